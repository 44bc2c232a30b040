//! `ghlog experiment` end to end on generated logs with the three test models: every named
//! study with `--quick` (a tiny training), its table checked against `ghlog score` run
//! separately on the cells' outputs, and a cell's pseudo-labels fused from the kept
//! predictions equal to a `ghlog pseudolabel` run with that cell's sources; a killed study
//! resumes its training and a rerun skips finished cells; a changed setting reruns only its
//! cell; a test log that is also the training log is refused unless split by time or allowed;
//! shards merge into the whole study.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{code, ghlog, runtime_available, s, stderr, workspace};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

/// The camera topic of the generated logs (PNG frames, `CompressedImage`), and its label base.
const BASE: &str = "/camera/image_raw";

struct Data {
    models: PathBuf,
    train: PathBuf,
    test: PathBuf,
    gt: PathBuf,
}

fn data(dir: &Path) -> Data {
    let spec = |seed: u64, frames: u32| {
        LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
            .frames(frames)
            .size(96, 64)
            .seed(seed)
    };
    let train = dir.join("train.mcap");
    write_log(&train, &spec(1, 8)).unwrap();
    let test = dir.join("test.mcap");
    let labels = write_log(&test, &spec(2, 4)).unwrap();
    let gt = dir.join("gt");
    write_labels(&gt, &labels).unwrap();
    Data {
        models: write_test_models(&dir.join("models")).unwrap(),
        train,
        test,
        gt,
    }
}

/// The training settings of every test study on top of `--quick`: a tiny input, one epoch a
/// round (three rounds, so update once and every round differ).
const TINY: [&str; 6] = [
    "--train-opt",
    "input=64x64",
    "--train-opt",
    "epochs=1",
    "--train-opt",
    "lr=2e-3",
];

fn study_args(d: &Data, study: &str, out: &Path) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "experiment".into(),
        study.into(),
        "--models".into(),
        s(&d.models),
        "--train".into(),
        s(&d.train),
        "--test".into(),
        s(&d.test),
        "--gt".into(),
        s(&d.gt),
        "-o".into(),
        s(out),
        "--quick".into(),
    ];
    a.extend(TINY.iter().map(|x| x.to_string()));
    a
}

fn run_ok(args: &[String]) -> String {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = ghlog(&refs);
    assert_eq!(code(&o), 0, "ghlog {args:?}\n{}", stderr(&o));
    stderr(&o)
}

fn results(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap()
}

/// `ghlog score`'s figures of one prediction, as JSON.
fn score(gt: &Path, pred: &str) -> serde_json::Value {
    let o = ghlog(&[
        "score",
        "--gt",
        &s(gt),
        "--pred",
        &format!("p={pred}"),
        "--json",
    ]);
    assert_eq!(code(&o), 0, "score {pred}: {}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v["predictions"][0].clone()
}

fn close(a: &serde_json::Value, b: &serde_json::Value, what: &str) {
    let (x, y) = (a.as_f64().unwrap(), b.as_f64().unwrap());
    assert!((x - y).abs() < 1e-9, "{what}: {x} vs {y}");
}

fn pass_mcap(dir: &Path, role: &str) -> PathBuf {
    let sources = dir.join("sources");
    let found: Vec<PathBuf> = std::fs::read_dir(&sources)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with(&format!("{role}0-"))
        })
        .collect();
    assert_eq!(found.len(), 1, "one {role} pass in {}", sources.display());
    found[0].join("pass.mcap")
}

/// A models config of the named test sources only.
fn subset_config(models: &Path, names: &[&str], out: &Path) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(models).unwrap()).unwrap();
    let dir = models.parent().unwrap();
    let sources: Vec<serde_json::Value> = v["sources"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|src| names.contains(&src["name"].as_str().unwrap()))
        .map(|src| {
            let mut src = src.clone();
            src["model"] = s(&dir.join(src["model"].as_str().unwrap())).into();
            src
        })
        .collect();
    v["sources"] = sources.into();
    std::fs::write(out, serde_json::to_string(&v).unwrap()).unwrap();
    out.to_path_buf()
}

