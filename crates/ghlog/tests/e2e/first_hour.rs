//! A newcomer's mistakes answered in their terms, each with its message and exit code: weights
//! of another scale, a JSON file as weights, an ONNX model as a models config, a training
//! directory as `--model`, training from random weights (a note, not a warning) and a failed
//! run that leaves no output directory behind; Ctrl-C and SIGTERM say what is kept and how to
//! continue, with exit code 130.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{expect, fresh_weights, ghlog, runtime_available, s, stderr};
use crate::train::dataset;

const SMALL: [&str; 6] = ["--input", "96x64", "--rounds", "1", "--epochs", "1"];

#[test]
fn mistakes_are_answered_in_the_users_terms() {
    if !runtime_available() {
        eprintln!("SKIPPED: no ONNX Runtime for the test models");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let (log, _, ds) = dataset(dir.path(), 3);
    let train = |out: &str, extra: &[&str]| {
        let mut args = vec!["train".to_string(), s(&ds), "-o".into(), s(&d(out))];
        args.extend(SMALL.iter().map(|a| a.to_string()));
        args.extend(extra.iter().map(|a| a.to_string()));
        ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>())
    };

    // Weights of scale 2 given to a network of scale 0.5: the fix is named, and the failed run
    // leaves no output directory.
    fresh_weights(&d("s2.safetensors"), 2.0, 0);
    let o = train(
        "run-scale",
        &["--init", &s(&d("s2.safetensors")), "--scale", "0.5"],
    );
    expect(
        &o,
        1,
        "they are the weights of an ESPNetv2 at scale 2: pass `--scale 2`",
    );
    assert!(
        !d("run-scale").exists(),
        "a failed run left its output directory"
    );

    // A JSON file as weights.
    std::fs::write(d("keys.json"), "{\"base_net.level1\": 1}\n").unwrap();
    let o = train("run-json", &["--init", &s(&d("keys.json"))]);
    expect(&o, 1, "a JSON file, not weights");
    assert!(!d("run-json").exists());

    // Without `--init`: a note once the inputs are read, exit 0, no warning.
    let o = train("run-random", &["--scale", "0.5", "--json"]);
    expect(&o, 0, "note: training from random weights");
    assert!(!stderr(&o).contains("warning:"), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["warnings"], serde_json::json!([]));
    // A missing input is named before anything else is said, and nothing is made.
    let o = ghlog(&["train", &s(&d("nosuch")), "-o", &s(&d("run-nosuch"))]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!stderr(&o).contains("random weights"), "{}", stderr(&o));
    assert!(!d("run-nosuch").exists());
    // The same in the commands that read annotations and in a study: the input by its name.
    for (args, needle) in [
        (
            vec!["export-labels", "nosuch", "--format", "cvat", "-o", "el"],
            "`nosuch` does not exist",
        ),
        (
            vec!["import-labels", "nosuch", "--format", "cvat", "-o", "il"],
            "`nosuch` does not exist",
        ),
    ] {
        let mut args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        let out = args.pop().unwrap();
        args.push(s(&d(&out)));
        let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
        expect(&o, 1, needle);
        assert!(!d(&out).exists(), "{out} was made");
    }
    let o = ghlog(&[
        "experiment",
        "fusion",
        "--models",
        &s(&d("models").join("models.json")),
        "--train",
        &s(&log),
        "--test",
        &s(&log),
        "--gt",
        &s(&d("nosuch")),
        "-o",
        &s(&d("study")),
        "--quick",
    ]);
    expect(&o, 1, "(--gt) does not exist");
    assert!(!stderr(&o).contains("random weights"), "{}", stderr(&o));
    assert!(!d("study").exists(), "the failed study left its directory");

    // An ONNX model given as the models config.
    let onnx = d("models").join("camvid.onnx");
    assert!(onnx.is_file());
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&onnx),
        "-o",
        &s(&d("p.mcap")),
    ]);
    expect(&o, 1, "is an ONNX model, not a models config");
    assert!(
        stderr(&o).contains("`ghlog model import`"),
        "{}",
        stderr(&o)
    );

    // A training directory as `--model`: the file inside it is named.
    let o = ghlog(&[
        "segment",
        &s(&log),
        "--model",
        &s(&d("run-random")),
        "-o",
        &s(&d("seg.mcap")),
    ]);
    expect(
        &o,
        1,
        "is a directory: `--model` takes the `target.onnx` that `ghlog train` wrote",
    );
    assert!(
        stderr(&o).contains(&s(&d("run-random").join("target.onnx"))),
        "{}",
        stderr(&o)
    );
}

