//! Cameras as robots record them, made by third-party tools (`tests/interop/cameras.py`):
//! raw driver encodings written by rosbags decode as OpenCV's `cvtColor` (with `cv_bridge`'s
//! codes) decodes them, and video made by FFmpeg's encoders (x264, x265, SVT-AV1, libvpx)
//! in `foxglove.CompressedVideo` (foxglove-sdk) and ROS 2 `foxglove_msgs` (rosbags) decodes
//! as FFmpeg decodes it, frame by frame at each message's log time; a recording that starts
//! between keyframes, a damaged packet, B-frames, open groups of pictures (H.265 CRA), 1080p
//! and a start inside a group of pictures, in `extract`, `info` and `pseudolabel`.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{
    code, ghlog, ghlog_ok, kill_once_written, raw_topics, runtime_available, s, stderr,
    tool_python, workspace,
};

const START: u64 = 1_700_000_000_000_000_000;
const STEP: u64 = 100_000_000;

fn script() -> PathBuf {
    workspace().join("tests/interop/cameras.py")
}

fn run_python(py: &Path, args: &[&str]) -> String {
    let o = Command::new(py).arg(script()).args(args).output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "cameras.py {args:?}: {text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    text
}

/// The logs `cameras.py write` makes, and what ghlog must report for each.
fn cases(dir: &Path) -> serde_json::Map<String, serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("cases.json")).unwrap();
    serde_json::from_str::<serde_json::Value>(&text)
        .unwrap()
        .as_object()
        .unwrap()
        .clone()
}