#[test]
fn every_named_study_runs_quick_and_its_table_is_what_ghlog_score_says() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    let expected_rows = [
        ("sources", 10),
        ("fusion", 2),
        ("update", 3),
        ("ablation", 5),
        ("alpha", 4),
    ];
    for (study, rows) in expected_rows {
        let out = tmp.path().join(study);
        let err = run_ok(&study_args(&d, study, &out));
        assert!(err.contains("every source, predictions kept"), "{err}");
        let r = results(&out);
        let cells = r["cells"].as_array().unwrap();
        assert_eq!(cells.len(), rows, "{study}: {cells:?}");
        assert_eq!(r["quick"]["scale"], 0.5, "{study}");
        let table = std::fs::read_to_string(out.join("table.md")).unwrap();
        assert!(table.contains("`--quick`"), "{table}");
        assert!(table.contains("Held out"), "{table}");
        assert!(std::fs::read_to_string(out.join("table.csv"))
            .unwrap()
            .starts_with("cell,kind,"));
        let chart = image::open(out.join("chart.png")).unwrap();
        assert!(chart.width() > 100 && chart.height() > 100);
        // One inference pass per log, whatever the number of cells.
        assert_eq!(std::fs::read_dir(out.join("sources")).unwrap().count(), 3);

        for c in cells {
            let name = c["name"].as_str().unwrap();
            let key = c["key"].as_str().unwrap();
            let pred = if c["kind"] == "no_adapt" {
                let source = c["sources"][0].as_str().unwrap();
                format!("{}:{BASE}/source/{source}", s(&pass_mcap(&out, "test")))
            } else {
                let cell = out.join("cells").join(&key[..16]);
                assert!(cell.join("train/target.onnx").is_file(), "{name}");
                format!(
                    "{}:{BASE}/segmentation",
                    s(&cell.join("test0.segment.mcap"))
                )
            };
            let m = score(&d.gt, &pred);
            close(
                &c["score"]["miou"],
                &m["miou"],
                &format!("{study} `{name}` mIoU"),
            );
            for (k, class) in ["plant", "artificial_object", "ground"].iter().enumerate() {
                if m["iou"][class].is_null() {
                    assert!(c["score"]["iou"][k].is_null());
                    continue;
                }
                close(
                    &c["score"]["iou"][k],
                    &m["iou"][class],
                    &format!("{study} `{name}` IoU {class}"),
                );
            }
            // The table prints the same figure (x100, two decimals).
            let shown = format!("{:.2}", m["miou"].as_f64().unwrap() * 100.0);
            let row = table
                .lines()
                .find(|l| l.starts_with(&format!("| {name} |")))
                .unwrap_or_else(|| panic!("no row `{name}` in\n{table}"));
            assert!(row.contains(&shown), "{row} lacks {shown}");
            if c["kind"] == "trained" {
                assert!(c["pseudo_labels"]["coverage"].as_f64().unwrap() > 0.0);
                assert_eq!(c["validation"].as_array().unwrap().len(), 3, "{name}");
            }
        }
        // The best mIoU is bold.
        let best = cells
            .iter()
            .map(|c| c["score"]["miou"].as_f64().unwrap())
            .fold(f64::MIN, f64::max);
        assert!(
            table.contains(&format!("**{:.2}**", best * 100.0)),
            "{table}"
        );

        if study == "sources" {
            // A subset's labels, fused again from the kept predictions, are those of a
            // pseudolabel run with only that subset's models.
            let cell = cells.iter().find(|c| c["name"] == "camvid+forest").unwrap();
            let cfg = subset_config(
                &d.models,
                &["camvid", "forest"],
                &tmp.path().join("cf.json"),
            );
            let pl = tmp.path().join("cf.pseudo.mcap");
            ghlog(&[
                "pseudolabel",
                &s(&d.test),
                "--models",
                &s(&cfg),
                "-o",
                &s(&pl),
            ]);
            let m = score(&d.gt, &format!("{}:{BASE}/pseudolabel", s(&pl)));
            close(
                &cell["pseudo_labels"]["coverage"],
                &m["coverage"],
                "PL coverage",
            );
            close(
                &cell["pseudo_labels"]["labelled_miou"],
                &m["labelled"]["miou"],
                "PL IoU",
            );
            close(&cell["pseudo_labels"]["miou"], &m["miou"], "PL mIoU");
        }
    }
}

