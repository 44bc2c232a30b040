//! The contract with distributed engines, without any engine: `ghlog plan` is deterministic;
//! shards of a manifest, one killed mid-way and rerun, one run twice at once, give outputs equal
//! byte for byte to a single-process run; score partials merge in any grouping to the figures
//! of a single run; exit codes tell bad input (65) from retryable failures (75); the shard index
//! comes from the engines' variables. With Python's `ray` installed (scripts/setup.sh), the Ray
//! driver of `examples/fleet/` runs a manifest for real on loopback, one task failing once with
//! the retry code.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use crate::common::{runtime_available, s, workspace};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

fn ghlog_raw(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ghlog"));
    c.args(args).current_dir(workspace());
    for v in ghlog_index_vars() {
        c.env_remove(v);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn ghlog_index_vars() -> [&'static str; 3] {
    [
        "JOB_COMPLETION_INDEX",
        "SLURM_ARRAY_TASK_ID",
        "AWS_BATCH_JOB_ARRAY_INDEX",
    ]
}

fn ghlog(args: &[&str]) -> Output {
    let o = ghlog_raw(args, &[]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "ghlog {args:?}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `n` generated logs `logs/logK.mcap` with their hand labels `labels/logK/`, and the models.
fn fleet(dir: &Path, n: u64, frames: u32) -> (PathBuf, PathBuf) {
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    for k in 0..n {
        let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(frames)
            .size(160, 120)
            .seed(100 + k);
        let labels = write_log(&logs.join(format!("log{k}.mcap")), &spec).unwrap();
        write_labels(&dir.join("labels").join(format!("log{k}")), &labels).unwrap();
    }
    (logs, write_test_models(&dir.join("models")).unwrap())
}

/// Every output file under `dir`, relative path -> bytes (result records hold timings and
/// are compared separately).
fn outputs(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let sub = e.unwrap().path();
        for f in std::fs::read_dir(&sub).unwrap() {
            let f = f.unwrap().path();
            let name = f.file_name().unwrap().to_string_lossy().into_owned();
            if name.ends_with(".result.json") {
                continue;
            }
            assert!(
                !name.ends_with(".tmp"),
                "a temporary file was left: {}",
                f.display()
            );
            out.insert(
                format!("{}/{name}", sub.file_name().unwrap().to_string_lossy()),
                std::fs::read(&f).unwrap(),
            );
        }
    }
    out
}

/// `v` has the properties `schemas/NAME` requires, and no others (the schemas say
/// `additionalProperties: false`), recursively through `items` of arrays of objects.
fn conforms(name: &str, v: &serde_json::Value) {
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(workspace().join("schemas").join(name)).unwrap(),
    )
    .unwrap();
    check_object(name, &schema, v);
}

fn check_object(name: &str, schema: &serde_json::Value, v: &serde_json::Value) {
    let props = schema["properties"].as_object().unwrap();
    let obj = v
        .as_object()
        .unwrap_or_else(|| panic!("{name}: not an object: {v}"));
    for r in schema["required"].as_array().unwrap() {
        assert!(
            obj.contains_key(r.as_str().unwrap()),
            "{name}: no `{r}` in {v}"
        );
    }
    for (k, val) in obj {
        let p = props
            .get(k)
            .unwrap_or_else(|| panic!("{name}: `{k}` is not in the schema"));
        if let Some(items) = p.get("items").filter(|i| i.get("properties").is_some()) {
            for item in val.as_array().unwrap() {
                check_object(name, items, item);
            }
        }
        if let Some(allowed) = p.get("enum") {
            assert!(
                allowed.as_array().unwrap().contains(val),
                "{name}: `{k}` = {val}"
            );
        }
    }
}

fn records(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn shards_killed_rerun_and_duplicated_equal_a_single_process_run() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (logs, models) = fleet(dir, 6, 120);
    let models = s(&models);

    // The plan is deterministic.
    let plan = |m: &str, out: &str| {
        ghlog(&[
            "plan",
            &s(&logs),
            "-o",
            &s(&dir.join(m)),
            "--out-dir",
            &s(&dir.join(out)),
            "--overwrite",
        ]);
        std::fs::read(dir.join(m)).unwrap()
    };
    let single = plan("single.jsonl", "single");
    assert_eq!(plan("single.jsonl", "single"), single);
    let lines: Vec<serde_json::Value> = records(&single);
    assert_eq!(lines.len(), 6);
    assert_eq!(lines[2]["index"], 2);
    assert!(lines[2]["sha256"].as_str().unwrap().len() == 64);
    // `--json`: what was planned.
    let o = ghlog(&[
        "plan",
        &s(&logs),
        "-o",
        &s(&dir.join("json.jsonl")),
        "--out-dir",
        &s(&dir.join("single")),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["logs"], 6);
    let bytes: u64 = lines.iter().map(|l| l["size"].as_u64().unwrap()).sum();
    assert_eq!(v["bytes"], bytes);

    // One process over the whole manifest.
    let m_single = s(&dir.join("single.jsonl"));
    ghlog(&["pseudolabel", "--manifest", &m_single, "--models", &models]);

    // Two shards. Shard 0 runs twice at once (a duplicated task); shard 1 is killed once its
    // first log is done, then rerun.
    plan("sharded.jsonl", "sharded");
    let m = s(&dir.join("sharded.jsonl"));
    let shard_cmd = |i: &str| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_ghlog"));
        c.args([
            "pseudolabel",
            "--manifest",
            &m,
            "--models",
            &models,
            "--shard-index",
            i,
            "--shard-count",
            "2",
        ])
        .current_dir(workspace())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null());
        c
    };
    let a = shard_cmd("0").spawn().unwrap();
    let b = shard_cmd("0").spawn().unwrap();
    let mut killed = shard_cmd("1").spawn().unwrap();
    let records_done = |d: &Path| -> usize {
        std::fs::read_dir(d)
            .map(|rd| {
                rd.filter(|e| {
                    e.as_ref()
                        .map(|e| e.path().join("pseudolabel.result.json").exists())
                        .unwrap_or(false)
                })
                .count()
            })
            .unwrap_or(0)
    };
    // Shard 1 has logs 1, 3 and 5.
    let shard1_dirs: Vec<PathBuf> = lines
        .iter()
        .filter(|l| l["index"].as_u64().unwrap() % 2 == 1)
        .map(|l| {
            let p = PathBuf::from(l["output"].as_str().unwrap());
            dir.join("sharded").join(p.file_name().unwrap())
        })
        .collect();
    let started = Instant::now();
    loop {
        let done: usize = shard1_dirs
            .iter()
            .filter(|d| d.join("pseudolabel.result.json").exists())
            .count();
        if done >= 1 {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(2));
    }
    let still_running = killed.try_wait().unwrap().is_none();
    killed.kill().unwrap();
    killed.wait().unwrap();
    for p in [a, b] {
        let o = p.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(0));
    }
    let done_at_kill = shard1_dirs
        .iter()
        .filter(|d| d.join("pseudolabel.result.json").exists())
        .count();
    eprintln!("shard 1 killed with {done_at_kill} of 3 logs done (running: {still_running})");
    let rerun = ghlog(&[
        "pseudolabel",
        "--manifest",
        &m,
        "--models",
        &models,
        "--shard-count",
        "2",
        "--shard-index",
        "1",
    ]);
    let recs = records(&rerun.stdout);
    assert_eq!(recs.len(), 3);
    let skipped = recs.iter().filter(|r| r["status"] == "skipped").count();
    assert_eq!(skipped, done_at_kill, "{recs:?}");
    // The kill hit a running shard with logs left, or the test shows nothing.
    assert!(
        still_running && done_at_kill < 3,
        "shard 1 ended before it was killed"
    );
    assert_eq!(records_done(&dir.join("sharded")), 6);
    // Byte for byte the single-process outputs.
    let (x, y) = (outputs(&dir.join("single")), outputs(&dir.join("sharded")));
    assert_eq!(x.len(), 6);
    assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>());
    for (k, v) in &x {
        assert!(
            v == &y[k],
            "{k} differs between the sharded and the single-process run"
        );
    }
    // Records: one per log, with counts and per-class pixels.
    let rec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(shard1_dirs[0].join("pseudolabel.result.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(rec["status"], "ok");
    conforms("result-record.schema.json", &rec);
    for l in &lines {
        conforms("plan-line.schema.json", l);
    }
    let counts = rec["report"]["pixel_counts"].as_object().unwrap();
    let names: Vec<&str> = counts.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        ["artificial_object", "ground", "plant", "unlabelled"],
        "pixel counts by class name"
    );
    assert_eq!(rec["outputs"][0], "log1.pseudo.mcap");

    // Score partials, one per log, merged in two groupings, and against a direct run.
    let mut partials = Vec::new();
    for (k, l) in lines.iter().enumerate() {
        let out = PathBuf::from(l["output"].as_str().unwrap());
        let out = dir.join("sharded").join(out.file_name().unwrap());
        let p = dir.join(format!("p{k}.json"));
        ghlog(&[
            "score",
            "--gt",
            &s(&dir.join("labels").join(format!("log{k}"))),
            "--pred",
            &format!(
                "fused={}:/camera/image_raw/pseudolabel",
                s(&out.join(format!("log{k}.pseudo.mcap")))
            ),
            "--partial",
            &s(&p),
        ]);
        partials.push(s(&p));
    }
    let merge = |ps: &[String], out: Option<&str>| -> serde_json::Value {
        let mut a = vec!["score".to_string(), "merge".into()];
        a.extend(ps.iter().cloned());
        a.push("--json".into());
        if let Some(o) = out {
            a.extend(["--partial".into(), s(&dir.join(o))]);
        }
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        serde_json::from_slice(&ghlog(&a).stdout).unwrap()
    };
    for p in &partials {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        conforms("score-partial.schema.json", &v);
    }
    let all = merge(&partials, None);
    let reversed: Vec<String> = partials.iter().rev().cloned().collect();
    assert_eq!(all, merge(&reversed, None));
    merge(&partials[..3], Some("left.json"));
    merge(&partials[3..], Some("right.json"));
    let grouped = merge(
        &[s(&dir.join("right.json")), s(&dir.join("left.json"))],
        None,
    );
    assert_eq!(all, grouped);
    // The same partial twice: its frames are counted twice, and the merge says so (exit 3).
    let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(["score", "merge", &partials[0], &partials[0]])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("counted twice"), "{err}");
    assert_eq!(all["predictions"][0]["counts"]["frames"], 6 * 120);
    // One partial merged alone gives what scoring that log directly gives.
    let direct: serde_json::Value = serde_json::from_slice(
        &ghlog(&[
            "score",
            "--gt",
            &s(&dir.join("labels/log0")),
            "--pred",
            &format!(
                "fused={}:/camera/image_raw/pseudolabel",
                s(&PathBuf::from(lines[0]["output"].as_str().unwrap()).join("log0.pseudo.mcap"))
                    .replace("/single/", "/sharded/")
            ),
            "--json",
        ])
        .stdout,
    )
    .unwrap();
    let one = merge(&partials[..1], None);
    for k in ["iou", "miou", "coverage", "confusion", "labelled"] {
        assert_eq!(one["predictions"][0][k], direct["predictions"][0][k], "{k}");
    }
}