#[test]
fn raw_encodings_and_video_extract_as_opencv_and_ffmpeg_decode_them() {
    let Some(py) = tool_python(".venv", "av, cv2, rosbags, foxglove") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (logs, out) = (tmp.path().join("logs"), tmp.path().join("out"));
    run_python(&py, &["write", &s(&logs)]);
    let cases = cases(&logs);
    assert_eq!(cases.len(), 33, "{:?}", cases.keys());
    for (name, case) in &cases {
        let path = logs.join(case["path"].as_str().unwrap());
        let o = ghlog(&[
            "extract",
            &s(&path),
            "-o",
            &s(&out.join(name)),
            "--format",
            "png",
        ]);
        let err = stderr(&o);
        let skipped = case["skipped"].as_u64().unwrap();
        // A damaged packet is a warning for it and each frame after it up to the next
        // keyframe (exit 3); a recording that starts mid-GOP is one note (exit 0).
        assert_eq!(code(&o), if skipped > 0 { 3 } else { 0 }, "{name}: {err}");
        assert_eq!(
            err.matches("frame skipped").count() as u64,
            skipped,
            "{name}: {err}"
        );
        assert_eq!(
            err.matches("note: ").count() as u64,
            case["notes"].as_u64().unwrap(),
            "{name}: {err}"
        );
        let frames = case["frames"].as_u64().unwrap();
        assert!(
            err.contains(&format!("extracted {frames} frames")),
            "{name}: {err}"
        );

        // `info`: every one of them is a colour camera; video with its codec.
        let info = String::from_utf8(ghlog_ok(&["info", &s(&path)]).stdout).unwrap();
        let line = info
            .lines()
            .skip_while(|l| !l.starts_with("image topics"))
            .nth(1)
            .unwrap_or_default()
            .to_string();
        assert!(!line.contains("not labelled"), "{name}: {line}");
        if case["kind"] == "video" {
            let codec = match &name[..] {
                n if n.starts_with("h265") => "h265 Main",
                n if n.starts_with("av1") => "av1",
                n if n.starts_with("vp9") => "vp9",
                n if n.starts_with("h264_baseline") => "h264 ConstrainedBaseline",
                n if n.starts_with("h264_main") => "h264 Main",
                n if n.starts_with("h264_1080p") => "1920x1080  h264 High",
                _ => "h264 High",
            };
            // An H.264 `CompressedImage` is a compressed topic holding video.
            let kind = if name.ends_with("compressed_image") {
                " compressed "
            } else {
                " video "
            };
            assert!(
                line.contains(kind) && line.contains(codec),
                "{name}: {line}"
            );
            if name == "h264_high" {
                assert!(line.contains("a keyframe every 10 frames"), "{line}");
            }
            if name == "h264_midgop" {
                assert!(
                    line.contains("starts 3 frames before its first keyframe"),
                    "{line}"
                );
            }
        }
    }
    // The pixels, against OpenCV (raw) and FFmpeg's own decode (video).
    let report = run_python(&py, &["check", &s(&logs), &s(&out)]);
    eprintln!("{report}");
    assert_eq!(report.lines().count(), cases.len(), "{report}");

    // `--start` inside a group of pictures (keyframes at 0, 10, 20): the frames from 1.3 s on,
    // decoded from the keyframe at 1.0 s (found through the index: the messages before it are
    // not read), the same pixels as the full extraction's. Written as uncompressed PPM
    // (`--format pnm`): OpenCV reads them as the same pixels as the full extraction's PNGs.
    let extract_json = |out: &Path, extra: &[&str]| -> serde_json::Value {
        let log = s(&logs.join("h264_high.mcap"));
        let out = s(out);
        let mut args = vec!["extract", &log, "-o", &out, "--json"];
        args.extend_from_slice(extra);
        serde_json::from_slice(&ghlog_ok(&args).stdout).unwrap()
    };
    let part = tmp.path().join("part");
    let whole = extract_json(&tmp.path().join("whole"), &["--format", "png"]);
    let start = (START + 13 * STEP).to_string();
    let report = extract_json(&part, &["--format", "pnm", "--start", &start]);
    assert_eq!(report["written"]["/camera/video"], 12, "{report}");
    let (read, all) = (
        report["bytes_read"].as_u64().unwrap(),
        whole["bytes_read"].as_u64().unwrap(),
    );
    // Messages 10..24 of 25 (the keyframe at 10 is the largest of them).
    assert!(
        read < all * 7 / 10 && read > all / 3,
        "{read} of {all} bytes read"
    );
    // Every 5th frame: judged on the messages as they are read, decoding the others only as
    // references (not converted, not written).
    let strided = tmp.path().join("every");
    let report = extract_json(&strided, &["--format", "pnm", "--every", "5"]);
    assert_eq!(report["written"]["/camera/video"], 5, "{report}");
    assert_eq!(report["subsampled"], 20, "{report}");
    let mut pairs = Vec::new();
    let picked = (13..25u64)
        .map(|k| (k, &part))
        .chain((0..25u64).step_by(5).map(|k| (k, &strided)));
    for (k, dir) in picked {
        let t = START + k * STEP;
        let file = |d: &Path, ext: &str| s(&d.join("camera_video").join(format!("{t}.{ext}")));
        pairs.push(file(dir, "ppm"));
        pairs.push(file(&out.join("h264_high"), "png"));
    }
    let o = Command::new(&py)
        .args(["-c", SAME_PIXELS])
        .args(&pairs)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(text.trim(), "17 equal", "{text}");

    // x265's open groups of pictures: the leading pictures (RASL) after each CRA keyframe
    // refer to the pictures before it. Every 4th frame, and a start at the first RASL picture
    // (message 8, after the CRA at 7), give the full extraction's frames, without a warning
    // (before: `--every 4` wrote frame 8 decoded from the wrong pictures, and the start skipped
    // frames 8-10 with "the decoder gave no frame for it").
    let open = s(&logs.join("h265_open_gop.mcap"));
    let rasl = (START + 8 * STEP).to_string();
    for (dir, extra, frames) in [
        (
            "open-every",
            ["--every", "4"],
            (0..60).step_by(4).collect::<Vec<u64>>(),
        ),
        ("open-start", ["--start", rasl.as_str()], (8..60).collect()),
    ] {
        let d = tmp.path().join(dir);
        let mut args = vec![
            "extract",
            &open,
            "-o",
            d.to_str().unwrap(),
            "--format",
            "png",
        ];
        args.extend(extra);
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{dir}: {}", stderr(&o));
        let written: Vec<u64> = std::fs::read_dir(d.join("camera_video"))
            .unwrap()
            .filter_map(|e| e.ok()?.path().file_stem()?.to_str()?.parse().ok())
            .collect::<std::collections::BTreeSet<u64>>()
            .into_iter()
            .collect();
        let want: Vec<u64> = frames.iter().map(|k| START + k * STEP).collect();
        assert_eq!(written, want, "{dir}");
        for t in want {
            let name = format!("camera_video/{t}.png");
            assert!(
                std::fs::read(d.join(&name)).unwrap()
                    == std::fs::read(out.join("h265_open_gop").join(&name)).unwrap(),
                "{dir}: frame {t} is not the full extraction's"
            );
        }
    }
}

