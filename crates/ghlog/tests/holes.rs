//! Regression tests of the correctness holes a code review found (the restructuring issue), and
//! of one that CI's build cache found: each is named after the hole and failed before its fix.

#![allow(clippy::unwrap_used)]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::{code, expect, ghlog, runtime_available, s, stderr};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::{encode_image, Family, ImageKind, ImageMessage, ImagePayload, Stamp};

fn log(dir: &Path, name: &str, frames: u32, seed: u64) -> PathBuf {
    let p = dir.join(name);
    write_log(
        &p,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(frames)
            .size(64, 48)
            .seed(seed),
    )
    .unwrap();
    p
}

/// A ROS 2 log with raw frames (`rgb8`, or `mono8` for 0-sized ones) on each of `topics`.
fn log_on_topics(path: &Path, topics: &[&str], frames: u32, width: u32, height: u32) {
    log_on_channels(path, topics, None, frames, width, height);
}

/// [`log_on_topics`] with the channel ids counting down from `top_id` when given.
fn log_on_channels(
    path: &Path,
    topics: &[&str],
    top_id: Option<u16>,
    frames: u32,
    width: u32,
    height: u32,
) {
    let (encoding, bpp) = if width == 0 {
        ("mono8", 1)
    } else {
        ("rgb8", 3)
    };
    let schema = ghlog_mcap::schemas::image_schema(Family::Ros2, ImageKind::Raw);
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let sid = w
        .add_schema(schema.name, schema.encoding, &schema.data)
        .unwrap();
    let chans: Vec<u16> = topics
        .iter()
        .enumerate()
        .map(|(i, t)| match top_id {
            Some(top) => {
                let id = top - i as u16;
                w.add_channel_with_id(id, sid, t, schema.message_encoding, &Default::default())
                    .unwrap();
                id
            }
            None => w
                .add_channel(sid, t, schema.message_encoding, &Default::default())
                .unwrap(),
        })
        .collect();
    let data = vec![90u8; (width * height * bpp) as usize];
    for i in 0..frames {
        for &ch in &chans {
            let msg = ImageMessage {
                stamp: Stamp { sec: 1, nsec: i },
                frame_id: "cam".into(),
                payload: ImagePayload::Raw(ghlog_mcap::image_msg::RawImage {
                    width,
                    height,
                    encoding: encoding.into(),
                    is_bigendian: false,
                    step: width * bpp,
                    data: data.as_slice().into(),
                }),
            };
            let t = 1_700_000_000_000_000_000 + u64::from(i) * 100_000_000;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: i,
                    log_time: t,
                    publish_time: t,
                },
                &encode_image(Family::Ros2, &msg),
            )
            .unwrap();
        }
    }
    w.finish().unwrap();
}

#[test]
fn fleet_skip_if_done_redoes_a_log_of_another_job() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = log(dir.path(), "a.mcap", 3, 1);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let manifest = dir.path().join("m.jsonl");
    let out = dir.path().join("out");
    let o = ghlog(&["plan", &s(&a), "-o", &s(&manifest), "--out-dir", &s(&out)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let run = |fusion: &str| {
        ghlog(&[
            "pseudolabel",
            "--manifest",
            &s(&manifest),
            "--models",
            &s(&models),
            "--fusion",
            fusion,
        ])
    };
    let status = |o: &Output| -> String {
        let line = String::from_utf8_lossy(&o.stdout)
            .lines()
            .last()
            .unwrap()
            .to_string();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        v["status"].as_str().unwrap().to_string()
    };
    let o = run("unanimity");
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert_eq!(status(&o), "ok");
    // The same job again: skipped.
    let o = run("unanimity");
    assert_eq!(status(&o), "skipped", "{}", stderr(&o));
    // Another fusion is another job: redone, and its labels are majority's.
    let o = run("majority");
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert_eq!(status(&o), "ok", "{}", stderr(&o));
    let record = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path().join("pseudolabel.result.json"))
        .find(|p| p.exists())
        .unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(record).unwrap()).unwrap();
    assert_eq!(v["job"].as_str().unwrap().len(), 64);
}

