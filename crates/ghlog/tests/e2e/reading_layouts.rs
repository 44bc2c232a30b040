//! Camera logs in every layout of MCAP's optional features (`ghlog_fixtures::layout`: chunks,
//! message/chunk/metadata/attachment indexes, statistics, schemas and channels repeated in the
//! summary or not, summary offsets, padded records) give every frame, their metadata record and
//! their attachment, with exit 0 and no warning: all 320 layouts through `info` and the reads
//! every command shares (`LogSet::read`, `RecordReader`), and a layout of each reading path
//! through `extract`, `pseudolabel`, `select --models` and `plan`.

use std::path::{Path, PathBuf};

use crate::common::{code, ghlog, s, stderr};
use ghlog_fixtures::layout::{
    all_layouts, layout_name, write_layout_log, Feature, LAYOUT_ATTACHMENT, LAYOUT_METADATA,
};
use ghlog_fixtures::{FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;
use ghlog_mcap::read::{LogFile, LogSet, ReadEvent, ReadFilter};
use ghlog_mcap::read::{RecordEvent, RecordReader};
use serde_json::Value;

const FRAMES: u32 = 5;
const TOPIC: &str = "/camera/image_raw";

fn spec() -> LogSpec {
    LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(FRAMES)
        .size(32, 24)
        .topic(TOPIC)
}

/// The frames' (log time, bytes) as the generator wrote them.
fn written_frames(spec: &LogSpec) -> Vec<(u64, Vec<u8>)> {
    (0..spec.frames)
        .map(|i| (spec.log_time(i), ghlog_fixtures::frame(spec, i).unwrap().0))
        .collect()
}

/// What the reads shared by every command give of a log.
struct LibraryView {
    /// Its frames: log time and bytes.
    frames: Vec<(u64, Vec<u8>)>,
    /// The layout values of its layout metadata records.
    layouts: Vec<String>,
    /// Its attachments' names.
    attachments: Vec<String>,
    /// The warnings of the reads.
    warnings: Vec<String>,
}

fn library_view(log: &Path) -> LibraryView {
    let set = LogSet::open(&[log.to_path_buf()]).unwrap();
    let mut frames = Vec::new();
    let mut warnings = Vec::new();
    for ev in set.read(&ReadFilter::images()).unwrap() {
        match ev.unwrap() {
            ReadEvent::Message(m) => frames.push((m.log_time, m.data)),
            other => warnings.extend(other.warning()),
        }
    }
    frames.sort();
    let mut reader = RecordReader::open(log).unwrap();
    let mut copied = 0;
    while let Some(ev) = reader.next_record().unwrap() {
        match ev {
            RecordEvent::Record(mcap::records::Record::Message { .. }) => copied += 1,
            RecordEvent::Record(_) => {}
            other => warnings.push(format!("{other:?}")),
        }
    }
    assert_eq!(copied, FRAMES, "{}: messages copied", log.display());
    let file = LogFile::open(log).unwrap();
    let ghlog_mcap::read::MetadataAndAttachments {
        metadata,
        attachments,
    } = file.metadata_and_attachments().unwrap();
    let layouts = metadata
        .into_iter()
        .filter(|(n, _)| n == LAYOUT_METADATA)
        .map(|(_, v)| v["layout"].clone())
        .collect();
    LibraryView {
        frames,
        layouts,
        attachments: attachments.into_iter().map(|a| a.name).collect(),
        warnings,
    }
}

#[test]
fn every_layout_gives_every_frame_its_metadata_and_its_attachment() {
    let dir = tempfile::tempdir().unwrap();
    let spec = spec();
    let want = written_frames(&spec);
    let layouts = all_layouts();
    assert_eq!(layouts.len(), 320);
    for layout in &layouts {
        let name = layout_name(layout);
        let log = dir.path().join(format!("{name}.mcap"));
        write_layout_log(&log, &spec, layout).unwrap();
        let view = library_view(&log);
        assert_eq!(view.frames, want, "{name}: frames read");
        assert_eq!(view.layouts, vec![name.clone()], "{name}: metadata");
        assert_eq!(
            view.attachments,
            vec![LAYOUT_ATTACHMENT],
            "{name}: attachments"
        );
        assert!(view.warnings.is_empty(), "{name}: {:?}", view.warnings);

        let o = ghlog(&["info", "--json", &s(&log)]);
        assert_eq!((code(&o), stderr(&o)), (0, String::new()), "{name}: info");
        let info: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(info["message_count"], FRAMES, "{name}");
        let camera = info["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == TOPIC)
            .unwrap_or_else(|| panic!("{name}: no camera in {info}"));
        assert_eq!(camera["message_count"], FRAMES, "{name}");
        assert_eq!(camera["image"]["width"], 32, "{name}");
        assert_eq!(info["files"][0]["metadata"], 1, "{name}");
        assert_eq!(
            info["files"][0]["attachment_names"],
            serde_json::json!([LAYOUT_ATTACHMENT]),
            "{name}"
        );
        assert_eq!(info["start_ns"], want[0].0, "{name}");
        assert_eq!(info["end_ns"], want[want.len() - 1].0, "{name}");
    }
}

/// A layout for each way a log is read: scanned (no summary; a summary without channels; one
/// with channels but not their schemas; statistics naming channels it does not list), indexed
/// (chunk indexes with a complete summary), with and without padding.
fn reading_paths() -> Vec<Vec<Feature>> {
    use Feature::*;
    let full = vec![
        Chunks,
        MessageIndexes,
        ChunkIndexes,
        Statistics,
        RepeatSchemas,
        RepeatChannels,
        MetadataAttachmentIndexes,
        SummaryOffsets,
    ];
    vec![
        vec![],
        vec![Padding],
        vec![Chunks, ChunkIndexes],
        vec![Chunks, ChunkIndexes, MessageIndexes, RepeatChannels],
        vec![Statistics, SummaryOffsets, Padding],
        full.clone(),
        [full, vec![Padding]].concat(),
    ]
}

fn frames_in(dir: &Path) -> usize {
    crate::common::walk(dir)
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .count()
}

#[test]
fn every_command_reads_every_frame_of_each_reading_path() {
    if !crate::common::runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let models = ghlog_fixtures::models::write_test_models(&d.join("models")).unwrap();
    let spec = spec();
    for layout in reading_paths() {
        let name = layout_name(&layout);
        let log: PathBuf = d.join(format!("{name}.mcap"));
        write_layout_log(&log, &spec, &layout).unwrap();
        let clean = |what: &str, o: &std::process::Output| {
            assert_eq!(code(o), 0, "{name}: {what}: {}", stderr(o));
            assert!(
                !stderr(o).contains("warning"),
                "{name}: {what}: {}",
                stderr(o)
            );
        };

        let out = d.join(format!("{name}.extract"));
        let o = ghlog(&["extract", &s(&log), "-o", &s(&out), "-q"]);
        clean("extract", &o);
        assert_eq!(frames_in(&out), FRAMES as usize, "{name}: extract");

        let pseudo = d.join(format!("{name}.pseudo.mcap"));
        let o = ghlog(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "-o",
            &s(&pseudo),
            "-q",
        ]);
        clean("pseudolabel", &o);
        let o = ghlog(&["info", "--json", &s(&pseudo)]);
        clean("info of the output", &o);
        let info: Value = serde_json::from_slice(&o.stdout).unwrap();
        let counts: Vec<(String, u64)> = info["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["topic"].as_str().unwrap().to_string(),
                    c["message_count"].as_u64().unwrap(),
                )
            })
            .collect();
        assert!(
            counts.contains(&(TOPIC.to_string(), FRAMES as u64))
                && counts.contains(&(format!("{TOPIC}/pseudolabel"), FRAMES as u64)),
            "{name}: pseudolabel output {counts:?}"
        );
        // The input's metadata record and attachment are copied.
        assert_eq!(
            info["files"][0]["attachment_names"],
            serde_json::json!([LAYOUT_ATTACHMENT]),
            "{name}"
        );
        let o = ghlog(&["info", "--metadata", LAYOUT_METADATA, &s(&pseudo)]);
        clean("info --metadata of the output", &o);

        let chosen = d.join(format!("{name}.select"));
        let o = ghlog(&[
            "select",
            &s(&log),
            "--models",
            &s(&models),
            "-n",
            "2",
            "--min-gap",
            "0",
            "-o",
            &s(&chosen),
            "--json",
            "-q",
        ]);
        clean("select", &o);
        let picked: Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(
            picked["chosen"].as_array().map(Vec::len),
            Some(2),
            "{name}: {picked}"
        );

        let manifest = d.join(format!("{name}.plan.jsonl"));
        let o = ghlog(&[
            "plan",
            &s(&log),
            "-o",
            &s(&manifest),
            "--out-dir",
            &s(&d.join(format!("{name}.plan"))),
        ]);
        clean("plan", &o);
        let lines = std::fs::read_to_string(&manifest).unwrap();
        assert_eq!(lines.lines().count(), 1, "{name}: plan");
    }
}
