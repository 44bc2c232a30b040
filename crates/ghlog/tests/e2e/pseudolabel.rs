//! `ghlog pseudolabel` end to end with a real ONNX Runtime and the test models built in code:
//! fused labels equal an independent fusion of the per-source predictions, the sources predict
//! what their colour prototypes say, every original record survives, output is deterministic,
//! bad frames and interruptions are handled, and Python's readers accept the output.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::{
    ghlog, kill_once_written, label_png, raw_topics, runtime_available, workspace,
};
use ghlog_fixtures::models::{test_models, write_test_models};
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};

fn ok(o: &Output) {
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn setup(
    dir: &Path,
    family: Family,
    encoding: FrameEncoding,
    frames: u32,
) -> (PathBuf, PathBuf, LogSpec) {
    let models = write_test_models(&dir.join("models")).unwrap();
    let spec = LogSpec::new(family, encoding).frames(frames).size(120, 90);
    let log = dir.join("run.mcap");
    write_log(&log, &spec).unwrap();
    (log, models, spec)
}

#[test]
fn fused_labels_equal_an_independent_fusion_of_the_sources() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, spec) = setup(dir.path(), Family::Ros2, FrameEncoding::Png, 6);
    let out = dir.path().join("out.mcap");
    ok(&ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--keep-sources",
    ]));
    let topics = raw_topics(&out);
    let fused = &topics["/camera/image_raw/pseudolabel"];
    let srcs: Vec<_> = ["camvid", "cityscapes", "forest"]
        .iter()
        .map(|n| &topics[&format!("/camera/image_raw/source/{n}")])
        .collect();
    assert_eq!(fused.len(), 6);
    let mut labelled = 0;
    for (t, (w, h, labels)) in fused {
        assert_eq!((*w, *h), (120, 90));
        for (i, &l) in labels.iter().enumerate() {
            let votes: Vec<u8> = srcs.iter().map(|s| s[t].2[i]).collect();
            let want = if votes.iter().all(|&v| v == votes[0]) && votes[0] != 255 {
                votes[0]
            } else {
                255
            };
            assert_eq!(l, want, "frame {t} pixel {i}: votes {votes:?}");
            labelled += usize::from(l != 255);
        }
    }
    // The sources disagree somewhere (else the test proves little) and agree mostly.
    let total = 6 * 120 * 90;
    assert!(
        labelled > total / 2 && labelled < total,
        "{labelled} of {total}"
    );

    // Each source predicts what its colour prototypes say: the reference resizes the frame the
    // same way and classifies every model-input pixel by nearest prototype, then resizes back.
    let (rgb, _) = ghlog_fixtures::scene::render(spec.seed, 2, 120, 90);
    let t2 = spec.log_time(2);
    for (m, src) in test_models().iter().zip(&srcs) {
        let input = ghlog_infer::config::InputSpec {
            width: m.width,
            height: m.height,
            color: ghlog_infer::config::ColorOrder::Rgb,
            scale: 255.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ghlog_infer::config::ResizeMode::Bilinear,
        };
        let (mw, mh) = (m.width as usize, m.height as usize);
        let mut x = vec![0f32; 3 * mw * mh];
        ghlog_infer::process::preprocess(rgb.as_raw(), 120, 90, &input, &mut x);
        if m.blur {
            x = box_blur(&x, mw, mh);
        }
        let preset = ghlog_infer::config::preset(m.preset).unwrap();
        let table: Vec<u8> = preset
            .targets
            .iter()
            .map(|t| {
                ["plant", "artificial_object", "ground"]
                    .iter()
                    .position(|c| c == t)
                    .map_or(255, |i| i as u8)
            })
            .collect();
        let small: Vec<u8> = (0..mw * mh)
            .map(|i| table[m.classify([x[i], x[mw * mh + i], x[2 * mw * mh + i]])])
            .collect();
        let want = ghlog_labels::map::resize_nearest(&small, mw, mh, 120, 90);
        let got = &src[&t2].2;
        let agree = want.iter().zip(got).filter(|(a, b)| a == b).count();
        assert!(
            agree as f64 / want.len() as f64 > 0.995,
            "{}: {agree} of {}",
            m.name,
            want.len()
        );
    }
}