#[test]
fn two_cameras_never_write_one_label_topic() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let both = dir.path().join("both.mcap");
    log_on_topics(
        &both,
        &["/cam/image_raw", "/cam/image_raw/compressed"],
        2,
        32,
        24,
    );
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let out = dir.path().join("p.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&both),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
    ]);
    expect(&o, 1, "would both be labelled");
    assert!(!out.exists());
    // One of them, chosen: fine.
    let o = ghlog(&[
        "pseudolabel",
        &s(&both),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
        "--topic",
        "/cam/image_raw",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
}

#[test]
fn score_refuses_two_label_files_of_one_log_time_and_names_ignored_files() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    let img = image::GrayImage::from_pixel(4, 4, image::Luma([1]));
    img.save(gt.join("5.png")).unwrap();
    let pred = dir.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    img.save(pred.join("5.png")).unwrap();
    // A stray file is named in a warning.
    img.save(pred.join("legend.png")).unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("p={}", s(&pred)),
    ]);
    expect(&o, 3, "legend.png");
    // `extract` names a second frame at one log time `5-1.png`: ambiguous, refused.
    img.save(pred.join("5-1.png")).unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("p={}", s(&pred)),
    ]);
    expect(&o, 1, "two files for log time 5");
}

#[test]
fn a_0x0_label_message_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("zero.mcap");
    log_on_topics(&f, &["/cam/labels"], 1, 0, 0);
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    image::GrayImage::from_pixel(4, 4, image::Luma([1]))
        .save(gt.join("1700000000000000000.png"))
        .unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("p={}:/cam/labels", s(&f)),
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert!(stderr(&o).contains("empty"), "{}", stderr(&o));
}

#[test]
fn the_export_manifest_lists_only_this_runs_frames() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = log(dir.path(), "a.mcap", 3, 1);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let export = dir.path().join("ds");
    std::fs::create_dir_all(export.join("labels")).unwrap();
    std::fs::create_dir_all(export.join("images")).unwrap();
    // A stale sample of an earlier run.
    let stale = image::GrayImage::from_pixel(4, 4, image::Luma([0]));
    stale.save(export.join("labels/old_topic_42.png")).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&a),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("p.mcap")),
        "--export",
        &s(&export),
        "--overwrite",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let manifest = std::fs::read_to_string(export.join("manifest.jsonl")).unwrap();
    assert_eq!(manifest.lines().count(), 3, "{manifest}");
    assert!(!manifest.contains("old_topic"), "{manifest}");
}

#[test]
fn resume_with_export_is_refused_and_resume_keys_on_content() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = log(dir.path(), "a.mcap", 2, 1);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&a),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("p.mcap")),
        "--export",
        &s(&dir.path().join("ds")),
        "--resume",
    ]);
    expect(&o, 1, "--resume` cannot be combined");
    // Two logs of one path and size but other frames: a partial of the first is not resumed
    // into the second's output.
    let spec = |seed| {
        let mut s = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
            .frames(40)
            .size(160, 120)
            .seed(seed);
        s.compression = None;
        s
    };
    let x = dir.path().join("x.mcap");
    write_log(&x, &spec(1)).unwrap();
    let first = std::fs::read(&x).unwrap();
    write_log(&x, &spec(2)).unwrap();
    let second = std::fs::read(&x).unwrap();
    assert_eq!(first.len(), second.len(), "same size");
    assert_ne!(first, second);
    std::fs::write(&x, &first).unwrap();
    let out = dir.path().join("x.pseudo.mcap");
    let args = [
        "pseudolabel",
        x.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--resume",
        "--json",
    ];
    let tmp_of = |dir: &Path| -> Option<PathBuf> {
        std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| p.to_string_lossy().ends_with(".tmp"))
    };
    // The first log's complete output ...
    let o = ghlog(&args);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let complete = std::fs::read(&out).unwrap();
    std::fs::remove_file(&out).unwrap();
    // ... under the temporary name a killed run of the first log's job leaves (learnt from a
    // run killed as soon as it names its output).
    let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let tmp = loop {
        if let Some(p) = tmp_of(dir.path()) {
            break p;
        }
        assert!(start.elapsed() < std::time::Duration::from_secs(30));
        std::thread::sleep(std::time::Duration::from_millis(1));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let _ = std::fs::remove_file(&out);
    let resumed = |content: &[u8]| {
        std::fs::write(&tmp, &complete).unwrap();
        std::fs::write(&x, content).unwrap();
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        std::fs::remove_file(&out).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["resumed_frames"].as_u64().unwrap()
    };
    assert_eq!(resumed(&second), 0, "a partial of another log was resumed");
    assert_eq!(resumed(&first), 40, "the same log's partial is resumed");
}