#[test]
fn exit_codes_tell_bad_input_from_retryable_failures_and_engines_set_the_index() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (logs, models) = fleet(dir, 2, 4);
    std::fs::write(logs.join("broken.mcap"), b"this is not an MCAP file").unwrap();
    let m = dir.join("m.jsonl");
    ghlog(&[
        "plan",
        &s(&logs),
        "-o",
        &s(&m),
        "--out-dir",
        &s(&dir.join("out")),
    ]);
    let models = s(&models);
    let args = ["pseudolabel", "--manifest", &s(&m), "--models", &models];
    // The broken log is bad input: 65, the other logs are done, the record says why.
    let o = ghlog_raw(&args, &[]);
    assert_eq!(
        o.status.code(),
        Some(65),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let recs = records(&o.stdout);
    assert_eq!(recs.len(), 3);
    let broken = recs.iter().find(|r| r["status"] == "failed").unwrap();
    conforms("result-record.schema.json", broken);
    assert_eq!(broken["failure"], "bad-input");
    assert!(
        broken["error"].as_str().unwrap().contains("broken.mcap"),
        "{broken}"
    );
    assert_eq!(recs.iter().filter(|r| r["status"] == "ok").count(), 2);
    // A log that is gone (a lost mount) is worth retrying: 75.
    std::fs::remove_file(logs.join("broken.mcap")).unwrap();
    let o = ghlog_raw(&args, &[]);
    assert_eq!(
        o.status.code(),
        Some(75),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let recs = records(&o.stdout);
    assert_eq!(recs.iter().filter(|r| r["status"] == "skipped").count(), 2);
    // A log changed since the plan is bad input.
    let log0 = logs.join("log0.mcap");
    let mut bytes = std::fs::read(&log0).unwrap();
    bytes.extend_from_slice(b"tail");
    let lines = records(&std::fs::read(&m).unwrap());
    let out0 = PathBuf::from(lines[1]["output"].as_str().unwrap());
    std::fs::remove_dir_all(&out0).unwrap();
    std::fs::write(&log0, &bytes).unwrap();
    let o = ghlog_raw(&args, &[]);
    assert!(matches!(o.status.code(), Some(65) | Some(75)));
    assert!(String::from_utf8_lossy(&o.stderr).contains("changed since `ghlog plan`"));

    // The shard index from each engine's variable.
    for var in ghlog_index_vars() {
        let o = ghlog_raw(
            &[
                "extract",
                "--manifest",
                &s(&m),
                "--shard-count",
                "3",
                "--format",
                "png",
            ],
            &[(var, "2")],
        );
        let recs = records(&o.stdout);
        assert_eq!(recs.len(), 1, "{var}");
        assert!(
            recs[0]["log"].as_str().unwrap().ends_with("log1.mcap"),
            "{var}: {recs:?}"
        );
    }
    // Without an index and with several shards: a usage error.
    let o = ghlog_raw(
        &["extract", "--manifest", &s(&m), "--shard-count", "3"],
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("JOB_COMPLETION_INDEX"));
}

#[test]
fn the_ray_driver_runs_a_manifest_with_retries_on_loopback() {
    if !runtime_available() {
        return;
    }
    let Some(py) = crate::common::tool_python(".venv", "ray") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (logs, models) = fleet(dir, 4, 6);
    let plan = |m: &str, out: &str| {
        ghlog(&[
            "plan",
            &s(&logs),
            "-o",
            &s(&dir.join(m)),
            "--out-dir",
            &s(&dir.join(out)),
        ]);
    };
    plan("single.jsonl", "single");
    ghlog(&[
        "pseudolabel",
        "--manifest",
        &s(&dir.join("single.jsonl")),
        "--models",
        &s(&models),
    ]);
    plan("ray.jsonl", "ray");
    // A wrapper that fails the first call of shard 1 with the retry code.
    let wrapper = dir.join("fail-once.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \" $* \" in *\" --shard-index 1 \"*) if [ ! -e {m} ]; then touch {m}; echo 'injected failure' >&2; exit 75; fi;; esac\nexec {bin} \"$@\"\n",
            m = s(&dir.join("failed-once")),
            bin = env!("CARGO_BIN_EXE_ghlog")
        ),
    )
    .unwrap();
    let o = Command::new(&py)
        .args([
            s(&workspace().join("examples/fleet/ray_driver.py")),
            "--manifest".into(),
            s(&dir.join("ray.jsonl")),
            "--shards".into(),
            "3".into(),
            "--ghlog".into(),
            format!("sh {}", s(&wrapper)),
            "--work".into(),
            s(&dir.join("ray-work")),
            "--gt-template".into(),
            format!("{}/{{stem}}", s(&dir.join("labels"))),
            "--topic".into(),
            "/camera/image_raw/pseudolabel".into(),
            "--".into(),
            "pseudolabel".into(),
            "--models".into(),
            s(&models),
        ])
        .current_dir(workspace())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        dir.join("failed-once").exists(),
        "the injected failure did not run"
    );
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["logs"], 4);
    assert_eq!(report["retries"], 1, "{report}");
    let (x, y) = (outputs(&dir.join("single")), outputs(&dir.join("ray")));
    assert_eq!(x.len(), 4);
    assert_eq!(
        x, y,
        "the Ray run's outputs differ from the single-process run's"
    );
    // The merged score equals the merge of per-log partials computed here.
    let mut partials = Vec::new();
    for k in 0..4 {
        let p = dir.join(format!("p{k}.json"));
        let out = y
            .keys()
            .find(|n| n.ends_with(&format!("/log{k}.pseudo.mcap")))
            .unwrap();
        ghlog(&[
            "score",
            "--gt",
            &s(&dir.join(format!("labels/log{k}"))),
            "--pred",
            &format!(
                "fused={}:/camera/image_raw/pseudolabel",
                s(&dir.join("ray").join(out))
            ),
            "--partial",
            &s(&p),
        ]);
        partials.push(s(&p));
    }
    let mut a = vec!["score".to_string(), "merge".into()];
    a.extend(partials);
    a.push("--json".into());
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    let want: serde_json::Value = serde_json::from_slice(&ghlog(&a).stdout).unwrap();
    assert_eq!(report["score"], want);
}