#[test]
fn an_interrupt_says_what_is_kept_and_how_to_continue() {
    if !runtime_available() {
        eprintln!("SKIPPED: no ONNX Runtime for the test models");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (_, _, ds) = dataset(dir.path(), 3);
    for signal in ["INT", "TERM"] {
        let out = dir.path().join(format!("run-{signal}"));
        let child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args(["train", &s(&ds), "-o", &s(&out), "--scale", "0.5"])
            .args(["--input", "96x64", "--rounds", "1000"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Once it is training (its first line is out after the data is read).
        std::thread::sleep(Duration::from_secs(2));
        let killed = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(130), "SIG{signal}: {err}");
        assert!(
            err.contains("interrupted: ghlog stopped")
                && err.contains("the same command with `--resume` continues"),
            "SIG{signal}: {err}"
        );
    }
}

/// Two simulated runs (clocks from zero: one topic at the same log times in both) labelled with
/// one `--export`: the folder given to `--export` is one dataset for `train`, both runs'
/// frames trained on; `score --pred NAME=DIR` reads an export; a dataset path that does not
/// exist is called that.
#[test]
fn the_export_folder_of_two_simulated_runs_is_one_dataset() {
    if !runtime_available() {
        eprintln!("SKIPPED: no ONNX Runtime for the test models");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let models = ghlog_fixtures::models::write_test_models(&d("models")).unwrap();
    for (name, seed) in [("sim_a", 1), ("sim_b", 2)] {
        let mut spec = ghlog_fixtures::LogSpec::new(
            ghlog_mcap::image_msg::Family::Ros2,
            ghlog_fixtures::FrameEncoding::Raw("rgb8"),
        )
        .frames(3)
        .size(96, 72);
        spec.seed = seed;
        ghlog_fixtures::write_log(&d(&format!("{name}.mcap")), &spec).unwrap();
    }
    let (ds, out) = (d("ds"), d("out"));
    let o = ghlog(&[
        "pseudolabel",
        &s(&d("sim_a.mcap")),
        &s(&d("sim_b.mcap")),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
        "--export",
        &s(&ds),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let times = |export: &str| {
        std::fs::read_to_string(ds.join(export).join("manifest.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["log_time_ns"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(times("sim_a"), times("sim_b"), "the same log times");
    let (ds_arg, run_arg) = (s(&ds), s(&d("run")));
    let mut args = vec!["train", ds_arg.as_str(), "-o", run_arg.as_str()];
    args.extend(SMALL);
    args.extend(["--scale", "0.5"]);
    let o = ghlog(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("6 training frames"), "{}", stderr(&o));
    // An export's list of frames given for the export: its folder is what to pass.
    let manifest = s(&ds.join("sim_a").join("manifest.jsonl"));
    let run2 = s(&d("run2"));
    let mut args = vec!["train", manifest.as_str(), "-o", run2.as_str()];
    args.extend(SMALL);
    let o = ghlog(&args);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("the list of an export's frames, not the export: pass its folder"),
        "{}",
        stderr(&o)
    );
    assert!(!d("run2").exists(), "a failed run leaves no output");
    // An export as a prediction, scored against its own labels.
    let export = s(&ds.join("sim_a"));
    // sim_a's pseudo-labels against `gt`: all 3 frames, every pixel as labelled.
    let scores_exactly = |gt: &str| {
        let o = ghlog(&[
            "score",
            "--gt",
            gt,
            "--pred",
            &format!("a={export}"),
            "--json",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["predictions"][0]["counts"]["frames"], 3, "{v}");
        assert_eq!(v["predictions"][0]["miou"], 1.0, "{v}");
    };
    scores_exactly(&export);
    // The folder as the frames to annotate: both runs, their frames' names kept apart.
    let o = ghlog(&[
        "export-labels",
        &s(&ds),
        "--format",
        "cvat",
        "-o",
        &s(&d("cvat")),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["frames"], 6, "{v}");
    let masks: Vec<String> = std::fs::read_dir(d("cvat").join("SegmentationClass"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(masks.len(), 6, "{masks:?}");
    for run in ["sim_a__", "sim_b__"] {
        assert_eq!(
            masks.iter().filter(|m| m.starts_with(run)).count(),
            3,
            "{masks:?}"
        );
    }
    // The masks back (as exported): each run's labels in a folder of its own, at the same
    // log times, and training on both matches each folder to its run.
    let hand = d("hand");
    let o = ghlog(&[
        "import-labels",
        &s(&d("cvat")),
        "--format",
        "cvat",
        "-o",
        &s(&hand),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["recordings"],
        serde_json::json!(["sim_a", "sim_b"]),
        "{v}"
    );
    let pngs = |dir: &std::path::Path| {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".png"))
            .collect();
        names.sort();
        names
    };
    let stamps = |export: &str| -> Vec<String> {
        times(export).iter().map(|t| format!("{t}.png")).collect()
    };
    assert_eq!(pngs(&hand.join("sim_a")), stamps("sim_a"));
    assert_eq!(pngs(&hand.join("sim_b")), stamps("sim_b"));
    // Label Studio's tasks carry the recording too (`ghlog_recording`): the tasks as exported,
    // their pre-annotations taken, give the same folders and labels.
    let o = ghlog(&[
        "export-labels",
        &s(&ds),
        "--format",
        "label-studio",
        "-o",
        &s(&d("ls")),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = ghlog(&[
        "import-labels",
        &s(&d("ls").join("tasks.json")),
        "--format",
        "label-studio",
        "--predictions",
        "-o",
        &s(&d("hand-ls")),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for run in ["sim_a", "sim_b"] {
        assert_eq!(pngs(&d("hand-ls").join(run)), stamps(run));
        for name in stamps(run) {
            assert_eq!(
                std::fs::read(d("hand-ls").join(run).join(&name)).unwrap(),
                std::fs::read(hand.join(run).join(&name)).unwrap(),
                "{run}/{name}"
            );
        }
    }
    let (hand_arg, run3) = (s(&hand), s(&d("run3")));
    let mut args = vec![
        "train",
        ds_arg.as_str(),
        "-o",
        run3.as_str(),
        "--labels",
        hand_arg.as_str(),
    ];
    args.extend(SMALL);
    args.extend(["--scale", "0.5"]);
    let o = ghlog(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("6 of them with hand labels"),
        "{}",
        stderr(&o)
    );
    // Validation labels are matched by log time: against frames of two runs at that time,
    // which run they label cannot be told, and the run says so before it trains.
    let (val_arg, run4) = (s(&hand.join("sim_a")), s(&d("run4")));
    let mut args = vec![
        "train",
        ds_arg.as_str(),
        "-o",
        run4.as_str(),
        "--val",
        val_arg.as_str(),
    ];
    args.extend(SMALL);
    let o = ghlog(&args);
    expect(&o, 1, "matches frames of 2 recordings (sim_a, sim_b)");
    assert!(stderr(&o).contains("--val-frames"), "{}", stderr(&o));
    assert!(!d("run4").exists(), "a failed run leaves no output");
    // Scored, a run's labels are those of its own folder; the folder of both is refused.
    let o = ghlog(&["score", "--gt", &hand_arg, "--pred", &format!("a={export}")]);
    expect(&o, 1, "holds the labels of several recordings");
    assert!(stderr(&o).contains("sim_a"), "{}", stderr(&o));
    scores_exactly(&s(&hand.join("sim_a")));
    let o = ghlog(&["train", &s(&d("nosuch")), "-o", &s(&d("run-nosuch"))]);
    expect(&o, 1, "does not exist");
    // A failed run leaves no folder it made: a topic that is not there, into new folders.
    let o = ghlog(&[
        "pseudolabel",
        &s(&d("sim_a.mcap")),
        &s(&d("sim_b.mcap")),
        "--models",
        &s(&models),
        "--topic",
        "/nosuch",
        "-o",
        &s(&d("failed/out")),
        "--export",
        &s(&d("failed-ds")),
    ]);
    expect(&o, 1, "no image topic");
    assert!(!d("failed").exists() && !d("failed-ds").exists());
}

/// Sources that do not fit the camera: the run warns with the figures and the way forward (exit
/// 3); sources that agree are not warned about. Here the Cityscapes test source's plant and
/// ground are swapped in its `to_target`, so the sources agree on neither.
#[test]
fn sources_that_disagree_on_the_camera_are_a_warning_with_the_way_forward() {
    if !runtime_available() {
        eprintln!("SKIPPED: no ONNX Runtime for the test models");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let models = ghlog_fixtures::models::write_test_models(&d("models")).unwrap();
    let log = d("field.mcap");
    let spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Jpeg,
    )
    .frames(3);
    ghlog_fixtures::write_log(&log, &spec).unwrap();
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&models).unwrap()).unwrap();
    for src in config["sources"].as_array_mut().unwrap() {
        if src["name"] == "cityscapes" {
            src["to_target"] = serde_json::json!({
                "road": "plant", "sidewalk": "plant", "terrain": "plant", "vegetation": "ground"
            });
        }
    }
    let swapped = d("models/swapped.json");
    std::fs::write(&swapped, config.to_string()).unwrap();
    let run = |models: &std::path::Path, out: &str| {
        let o = ghlog(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(models),
            "-o",
            &s(&d(out)),
            "--json",
        ]);
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
        (o, report)
    };
    let (o, report) = run(&swapped, "swapped.mcap");
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("warning")
            && err.contains("do not fit this camera")
            && err.contains("ghlog select"),
        "{err}"
    );
    assert_eq!(report["agreement"]["low"], true, "{report}");
    let (o, report) = run(&models, "fit.mcap");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    assert_eq!(report["agreement"]["low"], false, "{report}");
    assert!(
        report["agreement"]["overall"].as_f64().unwrap() > 0.4,
        "{report}"
    );
}

/// The README's quick start, run as written on a generated bag directory: its `ghlog` lines are
/// read from README.md, its placeholders (the user's bag, models, labels, weights) replaced by
/// generated ones, and only flags that make training short appended to `train`. A README line
/// this test cannot place, or a command that fails, fails it.
#[test]
fn the_readme_quick_start_runs_as_written() {
    if !runtime_available() {
        eprintln!("SKIPPED: no ONNX Runtime for the test models");
        return;
    }
    let readme = std::fs::read_to_string(crate::common::workspace().join("README.md")).unwrap();
    let start = readme.find("## Quick start").expect("a quick start");
    let block = &readme[start..];
    let block = &block[block.find("```sh").unwrap() + 5..];
    let block = &block[..block.find("```").unwrap()];
    let commands: Vec<&str> = block
        .lines()
        .map(|l| l.split(" #").next().unwrap().trim())
        .filter(|l| l.starts_with("ghlog "))
        .collect();
    assert!(commands.len() >= 5, "{commands:?}");

    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    // `my_bag/`: a bag directory of one generated log, its hand labels as `my_labels/`.
    let spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Jpeg,
    )
    .frames(4);
    std::fs::create_dir_all(d("my_bag")).unwrap();
    let labels = ghlog_fixtures::write_log(&d("my_bag/my_bag_0.mcap"), &spec).unwrap();
    let bag_yaml = |file: &str| {
        format!("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  relative_file_paths:\n  - {file}\n")
    };
    std::fs::write(d("my_bag/metadata.yaml"), bag_yaml("my_bag_0.mcap")).unwrap();
    ghlog_fixtures::write_labels(&d("my_labels"), &labels).unwrap();
    std::fs::create_dir_all(d("models")).unwrap();
    let models = ghlog_fixtures::models::write_test_models(&d("models/real")).unwrap();
    assert_eq!(models, d("models/real/models.json"));
    fresh_weights(&d("espnetv2_s_2.0_city_512x256.pth"), 0.5, 0);
    std::fs::create_dir_all(d("other_bag")).unwrap();
    ghlog_fixtures::write_log(&d("other_bag/other_bag_0.mcap"), &spec).unwrap();
    std::fs::write(d("other_bag/metadata.yaml"), bag_yaml("other_bag_0.mcap")).unwrap();

    for line in commands {
        let mut args: Vec<String> = line.split_whitespace().skip(1).map(String::from).collect();
        if args[0] == "train" {
            // Weights of scale 0.5 (the README's are s=2.0), a short run.
            args.extend(SMALL.iter().map(|a| a.to_string()));
            args.extend(["--scale".into(), "0.5".into()]);
        }
        let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args(&args)
            .current_dir(dir.path())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(0), "`{line}`: {}", stderr(&o));
    }
    assert!(d("my_bag.pseudo/metadata.yaml").is_file());
    assert!(d("run/target.onnx").is_file());
    assert!(d("other_bag.segment").is_dir());
}