fn box_blur(x: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0f32; x.len()];
    for c in 0..3 {
        for y in 0..h {
            for xx in 0..w {
                let mut s = 0.0;
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (yy, xx2) = (y as i64 + dy, xx as i64 + dx);
                        if yy >= 0 && yy < h as i64 && xx2 >= 0 && xx2 < w as i64 {
                            s += x[c * w * h + yy as usize * w + xx2 as usize];
                        }
                    }
                }
                out[c * w * h + y * w + xx] = s / 9.0;
            }
        }
    }
    out
}

#[test]
fn every_original_record_survives_and_reruns_give_the_same_bytes() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
        .frames(25)
        .size(64, 48);
    let log = dir.path().join("run.mcap");
    write_log(&log, &spec).unwrap();
    // Add a metadata record and an attachment to the input, as recorders do.
    let with_extras = dir.path().join("extras.mcap");
    {
        let src = LogSet::open(std::slice::from_ref(&log)).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&with_extras).unwrap(),
        ))
        .unwrap();
        let mut ids = BTreeMap::new();
        for ev in src.read(&ReadFilter::default()).unwrap() {
            let ReadEvent::Message(m) = ev.unwrap() else {
                continue;
            };
            let id = *ids.entry(m.channel.id).or_insert_with(|| {
                let s = m.channel.schema.as_ref().unwrap();
                let sid = w
                    .add_schema_with_id(s.id, &s.name, &s.encoding, &s.data)
                    .unwrap();
                w.add_channel_with_id(
                    m.channel.id,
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
        w.write_metadata(&mcap::records::Metadata {
            name: "robot".into(),
            metadata: BTreeMap::from([("id".to_string(), "gh-07".to_string())]),
        })
        .unwrap();
        w.attach(&mcap::Attachment {
            log_time: 5,
            create_time: 6,
            name: "calibration.yaml".into(),
            media_type: "application/yaml".into(),
            data: std::borrow::Cow::Borrowed(b"fx: 500\n"),
        })
        .unwrap();
        w.finish().unwrap();
    }
    let before = std::fs::read(&with_extras).unwrap();
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    for out in [&a, &b] {
        ok(&ghlog(&[
            "pseudolabel",
            with_extras.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--batch",
            "4",
        ]));
    }
    assert_eq!(
        std::fs::read(&with_extras).unwrap(),
        before,
        "the input was modified"
    );
    assert!(
        std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
        "two runs gave different bytes"
    );
    // Every original message is in the output, byte for byte.
    let messages = |p: &Path| -> Vec<(String, u64, Vec<u8>)> {
        let set = LogSet::open(&[p.to_path_buf()]).unwrap();
        set.read(&ReadFilter::default())
            .unwrap()
            .filter_map(|e| match e.unwrap() {
                ReadEvent::Message(m) => Some((m.channel.topic.clone(), m.log_time, m.data)),
                _ => None,
            })
            .collect()
    };
    let orig = messages(&with_extras);
    let out: Vec<_> = messages(&a)
        .into_iter()
        .filter(|m| !m.0.contains("pseudolabel"))
        .collect();
    assert_eq!(orig, out);
    // Metadata and attachments, old and new.
    let bytes = std::fs::read(&a).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&bytes, i).unwrap().name)
        .collect();
    names.sort();
    assert_eq!(names, ["ghlog.pseudolabel", "robot"]);
    let meta = summary
        .metadata_indexes
        .iter()
        .map(|i| mcap::read::metadata(&bytes, i).unwrap())
        .find(|m| m.name == "ghlog.pseudolabel")
        .unwrap();
    assert_eq!(meta.metadata["fusion"], "\"unanimity\"");
    assert!(meta.metadata["model_sha256"].contains("camvid"));
    let counts: serde_json::Value = serde_json::from_str(&meta.metadata["pixel_counts"]).unwrap();
    let total: u64 = ["plant", "artificial_object", "ground", "unlabelled"]
        .iter()
        .map(|k| counts[k].as_u64().unwrap())
        .sum();
    assert_eq!(total, 25 * 64 * 48);
    assert_eq!(summary.attachment_indexes.len(), 1);
    let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(
        (att.name.as_str(), &*att.data),
        ("calibration.yaml", &b"fx: 500\n"[..])
    );
}

