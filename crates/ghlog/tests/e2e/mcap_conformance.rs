//! The official MCAP conformance suite (foxglove/mcap's `tests/conformance`, in the project's test
//! data as `mcap-conformance/`): every one of its valid files, in every layout of optional
//! features (chunks, message/chunk/metadata/attachment indexes, statistics, schemas and channels
//! repeated in the summary or not, summary offsets, records padded with bytes of later format
//! versions), is read as its JSON spec says it holds, with exit 0 and no warning:
//!
//! - `ghlog info --json`: the message count, the time range, the per-topic counts, the metadata
//!   and attachment counts and the attachments' names;
//! - `ghlog info --metadata --json`: every metadata record's name and values, in order;
//! - the reads every command goes through: `LogSet::read` (extract, pseudolabel, segment, score,
//!   select, train's loader) gives every message with its topic, times, sequence and bytes, and
//!   `RecordReader` (the copy `pseudolabel` and `segment` write) every record of the data
//!   section, by type.
//!
//! A file of the suite this test does not check fails it. Skips, saying so, when the test data
//! is not there.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};
use ghlog_mcap::read::{RecordEvent, RecordReader};
use mcap::records::Record;
use serde_json::Value;

fn suite() -> Option<PathBuf> {
    let p = crate::common::workspace().join("../shared/data/mcap-conformance");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} not found", p.display());
        None
    }
}

/// One message as the spec and ghlog both give it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Msg {
    log_time: u64,
    publish_time: u64,
    sequence: u32,
    topic: String,
    data: Vec<u8>,
}

/// What a spec says a file holds.
#[derive(Debug, Default)]
struct Expected {
    /// Records of the data section by type (the spec's names), chunks and message indexes
    /// aside (the spec lists the records inside chunks, not the chunks).
    data_records: BTreeMap<String, usize>,
    messages: Vec<Msg>,
    metadata: Vec<(String, BTreeMap<String, String>)>,
    attachments: Vec<String>,
}

fn field<'a>(record: &'a Value, name: &str) -> &'a Value {
    record["fields"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f[0] == name)
        .map(|f| &f[1])
        .unwrap_or_else(|| panic!("no field `{name}` in {record}"))
}

fn number(v: &Value) -> u64 {
    v.as_str().unwrap().parse().unwrap()
}

fn text(v: &Value) -> String {
    v.as_str().unwrap().to_string()
}

fn bytes(v: &Value) -> Vec<u8> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|b| b.as_str().unwrap().parse().unwrap())
        .collect()
}

fn string_map(v: &Value) -> BTreeMap<String, String> {
    v.as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| (k.clone(), text(v)))
        .collect()
}

fn expected(spec: &Value) -> Expected {
    let mut out = Expected::default();
    let mut topics: BTreeMap<u64, String> = BTreeMap::new();
    for r in spec["records"].as_array().unwrap() {
        let kind = r["type"].as_str().unwrap();
        if kind == "DataEnd" {
            break;
        }
        *out.data_records.entry(kind.to_string()).or_default() += 1;
        match kind {
            "Channel" => {
                topics.insert(number(field(r, "id")), text(field(r, "topic")));
            }
            "Message" => out.messages.push(Msg {
                log_time: number(field(r, "log_time")),
                publish_time: number(field(r, "publish_time")),
                sequence: number(field(r, "sequence")) as u32,
                topic: topics[&number(field(r, "channel_id"))].clone(),
                data: bytes(field(r, "data")),
            }),
            "Metadata" => out
                .metadata
                .push((text(field(r, "name")), string_map(field(r, "metadata")))),
            "Attachment" => out.attachments.push(text(field(r, "name"))),
            _ => {}
        }
    }
    out
}

