//! A real viewer opens every output kind: `rerun mcap convert` (rerun-sdk from PyPI, in
//! `.venv-rerunsdk`) turns each into a recording, and `rerun rrd print` lists what the viewer
//! gets: per topic an entity with one row per message, as an image where rerun decodes the
//! encoding (ROS 2 and Foxglove protobuf: the camera as an encoded image, the label topics as
//! images, `mono8` ids as depth images) and as raw messages where it does not (ROS 1 and
//! Foxglove JSON in rerun 0.41), and the `ghlog.pseudolabel` metadata record.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{ghlog, runtime_available, s, tool_python};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

const FRAMES: u64 = 4;
const CAM: &str = "/camera/image_raw";

fn ok(o: &std::process::Output) {
    assert!(o.status.success(), "{}", crate::common::stderr(o));
}

/// Rows per (entity, data kind) of a recording, as `rerun rrd print` lists its chunks
/// (`... with N rows (SIZE) - /entity - data columns: [Kind:field ...]`); the static channel
/// and schema description rows and the coordinate frame column left out.
fn recording_rows(rerun: &Path, xdg: &Path, mcap: &Path) -> BTreeMap<(String, String), u64> {
    let rrd = mcap.with_extension("rrd");
    let run = |args: &[&str]| {
        let o = Command::new(rerun)
            .args(args)
            .env("XDG_CONFIG_HOME", xdg)
            .env("XDG_DATA_HOME", xdg)
            .env("XDG_CACHE_HOME", xdg)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "rerun {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    run(&["mcap", "convert", &s(mcap), "-o", &s(&rrd)]);
    let text = run(&["rrd", "print", &s(&rrd)]);
    let mut rows = BTreeMap::new();
    for line in text.lines() {
        let Some((head, cols)) = line.split_once(" - data columns: [") else {
            continue;
        };
        let Some((left, entity)) = head.rsplit_once(" - ") else {
            continue;
        };
        let n: u64 = left
            .split_once(" with ")
            .and_then(|(_, r)| r.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no row count in `{line}`"));
        let kinds: Vec<&str> = cols
            .trim_end_matches(']')
            .split_whitespace()
            .map(|c| c.split(':').next().unwrap_or(c))
            .collect();
        if kinds
            .iter()
            .any(|k| k.starts_with("McapChannel") || k.starts_with("McapSchema"))
        {
            continue;
        }
        let mut kinds: Vec<&str> = kinds
            .into_iter()
            .filter(|k| *k != "CoordinateFrame")
            .collect();
        kinds.sort();
        kinds.dedup();
        *rows
            .entry((entity.to_string(), kinds.join(",")))
            .or_default() += n;
    }
    rows
}

fn expect(rows: &BTreeMap<(String, String), u64>, what: &str, entity: &str, kind: &str, n: u64) {
    let got = rows.get(&(entity.to_string(), kind.to_string()));
    assert_eq!(
        got,
        Some(&n),
        "{what}: {entity} as {kind}; the recording has {rows:#?}"
    );
}

/// What rerun makes of an image message of each encoding: (camera, labels, colour images).
fn kinds(encoding: &str) -> (&'static str, &'static str, &'static str) {
    match encoding {
        // Labels as PNG and colour views as JPEG (the defaults): encoded images.
        "ros2" | "foxglove-protobuf" => ("EncodedImage", "EncodedImage", "EncodedImage"),
        _ => ("EncodedImage", "McapMessage", "McapMessage"),
    }
}

#[test]
fn rerun_shows_every_output_kind_frame_by_frame() {
    if !runtime_available() {
        return;
    }
    let Some(py) = tool_python(".venv-rerunsdk", "rerun") else {
        return;
    };
    let rerun: PathBuf = py.with_file_name("rerun");
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let xdg = dir.join("xdg");
    std::fs::create_dir_all(&xdg).unwrap();
    let log = dir.join("run.mcap");
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
        .frames(FRAMES as u32)
        .size(128, 96);
    write_log(&log, &spec).unwrap();
    let models = write_test_models(&dir.join("models")).unwrap();
    let sources = ["camvid", "cityscapes", "forest"];

    // pseudolabel in each encoding; ROS 2 with every optional topic.
    for encoding in ["ros2", "ros1", "foxglove-protobuf", "foxglove-json"] {
        let out = dir.join(format!("pseudo-{encoding}.mcap"));
        ok(&ghlog(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "--keep-sources",
            "--maps",
            "--encoding",
            encoding,
            "-o",
            &s(&out),
            "-q",
        ]));
        let rows = recording_rows(&rerun, &xdg, &out);
        let (camera, ids, colour) = kinds(encoding);
        let what = format!("pseudolabel --encoding {encoding}");
        expect(&rows, &what, &format!("{CAM}/compressed"), camera, FRAMES);
        let mut id_topics = vec![
            format!("{CAM}/pseudolabel"),
            format!("{CAM}/pseudolabel/agreement"),
            format!("{CAM}/pseudolabel/confidence"),
        ];
        id_topics.extend(sources.iter().map(|src| format!("{CAM}/source/{src}")));
        let mut colour_topics = vec![
            format!("{CAM}/pseudolabel/color"),
            format!("{CAM}/pseudolabel/agreement/color"),
        ];
        colour_topics.extend(
            sources
                .iter()
                .map(|src| format!("{CAM}/source/{src}/color")),
        );
        for t in &id_topics {
            expect(&rows, &what, t, ids, FRAMES);
        }
        for t in &colour_topics {
            expect(&rows, &what, t, colour, FRAMES);
        }
        expect(&rows, &what, "/__mcap_metadata", "ghlog.pseudolabel", 1);
    }

    // segment: a small target model trained on the pseudo-labels, run over the log.
    let ds = dir.join("ds");
    ok(&ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.join("for-training.mcap")),
        "--export",
        &s(&ds),
        "-q",
    ]));
    let train = dir.join("train");
    ok(&ghlog(&[
        "train",
        &s(&ds),
        "-o",
        &s(&train),
        "--rounds",
        "1",
        "--epochs",
        "1",
        "--scale",
        "0.5",
        "--input",
        "96x64",
        "--batch",
        "4",
        "-q",
    ]));
    let out = dir.join("segment.mcap");
    ok(&ghlog(&[
        "segment",
        &s(&log),
        "--model",
        &s(&train.join("target.onnx")),
        "--maps",
        // The raw forms: rerun shows ids and maps as depth images, views as images.
        "--label-format",
        "raw",
        "--view-format",
        "raw",
        "-o",
        &s(&out),
        "-q",
    ]));
    let rows = recording_rows(&rerun, &xdg, &out);
    let what = "segment";
    expect(
        &rows,
        what,
        &format!("{CAM}/compressed"),
        "EncodedImage",
        FRAMES,
    );
    expect(
        &rows,
        what,
        &format!("{CAM}/segmentation"),
        "DepthImage",
        FRAMES,
    );
    expect(
        &rows,
        what,
        &format!("{CAM}/segmentation/color"),
        "Image",
        FRAMES,
    );
    for t in ["confidence", "agreement"] {
        expect(
            &rows,
            what,
            &format!("{CAM}/segmentation/{t}"),
            "DepthImage",
            FRAMES,
        );
    }
    expect(
        &rows,
        what,
        &format!("{CAM}/segmentation/agreement/color"),
        "Image",
        FRAMES,
    );
    assert!(
        rows.keys().any(|(e, _)| e == "/__mcap_metadata"),
        "segment's metadata record: {rows:#?}"
    );
}
