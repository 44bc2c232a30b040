//! Reader behaviour on generated logs: indexed and scanned reads agree, truncated logs keep
//! every complete message, corrupt chunks are errors, and a read-write-read round trip holds.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};

/// Messages as (topic, log time, bytes), warnings, and the error that ended the read.
type ReadAll = (Vec<(String, u64, Vec<u8>)>, Vec<String>, Option<String>);

fn read_all(paths: &[PathBuf], filter: &ReadFilter) -> ReadAll {
    let set = LogSet::open(paths).unwrap();
    let mut messages = Vec::new();
    let mut warnings = Vec::new();
    let mut error = None;
    for ev in set.read(filter).unwrap() {
        match ev {
            Ok(ReadEvent::Message(m)) => {
                messages.push((m.channel.topic.clone(), m.log_time, m.data))
            }
            Ok(ReadEvent::Truncated {
                offset, messages, ..
            }) => warnings.push(format!("truncated at {offset} after {messages}")),
            Ok(ReadEvent::Damaged { reason, .. }) => warnings.push(format!("damaged: {reason}")),
            Err(e) => error = Some(e.to_string()),
        }
    }
    (messages, warnings, error)
}

fn spec(frames: u32) -> LogSpec {
    let mut s = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
        .frames(frames)
        .size(64, 48);
    // Small chunks so that a cut lands after several complete chunks.
    s.chunk_size = 8 * 1024;
    s
}

fn copy_truncated(src: &Path, dst: &Path, keep: usize) {
    let bytes = std::fs::read(src).unwrap();
    std::fs::write(dst, &bytes[..keep]).unwrap();
}

#[test]
fn indexed_and_scanned_reads_give_the_same_messages() {
    let dir = tempfile::tempdir().unwrap();
    let indexed = dir.path().join("indexed.mcap");
    let scanned = dir.path().join("scanned.mcap");
    write_log(&indexed, &spec(30)).unwrap();
    let mut unchunked = spec(30);
    unchunked.chunked = false;
    write_log(&scanned, &unchunked).unwrap();
    let set = LogSet::open(&[indexed.clone(), scanned.clone()]).unwrap();
    assert!(set.files()[0].is_indexed());
    assert!(!set.files()[1].is_indexed());
    let (a, wa, ea) = read_all(&[indexed], &ReadFilter::default());
    let (b, wb, eb) = read_all(&[scanned], &ReadFilter::default());
    assert_eq!((wa.len(), wb.len(), ea, eb), (0, 0, None, None));
    assert_eq!(a.len(), 30 + 6);
    assert_eq!(a, b);
}

#[test]
fn time_and_channel_filters_apply_in_both_modes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.mcap");
    let t = write_log(&path, &spec(20)).unwrap();
    let times: Vec<u64> = t.keys().copied().collect();
    let filter = ReadFilter {
        channels: Some(std::sync::Arc::new(|c: &mcap::Channel<'_>| {
            c.topic.ends_with("compressed")
        })),
        start_ns: Some(times[5]),
        end_ns: Some(times[9]),
    };
    let (m, _, _) = read_all(std::slice::from_ref(&path), &filter);
    assert_eq!(
        m.iter().map(|x| x.1).collect::<Vec<_>>(),
        times[5..=9].to_vec()
    );
    let mut scanned = spec(20);
    scanned.chunked = false;
    let path2 = dir.path().join("b.mcap");
    write_log(&path2, &scanned).unwrap();
    let (m2, _, _) = read_all(&[path2], &filter);
    assert_eq!(m, m2);
}