#[test]
fn foxglove_cameras_get_foxglove_labels_and_the_export_is_complete() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, _) = setup(
        dir.path(),
        Family::FoxgloveProtobuf,
        FrameEncoding::Raw("bgr8"),
        4,
    );
    let out = dir.path().join("out.mcap");
    let export = dir.path().join("dataset");
    ok(&ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--export",
        export.to_str().unwrap(),
    ]));
    let set = LogSet::open(std::slice::from_ref(&out)).unwrap();
    let chans = set.summary_channels();
    let label = chans
        .iter()
        .find(|(_, c)| c.topic == "/camera/image_raw/pseudolabel")
        .unwrap();
    // Class ids as PNG, in the camera's family.
    assert_eq!(
        label.1.schema.as_ref().unwrap().name,
        "foxglove.CompressedImage"
    );
    assert_eq!(label.1.message_encoding, "protobuf");
    let stem = log.file_stem().unwrap().to_string_lossy().into_owned();
    let export = crate::common::only_export(&export, &stem);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(export.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    let topics = raw_topics(&out);
    for l in &lines {
        let t = l["log_time_ns"].as_u64().unwrap();
        let label_path = export.join(l["label"].as_str().unwrap());
        let png = label_png(&label_path);
        // A palette PNG whose palette is ghlog's: tools show the colours, read the ids.
        let reader = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&label_path).unwrap(),
        ))
        .read_info()
        .unwrap();
        assert_eq!(reader.info().color_type, png::ColorType::Indexed);
        assert_eq!(
            reader.info().palette.as_deref(),
            Some(&ghlog_labels::palette::png_palette()[..])
        );
        assert_eq!(
            png.as_raw(),
            &topics["/camera/image_raw/pseudolabel"][&t].2,
            "exported label {t}"
        );
        assert!(export.join(l["image"].as_str().unwrap()).is_file());
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(export.join("dataset.json")).unwrap())
            .unwrap();
    assert_eq!(
        info["classes"],
        serde_json::json!(["plant", "artificial_object", "ground"])
    );
    assert_eq!(info["ignore_id"], 255);
    assert_eq!(
        info["colors"],
        serde_json::json!([[0, 158, 115], [230, 159, 0], [0, 114, 178]])
    );
    // --encoding overrides the family.
    let out2 = dir.path().join("ros2.mcap");
    ok(&ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out2.to_str().unwrap(),
        "--encoding",
        "ros2",
    ]));
    let set = LogSet::open(&[out2]).unwrap();
    let chans = set.summary_channels();
    let label = chans
        .iter()
        .find(|(_, c)| c.topic == "/camera/image_raw/pseudolabel")
        .unwrap();
    assert_eq!(
        label.1.schema.as_ref().unwrap().name,
        "sensor_msgs/msg/CompressedImage"
    );
}

#[test]
fn other_fusions_and_confidence_run_and_majority_covers_at_least_unanimity() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, _) = setup(dir.path(), Family::Ros1, FrameEncoding::Jpeg, 3);
    let coverage = |extra: &[&str]| -> f64 {
        let out = dir
            .path()
            .join(format!("o{}.mcap", extra.join("_").replace(['-', '.'], "")));
        let mut args = vec![
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(extra);
        let o = ghlog(&args);
        ok(&o);
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let steady = v["steady_frames_per_s"].as_f64();
        assert!(
            steady.is_some_and(|r| r.is_finite() && r > 0.0),
            "a run of {} frames has a rate once running: {steady:?}",
            v["inferred_frames"]
        );
        v["coverage"].as_f64().unwrap()
    };
    let unanimity = coverage(&[]);
    let majority = coverage(&["--fusion", "majority"]);
    let soft = coverage(&["--fusion", "soft"]);
    let confident = coverage(&["--min-confidence", "0.9"]);
    assert!(majority >= unanimity, "{majority} < {unanimity}");
    assert!(
        soft > 0.9,
        "soft labels every pixel with some target mass: {soft}"
    );
    assert!(confident <= unanimity, "{confident} > {unanimity}");
}

