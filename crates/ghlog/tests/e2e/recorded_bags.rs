//! The bags robots record: a `ros2 bag record -a` directory written by `rosbags`
//! (`tests/interop/record_bag.py`): split into two files, a colour camera published raw and
//! compressed, 16UC1 and 32FC1 depth, mono16 infrared, compressedDepth, a log topic.
//!
//! Needs `.venv` with rosbags (scripts/setup.sh) and ONNX Runtime; without them the tests say
//! that they skipped, unless `GHLOG_REQUIRE_INTEROP=1`.

use crate::common::{code, expect, ghlog, runtime_available, s, stderr, tool_python, workspace};
use std::path::{Path, PathBuf};
use std::process::Command;

const COLOUR: &str = "/camera/color/image_raw";
const SKIPPED: [&str; 5] = [
    "/camera/color/image_raw/compressed",
    "/camera/depth/image_rect_raw",
    "/camera/aligned_depth/image_raw",
    "/camera/infra1/image_rect_raw",
    "/camera/depth/image_rect_raw/compressedDepth",
];

/// The recorded bag (10 frames) and the test models, in `dir`.
fn recorded(dir: &Path, py: &Path, extra: &[&str]) -> (PathBuf, PathBuf) {
    let o = Command::new(py)
        .arg(workspace().join("tests/interop/record_bag.py"))
        .arg(dir)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let models = ghlog_fixtures::models::write_test_models(&dir.join("models")).unwrap();
    (dir.join("robot_bag"), models)
}

