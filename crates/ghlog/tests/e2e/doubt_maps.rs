//! `ghlog pseudolabel --maps` and per-class `--min-confidence` end to end with a real ONNX
//! Runtime and the test models: the agreement map counts the sources (checked against the
//! sources' own topics), the confidence map is 0 exactly where nothing is labelled and never
//! below a threshold where something is, the survival table adds up against runs without
//! thresholds, `ghlog train` reads such a log as before, and a killed run with maps resumes to
//! the uninterrupted run's bytes.

use std::path::{Path, PathBuf};

use crate::common::{code, ghlog, kill_once_written, raw_topics, runtime_available, s, stderr};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

const CAM: &str = "/camera/image_raw";

fn setup(dir: &Path, frames: u32, size: (u32, u32)) -> (PathBuf, PathBuf) {
    let models = write_test_models(&dir.join("models")).unwrap();
    let log = dir.join("run.mcap");
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(frames)
        .size(size.0, size.1);
    write_log(&log, &spec).unwrap();
    (log, models)
}

/// Runs pseudolabel with `extra` into `out` and returns its JSON report.
fn pseudolabel(log: &Path, models: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "pseudolabel".to_string(),
        s(log),
        "--models".into(),
        s(models),
        "-o".into(),
        s(out),
        "--json".into(),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = ghlog(&args);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn agreement_counts_the_agreeing_sources_and_confidence_marks_exactly_the_labels() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models) = setup(dir.path(), 4, (120, 90));
    for (fusion, threshold) in [
        ("majority", "0.22"),
        ("unanimity", "0.22"),
        ("soft", "0.42"),
    ] {
        let out = dir.path().join(format!("{fusion}.mcap"));
        pseudolabel(
            &log,
            &models,
            &out,
            &[
                "--maps",
                "--keep-sources",
                "--fusion",
                fusion,
                "--min-confidence",
                threshold,
            ],
        );
        let topics = raw_topics(&out);
        // The Foxglove layout in docs/ shows topics such a run writes.
        let layout: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(crate::common::workspace().join("docs/foxglove-layout.json"))
                .unwrap(),
        )
        .unwrap();
        for panel in layout["configById"].as_object().unwrap().values() {
            let shown = panel["imageMode"]["imageTopic"].as_str().unwrap();
            let camera = shown == format!("{CAM}/compressed");
            assert!(
                camera || topics.contains_key(shown),
                "the layout shows `{shown}`"
            );
        }
        // `ghlog layout` shows what this log has: the camera and its seven label views.
        let generated = dir.path().join(format!("{fusion}-layout.json"));
        let o = ghlog(&["layout", &s(&out), "-o", &s(&generated)]);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        let layout: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&generated).unwrap()).unwrap();
        let shown: Vec<&str> = layout["configById"]
            .as_object()
            .unwrap()
            .values()
            .map(|p| p["imageMode"]["imageTopic"].as_str().unwrap())
            .collect();
        assert_eq!(shown.len(), 8, "{shown:?}");
        for t in &shown {
            assert!(
                topics.contains_key(*t) || *t == format!("{CAM}/compressed"),
                "{t}"
            );
        }
        // Every panel is placed in the layout tree exactly once.
        let tree = layout["layout"].to_string();
        for id in layout["configById"].as_object().unwrap().keys() {
            assert_eq!(
                tree.matches(&format!("\"{id}\"")).count(),
                1,
                "{id} in {tree}"
            );
        }
        let topic = |sfx: &str| &topics[&format!("{CAM}{sfx}")];
        let fused = topic("/pseudolabel");
        let (agreement, view, confidence) = (
            topic("/pseudolabel/agreement"),
            topic("/pseudolabel/agreement/color"),
            topic("/pseudolabel/confidence"),
        );
        let sources: Vec<_> = ["camvid", "cityscapes", "forest"]
            .iter()
            .map(|n| topic(&format!("/source/{n}")))
            .collect();
        assert_eq!(fused.len(), 4, "{fusion}");
        // Each source's prediction has its colour view too, one frame for each labelled one.
        for n in ["camvid", "cityscapes", "forest"] {
            let view = topic(&format!("/source/{n}/color"));
            assert_eq!(view.len(), 4, "{fusion} {n}");
            for (t, (w, h, px)) in view {
                assert_eq!((*w, *h), (fused[t].0, fused[t].1));
                assert_eq!(px.len(), fused[t].2.len() * 3);
            }
        }
        let floor = (threshold.parse::<f32>().unwrap() * 255.0).floor() as u8;
        let (mut labelled, mut disagreeing) = (0, 0);
        for (t, (w, h, labels)) in fused {
            assert_eq!(agreement[t].0, *w);
            assert_eq!((view[t].0, view[t].1), (*w, *h));
            assert_eq!(view[t].2.len(), labels.len() * 3, "{fusion}: rgb8 view");
            for (i, &l) in labels.iter().enumerate() {
                let (a, c) = (agreement[t].2[i], confidence[t].2[i]);
                if l == 255 {
                    assert_eq!((a, c), (0, 0), "{fusion} frame {t} pixel {i}");
                    continue;
                }
                labelled += 1;
                let want = sources.iter().filter(|src| src[t].2[i] == l).count() as u8;
                assert_eq!(a, want, "{fusion} frame {t} pixel {i}: agreement");
                disagreeing += usize::from(a < 3);
                assert!(
                    c >= floor && c > 0,
                    "{fusion} frame {t} pixel {i}: confidence {c} below the threshold"
                );
            }
        }
        assert!(labelled > 0, "{fusion}: nothing labelled");
        // `ghlog train` reads such a log as its frames and labels: the maps are no cameras.
        let ds =
            ghlog_train::data::load(&out, None, &Default::default(), Default::default()).unwrap();
        assert_eq!(ds.samples.len(), 4, "{fusion}");
        for sample in &ds.samples {
            assert_eq!(sample.label.ids, fused[&sample.log_time_ns].2, "{fusion}");
        }
        if fusion == "unanimity" {
            assert_eq!(disagreeing, 0, "unanimity labels only where all agree");
        } else {
            assert!(disagreeing > 0, "{fusion}: the sources never disagree");
        }
    }
}