#[test]
fn bad_frames_are_skipped_and_named_and_bad_setups_fail_clearly() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, spec) = setup(dir.path(), Family::Ros2, FrameEncoding::Jpeg, 4);
    // A log whose second frame is not a JPEG.
    let bad = dir.path().join("bad.mcap");
    {
        let src = LogSet::open(std::slice::from_ref(&log)).unwrap();
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&bad).unwrap(),
        ))
        .unwrap();
        let mut ids = BTreeMap::new();
        for ev in src.read(&ReadFilter::default()).unwrap() {
            let ReadEvent::Message(m) = ev.unwrap() else {
                continue;
            };
            let id = *ids.entry(m.channel.id).or_insert_with(|| {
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
            let mut data = m.data.clone();
            if m.log_time == spec.log_time(1) && m.channel.topic.ends_with("compressed") {
                let n = data.len();
                data[n - 200..].fill(0);
                data.truncate(n - 150);
            }
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                },
                &data,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    let out = dir.path().join("bad.pseudo.mcap");
    let o = ghlog(&[
        "pseudolabel",
        bad.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains(&spec.log_time(1).to_string())
            && err.contains("frame skipped")
            && err.contains("/camera/image_raw/compressed"),
        "{err}"
    );
    assert_eq!(raw_topics(&out)["/camera/image_raw/pseudolabel"].len(), 3);
    // The output exists now: refused without --overwrite.
    let o = ghlog(&[
        "pseudolabel",
        bad.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--overwrite"));
    // The input as output is refused.
    let o = ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        log.to_str().unwrap(),
        "--overwrite",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("never modifies an input log"));
    // No runtime library: the error gives the setup hint.
    let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args([
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            dir.path().join("x.mcap").to_str().unwrap(),
        ])
        .env("ORT_DYLIB_PATH", dir.path().join("missing.so"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("ONNX Runtime library not found") && err.contains("scripts/setup.sh"),
        "{err}"
    );
    assert!(!dir.path().join("x.mcap").exists());
    // A config whose model is not ONNX.
    let cfg = dir.path().join("models/bad.json");
    std::fs::write(dir.path().join("models/ckpt.pth"), b"PK\x03\x04").unwrap();
    std::fs::write(&cfg, r#"{"target_classes":["plant","artificial_object","ground"],"sources":[{"name":"x","model":"ckpt.pth","preset":"forest","input":{"width":8,"height":8}}]}"#).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        cfg.to_str().unwrap(),
        "-o",
        dir.path().join("y.mcap").to_str().unwrap(),
    ]);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is not an ONNX model"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // `--device cuda` in a build without the CUDA provider: an error, never a silent CPU run.
    let o = ghlog(&[
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        dir.path().join("z.mcap").to_str().unwrap(),
        "--device",
        "cuda",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("CUDA") && err.contains("--features cuda"),
        "{err}"
    );
    assert!(!dir.path().join("z.mcap").exists());
}

#[test]
fn a_killed_run_leaves_no_output_file() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(400)
        .size(320, 240);
    let log = dir.path().join("long.mcap");
    write_log(&log, &spec).unwrap();
    let out = dir.path().join("long.pseudo.mcap");
    let killed = [
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ];
    // Killed once it has written labelled frames (a temporary file of 1 MiB, not just an
    // opened one).
    kill_once_written(&killed, dir.path(), "long.pseudo.mcap", 1 << 20);
    assert!(
        !out.exists(),
        "a killed run left a partial output at the output path"
    );
}

#[test]
fn python_readers_accept_the_output() {
    if !runtime_available() {
        return;
    }
    let py = workspace().join(".venv/bin/python");
    if !py.exists() {
        assert!(
            std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
            "no .venv"
        );
        eprintln!("SKIPPED python_readers_accept_the_output: no .venv (run scripts/setup.sh)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (family, name) in [
        (Family::Ros2, "ros2"),
        (Family::FoxgloveProtobuf, "foxglove"),
    ] {
        let sub = dir.path().join(name);
        std::fs::create_dir_all(&sub).unwrap();
        let (log, models, _) = setup(&sub, family, FrameEncoding::Jpeg, 3);
        let out = sub.join("out.mcap");
        ok(&ghlog(&[
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]));
        let o = Command::new(&py)
            .arg(workspace().join("tests/interop/interop.py"))
            .arg("check-pseudo")
            .arg(&out)
            .arg(name)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "{text}");
        assert!(text.contains("3 label frames"), "{text}");
    }
}

#[test]
fn ros2_tools_read_the_output_of_a_rosbag2_log() {
    if !runtime_available() {
        return;
    }
    let py = workspace().join(".venv/bin/python");
    if !py.exists() {
        assert!(
            std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
            "no .venv"
        );
        eprintln!("SKIPPED ros2_tools_read_the_output_of_a_rosbag2_log: no .venv");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let interop = workspace().join("tests/interop/interop.py");
    let bag = dir.path().join("bag");
    let o = Command::new(&py)
        .arg(&interop)
        .arg("write-rosbag2")
        .arg(&bag)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = PathBuf::from(String::from_utf8_lossy(&o.stdout).trim());
    let models = write_test_models(&dir.path().join("models")).unwrap();
    // ROS 2 labels: rosbags opens the file and reads every message, and deserializes the
    // labels; other encodings claim no profile. The input's rosbag2 record (its counts) is
    // not carried into the output.
    for encoding in ["ros2", "ros1", "foxglove-protobuf", "foxglove-json"] {
        let out = dir.path().join(format!("out-{encoding}.mcap"));
        ok(&ghlog(&[
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "--keep-sources",
            "--encoding",
            encoding,
            "-o",
            out.to_str().unwrap(),
            // The interop frames are patterns the test models were not made for (their
            // sources agree on 31% of the pixels): this test is about the readers, not that
            // warning.
            "--min-agreement",
            "0",
        ]));
        let o = Command::new(&py)
            .arg(&interop)
            .arg("check-ros2-tools")
            .arg(&out)
            .arg("4")
            .arg(encoding)
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "{encoding}: {text}");
        let says = if encoding == "ros2" {
            "8 label images decoded"
        } else {
            "no profile claimed"
        };
        assert!(text.contains(says), "{encoding}: {text}");
    }
}

/// The log times of the frames under `topic` glob in `log`, as `ghlog extract` writes them.
fn extracted_times(log: &Path, dir: &Path, extra: &[&str]) -> Vec<u64> {
    let _ = std::fs::remove_dir_all(dir);
    let mut args = vec![
        "extract",
        log.to_str().unwrap(),
        "-o",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ok(&ghlog(&args));
    let text = std::fs::read_to_string(dir.join("manifest.jsonl")).unwrap();
    let mut times: Vec<u64> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["log_time_ns"].as_u64().unwrap()
        })
        .collect();
    times.sort_unstable();
    times
}

#[test]
fn frame_selection_labels_exactly_what_extract_selects() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, spec) = setup(dir.path(), Family::Ros2, FrameEncoding::Jpeg, 30);
    for (name, sel) in [
        ("range", vec!["--start", "1.0", "--end", "2s"]),
        ("every", vec!["--every", "3"]),
        ("hz", vec!["--hz", "4"]),
        ("tail", vec!["--start", "-1s", "--every", "2"]),
    ] {
        let want = extracted_times(&log, &dir.path().join(format!("x-{name}")), &sel);
        assert!(!want.is_empty() && want.len() < 30, "{name}: {want:?}");
        let out = dir.path().join(format!("{name}.mcap"));
        let mut args = vec![
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--json",
        ];
        args.extend_from_slice(&sel);
        let o = ghlog(&args);
        ok(&o);
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        // Labelled: the frames extract selects, at the same log times.
        let labelled = extracted_times(
            &out,
            &dir.path().join(format!("l-{name}")),
            &["--topic", "*/pseudolabel"],
        );
        assert_eq!(labelled, want, "{name}");
        assert_eq!(report["unselected_frames"], 30 - want.len(), "{name}");
        assert!(report["selection"].is_object(), "{name}: {report}");
        // Every camera frame is still in the output, unchanged.
        let cams = extracted_times(
            &out,
            &dir.path().join(format!("c-{name}")),
            &["--topic", "/camera/image_raw/compressed"],
        );
        assert_eq!(cams, (0..30).map(|i| spec.log_time(i)).collect::<Vec<_>>());
        // The provenance names the selection.
        let meta = ghlog(&[
            "info",
            out.to_str().unwrap(),
            "--metadata",
            "ghlog.pseudolabel",
        ]);
        let text = String::from_utf8_lossy(&meta.stdout);
        assert!(
            text.contains("selection: {") && text.contains("unselected_frames:"),
            "{text}"
        );
    }
}