fn json(o: &std::process::Output) -> serde_json::Value {
    assert_eq!(code(o), 0, "{}", stderr(o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn setup(test: &str) -> Option<(tempfile::TempDir, PathBuf, PathBuf, PathBuf)> {
    let py = tool_python(".venv", "rosbags")?;
    if !runtime_available() {
        eprintln!("SKIPPED {test}");
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    let (bag, models) = recorded(dir.path(), &py, &[]);
    Some((dir, py, bag, models))
}

#[test]
fn a_split_bag_directory_is_labelled_into_a_bag_that_rosbags_reads() {
    let Some((dir, py, bag, models)) = setup("a_split_bag_directory_is_labelled") else {
        return;
    };
    let before = crate::common::digests(&bag);
    let o = ghlog(&["pseudolabel", &s(&bag), "--models", &s(&models), "--json"]);
    let reports = json(&o);
    let err = stderr(&o);
    assert!(!err.contains("warning"), "a valid bag warns: {err}");
    // One output per file of the bag, into a bag directory beside it (never into it).
    let out = dir.path().join("robot_bag.pseudo");
    let reports = reports.as_array().unwrap();
    assert_eq!(reports.len(), 2, "{reports:?}");
    for (i, r) in reports.iter().enumerate() {
        assert_eq!(
            Path::new(r["output"].as_str().unwrap()),
            out.join(format!("robot_bag_{i}.mcap"))
        );
    }
    assert_eq!(
        crate::common::digests(&bag),
        before,
        "the input bag changed"
    );
    // rosbags reads the output bag through its metadata.yaml: every input message and the
    // labels, as PNG class ids.
    let check = r#"
import io, sys, numpy as np
from PIL import Image
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS2_HUMBLE)
with Reader(sys.argv[1]) as r:
    counts = {c.topic: c.msgcount for c in r.connections}
    ids = set()
    for c, t, raw in r.messages():
        if c.topic == "/camera/color/image_raw/pseudolabel":
            m = ts.deserialize_cdr(raw, c.msgtype)
            assert m.format == "png", m.format
            ids |= set(np.unique(np.array(Image.open(io.BytesIO(m.data.tobytes())))).tolist())
print(counts)
print(sorted(ids))
"#;
    let o = Command::new(&py)
        .args(["-c", check, &s(&out)])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{}", stderr(&o));
    for t in SKIPPED.iter().chain([&COLOUR]) {
        assert!(text.contains(&format!("'{t}': 10")), "{t}: {text}");
    }
    assert!(
        text.contains("'/camera/color/image_raw/pseudolabel': 10"),
        "{text}"
    );
    assert!(text.contains("'/rosout': 1"), "{text}");
    let ids = text.lines().nth(1).unwrap();
    assert!(
        ids != "[]"
            && ids
                .trim_matches(['[', ']'])
                .split(", ")
                .all(|v| ["0", "1", "2", "255"].contains(&v)),
        "{ids}"
    );

    // `info` of the input bag still counts each camera message once; `plan` and `info` of a
    // folder holding an output leave it out, with a note.
    let info = json(&ghlog(&["info", &s(&bag), "--json"]));
    let topics = info["channels"].as_array().unwrap();
    let colour = topics.iter().find(|t| t["topic"] == COLOUR).unwrap();
    assert_eq!(colour["message_count"], 10, "{colour}");
    let copied = bag.join("robot_bag.pseudo_0.mcap");
    std::fs::copy(out.join("robot_bag_0.mcap"), &copied).unwrap();
    let o = ghlog(&["info", &s(&bag), "--json"]);
    let info = json(&o);
    let colour = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == COLOUR)
        .unwrap()
        .clone();
    assert_eq!(colour["message_count"], 10, "{colour}");
    assert!(
        stderr(&o).contains("left out: it is an output of `ghlog pseudolabel`"),
        "{}",
        stderr(&o)
    );
    let o = ghlog(&["plan", &s(&bag), "-o", &s(&dir.path().join("plan.jsonl"))]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let plan = std::fs::read_to_string(dir.path().join("plan.jsonl")).unwrap();
    assert_eq!(plan.lines().count(), 2, "{plan}");
    assert!(!plan.contains("pseudo"), "{plan}");
    let frames = dir.path().join("frames");
    let o = ghlog(&["extract", &s(&bag), "-o", &s(&frames), "--topic", COLOUR]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let pngs = crate::common::walk(&frames)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .count();
    assert_eq!(pngs, 10, "every frame once");

    // The output bag reads as a bag: `info` of it, `select` from it.
    let info = json(&ghlog(&["info", &s(&out), "--json"]));
    let labels = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/camera/color/image_raw/pseudolabel")
        .unwrap()
        .clone();
    assert_eq!(labels["message_count"], 10, "{labels}");
    let o = ghlog(&[
        "select",
        &s(&out),
        "--count",
        "2",
        "--min-gap",
        "0",
        "-o",
        &s(&dir.path().join("sel")),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    // `select --models` takes the bag directory too.
    let o = ghlog(&[
        "select",
        &s(&bag),
        "--models",
        &s(&models),
        "--count",
        "2",
        "--min-gap",
        "0",
        "-o",
        &s(&dir.path().join("sel2")),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));

    // The output bag trains as one dataset: each label with the raw frame of its log time
    // (the compressed twin beside it is not a second camera).
    {
        let o = ghlog(&[
            "train",
            &s(&out),
            "-o",
            &s(&dir.path().join("train")),
            "--scale",
            "0.5",
            "--input",
            "64x64",
            "--rounds",
            "1",
            "--epochs",
            "1",
            "--batch",
            "2",
        ]);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        assert!(dir.path().join("train/target.onnx").is_file());
        // `segment` takes the bag directory as `pseudolabel` does.
        let model = dir.path().join("train/target.onnx");
        let o = ghlog(&["segment", &s(&bag), "--model", &s(&model)]);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        let seg = dir.path().join("robot_bag.segment");
        for f in ["metadata.yaml", "robot_bag_0.mcap", "robot_bag_1.mcap"] {
            assert!(seg.join(f).is_file(), "{f}");
        }
    }

    // A file of the bag: its output beside the bag, not in it.
    std::fs::remove_file(&copied).unwrap();
    let one = bag.join("robot_bag_1.mcap");
    let o = ghlog(&["pseudolabel", &s(&one), "--models", &s(&models)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(dir.path().join("robot_bag_1.pseudo.mcap").is_file());
    assert_eq!(crate::common::digests(&bag), before);
}

#[test]
fn depth_infrared_and_the_compressed_twin_are_skipped_with_their_reasons() {
    let Some((dir, _py, bag, models)) = setup("depth_infrared_and_the_compressed_twin") else {
        return;
    };
    let first = bag.join("robot_bag_0.mcap");
    let out = dir.path().join("one.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&first),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
        "--json",
    ]);
    let r = json(&o);
    let err = stderr(&o);
    assert!(!err.contains("warning"), "{err}");
    // Only the colour camera, raw (lossless), is labelled.
    assert_eq!(
        r["frames"].as_object().unwrap().keys().collect::<Vec<_>>(),
        vec![COLOUR]
    );
    let skipped: Vec<(String, String)> = r["skipped_topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["topic"].as_str().unwrap().to_string(),
                t["reason"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    for t in SKIPPED {
        let (_, reason) = skipped
            .iter()
            .find(|(s, _)| s == t)
            .unwrap_or_else(|| panic!("{t} not listed: {skipped:?}"));
        assert!(
            err.contains(&format!("{t}: not labelled: {reason}")),
            "{err}"
        );
    }
    let reason = |t: &str| skipped.iter().find(|(s, _)| s == t).unwrap().1.clone();
    assert!(reason("/camera/depth/image_rect_raw").contains("depth image (16UC1)"));
    assert!(reason("/camera/aligned_depth/image_raw").contains("depth image (32FC1)"));
    assert!(reason("/camera/depth/image_rect_raw/compressedDepth").contains("depth image"));
    assert!(reason("/camera/infra1/image_rect_raw").contains("single-channel"));
    assert!(reason("/camera/color/image_raw/compressed")
        .contains("the same camera as `/camera/color/image_raw`"));
    assert!(
        r["skipped"].as_array().unwrap().is_empty(),
        "no frame failed: {r}"
    );
    // The rate is never above what the models' time allows.
    let bound = r["inferred_frames"].as_f64().unwrap() / r["inference_s"].as_f64().unwrap();
    if let Some(rate) = r["steady_frames_per_s"].as_f64() {
        assert!(rate <= bound * 1.0001, "{rate} frames/s over {bound}");
    }

    // Named with `--topic`, the infrared camera is labelled (grey as three channels).
    let ir = dir.path().join("ir.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&first),
        "--models",
        &s(&models),
        "-o",
        &s(&ir),
        "--json",
        "--topic",
        "/camera/infra1/image_rect_raw",
    ]);
    let r = json(&o);
    assert_eq!(r["frames"]["/camera/infra1/image_rect_raw"], 5, "{r}");

    // `info` names each topic's content, without a warning for compressedDepth.
    let o = ghlog(&["info", &s(&first)]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(
        text.contains("a depth image: not labelled unless named with `--topic`"),
        "{text}"
    );
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
}

#[test]
fn two_compressed_topics_of_one_label_topic_fail_before_a_model_is_loaded() {
    let Some(py) = tool_python(".venv", "rosbags") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (bag, _) = recorded(dir.path(), &py, &["--clash"]);
    // A models config whose model cannot be loaded: the camera choice fails first.
    let models = ghlog_fixtures::models::write_test_models(&dir.path().join("broken")).unwrap();
    std::fs::write(dir.path().join("broken/camvid.onnx"), b"not a model").unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&bag.join("robot_bag_0.mcap")),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("x.mcap")),
    ]);
    expect(
        &o,
        1,
        "camera topics `/camera2` and `/camera2/compressed` would both be labelled",
    );
}

#[test]
fn a_default_run_of_a_jpeg_log_stays_near_the_input_size() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = ghlog_fixtures::models::write_test_models(&dir.path().join("models")).unwrap();
    let log = dir.path().join("jpeg.mcap");
    let spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Jpeg,
    )
    .frames(20)
    .size(320, 240);
    ghlog_fixtures::write_log(&log, &spec).unwrap();
    let input = std::fs::metadata(&log).unwrap().len() as f64;
    for (extra, limit) in [(&[][..], 1.5), (&["--keep-sources", "--maps"][..], 4.0)] {
        let out = dir.path().join("out.mcap");
        let mut args = vec![
            "pseudolabel",
            log.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--overwrite",
        ];
        args.extend_from_slice(extra);
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        let ratio = std::fs::metadata(&out).unwrap().len() as f64 / input;
        assert!(
            ratio <= limit,
            "{extra:?}: output {ratio:.2}x the input (limit {limit}x)"
        );
    }
}

/// A folder of recordings as a robot's disk holds them: bag directories and MCAP files in
/// sub-folders, read recursively, each bag as one recording; a bag file compressed whole
/// (`.mcap.zstd`) is left out with a note saying how to decompress it, a `.bag` that is no bag
/// with a note saying so, and a folder of those
/// alone is an error that says the same.
#[test]
fn a_folder_of_bag_directories_and_files_is_read_recursively() {
    let Some((dir, _py, bag, _models)) = setup("a_folder_of_bag_directories") else {
        return;
    };
    let extra = dir.path().join("day2/run.mcap");
    std::fs::create_dir_all(extra.parent().unwrap()).unwrap();
    let spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Jpeg,
    )
    .frames(3);
    ghlog_fixtures::write_log(&extra, &spec).unwrap();
    std::fs::write(dir.path().join("day2/old_0.mcap.zstd"), b"(\xb5/\xfd").unwrap();
    // Named like a bag, but not one: left out with a note, the folder still read.
    std::fs::write(dir.path().join("day2/gear.bag"), b"a bag of spare parts").unwrap();
    let o = ghlog(&["info", &s(dir.path())]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let out = String::from_utf8(o.stdout.clone()).unwrap();
    let files: Vec<&str> = out.lines().filter(|l| l.starts_with("file ")).collect();
    // Sub-folders by name: `day2`'s log, then the bag's two files in its metadata.yaml's order.
    assert_eq!(files.len(), 3, "{out}");
    assert!(files[0].contains(&s(&extra)), "{out}");
    assert!(
        files[1].contains(&s(&bag.join("robot_bag_0.mcap"))),
        "{out}"
    );
    assert!(
        files[2].contains(&s(&bag.join("robot_bag_1.mcap"))),
        "{out}"
    );
    let err = stderr(&o);
    assert!(
        err.contains("old_0.mcap.zstd` left out: a bag file compressed whole with zstd")
            && err.contains("ros2 bag decompress")
            && err.contains("gear.bag` left out: named like a ROS bag"),
        "{err}"
    );
    // A folder holding only a compressed bag file: an error naming it and the way forward.
    let zstd = dir.path().join("zstd_bag");
    std::fs::create_dir_all(&zstd).unwrap();
    std::fs::write(zstd.join("zstd_bag_0.db3.zstd"), b"(\xb5/\xfd").unwrap();
    let o = ghlog(&["info", &s(&zstd)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("holds no log file") && stderr(&o).contains("zstd -d"),
        "{}",
        stderr(&o)
    );
}