#[test]
fn the_survival_table_adds_up_against_a_run_without_thresholds() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models) = setup(dir.path(), 3, (96, 72));
    // The test models are unsure (max softmax 0.16-0.31 per source, 0.31-0.5 fused by soft):
    // thresholds within those ranges remove a share.
    for (fusion, thresholds) in [
        ("unanimity", "plant=0.25,ground=0.22"),
        ("soft", "plant=0.45,ground=0.4"),
    ] {
        let plain = pseudolabel(
            &log,
            &models,
            &dir.path().join(format!("{fusion}-plain.mcap")),
            &["--fusion", fusion],
        );
        let per_class = pseudolabel(
            &log,
            &models,
            &dir.path().join(format!("{fusion}-thresholds.mcap")),
            &["--fusion", fusion, "--min-confidence", thresholds],
        );
        assert!(plain["survival"].as_array().unwrap().is_empty());
        let table = per_class["survival"].as_array().unwrap();
        let names: Vec<&str> = table.iter().map(|r| r["class"].as_str().unwrap()).collect();
        assert_eq!(names, ["plant", "artificial_object", "ground"], "{fusion}");
        let mut removed = 0;
        for (i, row) in table.iter().enumerate() {
            let (before, kept) = (
                row["before"].as_u64().unwrap(),
                row["kept"].as_u64().unwrap(),
            );
            // Without thresholds the fusion gives `before`; with them the output has `kept`.
            assert_eq!(
                before,
                plain["pixel_counts"][names[i]].as_u64().unwrap(),
                "{fusion}: {row}"
            );
            assert_eq!(
                kept,
                per_class["pixel_counts"][names[i]].as_u64().unwrap(),
                "{fusion}: {row}"
            );
            assert_eq!(row["removed"].as_u64().unwrap(), before - kept);
            removed += before - kept;
        }
        let plant: f64 = thresholds[6..10].parse().unwrap();
        assert_eq!(table[0]["threshold"], plant);
        assert_eq!(table[1]["threshold"], 0.0);
        // A class without a threshold loses nothing; the thresholds removed something.
        assert_eq!(table[1]["removed"], 0, "{fusion}");
        assert!(removed > 0, "{fusion}: the thresholds removed nothing");
        let kept: u64 = table.iter().map(|r| r["kept"].as_u64().unwrap()).sum();
        assert!(kept > 0, "{fusion}: the thresholds removed everything");
    }
    // A class the config does not have is refused before any frame, naming the classes.
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("bad.mcap")),
        "--min-confidence",
        "tree=0.5",
    ]);
    let err = stderr(&o);
    assert_eq!(code(&o), 1, "{err}");
    assert!(err.contains("`tree`") && err.contains("`plant`"), "{err}");
    assert!(!dir.path().join("bad.mcap").exists());
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--min-confidence",
        "1.5",
    ]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("within 0..1"), "{}", stderr(&o));
}

#[test]
fn a_killed_run_with_maps_resumes_to_the_uninterrupted_bytes() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models) = setup(dir.path(), 200, (320, 240));
    let whole = dir.path().join("whole.mcap");
    pseudolabel(&log, &models, &whole, &["--maps", "--threads", "1"]);
    let out = dir.path().join("long.pseudo.mcap");
    let args = [
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
        "--maps",
        "--resume",
        "--json",
        "--threads",
        "1",
    ]
    .map(str::to_string);
    let log_size = std::fs::metadata(&log).unwrap().len();
    kill_once_written(&args, dir.path(), "long.pseudo.mcap", log_size / 2);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = ghlog(&args);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        report["resumed_frames"].as_u64().unwrap() > 0,
        "nothing resumed"
    );
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&whole).unwrap(),
        "the resumed output differs from the uninterrupted run's"
    );
}