#[test]
fn a_resume_with_another_frame_selection_is_refused() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(240)
        .size(320, 240);
    let log = dir.path().join("long.mcap");
    write_log(&log, &spec).unwrap();
    let out = dir.path().join("long.pseudo.mcap");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    // Killed once its partial output holds half the log (labels of about 60 frames).
    let log_size = std::fs::metadata(&log).unwrap().len();
    kill_once_written(
        &args(&["--every", "2"]),
        dir.path(),
        "long.pseudo.mcap",
        log_size / 2,
    );
    // Other frames: refused, naming the options.
    let run = |a: Vec<String>| {
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        ghlog(&a)
    };
    let o = run(args(&["--every", "3", "--resume"]));
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("another frame selection"), "{err}");
    assert!(!out.exists());
    // The same frames: resumed.
    let o = run(args(&["--every", "2", "--resume", "--json"]));
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let resumed = report["resumed_frames"].as_u64().unwrap();
    assert!(resumed > 0, "{report}");
    assert_eq!(
        resumed + report["inferred_frames"].as_u64().unwrap(),
        120,
        "{report}"
    );
    assert_eq!(report["unselected_frames"], 120);
    // The summary says so, names every topic written and what the coverage is a share of.
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(
        said.contains(&format!(
            "{resumed} of them resumed from a killed run's output"
        )),
        "{said}"
    );
    assert!(
        said.contains("120 camera frames outside the selection"),
        "{said}"
    );
    assert!(
        said.contains("the share of all pixels of these frames given a target class"),
        "{said}"
    );
    let written = report["topics_written"].as_object().unwrap();
    for topics in written.values() {
        for t in topics.as_array().unwrap() {
            assert!(said.contains(t.as_str().unwrap()), "{t} not in {said}");
        }
    }
}

/// `-v`: the settings before the run and the pixels per class after; without it neither.
#[test]
fn verbose_tells_the_settings_and_quiet_says_nothing() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (log, models, _) = setup(dir.path(), Family::Ros2, FrameEncoding::Jpeg, 3);
    let run = |flag: &str, name: &str| -> String {
        let o = ghlog(&[
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "--keep-sources",
            "-o",
            dir.path().join(name).to_str().unwrap(),
            flag,
        ]);
        ok(&o);
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let said = run("-v", "v.mcap");
    for needle in [
        "models config",
        "fusion unanimity",
        "pixels plant:",
        "pixels unlabelled:",
        "/camera/image_raw/source/forest/color",
    ] {
        assert!(said.contains(needle), "`{needle}` not in {said}");
    }
    let plain = run("-q", "q.mcap");
    assert!(plain.contains("labelled 3 frames"), "{plain}");
    assert!(
        !plain.contains("models config") && !plain.contains("pixels plant"),
        "{plain}"
    );
}
