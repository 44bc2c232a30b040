//! The real pretrained source models end to end, when `../shared` is there (skips, saying so,
//! when it is not): `ghlog model import` for the Cityscapes ESPNetv2, the CamVid ESPNet and the
//! MS2PL greenhouse ESPNetv2 with the checked-in models config (`fixtures/real-models.json`),
//! `ghlog pseudolabel` on the real CamVid log, `ghlog score` against its coarse hand labels.

use crate::common::ghlog_ok as ghlog;
use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

#[test]
fn real_models_pseudolabel_the_camvid_log_and_fusion_beats_each_source() {
    let shared = workspace().join("../shared");
    let log = shared.join("data/mcap/camvid_seq05vd_ros2_jpeg.mcap");
    if !log.exists() || !shared.join("models").is_dir() {
        eprintln!("SKIPPED: {} not found", log.display());
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let models = shared.join("models");
    let m = |f: &str| models.join(f).to_str().unwrap().to_string();
    let o = |f: &str| dir.join(f).to_str().unwrap().to_string();
    for (weights, args, out) in [
        (
            "espnetv2_s2.0_city_512x256.safetensors",
            &[
                "--arch",
                "espnetv2",
                "--classes",
                "20",
                "--input",
                "512x256",
            ][..],
            "cityscapes.onnx",
        ),
        (
            "espnet_p2_q8_camvid.safetensors",
            &["--arch", "espnet", "--classes", "12", "--input", "480x360"][..],
            "camvid.onnx",
        ),
        (
            "ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors",
            &[
                "--arch",
                "espnetv2",
                "--aux",
                "--classes",
                "3",
                "--input",
                "480x256",
            ][..],
            "greenhouse.onnx",
        ),
    ] {
        let mut a = vec!["model", "import"];
        let (w, out) = (m(weights), o(out));
        a.push(&w);
        a.extend_from_slice(args);
        a.extend_from_slice(&["-o", &out]);
        ghlog(&a);
    }
    std::fs::copy(
        workspace().join("fixtures/real-models.json"),
        dir.join("models.json"),
    )
    .unwrap();
    let run = o("run.mcap");
    ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        &o("models.json"),
        "--keep-sources",
        "-o",
        &run,
    ]);
    let labels = shared.join("data/mcap/labels");
    let topic = "/camera/image_raw";
    let preds: Vec<String> = [
        ("fused", format!("{topic}/pseudolabel")),
        ("cityscapes", format!("{topic}/source/cityscapes")),
        ("camvid", format!("{topic}/source/camvid")),
        ("greenhouse", format!("{topic}/source/greenhouse")),
    ]
    .iter()
    .map(|(n, t)| format!("{n}={run}:{t}"))
    .collect();
    let mut a = vec!["score", "--gt", labels.to_str().unwrap()];
    for p in &preds {
        a.extend_from_slice(&["--pred", p]);
    }
    let table = String::from_utf8(ghlog(&a).stdout).unwrap();
    eprintln!("{table}");
    a.push("--json");
    let v: serde_json::Value = serde_json::from_slice(&ghlog(&a).stdout).unwrap();
    let p = v["predictions"].as_array().unwrap();
    let get = |name: &str, key: &str| -> f64 {
        p.iter().find(|x| x["name"] == name).unwrap()[key]
            .as_f64()
            .unwrap()
    };
    for x in p {
        assert_eq!(x["counts"]["frames"], 60, "{x}");
    }
    // Each real model alone labels this street scene well in the target classes.
    for s in ["cityscapes", "camvid", "greenhouse"] {
        assert!(get(s, "miou") > 0.75, "{s}: mIoU {}", get(s, "miou"));
    }
    // Unanimity leaves pixels out, and the pixels it keeps are cleaner than any one source.
    let fused_cov = get("fused", "coverage");
    assert!(fused_cov < 0.95 && fused_cov > 0.6, "coverage {fused_cov}");
    let fused_labelled = p.iter().find(|x| x["name"] == "fused").unwrap()["labelled"]["miou"]
        .as_f64()
        .unwrap();
    for s in ["cityscapes", "camvid", "greenhouse"] {
        assert!(
            fused_labelled > get(s, "miou"),
            "fused labelled mIoU {fused_labelled} vs {s} {}",
            get(s, "miou")
        );
    }

    // The same 60 frames as H.264 (FFmpeg's x264, `foxglove.CompressedVideo`) at the same log
    // times: labelled frame by frame at each message's time, so `score` pairs all 60 with the
    // hand labels, within a point of the JPEG frames' labels.
    let video = shared.join("data/video/camvid_seq05vd_h264.mcap");
    if video.exists() {
        let vrun = o("video.mcap");
        ghlog(&[
            "pseudolabel",
            video.to_str().unwrap(),
            "--models",
            &o("models.json"),
            "-o",
            &vrun,
        ]);
        let pred = format!("video={vrun}:/camera/front/video/pseudolabel");
        let o = ghlog(&[
            "score",
            "--gt",
            labels.to_str().unwrap(),
            "--pred",
            &pred,
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let x = &v["predictions"][0];
        assert_eq!(x["counts"]["frames"], 60, "{x}");
        let (video_miou, jpeg_miou) = (x["miou"].as_f64().unwrap(), get("fused", "miou"));
        assert!(
            (video_miou - jpeg_miou).abs() < 0.015,
            "video {video_miou} against JPEG {jpeg_miou}"
        );
    }
}

/// What `docs/benchmarks.md` claims of `ghlog select` on this log: with majority fusion, the
/// frames it chooses have worse pseudo-labels than random choices under the same rules.
#[test]
fn select_points_at_worse_labels_than_random_choices_on_the_camvid_log() {
    let shared = workspace().join("../shared");
    let log = shared.join("data/mcap/camvid_seq05vd_ros2_jpeg.mcap");
    let weights = shared.join("models/espnetv2_s2.0_city_512x256.safetensors");
    if !log.exists() || !weights.exists() {
        eprintln!("SKIPPED: {} not found", log.display());
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let o = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let script = workspace().join("scripts/import-real-models.sh");
    let status = Command::new("bash")
        .arg(&script)
        .arg(shared.join("models"))
        .arg(dir.join("models"))
        .env("GHLOG", env!("CARGO_BIN_EXE_ghlog"))
        .status()
        .unwrap();
    assert!(status.success());
    let run = o("majority.mcap");
    ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        &o("models/models.json"),
        "--fusion",
        "majority",
        "--keep-sources",
        "--maps",
        "-o",
        &run,
    ]);
    let labels = shared.join("data/mcap/labels");
    let miou = |name: &str, extra: &[&str]| -> f64 {
        let out = o(name);
        let mut a = vec!["select", &run, "-n", "10", "--min-gap", "0.5", "-o", &out];
        a.extend_from_slice(extra);
        ghlog(&a);
        let pred = format!("chosen={out}/manifest.jsonl");
        // Exit 3: the labels of frames not chosen have no prediction.
        let r = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args([
                "score",
                "--gt",
                labels.to_str().unwrap(),
                "--pred",
                &pred,
                "--json",
            ])
            .output()
            .unwrap();
        assert_eq!(
            r.status.code(),
            Some(3),
            "{}",
            String::from_utf8_lossy(&r.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
        // Random choices may fit fewer than 10 frames 0.5 s apart.
        let chosen = std::fs::read_to_string(format!("{out}/manifest.jsonl"))
            .unwrap()
            .lines()
            .count();
        assert!(chosen >= 8, "{name}: {chosen} frames");
        assert_eq!(v["predictions"][0]["counts"]["frames"], chosen as u64);
        v["predictions"][0]["miou"].as_f64().unwrap()
    };
    let chosen = miou("chosen", &[]);
    let random: Vec<f64> = (0..10)
        .map(|seed| miou(&format!("random{seed}"), &["--random", &seed.to_string()]))
        .collect();
    let mean = random.iter().sum::<f64>() / random.len() as f64;
    eprintln!("select: mIoU {chosen:.4}; random: mean {mean:.4} of {random:?}");
    assert!(chosen < mean, "select {chosen} is not below random {mean}");
}