/// OpenCV reads pairs of image files given as arguments and counts those with equal pixels.
const SAME_PIXELS: &str = r#"
import sys, cv2, numpy as np
f = sys.argv[1:]
equal = 0
for a, b in zip(f[::2], f[1::2]):
    x, y = cv2.imread(a, cv2.IMREAD_UNCHANGED), cv2.imread(b, cv2.IMREAD_UNCHANGED)
    equal += int(x is not None and y is not None and x.shape == y.shape and np.array_equal(x, y))
print(f"{equal} equal")
"#;

#[test]
fn video_frames_are_labelled_at_their_own_messages_log_times() {
    if !runtime_available() {
        return;
    }
    let Some(py) = tool_python(".venv", "av, cv2, rosbags, foxglove") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let logs = tmp.path().join("logs");
    run_python(&py, &["write", &s(&logs)]);
    let models = ghlog_fixtures::models::write_test_models(&tmp.path().join("models")).unwrap();
    let label = |name: &str, extra: &[&str]| {
        let out = tmp.path().join(format!("{name}.pseudo.mcap"));
        let log = logs.join(format!("{name}.mcap"));
        let mut args = vec![
            "pseudolabel".to_string(),
            s(&log),
            "--models".into(),
            s(&models),
            "-o".into(),
            s(&out),
        ];
        args.extend(extra.iter().map(|a| a.to_string()));
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = ghlog(&refs);
        let times: Vec<u64> = raw_topics(&out)
            .get("/camera/video/pseudolabel")
            .map(|t| t.keys().copied().collect())
            .unwrap_or_default();
        (o, times)
    };
    let at =
        |frames: std::ops::Range<u64>| -> Vec<u64> { frames.map(|k| START + k * STEP).collect() };

    // Every frame, at its message's log time; with B-frames too (pictures come out of the
    // decoder in another order than their messages).
    for name in ["h264_high", "h264_bframes"] {
        let (o, times) = label(name, &[]);
        assert_eq!(code(&o), 0, "{name}: {}", stderr(&o));
        let n = if name == "h264_high" { 25 } else { 20 };
        assert_eq!(times, at(0..n), "{name}");
    }
    // A recording that starts between keyframes: one note, labels from the first keyframe.
    let (o, times) = label("h264_midgop", &[]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("its first 3 video frames"),
        "{}",
        stderr(&o)
    );
    assert_eq!(times, at(3..18));
    // A damaged packet: it and the frames after it up to the next keyframe have no labels,
    // each named; exit 3.
    let (o, times) = label("h264_damaged", &[]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("7 frames could not be decoded"),
        "{}",
        stderr(&o)
    );
    let mut want = at(0..13);
    want.extend(at(20..25));
    assert_eq!(times, want);
    // A stride or rate is judged on the messages as they are read, in log order, as on an
    // image topic: every 5th frame is frames 0, 5, 10, 15, 20, with B-frames too (their
    // pictures leave the decoder in another order), and the one inside the damage (15) is a
    // warning, not replaced by a later frame.
    let every = |frames: &[u64]| -> Vec<u64> { frames.iter().map(|k| START + k * STEP).collect() };
    let (o, times) = label("h264_bframes", &["--every", "5", "--overwrite"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert_eq!(times, every(&[0, 5, 10, 15]));
    let (o, times) = label("h264_damaged", &["--every", "5", "--overwrite"]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    assert_eq!(times, every(&[0, 5, 10, 20]));
    // Outside the time range the damage is never decoded, so it is no warning: before it
    // (`--end` at frame 12) and from the keyframe after it (`--start` at frame 20).
    for (range, want) in [("--end", 0..13), ("--start", 20..25)] {
        let first = if range == "--end" { 12 } else { 20 };
        let bound = (START + first * STEP).to_string();
        let (o, times) = label("h264_damaged", &[range, &bound, "--overwrite"]);
        assert_eq!(code(&o), 0, "{range}: {}", stderr(&o));
        assert!(
            !stderr(&o).contains("could not be decoded"),
            "{}",
            stderr(&o)
        );
        assert_eq!(times, at(want), "{range}");
    }
    // `info` on the output: ghlog's own topics described as what they hold, not as cameras.
    let labelled = tmp.path().join("h264_high.pseudo.mcap");
    let info = String::from_utf8(ghlog_ok(&["info", &s(&labelled)]).stdout).unwrap();
    let line = |topic: &str| {
        info.lines()
            .find(|l| {
                l.trim_start().starts_with(&format!("{topic} ")) && l.contains("not a camera")
            })
            .unwrap_or_else(|| panic!("{topic}: {info}"))
            .to_string()
    };
    assert!(
        line("/camera/video/pseudolabel")
            .contains("ghlog's labels (target class ids, 255 unlabelled): 0 "),
        "{info}"
    );
    assert!(
        line("/camera/video/pseudolabel/color").contains("colour view"),
        "{info}"
    );
    // `select` on the labelled video log: the chosen frames' images are the video's frames at
    // their log times (the frame layer's reader of a frame with its labels decodes the topic).
    let frames = tmp.path().join("frames");
    ghlog_ok(&[
        "extract",
        &s(&logs.join("h264_high.mcap")),
        "-o",
        &s(&frames),
        "--format",
        "png",
    ]);
    let chosen = tmp.path().join("chosen");
    ghlog_ok(&[
        "select",
        &s(&labelled),
        "-n",
        "4",
        "--min-gap",
        "0",
        "-o",
        &s(&chosen),
    ]);
    let manifest = std::fs::read_to_string(chosen.join("manifest.jsonl")).unwrap();
    assert_eq!(manifest.lines().count(), 4, "{manifest}");
    for line in manifest.lines() {
        let l: serde_json::Value = serde_json::from_str(line).unwrap();
        let t = l["log_time_ns"].as_u64().unwrap();
        let img = image::open(chosen.join(l["image"].as_str().unwrap())).unwrap();
        let want = image::open(frames.join(format!("camera_video/{t}.png"))).unwrap();
        assert_eq!(img.to_rgb8(), want.to_rgb8(), "frame at {t}");
    }
    // `--start` inside a group of pictures: decoded from the keyframe before it.
    let (o, times) = label(
        "h264_high",
        &["--start", &(START + 13 * STEP).to_string(), "--overwrite"],
    );
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert_eq!(times, at(13..25));
}

/// Writes a 400-frame H.264 log (x264, a keyframe every 30 frames) that starts 3 frames into a
/// group of pictures and has a damaged packet at message 50.
const LONG_VIDEO: &str = r#"
import sys
sys.path.insert(0, sys.argv[2])
import cameras
pk = cameras.encode("libx264", [cameras.scene(i, 320, 240) for i in range(400)],
                    {"x264-params": "keyint=30:min-keyint=30:scenecut=0:bframes=0"})
pk = [None] * 3 + pk[3:]
bad = pk[50]
pk[50] = bad[: len(bad) // 2] + bytes(len(bad) - len(bad) // 2)
cameras.write_video_log(sys.argv[1], "foxglove", "h264", pk)
"#;

#[test]
fn a_killed_run_of_a_video_log_resumes_to_the_uninterrupted_bytes() {
    if !runtime_available() {
        return;
    }
    let Some(py) = tool_python(".venv", "av, foxglove") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("long.mcap");
    let interop = workspace().join("tests/interop");
    let o = Command::new(&py)
        .args(["-c", LONG_VIDEO, &s(&log), &s(&interop)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let models = ghlog_fixtures::models::write_test_models(&tmp.path().join("models")).unwrap();
    let run = |out: &Path| -> Vec<String> {
        [
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "-o",
            &s(out),
        ]
        .into_iter()
        .map(str::to_string)
        .chain(["--resume", "--json", "--threads", "1"].map(str::to_string))
        .collect()
    };
    let whole = tmp.path().join("whole.mcap");
    let args = run(&whole);
    let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
    // The damaged packet and the frames after it up to the next keyframe: exit 3.
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let labelled = serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()["frames"]
        ["/camera/video"]
        .as_u64()
        .unwrap();
    // 397 messages, less the 27 before the first keyframe (message 30) and those the damage
    // spoils (message 50 to the keyframe at 60).
    assert_eq!(labelled, 397 - 27 - 10);
    // Killed once its partial output holds a good share of the frames, then resumed: the
    // resumed frames are placed without being decoded (one camera), from the keyframe before
    // the first frame left, and the output is the uninterrupted run's, byte for byte.
    let out = tmp.path().join("long.pseudo.mcap");
    let args = run(&out);
    // At half the whole output: the labels are most of it (a video log is small beside its
    // labels), so the partial holds labelled frames, not only the copied input's chunks.
    let whole_size = std::fs::metadata(&whole).unwrap().len();
    kill_once_written(&args, tmp.path(), "long.pseudo.mcap", whole_size / 2);
    let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (resumed, inferred) = (
        report["resumed_frames"].as_u64().unwrap(),
        report["inferred_frames"].as_u64().unwrap(),
    );
    assert!(resumed > 0, "nothing resumed: {report}");
    assert_eq!(resumed + inferred, labelled, "{report}");
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&whole).unwrap(),
        "the resumed output differs from the uninterrupted run's"
    );
}