#[test]
fn shipped_studies_follow_the_spec_schema() {
    let Some(py) = crate::common::tool_python(".venv", "jsonschema") else {
        return;
    };
    let script = r#"
import json, sys, glob, jsonschema
schema = json.load(open(sys.argv[1]))
files = sorted(glob.glob(sys.argv[2] + "/*.json"))
assert len(files) == 5, files
for f in files:
    jsonschema.validate(json.load(open(f)), schema)
bad = {"study": "x", "cells": [{"sources": "some"}]}
try:
    jsonschema.validate(bad, schema)
    sys.exit("a bad spec passed")
except jsonschema.ValidationError:
    pass
print(len(files))
"#;
    let o = Command::new(&py)
        .args([
            "-c",
            script,
            &s(&workspace().join("schemas/experiment-spec.schema.json")),
            &s(&workspace().join("crates/ghlog-experiment/studies")),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "5");
}

/// `experiment --spec SPEC` on `train` and the test log into `out`.
fn spec_argv(d: &Data, spec: &Path, train: &Path, out: &Path) -> Vec<String> {
    [
        "experiment",
        "--spec",
        &s(spec),
        "--models",
        &s(&d.models),
        "--train",
        &s(train),
        "--test",
        &s(&d.test),
        "--gt",
        &s(&d.gt),
        "-o",
        &s(out),
    ]
    .map(String::from)
    .to_vec()
}

/// A study of the no-adapt cells alone (no training: fast).
fn no_adapt_spec(dir: &Path) -> PathBuf {
    let spec = dir.join("noadapt.json");
    std::fs::write(
        &spec,
        r#"{"study": "n", "cells": [{"sources": "each", "no_adapt": true}]}"#,
    )
    .unwrap();
    spec
}

fn spec_file(dir: &Path, alpha_b: f64) -> PathBuf {
    let p = dir.join(format!("spec-{alpha_b}.json"));
    let spec = serde_json::json!({
        "study": "mine",
        "cells": [
            {"name": "a", "train": {"alpha": 0.9, "epochs": 3}},
            {"name": "b", "sources": ["camvid", "cityscapes"], "pseudolabel": {"fusion": "majority"},
             "train": {"alpha": alpha_b}},
            {"name": "c", "sources": ["camvid", "forest"], "pseudolabel": {"min-confidence": "0.5"}}
        ]
    });
    std::fs::write(&p, spec.to_string()).unwrap();
    p
}

fn spec_args(d: &Data, spec: &Path, out: &Path) -> Vec<String> {
    let mut a = study_args(d, "x", out);
    a[1] = "--spec".into();
    a.insert(2, s(spec));
    a
}

#[test]
fn a_killed_study_resumes_its_training_and_a_changed_setting_reruns_only_its_cell() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    let out = tmp.path().join("study");
    let spec = spec_file(tmp.path(), 0.8);
    let args = spec_args(&d, &spec, &out);
    let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(&args)
        .current_dir(workspace())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Killed once the first cell's training has a checkpoint (of its first of nine epochs).
    let started = Instant::now();
    let checkpoint = || {
        std::fs::read_dir(out.join("cells")).ok().is_some_and(|rd| {
            rd.flatten()
                .any(|e| e.path().join("train/checkpoint.json").is_file())
        })
    };
    while !checkpoint() && started.elapsed() < Duration::from_secs(300) {
        assert!(child.try_wait().unwrap().is_none(), "the study ended early");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(checkpoint(), "no checkpoint within 5 minutes");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out
        .join("cells")
        .read_dir()
        .unwrap()
        .flatten()
        .any(|e| e.path().join("result.json").is_file()));

    let err = run_ok(&args);
    assert!(err.contains("resuming after epoch"), "{err}");
    assert!(err.contains("predictions of an earlier run"), "{err}");
    let first = results(&out);
    assert_eq!(first["cells"].as_array().unwrap().len(), 3);
    let c = &first["cells"][2];
    assert_eq!(c["labels_from"], "a pseudolabel run", "{c}");
    let b = &first["cells"][1];
    assert_eq!(
        b["labels_from"], "fused by majority from the kept predictions",
        "{b}"
    );

    // Everything done: nothing runs again.
    let err = run_ok(&args);
    assert_eq!(err.matches("done in an earlier run").count(), 3, "{err}");
    assert!(!err.contains("ghlog train"), "{err}");
    assert_eq!(results(&out)["cells"], first["cells"]);

    // Cell b's alpha changed: only b trains again, on the labels it already has.
    let spec2 = spec_file(tmp.path(), 0.7);
    let err = run_ok(&spec_args(&d, &spec2, &out));
    assert_eq!(err.matches("done in an earlier run").count(), 2, "{err}");
    assert_eq!(err.matches("ghlog train").count(), 1, "{err}");
    assert!(!err.contains("pseudo-labels:"), "labels are reused: {err}");
    let second = results(&out);
    assert_eq!(second["cells"][0], first["cells"][0]);
    assert_eq!(second["cells"][2], first["cells"][2]);
    assert_ne!(second["cells"][1]["key"], first["cells"][1]["key"]);
}

