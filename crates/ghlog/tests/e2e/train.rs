//! `ghlog train` and `ghlog segment` end to end on a generated greenhouse log, on the CPU:
//! pseudo-labels from the three test models, made noisy (a fifth of their 8x8 blocks given a
//! wrong class), train a small ESPNetv2 on them, and the trained model's IoU against the hand
//! labels ends above the noisy pseudo-labels'; the exported ONNX model run by `ghlog segment`
//! scores what the trainer's own validation scored; a run killed with SIGKILL mid-training and
//! resumed ends with the same weights as an uninterrupted run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{ghlog_ok as ghlog, runtime_available, s, workspace};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

/// A generated log, its hand labels and the pseudo-label dataset of the three test models.
pub(crate) fn dataset(dir: &Path, frames: u32) -> (PathBuf, PathBuf, PathBuf) {
    let log = dir.join("greenhouse.mcap");
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(frames)
        .size(128, 96);
    let labels = write_log(&log, &spec).unwrap();
    let gt = dir.join("labels");
    write_labels(&gt, &labels).unwrap();
    let models = write_test_models(&dir.join("models")).unwrap();
    let ds = dir.join("ds");
    ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.join("pseudo.mcap")),
        "--export",
        &s(&ds),
    ]);
    (log, gt, crate::common::only_export(&ds, "greenhouse"))
}

