//! `ghlog select` end to end on generated logs with a real ONNX Runtime: the chosen frames are
//! the most doubtful by an independent computation of the criteria from the log's own topics,
//! the written images and labels are the log's, gaps and determinism hold, and bad setups fail
//! clearly without touching anything.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::common::{code, ghlog, labelled, raw_topics, runtime_available, s, stderr, RawTopics};

const CAM: &str = "/camera/image_raw";

fn manifest(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Disagreement plus low confidence of every frame, computed here from the topics.
fn doubt(topics: &RawTopics) -> BTreeMap<u64, f64> {
    let sources: Vec<_> = ["camvid", "cityscapes", "forest"]
        .iter()
        .map(|n| &topics[&format!("{CAM}/source/{n}")])
        .collect();
    let confidence = &topics[&format!("{CAM}/pseudolabel/confidence")];
    confidence
        .iter()
        .map(|(t, (_, _, conf))| {
            let n = conf.len() as f64;
            let differ = (0..conf.len())
                .filter(|&i| {
                    let v = sources[0][t].2[i];
                    sources.iter().any(|s| s[t].2[i] != v)
                })
                .count() as f64;
            let mean = conf.iter().map(|&c| f64::from(c)).sum::<f64>() / (255.0 * n);
            (*t, differ / n + 1.0 - mean)
        })
        .collect()
}

#[test]
fn the_most_doubtful_frames_are_chosen_and_written_as_the_log_holds_them() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = labelled(dir.path(), "a", 30, 7);
    let before = std::fs::read(&log).unwrap();
    let topics = raw_topics(&log);
    let doubt = doubt(&topics);
    // The overlay tells doubt (unlabelled, some source gave a class: dark grey) from other
    // (every source said so: the camera pixel) and blends the labelled pixels.
    let (mut dark, mut other) = (0, 0);
    for (t, (_, _, fused)) in &topics[&format!("{CAM}/pseudolabel")] {
        let cam = &topics[CAM][t].2;
        let view = &topics[&format!("{CAM}/pseudolabel/color")][t].2;
        let srcs: Vec<&Vec<u8>> = ["camvid", "cityscapes", "forest"]
            .iter()
            .map(|n| &topics[&format!("{CAM}/source/{n}")][t].2)
            .collect();
        for (i, &l) in fused.iter().enumerate() {
            let (c, v) = (&cam[i * 3..i * 3 + 3], &view[i * 3..i * 3 + 3]);
            if l != 255 {
                assert_ne!(c, v, "frame {t} pixel {i}: a label not drawn");
            } else if srcs.iter().all(|s| s[i] == 255) {
                assert_eq!(c, v, "frame {t} pixel {i}: other is the camera pixel");
                other += 1;
            } else {
                let luma =
                    (299 * u32::from(c[0]) + 587 * u32::from(c[1]) + 114 * u32::from(c[2])) / 1000;
                assert_eq!(
                    v,
                    [(luma / 2) as u8; 3],
                    "frame {t} pixel {i}: doubt is dark grey"
                );
                dark += 1;
            }
        }
    }
    assert!(dark > 0 && other > 0, "dark {dark}, other {other}");
    let out = dir.path().join("pick");
    let args = [
        "select",
        &s(&log),
        "-n",
        "5",
        "--min-gap",
        "0",
        "--weights",
        "flicker=0,rarity=0",
        "-o",
        &s(&out),
        "--json",
    ];
    let o = ghlog(&args);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["frames"], 30);
    let lines = manifest(&out);
    assert_eq!(lines.len(), 5);
    // The five highest by the independent computation, best first.
    let mut ranked: Vec<(u64, f64)> = doubt.into_iter().collect();
    ranked.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let want: Vec<u64> = ranked[..5].iter().map(|r| r.0).collect();
    let got: Vec<u64> = lines
        .iter()
        .map(|l| l["log_time_ns"].as_u64().unwrap())
        .collect();
    assert_eq!(got, want);
    // Ranked from 1, as the console prints them.
    let ranks: Vec<u64> = lines.iter().map(|l| l["rank"].as_u64().unwrap()).collect();
    assert_eq!(ranks, [1, 2, 3, 4, 5]);
    for (l, (_, d)) in lines.iter().zip(&ranked) {
        assert!((l["score"].as_f64().unwrap() - d).abs() < 1e-9, "{l}");
        // The label PNG is the log's pseudo-label, the image its camera frame.
        let t = l["log_time_ns"].as_u64().unwrap();
        let label = crate::common::label_png(&out.join(l["label"].as_str().unwrap()));
        assert_eq!(
            label.into_raw(),
            topics[&format!("{CAM}/pseudolabel")][&t].2
        );
        let img = image::open(out.join(l["image"].as_str().unwrap())).unwrap();
        assert_eq!(img.to_rgb8().into_raw(), topics[CAM][&t].2);
    }
    assert_eq!(std::fs::read(&log).unwrap(), before, "the input changed");
    // `ghlog score` reads the manifest as the chosen frames' predictions.
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    for l in &lines {
        std::fs::copy(
            out.join(l["label"].as_str().unwrap()),
            gt.join(format!("{}.png", l["log_time_ns"])),
        )
        .unwrap();
    }
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("chosen={}", s(&out.join("manifest.jsonl"))),
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let score: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(score["predictions"][0]["counts"]["frames"], 5, "{score}");

    // The same inputs: the same choice, byte for byte; a used directory is refused.
    let o = ghlog(&args);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    let again = dir.path().join("again");
    let mut rerun = args.to_vec();
    let again_s = s(&again);
    *rerun.iter_mut().find(|a| **a == s(&out)).unwrap() = &again_s;
    assert_eq!(code(&ghlog(&rerun)), 0);
    // Every file but the report (its wall time and output path differ).
    let files = |d: &Path| -> BTreeMap<PathBuf, Vec<u8>> {
        crate::common::walk(d)
            .into_iter()
            .filter(|p| !p.ends_with("report.json"))
            .map(|p| {
                (
                    p.strip_prefix(d).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(files(&out).len(), 11);
    assert!(
        files(&out) == files(&again),
        "a rerun chose or wrote otherwise"
    );
}

#[test]
fn gaps_spread_over_logs_and_random_choices_keep_the_rules() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = labelled(dir.path(), "a", 40, 7);
    let b = labelled(dir.path(), "b", 40, 11);
    for extra in [&[][..], &["--random", "3"][..]] {
        let out = dir.path().join(format!("pick{}", extra.len()));
        let mut args = vec![
            "select".to_string(),
            s(&a),
            s(&b),
            "-n".into(),
            "6".into(),
            "--min-gap".into(),
            "0.5".into(),
            "-o".into(),
            s(&out),
        ];
        args.extend(extra.iter().map(|x| x.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        let lines = manifest(&out);
        assert_eq!(lines.len(), 6, "{extra:?}");
        let mut per_log: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for l in &lines {
            per_log
                .entry(l["log"].as_str().unwrap().to_string())
                .or_default()
                .push(l["log_time_ns"].as_u64().unwrap());
        }
        assert_eq!(per_log.len(), 2, "{extra:?}: both logs");
        for times in per_log.values_mut() {
            assert_eq!(times.len(), 3, "{extra:?}: three a log");
            times.sort_unstable();
            assert!(
                times.windows(2).all(|w| w[1] - w[0] >= 500_000_000),
                "{extra:?}: {times:?}"
            );
        }
        let scores: Vec<f64> = lines.iter().map(|l| l["score"].as_f64().unwrap()).collect();
        assert!(scores.windows(2).all(|w| w[0] >= w[1]), "{scores:?}");
    }
    // A log without labels is refused, naming it; nothing is written.
    let raw = dir.path().join("a.mcap");
    let out = dir.path().join("none");
    let o = ghlog(&["select", &s(&raw), "-o", &s(&out)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("a.mcap") && stderr(&o).contains("pseudolabel"),
        "{}",
        stderr(&o)
    );
    assert!(!out.join("manifest.jsonl").exists());
}

#[test]
fn given_a_models_config_select_pseudo_labels_first_and_chooses_the_same() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let models = ghlog_fixtures::models::write_test_models(&d.join("models")).unwrap();
    let log = d.join("cam.mcap");
    let spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Jpeg,
    )
    .frames(20)
    .size(96, 72);
    ghlog_fixtures::write_log(&log, &spec).unwrap();
    let before = std::fs::read(&log).unwrap();
    // In one go.
    let one = d.join("one");
    let o = ghlog(&[
        "select",
        &s(&log),
        "--models",
        &s(&models),
        "--fusion",
        "majority",
        "-n",
        "4",
        "--min-gap",
        "0.3",
        "-o",
        &s(&one),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(one.join("pseudolabel/cam.pseudo.mcap").is_file());
    assert_eq!(std::fs::read(&log).unwrap(), before, "the input changed");
    // In two steps.
    let pseudo = d.join("cam.pseudo.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--fusion",
        "majority",
        "--keep-sources",
        "--maps",
        "-o",
        &s(&pseudo),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let two = d.join("two");
    let o = ghlog(&[
        "select",
        &s(&pseudo),
        "-n",
        "4",
        "--min-gap",
        "0.3",
        "-o",
        &s(&two),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let strip = |v: Vec<serde_json::Value>| -> Vec<serde_json::Value> {
        v.into_iter()
            .map(|mut l| {
                l.as_object_mut().unwrap().remove("log");
                l
            })
            .collect()
    };
    let (a, b) = (strip(manifest(&one)), strip(manifest(&two)));
    assert_eq!(a.len(), 4);
    assert_eq!(a, b);
    // A used directory is refused before anything runs.
    let o = ghlog(&["select", &s(&log), "--models", &s(&models), "-o", &s(&one)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
}
