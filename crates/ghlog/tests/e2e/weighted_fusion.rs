//! Reliability-weighted fusion end to end with a real ONNX Runtime and the test models:
//! `ghlog score --reliability-out` writes each source's per-class precision and IoU as the score
//! measured them, `ghlog pseudolabel --fusion weighted --reliability` fuses exactly as an
//! independent computation from the sources' own topics and those weights says, and a file that
//! does not fit the models config is refused, naming what is missing.

use std::path::Path;

use crate::common::{code, ghlog, raw_topics, runtime_available, s, stderr};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

const CAM: &str = "/camera/image_raw";
const SOURCES: [&str; 3] = ["camvid", "cityscapes", "forest"];

fn ok(args: &[&str]) -> Vec<u8> {
    let o = ghlog(args);
    assert!(code(&o) == 0 || code(&o) == 3, "{args:?}: {}", stderr(&o));
    o.stdout
}

#[test]
fn weights_come_from_the_score_and_votes_are_weighted_by_them() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let models = write_test_models(&d.join("models")).unwrap();
    let log = d.join("run.mcap");
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(6)
        .size(96, 72);
    let labels = write_log(&log, &spec).unwrap();
    let gt = d.join("gt");
    write_labels(&gt, &labels).unwrap();
    let sources = d.join("sources.mcap");
    ok(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--keep-sources",
        "-o",
        &s(&sources),
    ]);
    let rel = d.join("reliability.json");
    let preds: Vec<String> = SOURCES
        .iter()
        .map(|n| format!("{n}={}:{CAM}/source/{n}", s(&sources)))
        .collect();
    let mut args = vec!["score", "--gt", gt.to_str().unwrap(), "--json"];
    for p in &preds {
        args.extend(["--pred", p.as_str()]);
    }
    let rel_s = s(&rel);
    args.extend(["--reliability-out", &rel_s]);
    let report: serde_json::Value = serde_json::from_slice(&ok(&args)).unwrap();
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rel).unwrap()).unwrap();
    assert_eq!(
        file["classes"],
        serde_json::json!(["plant", "artificial_object", "ground"])
    );
    assert_eq!(file["frames"], 6);
    for (k, n) in SOURCES.iter().enumerate() {
        let p = &report["predictions"][k];
        assert_eq!(p["name"], *n);
        // The score's JSON keys its figures by class name; the file lists them in class order.
        let in_order = |v: &serde_json::Value| -> serde_json::Value {
            ["plant", "artificial_object", "ground"]
                .iter()
                .map(|c| v[*c].clone())
                .collect()
        };
        assert_eq!(
            file["sources"][n]["precision"],
            in_order(&p["labelled"]["precision"]),
            "{n}"
        );
        assert_eq!(file["sources"][n]["iou"], in_order(&p["iou"]), "{n}");
    }

    for (metric, support) in [("precision", "0.5"), ("iou", "0.8")] {
        let out = d.join(format!("weighted-{metric}.mcap"));
        ok(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "--fusion",
            "weighted",
            "--reliability",
            &s(&rel),
            "--reliability-metric",
            metric,
            "--min-support",
            support,
            "--keep-sources",
            "-o",
            &s(&out),
        ]);
        let w: Vec<Vec<f64>> = SOURCES
            .iter()
            .map(|n| {
                file["sources"][n][metric]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_f64().unwrap_or(0.0))
                    .collect()
            })
            .collect();
        let min: f64 = support.parse().unwrap();
        check_weighted(&out, &w, min);
    }

    // Refusals: weighted without a file (usage), a file without one of the sources.
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--fusion",
        "weighted",
    ]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    let mut partial = file.clone();
    partial["sources"].as_object_mut().unwrap().remove("forest");
    let bad = d.join("two.json");
    std::fs::write(&bad, partial.to_string()).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--fusion",
        "weighted",
        "--reliability",
        &s(&bad),
        "-o",
        &s(&d.join("never.mcap")),
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("two.json") && stderr(&o).contains("`forest`"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("never.mcap").exists());
}

/// Every fused pixel of `out` equals the weighted vote of its source topics.
fn check_weighted(out: &Path, w: &[Vec<f64>], min_support: f64) {
    let topics = raw_topics(out);
    let fused = &topics[&format!("{CAM}/pseudolabel")];
    let srcs: Vec<_> = SOURCES
        .iter()
        .map(|n| &topics[&format!("{CAM}/source/{n}")])
        .collect();
    let totals: Vec<f64> = (0..3).map(|c| w.iter().map(|ws| ws[c]).sum()).collect();
    let (mut labelled, mut total) = (0, 0);
    for (t, (_, _, labels)) in fused {
        for (i, &l) in labels.iter().enumerate() {
            let mut best = (255u8, 0.0f64);
            for c in 0..3u8 {
                let t_c = totals[usize::from(c)];
                if t_c <= 0.0 {
                    continue;
                }
                let support: f64 = srcs
                    .iter()
                    .zip(w)
                    .filter(|(src, _)| src[t].2[i] == c)
                    .map(|(_, ws)| ws[usize::from(c)])
                    .sum::<f64>()
                    / t_c;
                if support > best.1 {
                    best = (c, support);
                }
            }
            // f32 inside ghlog: a support within rounding of the minimum may go either way.
            if (best.1 - min_support).abs() < 1e-5 {
                continue;
            }
            let want = if best.0 != 255 && best.1 >= min_support {
                best.0
            } else {
                255
            };
            assert_eq!(l, want, "frame {t} pixel {i}: support {best:?}");
            labelled += usize::from(l != 255);
            total += 1;
        }
    }
    assert!(labelled > 0 && labelled < total, "{labelled} of {total}");
}