#[test]
fn a_killed_pseudolabel_run_resumes_after_its_last_complete_frame() {
    if !runtime_available() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let log = dir.join("long.mcap");
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(300)
        .size(640, 480);
    write_log(&log, &spec).unwrap();
    let models = s(&write_test_models(&dir.join("models")).unwrap());
    let run = |out: &Path, extra: &[&str]| {
        let mut a = vec![
            "pseudolabel".to_string(),
            s(&log),
            "--models".into(),
            models.clone(),
            "--keep-sources".into(),
            "-o".into(),
            s(out),
        ];
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let whole = dir.join("whole.mcap");
    let a = run(&whole, &[]);
    ghlog(&a.iter().map(String::as_str).collect::<Vec<_>>());

    // Killed once its temporary output holds a good part of the frames.
    let out = dir.join("cut.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(run(&out, &[]))
        .current_dir(workspace())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let partial_size = || -> u64 {
        std::fs::read_dir(dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.starts_with(".cut.mcap.") && n.ends_with(".tmp")
            })
            .map(|e| e.metadata().unwrap().len())
            .max()
            .unwrap_or(0)
    };
    let whole_size = std::fs::metadata(&whole).unwrap().len();
    let started = Instant::now();
    while partial_size() < whole_size / 3 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before it was killed"
        );
        assert!(started.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.exists());
    let r = run(&out, &["--resume", "--json"]);
    let o = ghlog(&r.iter().map(String::as_str).collect::<Vec<_>>());
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let resumed = report["resumed_frames"].as_u64().unwrap();
    eprintln!("resumed {resumed} of 300 frames");
    assert!(resumed > 0 && resumed < 300, "{resumed}");
    assert_eq!(report["frames"]["/camera/image_raw/compressed"], 300);
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&whole).unwrap(),
        "the resumed output differs from an uninterrupted run's"
    );
    // The partial is gone once the output is complete.
    assert_eq!(partial_size(), 0);
}