#[test]
fn a_source_with_more_than_255_classes_is_refused() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = log(dir.path(), "a.mcap", 1, 1);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&models).unwrap()).unwrap();
    let classes: Vec<String> = (0..300).map(|i| format!("c{i}")).collect();
    let mapping: serde_json::Map<String, serde_json::Value> = classes
        .iter()
        .map(|c| (c.clone(), "plant".into()))
        .collect();
    v["sources"][0]["classes"] = serde_json::json!(classes);
    v["sources"][0]["to_target"] = serde_json::Value::Object(mapping);
    v["sources"][0].as_object_mut().unwrap().remove("preset");
    let cfg = dir.path().join("models/many.json");
    std::fs::write(&cfg, v.to_string()).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&a),
        "--models",
        &s(&cfg),
        "-o",
        &s(&dir.path().join("p.mcap")),
    ]);
    expect(&o, 1, "at most 255");
}

#[cfg(feature = "train")]
#[test]
fn train_reports_a_cut_pseudo_label_log_instead_of_ignoring_it() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let a = log(dir.path(), "a.mcap", 4, 1);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let p = dir.path().join("p.mcap");
    let o = ghlog(&["pseudolabel", &s(&a), "--models", &s(&models), "-o", &s(&p)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let bytes = std::fs::read(&p).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() - 200]).unwrap();
    // A cut log has no summary, so no metadata index: the classes are given.
    let classes: Vec<String> = ["plant", "artificial_object", "ground"]
        .map(String::from)
        .to_vec();
    let ds = ghlog_train::data::load(&cut, Some(&classes), &Default::default()).unwrap();
    assert!(!ds.samples.is_empty());
    assert!(
        ds.warnings.iter().any(|w| w.contains("truncated")),
        "{:?}",
        ds.warnings
    );
}

#[test]
fn ghlog_reads_its_own_output_and_never_labels_a_topic_twice() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // A camera on channel id 65535, the id new channels used to start at.
    let cam = dir.path().join("cam.mcap");
    log_on_channels(&cam, &["/cam/image_raw"], Some(u16::MAX), 3, 16, 12);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let p = dir.path().join("p.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&cam),
        "--models",
        &s(&models),
        "-o",
        &s(&p),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    // Its own output: the label topics are not cameras, and labelling the camera again would
    // write a second `/cam/image_raw/pseudolabel`: refused, naming the topic.
    let again = dir.path().join("again.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&p),
        "--models",
        &s(&models),
        "-o",
        &s(&again),
    ]);
    expect(&o, 1, "already has `/cam/image_raw/pseudolabel`");
    assert!(!again.exists());
    let o = ghlog(&["info", &s(&p)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
}

#[test]
fn an_executable_outside_its_workspace_still_finds_the_workspace_runtime() {
    // A `target/` that is a link (CI's build cache) or a `CARGO_TARGET_DIR` elsewhere puts the
    // executable outside the workspace whose `.ort/` the set-up filled; run from elsewhere too.
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let exe = bin.join("ghlog");
    std::fs::copy(env!("CARGO_BIN_EXE_ghlog"), &exe).unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let input = log(dir.path(), "a.mcap", 2, 1);
    let out = dir.path().join("a.pseudo.mcap");
    let o = Command::new(&exe)
        .args([
            "pseudolabel",
            &s(&input),
            "--models",
            &s(&models),
            "-o",
            &s(&out),
        ])
        .current_dir(dir.path())
        .env_remove("ORT_DYLIB_PATH")
        .output()
        .unwrap();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(out.is_file());
}