#[test]
fn a_truncated_log_yields_every_complete_message_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    write_log(&full, &spec(40)).unwrap();
    let (all, _, _) = read_all(std::slice::from_ref(&full), &ReadFilter::default());
    let size = std::fs::metadata(&full).unwrap().len() as usize;
    for fraction in [0.3, 0.55, 0.8] {
        let cut = dir.path().join(format!("cut{fraction}.mcap"));
        copy_truncated(&full, &cut, (size as f64 * fraction) as usize);
        let (got, warnings, error) = read_all(&[cut], &ReadFilter::default());
        assert_eq!(error, None, "cut at {fraction}");
        assert_eq!(warnings.len(), 1, "cut at {fraction}: {warnings:?}");
        assert!(
            !got.is_empty() && got.len() < all.len(),
            "cut at {fraction}: {} of {}",
            got.len(),
            all.len()
        );
        // What was read is exactly a prefix of the full log.
        assert_eq!(&all[..got.len()], &got[..]);
    }
}

#[test]
fn a_corrupt_chunk_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crc.mcap");
    let mut s = spec(10);
    s.compression = None; // flip a byte of the payload itself, not of a compressed stream
    write_log(&path, &s).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() / 3;
    bytes[at] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let (_, _, error) = read_all(std::slice::from_ref(&path), &ReadFilter::default());
    let error = error.expect("a flipped byte must not go unnoticed");
    assert!(
        error.contains("crc.mcap") && error.contains("CRC"),
        "{error}"
    );
}

/// A log of uncompressed chunks whose first chunk's first record claims more bytes than the
/// chunk holds (its CRC cleared, as a writer that computes none leaves it).
fn log_with_a_record_past_its_chunk(dir: &Path, indexed: bool) -> PathBuf {
    let path = dir.join(if indexed {
        "indexed.mcap"
    } else {
        "scanned.mcap"
    });
    let mut s = spec(6);
    s.compression = None;
    write_log(&path, &s).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let at = summary.chunk_indexes[0].chunk_start_offset as usize;
    // Chunk: opcode, length, start and end time, uncompressed size, CRC, compression "",
    // records length, then the records.
    let crc = at + 9 + 24;
    bytes[crc..crc + 4].copy_from_slice(&[0; 4]);
    let records_len = u64::from_le_bytes(bytes[at + 41..at + 49].try_into().unwrap());
    let first = at + 49;
    bytes[first + 1..first + 9].copy_from_slice(&(records_len + 100).to_le_bytes());
    if !indexed {
        // Cut the summary off: the file is scanned.
        let data_end = summary.chunk_indexes.last().unwrap();
        let end = (data_end.chunk_start_offset + data_end.chunk_length) as usize;
        bytes.truncate(end);
    }
    std::fs::write(&path, &bytes).unwrap();
    path
}

#[test]
fn a_record_running_past_its_uncompressed_chunk_is_an_error_not_a_wrap() {
    let dir = tempfile::tempdir().unwrap();
    for indexed in [true, false] {
        let path = log_with_a_record_past_its_chunk(dir.path(), indexed);
        assert_eq!(
            LogSet::open(std::slice::from_ref(&path)).unwrap().files()[0].is_indexed(),
            indexed
        );
        // The error comes from the first read of the chunk (when the stream starts, or later).
        let set = LogSet::open(std::slice::from_ref(&path)).unwrap();
        let error = match set.read(&ReadFilter::default()) {
            Err(e) => Some(e.to_string()),
            Ok(stream) => {
                let mut error = None;
                for ev in stream {
                    match ev {
                        // The chunk's first record runs past it: nothing of it, or after it.
                        Ok(ReadEvent::Message(m)) => panic!("indexed {indexed}: read {m:?}"),
                        Ok(_) => {}
                        Err(e) => error = Some(e.to_string()),
                    }
                }
                error
            }
        };
        let error = error.unwrap_or_else(|| panic!("indexed {indexed}: no error"));
        assert!(
            error.contains("runs past the chunk's end")
                && error.contains(&path.display().to_string()),
            "indexed {indexed}: {error}"
        );
        // The copy pseudolabel and segment make reads through the same scan.
        let mut reader = ghlog_mcap::read::RecordReader::open(&path).unwrap();
        let verdict = loop {
            match reader.next_record() {
                Ok(Some(_)) => continue,
                Ok(None) => break None,
                Err(e) => break Some(e.to_string()),
            }
        };
        let verdict = verdict.unwrap_or_else(|| panic!("indexed {indexed}: the copy read on"));
        assert!(verdict.contains("runs past the chunk's end"), "{verdict}");
    }
}