fn record_kind(r: &Record<'_>) -> Option<&'static str> {
    Some(match r {
        Record::Header(_) => "Header",
        Record::Schema { .. } => "Schema",
        Record::Channel(_) => "Channel",
        Record::Message { .. } => "Message",
        Record::Metadata(_) => "Metadata",
        Record::Attachment { .. } => "Attachment",
        Record::Statistics(_) => "Statistics",
        Record::ChunkIndex(_) => "ChunkIndex",
        Record::MetadataIndex(_) => "MetadataIndex",
        Record::AttachmentIndex(_) => "AttachmentIndex",
        Record::SummaryOffset(_) => "SummaryOffset",
        Record::Footer(_) => "Footer",
        Record::DataEnd(_) => "DataEnd",
        // Not listed by the spec: the records of a chunk are.
        Record::MessageIndex(_) | Record::Chunk { .. } => return None,
        Record::Unknown { .. } => "Unknown",
    })
}

/// Every difference between what ghlog reads of `file` and what `spec` says it holds.
fn check(file: &Path, spec: &Value) -> Vec<String> {
    let want = expected(spec);
    let mut problems = Vec::new();
    let mut differ = |what: &str, got: String, wanted: String| {
        if got != wanted {
            problems.push(format!("{what}: ghlog {got}, spec {wanted}"));
        }
    };

    // `ghlog info --json`.
    let o = crate::common::ghlog(&["info", "--json", &crate::common::s(file)]);
    differ(
        "info exit code and stderr",
        format!(
            "{} {:?}",
            crate::common::code(&o),
            crate::common::stderr(&o)
        ),
        "0 \"\"".into(),
    );
    if let Ok(info) = serde_json::from_slice::<Value>(&o.stdout) {
        differ(
            "info warnings",
            info["warnings"].to_string(),
            "[]".to_string(),
        );
        differ(
            "message count",
            info["message_count"].to_string(),
            want.messages.len().to_string(),
        );
        let times = |f: fn(&Msg) -> u64| want.messages.iter().map(f);
        differ(
            "time range",
            format!("{} .. {}", info["start_ns"], info["end_ns"]),
            match (times(|m| m.log_time).min(), times(|m| m.log_time).max()) {
                (Some(s), Some(e)) => format!("{s} .. {e}"),
                _ => "null .. null".into(),
            },
        );
        let mut counts: BTreeMap<String, u64> = BTreeMap::new();
        for m in &want.messages {
            *counts.entry(m.topic.clone()).or_default() += 1;
        }
        let got: BTreeMap<String, u64> = info["channels"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|c| c["message_count"].as_u64() != Some(0))
            .map(|c| (text(&c["topic"]), c["message_count"].as_u64().unwrap()))
            .collect();
        differ(
            "per-topic counts",
            format!("{got:?}"),
            format!("{counts:?}"),
        );
        let f = &info["files"][0];
        differ(
            "metadata and attachment counts",
            format!("{} {}", f["metadata"], f["attachments"]),
            format!("{} {}", want.metadata.len(), want.attachments.len()),
        );
        differ(
            "attachment names",
            f["attachment_names"].to_string(),
            serde_json::to_string(&want.attachments).unwrap(),
        );
    } else {
        differ("info --json", "no JSON".into(), "JSON".into());
    }

    // `ghlog info --metadata --json`.
    let o = crate::common::ghlog(&["info", "--metadata", "--json", &crate::common::s(file)]);
    differ(
        "info --metadata exit code and stderr",
        format!(
            "{} {:?}",
            crate::common::code(&o),
            crate::common::stderr(&o)
        ),
        "0 \"\"".into(),
    );
    let got: Vec<(String, BTreeMap<String, String>)> = serde_json::from_slice::<Value>(&o.stdout)
        .ok()
        .and_then(|v| v.as_array().cloned())
        .unwrap_or_default()
        .iter()
        .map(|r| (text(&r["name"]), string_map(&r["values"])))
        .collect();
    differ(
        "metadata records",
        format!("{got:?}"),
        format!("{:?}", want.metadata),
    );

    // The message read of every command.
    let mut got = Vec::new();
    let mut warnings = Vec::new();
    match LogSet::open(&[file.to_path_buf()]).and_then(|set| {
        for ev in set.read(&ReadFilter::default())? {
            match ev? {
                ReadEvent::Message(m) => got.push(Msg {
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    sequence: m.sequence,
                    topic: m.channel.topic.clone(),
                    data: m.data,
                }),
                other => warnings.extend(other.warning()),
            }
        }
        Ok(())
    }) {
        Ok(()) => {
            got.sort();
            let mut wanted = want.messages.clone();
            wanted.sort();
            differ("messages read", format!("{got:?}"), format!("{wanted:?}"));
            differ("read warnings", format!("{warnings:?}"), "[]".into());
        }
        Err(e) => differ("read", format!("error {e}"), "no error".into()),
    }

    // The record copy of pseudolabel and segment.
    let mut kinds: BTreeMap<String, usize> = BTreeMap::new();
    let copied = RecordReader::open(file).and_then(|mut reader| {
        while let Some(ev) = reader.next_record()? {
            match ev {
                RecordEvent::Record(r) => {
                    if let Some(k) = record_kind(&r) {
                        *kinds.entry(k.to_string()).or_default() += 1;
                    }
                }
                other => warnings.push(format!("{other:?}")),
            }
        }
        Ok(())
    });
    match copied {
        Ok(()) => {
            differ(
                "data-section records by type",
                format!("{kinds:?}"),
                format!("{:?}", want.data_records),
            );
            differ("record warnings", format!("{warnings:?}"), "[]".into());
        }
        Err(e) => differ("records", format!("error {e}"), "no error".into()),
    }
    problems
}

#[test]
fn every_file_of_the_mcap_conformance_suite_reads_as_its_spec_says() {
    let Some(dir) = suite() else { return };
    let mut files: Vec<PathBuf> = crate::common::walk(&dir)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    // The suite's size: a file lost on the way would otherwise pass unseen.
    assert_eq!(files.len(), 416, "the suite has 416 valid files");
    let mut failed = Vec::new();
    for file in &files {
        let spec_path = file.with_extension("json");
        let Ok(spec_text) = std::fs::read(&spec_path) else {
            failed.push(format!("{}: no spec beside it", file.display()));
            continue;
        };
        let spec: Value = serde_json::from_slice(&spec_text).unwrap();
        for p in check(file, &spec) {
            failed.push(format!(
                "{}: {p}",
                file.strip_prefix(&dir).unwrap().display()
            ));
        }
    }
    let bad_files: std::collections::BTreeSet<&str> = failed
        .iter()
        .map(|f| f.split(':').next().unwrap_or(""))
        .collect();
    assert!(
        failed.is_empty(),
        "{} of {} files differ from their spec:\n{}",
        bad_files.len(),
        files.len(),
        failed.join("\n")
    );
}