/// Gives a fifth of the labelled 8x8 blocks of every label PNG a wrong class (deterministic).
fn add_noise(ds: &Path) {
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 33) as u32
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(ds.join("labels"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    for f in files {
        let mut img = crate::common::label_png(&f);
        let (w, h) = img.dimensions();
        for by in (0..h).step_by(8) {
            for bx in (0..w).step_by(8) {
                if next() % 5 != 0 {
                    continue;
                }
                let shift = 1 + (next() % 2) as u8;
                for y in by..(by + 8).min(h) {
                    for x in bx..(bx + 8).min(w) {
                        let p = img.get_pixel_mut(x, y);
                        if p.0[0] != 255 {
                            p.0[0] = (p.0[0] + shift) % 3;
                        }
                    }
                }
            }
        }
        img.save(&f).unwrap();
    }
}

fn miou(score_json: &[u8], name: &str) -> f64 {
    let v: serde_json::Value = serde_json::from_slice(score_json).unwrap();
    let p = v["predictions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap();
    p["miou"].as_f64().unwrap() * 100.0
}

/// The mIoU (in %) of `model` run over `log` by `ghlog segment`, scored against `gt`.
fn segment_miou(log: &Path, model: &Path, gt: &Path, dir: &Path) -> f64 {
    let seg = dir.join("seg.mcap");
    ghlog(&[
        "segment",
        &s(log),
        "--model",
        &s(model),
        "-o",
        &s(&seg),
        "--overwrite",
    ]);
    let scored = ghlog(&[
        "score",
        "--gt",
        &s(gt),
        "--pred",
        &format!("segment={}:/camera/image_raw/segmentation", s(&seg)),
        "--json",
    ]);
    miou(&scored.stdout, "segment")
}

/// A small network and input, on the paper's schedule (a fixed rate, the update after round
/// 3) under each test's own rounds and epochs: what these tests were measured with.
const SMALL: [&str; 10] = [
    "--scale",
    "0.5",
    "--input",
    "96x64",
    "--lr",
    "2e-3",
    "--batch",
    "4",
    "--schedule",
    "paper",
];

#[test]
fn training_on_noisy_pseudo_labels_beats_them_and_segment_runs_the_model() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (log, gt, ds) = dataset(dir, 24);
    add_noise(&ds);
    let pseudo = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("pseudo={}", s(&ds.join("manifest.jsonl"))),
        "--json",
    ]);
    let pseudo_miou = miou(&pseudo.stdout, "pseudo");
    let out = dir.join("train");
    let mut args = vec![
        "train".to_string(),
        s(&ds),
        "-o".into(),
        s(&out),
        "--val".into(),
        s(&gt),
        "--rounds".into(),
        "6".into(),
        "--epochs".into(),
        "3".into(),
        "--update-after".into(),
        "4".into(),
        "--json".into(),
    ];
    args.extend(SMALL.iter().map(|a| a.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let trained = ghlog(&args);
    let report: serde_json::Value = serde_json::from_slice(&trained.stdout).unwrap();
    let rounds = report["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 6);
    assert_eq!(report["history"].as_array().unwrap().len(), 18);
    // Rounds and epochs are numbered from 1 alike in train.json, the folders and the console.
    let numbers: Vec<u64> = rounds
        .iter()
        .map(|r| r["round"].as_u64().unwrap())
        .collect();
    assert_eq!(numbers, [1, 2, 3, 4, 5, 6]);
    let first = &report["history"][0];
    assert_eq!(
        (first["round"].as_u64(), first["epoch"].as_u64()),
        (Some(1), Some(1))
    );
    for n in 1..=6 {
        assert!(
            out.join(format!("val/round-{n:02}")).is_dir(),
            "val/round-{n:02}"
        );
    }
    assert!(!out.join("val/round-00").exists());
    let console = String::from_utf8_lossy(&trained.stderr);
    assert!(console.contains("round 1/6 epoch 1/3"), "{console}");
    assert!(console.contains("round 6: validation mIoU"), "{console}");
    let vals: Vec<f64> = rounds
        .iter()
        .map(|r| r["val_miou"].as_f64().unwrap() * 100.0)
        .collect();
    let final_miou = *vals.last().unwrap();
    eprintln!(
        "noisy pseudo-labels mIoU {pseudo_miou:.1}; trained model by round: {vals:?}; stderr:\n{}",
        String::from_utf8_lossy(&trained.stderr)
    );
    assert!(
        final_miou > pseudo_miou + 5.0,
        "trained {final_miou:.1} vs pseudo-labels {pseudo_miou:.1}"
    );
    // The loss went down over the run.
    let losses: Vec<f64> = report["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["loss"].as_f64().unwrap())
        .collect();
    assert!(losses[losses.len() - 1] < 0.5 * losses[0], "{losses:?}");
    // The label update ran before round 5 and its labels are on disk.
    assert_eq!(
        std::fs::read_dir(out.join("labels/round-05"))
            .unwrap()
            .count(),
        24
    );

    // The exported model, run by ONNX Runtime through `ghlog segment`, scores what the
    // trainer's own (libtorch) validation of the last round scored.
    let seg_miou = segment_miou(&log, &out.join("target.onnx"), &gt, dir);
    assert!(
        (seg_miou - final_miou).abs() < 0.5,
        "segment {seg_miou:.2} vs training validation {final_miou:.2}"
    );
    // A model without ghlog's metadata is refused with a pointer to `pseudolabel`.
    let bad = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args([
            "segment",
            &s(&log),
            "--model",
            &s(&dir.join("models/camvid.onnx")),
            "-o",
            &s(&dir.join("bad.mcap")),
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("ghlog.models_config") && err.contains("pseudolabel --models"),
        "{err}"
    );
    assert!(!dir.join("bad.mcap").exists());
}

#[test]
fn a_run_killed_mid_training_resumes_to_the_same_weights() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (_, _, ds) = dataset(dir, 16);
    let train_args = |out: &Path| -> Vec<String> {
        let mut a = vec![
            "train".to_string(),
            s(&ds),
            "-o".into(),
            s(out),
            "--rounds".into(),
            "3".into(),
            "--epochs".into(),
            "2".into(),
            "--update-after".into(),
            "1".into(),
            "--update".into(),
            "every-round".into(),
            "--no-confidence".into(),
        ];
        a.extend(SMALL.iter().map(|x| x.to_string()));
        a
    };
    let whole = dir.join("whole");
    let a = train_args(&whole);
    ghlog(&a.iter().map(String::as_str).collect::<Vec<_>>());

    // The same run, killed with SIGKILL once three epochs are checkpointed (round 2, after its
    // label update), then resumed.
    let cut = dir.join("cut");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(train_args(&cut))
        .current_dir(workspace())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let done = |p: &Path| -> u64 {
        std::fs::read_to_string(p.join("checkpoint.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v["epochs_done"].as_u64())
            .unwrap_or(0)
    };
    while done(&cut) < 3 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it was killed"
        );
        assert!(started.elapsed() < Duration::from_secs(300));
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let at_kill = done(&cut);
    assert!(at_kill < 6, "killed after the last epoch ({at_kill})");
    assert!(!cut.join("target.onnx").exists());
    // Without --resume the directory is not overwritten.
    let again = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(train_args(&cut))
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    let mut r = train_args(&cut);
    r.push("--resume".into());
    let resumed = ghlog(&r.iter().map(String::as_str).collect::<Vec<_>>());
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(
        log.contains(&format!("resuming after epoch {at_kill} of 6")),
        "{log}"
    );
    let (x, y) = (
        std::fs::read(whole.join("target.onnx")).unwrap(),
        std::fs::read(cut.join("target.onnx")).unwrap(),
    );
    assert!(x.len() > 10_000);
    assert!(
        x == y,
        "the resumed run's model differs from the uninterrupted run's"
    );
    // A resume with other options is refused, naming the difference.
    let mut other = train_args(&cut);
    other.extend(["--resume".into(), "--seed".into(), "9".into()]);
    let refused = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(&other)
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("same job"));
}

#[test]
fn init_from_pretrained_weights_loads_everything_but_the_classifiers() {
    let shared = workspace().join("../shared/models");
    let ms2pl = shared.join("ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors");
    let city = shared.join("espnetv2_s2.0_city_512x256.safetensors");
    if !ms2pl.exists() || !city.exists() {
        eprintln!("SKIPPED: {} not found", shared.display());
        return;
    }
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (_, _, ds) = dataset(dir, 4);
    let run = |init: &Path, out: &str| -> String {
        let o = ghlog(&[
            "train",
            &s(&ds),
            "-o",
            &s(&dir.join(out)),
            "--init",
            &s(init),
            "--input",
            "96x64",
            "--rounds",
            "1",
            "--epochs",
            "1",
            "--batch",
            "4",
        ]);
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    // The MS2PL greenhouse checkpoint has this very layout: only the two classifiers are fresh.
    let log = run(&ms2pl, "ms2pl");
    assert!(log.contains(", 2 fresh"), "{log}");
    assert!(log.contains(" 0 unused"), "{log}");
    // The Cityscapes ESPNetv2 (EdgeNets layout): the encoder loads, the decoder's 10-wide
    // projections do not fit MS2PL's 16-wide ones and start fresh.
    let log = run(&city, "city");
    let loaded: usize = log
        .split(" tensors loaded")
        .next()
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(loaded > 300, "{log}");
    // A checkpoint of another scale is refused before training.
    let bad = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args([
            "train",
            &s(&ds),
            "-o",
            &s(&dir.join("bad")),
            "--init",
            &s(&city),
            "--scale",
            "1.0",
            "--input",
            "96x64",
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("does not fit an ESPNetv2 encoder at `--scale 1`")
            && err.contains("pass `--scale 2`"),
        "{err}"
    );
}

#[test]
fn the_same_seed_trains_the_same_run_and_another_seed_another() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (_, gt, ds) = dataset(dir, 12);
    let run = |name: &str, seed: &str| -> (serde_json::Value, Vec<u8>) {
        let out = dir.join(name);
        let args: Vec<String> = [
            "train",
            &s(&ds),
            "-o",
            &s(&out),
            "--val",
            &s(&gt),
            "--rounds",
            "2",
            "--epochs",
            "2",
            "--update-after",
            "1",
            "--no-confidence",
            "--alpha",
            "0.5",
            "--seed",
            seed,
            "--scale",
            "0.5",
            "--input",
            "96x64",
            "--batch",
            "4",
            "--json",
        ]
        .iter()
        .map(|a| a.to_string())
        .collect();
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let report = serde_json::from_slice(&ghlog(&args).stdout).unwrap();
        (
            report,
            std::fs::read(out.join("target.safetensors")).unwrap(),
        )
    };
    let losses = |r: &serde_json::Value| -> Vec<f64> {
        r["history"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["loss"].as_f64().unwrap())
            .collect()
    };
    let (a, wa) = run("a", "5");
    let (b, wb) = run("b", "5");
    let (c, wc) = run("c", "6");
    let (la, lb, lc) = (losses(&a), losses(&b), losses(&c));
    eprintln!("losses: seed 5 {la:?}, again {lb:?}, seed 6 {lc:?}");
    assert_eq!(la.len(), 4);
    // Fresh weights, shuffles and crops are functions of the seed, and libtorch's CPU kernels
    // are deterministic here: the same seed gives the same losses, validation and weights, to
    // the bit.
    assert_eq!(la, lb);
    assert_eq!(a["rounds"], b["rounds"]);
    assert!(wa == wb, "the same seed gave other weights");
    assert_ne!(la, lc);
    assert!(wa != wc, "another seed gave the same weights");
}

#[test]
fn training_frames_of_an_mcap_follow_the_frame_selection() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (_, _, ds) = dataset(dir, 12);
    let pseudo = dir.join("pseudo.mcap");
    let sel = ["--start", "0.2", "--every", "3"];
    // What extract takes from the label topic with the same options.
    let x = dir.join("x");
    let mut args = vec![
        "extract".to_string(),
        s(&pseudo),
        "-o".into(),
        s(&x),
        "--topic".into(),
        "*/pseudolabel".into(),
    ];
    args.extend(sel.iter().map(|a| a.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ghlog(&args);
    let want = std::fs::read_to_string(x.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert!(want > 0 && want < 12, "{want}");
    let train_args = |data: &Path, out: &str| -> Vec<String> {
        let mut a: Vec<String> = [
            "train",
            &s(data),
            "-o",
            &s(&dir.join(out)),
            "--rounds",
            "1",
            "--epochs",
            "1",
            "--scale",
            "0.5",
            "--input",
            "64x32",
            "--batch",
            "4",
        ]
        .iter()
        .map(|a| a.to_string())
        .collect();
        a.extend(sel.iter().map(|a| a.to_string()));
        a
    };
    let a = train_args(&pseudo, "t");
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let o = ghlog(&a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("; {want} training frames at 64x32")),
        "want {want}: {err}"
    );
    // An export directory is taken whole: a selection there is refused, saying why.
    let a = train_args(&ds, "t2");
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(&a)
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("select frames of a pseudo-label MCAP"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn hand_labels_replace_pseudo_labels_and_survive_the_label_updates() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (_, gt, ds) = dataset(dir, 8);
    // Two frames hand-labelled (as `import-labels` writes them: `<log_time_ns>.png`).
    let hand = dir.join("hand");
    std::fs::create_dir_all(&hand).unwrap();
    let mut times: Vec<String> = std::fs::read_dir(&gt)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    times.sort();
    for t in &times[..2] {
        std::fs::copy(gt.join(t), hand.join(t)).unwrap();
    }
    let out = dir.join("run");
    let mut args = vec![
        "train".to_string(),
        s(&ds),
        "-o".into(),
        s(&out),
        "--labels".into(),
        s(&hand),
        "--rounds".into(),
        "2".into(),
        "--epochs".into(),
        "1".into(),
        "--update-after".into(),
        "1".into(),
        "--update".into(),
        "every-round".into(),
        // Without it a model this small changes no label in one epoch.
        "--no-confidence".into(),
    ];
    args.extend(SMALL.iter().map(|x| x.to_string()));
    let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(log.contains("2 of them with hand labels"), "{log}");
    // After the update before round 2, the hand-labelled frames carry exactly their hand
    // labels (at the input size).
    let round = out.join("labels/round-02");
    let mut kept = 0;
    for f in std::fs::read_dir(&round).unwrap().flatten() {
        let name = f.file_name().to_string_lossy().into_owned();
        let t = name
            .trim_end_matches(".png")
            .rsplit('_')
            .next()
            .unwrap()
            .to_string();
        let updated = crate::common::label_png(&f.path());
        if let Some(h) = times[..2].iter().find(|h| h.trim_end_matches(".png") == t) {
            let h = image::open(hand.join(h)).unwrap().to_luma8();
            let want = ghlog_labels::map::resize_nearest(
                h.as_raw(),
                h.width() as usize,
                h.height() as usize,
                updated.width() as usize,
                updated.height() as usize,
            );
            assert!(
                want == *updated.as_raw(),
                "{name}: the update changed a hand label"
            );
            kept += 1;
        }
    }
    assert_eq!(kept, 2);
    // Validation on a frame trained on is refused.
    let mut val = args.clone();
    *val.iter_mut().find(|a| **a == s(&out)).unwrap() = s(&dir.join("run2"));
    val.extend(["--val".into(), s(&gt)]);
    let refused = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(&val)
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("hand label") && err.contains("keep the two sets apart"),
        "{err}"
    );
}

/// Hand labels with every class shifted by one (`c -> c + 1 mod 3`): the better a model learns
/// the training labels, the worse it scores against these, so a run's last round scores worst.
fn contradicting_labels(gt: &Path, out: &Path) {
    std::fs::create_dir_all(out).unwrap();
    for e in std::fs::read_dir(gt).unwrap() {
        let f = e.unwrap().path();
        let mut img = crate::common::label_png(&f);
        for p in img.pixels_mut() {
            if p.0[0] != 255 {
                p.0[0] = (p.0[0] + 1) % 3;
            }
        }
        img.save(out.join(f.file_name().unwrap())).unwrap();
    }
}

#[test]
fn keep_best_exports_the_best_validated_round_and_says_so() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (log, gt, ds) = dataset(dir, 16);
    let val = dir.join("contradicting");
    contradicting_labels(&gt, &val);
    let out = dir.join("train");
    let mut args = vec![
        "train".to_string(),
        s(&ds),
        "-o".into(),
        s(&out),
        "--val".into(),
        s(&val),
        "--rounds".into(),
        "3".into(),
        "--epochs".into(),
        "2".into(),
        "--keep".into(),
        "best".into(),
        "--json".into(),
    ];
    args.extend(SMALL.iter().map(|a| a.to_string()));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let trained = ghlog(&argv);
    let console = String::from_utf8_lossy(&trained.stderr);
    // No --init: said once, as a note (a choice, not a warning), and the run succeeds with
    // exit 0 and no warning in its report.
    assert_eq!(
        console
            .matches("note: training from random weights")
            .count(),
        1,
        "{console}"
    );
    assert!(!console.contains("warning:"), "{console}");
    assert_eq!(trained.status.code(), Some(0), "{console}");
    let report: serde_json::Value = serde_json::from_slice(&trained.stdout).unwrap();
    let vals: Vec<f64> = report["rounds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["val_miou"].as_f64().unwrap())
        .collect();
    let best = vals.iter().cloned().fold(f64::MIN, f64::max);
    let best_round = vals.iter().rposition(|v| *v == best).unwrap() + 1;
    eprintln!("validation by round: {vals:?}\n{console}");
    // The case this test is for: the last round is worse than an earlier one.
    assert!(*vals.last().unwrap() < best, "{vals:?}");
    let kept = &report["kept"];
    assert_eq!(kept["round"].as_u64(), Some(best_round as u64), "{kept}");
    let reason = kept["reason"].as_str().unwrap();
    assert!(reason.contains("best validation mIoU"), "{reason}");
    assert!(
        console.contains(&format!(
            "kept round {best_round} of 3: best validation mIoU"
        )),
        "{console}"
    );
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("train.json")).unwrap()).unwrap();
    assert_eq!(written["kept"], *kept);
    // The exported model is that round's: segmented and scored, it gives its validation mIoU.
    let seg_miou = segment_miou(&log, &out.join("target.onnx"), &val, dir);
    assert!(
        (seg_miou - 100.0 * best).abs() < 0.5,
        "segment {seg_miou:.2} vs round {best_round}'s validation {:.2}",
        100.0 * best
    );
    // Only the best round's weights are kept beside the last epoch's.
    let saved: Vec<String> = std::fs::read_dir(out.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("best-"))
        .collect();
    assert_eq!(saved.len(), 2, "{saved:?}");
    assert!(
        saved
            .iter()
            .all(|n| n.starts_with(&format!("best-round-{best_round:02}."))),
        "{saved:?}"
    );

    // `--keep best` without `--val` is a usage error, before anything is read.
    let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args([
            "train",
            &s(&ds),
            "-o",
            &s(&dir.join("t2")),
            "--keep",
            "best",
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--val"));
    assert!(!dir.join("t2").exists());
}

/// What mcap-ros2-support (a third-party reader) finds on the soft-target topic of a
/// pseudo-label log: per message its encoding, and per labelled pixel whether its values sum
/// to 255 (within rounding) and the label's class has their largest value.
const READ_SOFT_TARGETS: &str = r#"
import sys, io, json, numpy as np
from PIL import Image
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
labels, soft = {}, {}
with open(sys.argv[1], "rb") as f:
    for _, ch, m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
        if ch.topic.endswith("/pseudolabel"):
            labels[m.log_time] = np.array(Image.open(io.BytesIO(bytes(msg.data))))
        elif ch.topic.endswith("/pseudolabel/distribution"):
            k = int(msg.encoding[3:])
            a = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
            soft[m.log_time] = (msg.encoding, a[:, : msg.width * k].reshape(msg.height, msg.width, k))
out = {"frames": len(soft), "encodings": sorted({e for e, _ in soft.values()}), "sum_off": 0, "argmax_off": 0, "unlabelled_nonzero": 0, "labelled": 0}
for t, (_, q) in soft.items():
    lab = labels[t]
    on = lab != 255
    out["labelled"] += int(on.sum())
    out["sum_off"] += int((np.abs(q.sum(-1).astype(int) - 255)[on] > 2).sum())
    ql = np.take_along_axis(q, lab.clip(0, q.shape[-1] - 1)[..., None], -1)[..., 0]
    out["argmax_off"] += int((ql != q.max(-1))[on].sum())
    out["unlabelled_nonzero"] += int((q.sum(-1)[~on] > 0).sum())
print(json.dumps(out))
"#;

#[test]
fn soft_targets_train_from_a_soft_fusion_log_and_are_refused_where_there_are_none() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (log, _, _) = dataset(dir, 6);
    let soft = dir.join("soft.mcap");
    let models = dir.join("models/models.json");
    ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "--fusion",
        "soft",
        "-o",
        &s(&soft),
    ]);
    // A third-party reader finds the soft targets beside the labels: `8UC3` (three target
    // classes), each labelled pixel's distribution summing to 255 with the label's class its
    // largest, nothing where unlabelled.
    if let Some(py) = crate::common::tool_python(".venv", "mcap_ros2") {
        let o = Command::new(py)
            .args(["-c", READ_SOFT_TARGETS, &s(&soft)])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["frames"], 6, "{v}");
        assert_eq!(v["encodings"], serde_json::json!(["8UC3"]), "{v}");
        assert!(v["labelled"].as_u64().unwrap() > 0, "{v}");
        for k in ["sum_off", "argmax_off", "unlabelled_nonzero"] {
            assert_eq!(v[k], 0, "{k}: {v}");
        }
    }
    let train = |data: &Path, out: &str| {
        Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args([
                "train",
                &s(data),
                "--targets",
                "soft",
                "-o",
                &s(&dir.join(out)),
            ])
            .args(SMALL)
            .args(["--rounds", "1", "--epochs", "1", "--json"])
            .current_dir(workspace())
            .output()
            .unwrap()
    };
    let o = train(&soft, "t");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let loss = report["history"][0]["loss"].as_f64().unwrap();
    assert!(loss.is_finite() && loss > 0.0, "{report}");
    let ck: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("t/checkpoint.json")).unwrap())
            .unwrap();
    assert_eq!(ck["job"]["options"]["targets"], "soft");
    // Hard labels have no soft targets: refused before training, naming the log, the frame and
    // the way to make them.
    let o = train(&dir.join("pseudo.mcap"), "t2");
    crate::common::expect(&o, 1, "pseudo.mcap");
    crate::common::expect(&o, 1, "has no soft targets for its 3 classes");
    crate::common::expect(&o, 1, "--fusion soft");
    assert!(!dir.join("t2/checkpoint.json").exists());
}