#[test]
fn several_files_merge_into_one_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let mut paths = Vec::new();
    // Three splits whose frames interleave in time.
    for k in 0..3u64 {
        let mut s = spec(5).seed(k);
        s.start_ns = ghlog_fixtures::START_NS + k * 33_000_000;
        s.status_topic = false;
        let p = dir.path().join(format!("bag_{k}.mcap"));
        write_log(&p, &s).unwrap();
        paths.push(p);
    }
    let (m, _, _) = read_all(&[dir.path().to_path_buf()], &ReadFilter::default());
    let times: Vec<u64> = m.iter().map(|x| x.1).collect();
    let mut sorted = times.clone();
    sorted.sort();
    assert_eq!(times.len(), 15);
    assert_eq!(times, sorted);
}

#[test]
fn read_write_read_round_trip_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.mcap");
    write_log(&src, &spec(12)).unwrap();
    let set = LogSet::open(std::slice::from_ref(&src)).unwrap();
    let first: Vec<_> = set
        .read(&ReadFilter::default())
        .unwrap()
        .map(|e| e.unwrap())
        .collect();
    let dst = dir.path().join("dst.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&dst).unwrap(),
        ))
        .unwrap();
        let mut ids: BTreeMap<String, u16> = BTreeMap::new();
        for ev in &first {
            let ReadEvent::Message(m) = ev else {
                panic!("warning in a clean log")
            };
            let id = *ids.entry(m.channel.topic.clone()).or_insert_with(|| {
                let s = m.channel.schema.as_ref().unwrap();
                let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
                w.add_channel(
                    sid,
                    &m.channel.topic,
                    &m.channel.message_encoding,
                    &BTreeMap::new(),
                )
                .unwrap()
            });
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                },
                &m.data,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    let (a, _, _) = read_all(&[src], &ReadFilter::default());
    let (b, _, _) = read_all(&[dst], &ReadFilter::default());
    assert_eq!(a, b);
}

/// Chunks that overlap in time (a writer that writes a frame's labels a few frames late, as
/// ghlog's own outputs do) are merged: an indexed read gives every message in log time order,
/// ties in the order written, as the mcap library's own reader does.
#[test]
fn overlapping_chunks_are_read_in_log_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("overlap.mcap");
    {
        let options = mcap::WriteOptions::new().chunk_size(Some(256));
        let mut w = options
            .create(std::io::BufWriter::new(
                std::fs::File::create(&path).unwrap(),
            ))
            .unwrap();
        let camera = w
            .add_channel(0, "/camera", "raw", &BTreeMap::new())
            .unwrap();
        let labels = w
            .add_channel(0, "/labels", "raw", &BTreeMap::new())
            .unwrap();
        let mut write = |channel_id: u16, t: u64| {
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: t as u32,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &[channel_id as u8; 100])
                .unwrap();
        };
        // The labels of frame k are written after frame k + 5.
        for k in 0..40u64 {
            write(camera, k);
            if k >= 5 {
                write(labels, k - 5);
            }
        }
        for k in 35..40u64 {
            write(labels, k);
        }
        w.finish().unwrap();
    }
    assert!(LogSet::open(std::slice::from_ref(&path)).unwrap().files()[0].is_indexed());
    let (messages, warnings, error) = read_all(&[path], &ReadFilter::default());
    assert_eq!((warnings.len(), error), (0, None));
    let order: Vec<(u64, &str)> = messages
        .iter()
        .map(|(topic, t, _)| (*t, topic.as_str()))
        .collect();
    let mut want: Vec<(u64, &str)> = (0..40u64)
        .flat_map(|k| [(k, "/camera"), (k, "/labels")])
        .collect();
    want.sort();
    assert_eq!(order, want);
}
