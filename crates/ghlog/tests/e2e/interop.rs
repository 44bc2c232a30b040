//! Interop with third-party tools: logs written by `mcap-ros2-support`, `rosbags`, `foxglove-sdk`
//! and the plain `mcap` writer are extracted by ghlog, and a Python checker
//! (`tests/interop/interop.py`) confirms the exact pixels and bytes those tools wrote.
//!
//! Needs a Python with those packages: `GHLOG_PYTHON`, else `.venv/bin/python` at the workspace
//! root (made by `scripts/setup.sh`). Without one the tests say that they skipped, unless
//! `GHLOG_REQUIRE_INTEROP=1` (set by CI), where a missing Python is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn python() -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = std::env::var_os("GHLOG_PYTHON")
        .map(PathBuf::from)
        .into_iter()
        .chain([workspace().join(".venv/bin/python")])
        .collect();
    for p in candidates {
        let ok = Command::new(&p)
            .args([
                "-c",
                "import mcap, mcap_ros2, rosbags, foxglove, numpy, PIL",
            ])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Some(p);
        }
    }
    None
}

fn python_or_skip(test: &str) -> Option<PathBuf> {
    let p = python();
    if p.is_none() {
        if std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() == Ok("1") {
            panic!("GHLOG_REQUIRE_INTEROP=1 but no Python with mcap, mcap-ros2-support, rosbags, foxglove-sdk, numpy and Pillow; run scripts/setup.sh");
        }
        eprintln!("SKIPPED {test}: no Python with the interop packages (run scripts/setup.sh)");
    }
    p
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().expect("spawn");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{cmd:?} failed:\n{text}");
    text
}

fn extract_both(log: &Path, out: &Path) {
    for (format, sub) in [("png", "png"), ("keep", "keep")] {
        run(Command::new(env!("CARGO_BIN_EXE_ghlog")).args([
            "extract",
            log.to_str().unwrap(),
            "-o",
            out.join(sub).to_str().unwrap(),
            "--format",
            format,
        ]));
    }
}

#[test]
fn logs_written_by_third_party_tools_extract_exactly() {
    let Some(py) = python_or_skip("logs_written_by_third_party_tools_extract_exactly") else {
        return;
    };
    let script = workspace().join("tests/interop/interop.py");
    let dir = tempfile::tempdir().unwrap();
    run(Command::new(&py).arg(&script).arg("write").arg(dir.path()));
    let logs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("logs.json")).unwrap())
            .unwrap();
    let out = dir.path().join("out");
    for (name, file) in logs.as_object().unwrap() {
        extract_both(&dir.path().join(file.as_str().unwrap()), &out.join(name));
    }
    let text = run(Command::new(&py)
        .arg(&script)
        .arg("check")
        .arg(dir.path())
        .arg(&out));
    assert!(
        text.contains("41 frames from 5 third-party writers match"),
        "{text}"
    );
}

#[test]
fn shared_camvid_logs_extract_to_what_the_python_reader_sees() {
    let shared = workspace().join("../shared/data/mcap");
    if !shared.exists() {
        eprintln!(
            "SKIPPED shared_camvid_logs_extract_to_what_the_python_reader_sees: {} not found",
            shared.display()
        );
        return;
    }
    let Some(py) = python_or_skip("shared_camvid_logs_extract_to_what_the_python_reader_sees")
    else {
        return;
    };
    let script = workspace().join("tests/interop/interop.py");
    let dir = tempfile::tempdir().unwrap();
    for (log, frames) in [
        ("camvid_seq05vd_ros2_jpeg.mcap", 60),
        ("camvid_seq05vd_ros2_rgb8.mcap", 12),
    ] {
        let out = dir.path().join(log);
        let path = shared.join(log);
        extract_both(&path, &out);
        let text = run(Command::new(&py)
            .arg(&script)
            .arg("check-log")
            .arg(&path)
            .arg(&out));
        assert!(
            text.contains(&format!("interop: {frames} frames")),
            "{text}"
        );
    }
}