#[test]
fn the_test_must_be_held_out_unless_split_by_time_or_allowed() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    // One log as both: refused.
    let spec = no_adapt_spec(tmp.path());
    let both = |out: &str, extra: &[&str]| {
        let mut a = spec_argv(&d, &spec, &d.test, &tmp.path().join(out));
        a.extend(extra.iter().map(|x| x.to_string()));
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        ghlog(&refs)
    };
    let o = both("same", &[]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("held out"), "{}", stderr(&o));
    // Split by time: the first two frames train, the last two test.
    let o = both("split", &["--train-end", "0.15s", "--test-start", "0.2s"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let r = results(&tmp.path().join("split"));
    assert_eq!(r["cells"][0]["score"]["frames"], 2);
    assert_eq!(r["overlap_frames"], 0);
    // Allowed: run, and said.
    let o = both("allowed", &["--allow-overlap"]);
    assert_eq!(code(&o), 3, "warnings: {}", stderr(&o));
    let r = results(&tmp.path().join("allowed"));
    assert_eq!(r["overlap_frames"], 4);
    let table = std::fs::read_to_string(tmp.path().join("allowed/table.md")).unwrap();
    assert!(table.contains("not held-out"), "{table}");
}

#[test]
fn shards_run_their_share_of_the_cells_and_merge_into_the_study() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    let spec = no_adapt_spec(tmp.path());
    let shard = |i: &str, env: bool| {
        let out = tmp.path().join(format!("shard{i}"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_ghlog"));
        cmd.args(spec_argv(&d, &spec, &d.train, &out))
            .args(["--cell-count", "2"]);
        if env {
            cmd.env("JOB_COMPLETION_INDEX", i);
        } else {
            cmd.args(["--cells-shard", i]);
        }
        let o = cmd.current_dir(workspace()).output().unwrap();
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        out
    };
    let (a, b) = (shard("0", false), shard("1", true));
    let ra = results(&a);
    assert_eq!(ra["cells"].as_array().unwrap().len(), 2);
    assert_eq!(results(&b)["cells"].as_array().unwrap().len(), 1);
    assert_eq!(ra["shard"], serde_json::json!([0, 2]));
    // One shard alone is not the study.
    let o = ghlog(&[
        "experiment",
        "merge",
        &s(&a),
        "-o",
        &s(&tmp.path().join("m1")),
    ]);
    assert_ne!(code(&o), 0);
    assert!(
        stderr(&o).contains("`cityscapes (no adapt)`"),
        "{}",
        stderr(&o)
    );
    let merged = tmp.path().join("merged");
    let o = ghlog(&["experiment", "merge", &s(&b), &s(&a), "-o", &s(&merged)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let m = results(&merged);
    let names: Vec<&str> = m["cells"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "camvid (no adapt)",
            "cityscapes (no adapt)",
            "forest (no adapt)"
        ]
    );
    assert_eq!(m["cells"][1], results(&b)["cells"][0]);
    assert_eq!(m["shard"], serde_json::Value::Null);
    assert!(merged.join("table.md").is_file());
}

#[test]
fn the_ray_driver_spreads_a_studys_cells_and_merges_them() {
    if !runtime_available() {
        return;
    }
    let Some(py) = crate::common::tool_python(".venv", "ray") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let d = data(tmp.path());
    let spec = no_adapt_spec(tmp.path());
    let out = tmp.path().join("study");
    let o = Command::new(&py)
        .args([
            s(&workspace().join("examples/fleet/ray_driver.py")),
            "--cells".into(),
            "2".into(),
            "--out".into(),
            s(&out),
            "--work".into(),
            s(&tmp.path().join("work")),
            "--num-cpus".into(),
            "2".into(),
            "--ghlog".into(),
            env!("CARGO_BIN_EXE_ghlog").into(),
            "--".into(),
            "experiment".into(),
            "--spec".into(),
            s(&spec),
            "--models".into(),
            s(&d.models),
            "--train".into(),
            s(&d.train),
            "--test".into(),
            s(&d.test),
            "--gt".into(),
            s(&d.gt),
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["study"]["cells"], 3, "{report}");
    assert_eq!(report["failed"], serde_json::json!([]));
    let r = results(&out);
    assert_eq!(r["cells"].as_array().unwrap().len(), 3);
    // The merged study's figures are those of a run without shards.
    let single = tmp.path().join("single");
    let mut a = study_args(&d, "x", &single);
    a[1] = "--spec".into();
    a.insert(2, s(&spec));
    run_ok(&a);
    let one = results(&single);
    for (m, u) in r["cells"]
        .as_array()
        .unwrap()
        .iter()
        .zip(one["cells"].as_array().unwrap())
    {
        assert_eq!(m["score"], u["score"], "{}", m["name"]);
        assert_eq!(m["key"], u["key"]);
    }
}

/// Fresh ESPNetv2 weights (s=0.5, 3 classes) as `ghlog train --init` reads them.
fn weights(path: &Path, seed: u64) {
    crate::common::fresh_weights(path, 0.5, seed);
}

#[test]
fn init_weights_and_the_supervised_row_are_keyed_tabled_and_timed() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let d = data(dir);
    // A training log an hour after the test log (hand labels are matched to frames by log
    // time), and its hand labels for the supervised row.
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(8)
        .size(96, 64)
        .seed(1);
    spec.start_ns = ghlog_fixtures::START_NS + 3_600_000_000_000;
    let train = dir.join("train-later.mcap");
    let train_labels = write_log(&train, &spec).unwrap();
    let train_gt = dir.join("train-gt");
    write_labels(&train_gt, &train_labels).unwrap();
    let init = dir.join("init.safetensors");
    weights(&init, 7);
    let spec_file = dir.join("spec.json");
    std::fs::write(
        &spec_file,
        r#"{"study": "i", "cells": [{"name": "all"}, {"name": "random", "train": {"init": false}}]}"#,
    )
    .unwrap();
    let out = dir.join("study");
    let mut args = spec_argv(&d, &spec_file, &train, &out);
    args.extend(
        [
            "--quick",
            "--init",
            &s(&init),
            "--train-gt",
            &s(&train_gt),
            "--train-opt",
            "scale=0.5",
        ]
        .map(String::from),
    );
    args.extend(TINY.iter().map(|x| x.to_string()));
    let console = run_ok(&args);
    assert!(!console.contains("starts from random weights"), "{console}");
    let r = results(&out);
    assert_eq!(
        r["inputs"]["init"]["sha256"].as_str().unwrap(),
        ghlog_output::digest::sha256_file(&init).unwrap()
    );
    let cells = r["cells"].as_array().unwrap();
    let names: Vec<&str> = cells.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["all", "random", "hand labels (supervised)"]);
    let commands = |i: usize| cells[i]["commands"].to_string();
    assert!(
        commands(0).contains(&format!("--init {}", s(&init))),
        "{}",
        commands(0)
    );
    assert!(!commands(1).contains("--init"), "{}", commands(1));
    assert_eq!(cells[2]["kind"], "supervised");
    assert!(
        commands(2).contains(&format!("--labels {}", s(&train_gt))),
        "{}",
        commands(2)
    );
    // The supervised row's labels are the hand labels: every training frame replaced.
    assert!(console.contains("8 of them with hand labels"), "{console}");
    assert!(cells[2]["pseudo_labels"].is_null());
    for c in cells {
        assert!(c["timings"]["train_s"].as_f64().unwrap() > 0.0, "{c}");
        assert!(c["timings"]["segment_s"].as_f64().unwrap() > 0.0, "{c}");
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.contains(&format!("start from the pretrained weights `{}`", s(&init))),
        "{table}"
    );
    assert!(table.contains("the supervised upper bound"), "{table}");
    assert!(table.contains("Seconds by stage"), "{table}");
    for name in names {
        assert_eq!(
            table.matches(&format!("| {name} |")).count(),
            2,
            "`{name}` in the score table and the seconds table:\n{table}"
        );
    }
    // New weights under the same name retrain the cells that start from them, and only those.
    weights(&init, 8);
    let console = run_ok(&args);
    let cached =
        |console: &str, name: &str| console.contains(&format!("`{name}`: done in an earlier run"));
    assert!(
        !cached(&console, "all") && !cached(&console, "hand labels (supervised)"),
        "{console}"
    );
    assert!(cached(&console, "random"), "{console}");
    let console = run_ok(&args);
    for name in ["all", "random", "hand labels (supervised)"] {
        assert!(cached(&console, name), "{name}: {console}");
    }

    // A study validates on its test logs: keeping the best round by it is refused.
    let mut keep = spec_argv(&d, &no_adapt_spec(dir), &d.train, &dir.join("keep"));
    keep.extend(["--train-opt", "keep=best"].map(String::from));
    let refs: Vec<&str> = keep.iter().map(String::as_str).collect();
    let o = ghlog(&refs);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("held out"), "{}", stderr(&o));
    // Without --init the study notes, once, that its cells start from random weights (a
    // choice, not a warning).
    let plain = spec_argv(&d, &no_adapt_spec(dir), &d.train, &dir.join("plain"));
    let console = run_ok(&plain);
    assert_eq!(
        console
            .matches("note: every trained cell starts from random weights")
            .count(),
        1,
        "{console}"
    );
    // A misspelt or out-of-range cell option fails the plan before any pass, naming the cell,
    // the option and (misspelt) the options there are.
    for (command, train, needle) in [
        ("train", r#"{"epochz": 1}"#, "`epochs`"),
        ("train", r#"{"lr": 0}"#, "`--lr 0` must be positive"),
        (
            "train",
            r#"{"alpha": 1.5}"#,
            "`--alpha 1.5` must be within 0..1",
        ),
        (
            "pseudolabel",
            r#"{"min-agreement": 1.5}"#,
            "`--min-agreement 1.5` must be within 0..1",
        ),
        (
            "pseudolabel",
            r#"{"fusion": "weighted"}"#,
            "`--fusion weighted` and `--reliability FILE` go together",
        ),
    ] {
        let spec = dir.join("typo.json");
        let text =
            format!(r#"{{"study": "t", "cells": [{{"name": "typo", "{command}": {train}}}]}}"#);
        std::fs::write(&spec, text).unwrap();
        let out = dir.join("typo");
        let args = spec_argv(&d, &spec, &d.train, &out);
        let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
        assert_eq!(code(&o), 1, "{train}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains("cell `typo`") && err.contains(needle),
            "{train}: {err}"
        );
        assert!(
            !out.join("sources").exists(),
            "{train}: the sources' pass ran"
        );
    }
}

/// `bench/camvid_split.sh --quick` on the CamVid split of the test data (skipped, saying so,
/// without it): the table is written and the target from the pretrained Cityscapes weights
/// beats the one from random weights (the script checks both and fails otherwise).
#[test]
fn the_camvid_split_benchmark_quick_variant_runs_and_init_beats_random_weights() {
    let shared = workspace().join("../shared");
    let data = shared.join("data/camvid-split");
    if !data.join("test_Seq05VD.mcap").exists() || !runtime_available() {
        eprintln!("SKIPPED: no CamVid split in {}", data.display());
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let o = Command::new("bash")
        .arg(workspace().join("bench/camvid_split.sh"))
        .arg("--quick")
        .arg(&data)
        .arg(shared.join("models"))
        .arg(tmp.path())
        .env("GHLOG", env!("CARGO_BIN_EXE_ghlog"))
        .current_dir(workspace())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains("camvid-split --quick: all three from --init"),
        "{out}"
    );
    let table = std::fs::read_to_string(tmp.path().join("study/table.md")).unwrap();
    assert!(
        table.contains("start from the pretrained weights"),
        "{table}"
    );
}
