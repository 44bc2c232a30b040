//! Bags in the storages that are not MCAP, written by rosbags (`tests/interop/other_bags.py`):
//! a ROS 2 bag in sqlite3 storage as Iron and later write it (with message definitions) and as
//! Humble does (without), bags in both storages whose messages are each zstd-compressed
//! (`--compression-mode message`), and ROS 1 bags with plain, bz2 and lz4 chunks. ghlog reads them as it
//! reads MCAP: the same frames give the same labels as the MCAP bag of `record_bag.py`, the
//! outputs are MCAP that rosbags reads back, the inputs are left as they were.
//!
//! Needs `.venv` with rosbags (scripts/setup.sh) and ONNX Runtime; without them the tests say
//! that they skipped, unless `GHLOG_REQUIRE_INTEROP=1`.

use crate::common::{code, ghlog, runtime_available, s, stderr, tool_python, walk, workspace};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const COLOUR: &str = "/camera/color/image_raw";

struct Bags {
    dir: tempfile::TempDir,
    py: PathBuf,
    paths: serde_json::Value,
}

impl Bags {
    fn get(&self, name: &str) -> PathBuf {
        PathBuf::from(self.paths[name].as_str().unwrap())
    }
}

fn bags(test: &str) -> Option<Bags> {
    let py = tool_python(".venv", "rosbags")?;
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(&py)
        .arg(workspace().join("tests/interop/other_bags.py"))
        .arg("write")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{test}: {}", stderr(&o));
    let paths = serde_json::from_slice(&o.stdout).unwrap();
    Some(Bags { dir, py, paths })
}

/// The label messages of an output as rosbags reads them: stamp to SHA-256 of the class ids.
fn labels(py: &Path, log: &Path) -> BTreeMap<String, String> {
    let o = Command::new(py)
        .arg(workspace().join("tests/interop/other_bags.py"))
        .arg("labels")
        .arg(log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}: {}", log.display(), stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn sqlite3_and_ros1_bags_are_labelled_as_their_mcap_recording_is() {
    let Some(b) = bags("sqlite3_and_ros1_bags_are_labelled") else {
        return;
    };
    if !runtime_available() {
        eprintln!("SKIPPED sqlite3_and_ros1_bags_are_labelled");
        return;
    }
    let d = b.dir.path();
    let models = ghlog_fixtures::models::write_test_models(&d.join("models")).unwrap();
    // The same frames recorded as an MCAP bag: the reference.
    let o = Command::new(&b.py)
        .arg(workspace().join("tests/interop/record_bag.py"))
        .arg(d.join("mcap"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = d.join("mcap/robot_bag");
    let names = [
        "db3",
        "humble_db3",
        "zstd_db3",
        "zstd_mcap",
        "none",
        "bz2",
        "lz4",
    ];
    let inputs: Vec<PathBuf> = names.iter().map(|n| b.get(n)).collect();
    let before: Vec<_> = inputs.iter().map(|p| crate::common::digests(p)).collect();
    let mut args = vec!["pseudolabel".to_string(), s(&reference)];
    args.extend(inputs.iter().map(|p| s(p)));
    let out = d.join("out");
    let export = d.join("export");
    args.extend(
        [
            "--models",
            &s(&models),
            "-o",
            &s(&out),
            "--export",
            &s(&export),
        ]
        .map(String::from),
    );
    let o = ghlog(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(!stderr(&o).contains("warning"), "{}", stderr(&o));
    for (p, was) in inputs.iter().zip(&before) {
        assert_eq!(&crate::common::digests(p), was, "{} changed", p.display());
    }
    let want = labels(&b.py, &out.join("robot_bag.pseudo"));
    assert_eq!(want.len(), 10, "{want:?}");
    // A sqlite3 bag gives an MCAP bag (`x.db3` becomes `x.mcap`), a ROS 1 bag an MCAP file.
    let outputs = [
        out.join("db3_bag.pseudo"),
        out.join("humble_db3_bag.pseudo"),
        out.join("zstd_db3_bag.pseudo"),
        out.join("zstd_mcap_bag.pseudo"),
        out.join("camera_none.pseudo.mcap"),
        out.join("camera_bz2.pseudo.mcap"),
        out.join("camera_lz4.pseudo.mcap"),
    ];
    for (name, output) in names.iter().zip(&outputs) {
        assert_eq!(
            labels(&b.py, output),
            want,
            "{name}: labels differ from MCAP's"
        );
    }
    let meta = std::fs::read_to_string(out.join("db3_bag.pseudo/metadata.yaml")).unwrap();
    assert!(
        meta.contains("storage_identifier: mcap") && meta.contains("- db3_bag.mcap"),
        "{meta}"
    );
    assert!(out.join("db3_bag.pseudo/db3_bag.mcap").is_file());
    // Scored against the MCAP bag's exported labels (its first file: 5 frames), an output bag
    // directory named with its topic, and a ROS 1 bag's output.
    let topic = format!("{COLOUR}/pseudolabel");
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&export.join("robot_bag_0")),
        "--pred",
        &format!("db3={}:{topic}", s(&out.join("db3_bag.pseudo"))),
        "--pred",
        &format!("ros1={}:{topic}", s(&out.join("camera_lz4.pseudo.mcap"))),
        "--json",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for p in v["predictions"].as_array().unwrap() {
        assert_eq!(p["counts"]["frames"], 5, "{p}");
        assert_eq!(p["miou"], 1.0, "{p}");
    }
}

#[test]
fn info_says_what_storage_a_bag_is_and_reads_it_whole() {
    let Some(b) = bags("info_says_what_storage") else {
        return;
    };
    for (name, format, schema) in [
        ("db3", "ros2-sqlite3", "sensor_msgs/msg/Image"),
        ("humble_db3", "ros2-sqlite3", "sensor_msgs/msg/Image"),
        ("zstd_db3", "ros2-sqlite3", "sensor_msgs/msg/Image"),
        ("zstd_mcap", "mcap", "sensor_msgs/msg/Image"),
        ("bz2", "ros1-bag", "sensor_msgs/Image"),
        ("lz4", "ros1-bag", "sensor_msgs/Image"),
    ] {
        let o = ghlog(&["info", &s(&b.get(name)), "--json"]);
        assert_eq!(code(&o), 0, "{name}: {}", stderr(&o));
        assert!(!stderr(&o).contains("warning"), "{name}: {}", stderr(&o));
        let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(info["files"][0]["format"], format, "{name}");
        let colour = info["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == COLOUR)
            .unwrap_or_else(|| panic!("{name}: no {COLOUR}"));
        assert_eq!(colour["message_count"], 10, "{name}: {colour}");
        assert_eq!(colour["schema_name"], schema, "{name}: {colour}");
        assert_eq!(colour["image"]["content"], "colour", "{name}: {colour}");
        assert_eq!(info["message_count"], 21, "{name}");
    }
    let o = ghlog(&["info", &s(&b.get("db3"))]);
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("a ROS 2 bag in sqlite3 storage"), "{text}");
}

/// A ROS 1 bag whose recorder was killed has no index: its messages are read, then the cut is
/// a warning (exit 3), as for an MCAP file cut short.
#[test]
fn a_ros1_bag_cut_short_gives_its_messages_and_says_so() {
    let Some(b) = bags("a_ros1_bag_cut_short") else {
        return;
    };
    let cut = b.get("cut");
    let out = b.dir.path().join("frames");
    let o = ghlog(&["extract", &s(&cut), "-o", &s(&out), "--topic", COLOUR]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("warning") && err.contains("camera_cut.bag") && err.contains("truncated"),
        "{err}"
    );
    let pngs = walk(&out)
        .into_iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .count();
    assert_eq!(pngs, 6, "the frames before the cut");
}

/// Damaged bytes are an error naming the file (exit 1), never a panic; a SQLite database that
/// is not a bag is called that.
#[test]
fn a_damaged_bag_or_a_database_that_is_not_one_is_an_error_naming_it() {
    let Some(b) = bags("a_damaged_bag") else {
        return;
    };
    let d = b.dir.path();
    // A bz2 chunk with its compressed bytes overwritten.
    let mut bytes = std::fs::read(b.get("bz2")).unwrap();
    let at = bytes
        .windows(4)
        .position(|w| w == b"BZh9")
        .expect("a bz2 stream");
    for x in bytes.iter_mut().skip(at + 40).take(64) {
        *x ^= 0x5a;
    }
    let broken = d.join("broken.bag");
    std::fs::write(&broken, &bytes).unwrap();
    let o = ghlog(&["info", &s(&broken)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("broken.bag") && err.contains("bz2 chunk") && !err.contains("panick"),
        "{err}"
    );
    // A database of another program.
    let other = d.join("other.db3");
    let o = Command::new(&b.py)
        .args([
            "-c",
            "import sqlite3,sys; c=sqlite3.connect(sys.argv[1]); c.execute('CREATE TABLE t(x)'); c.commit()",
        ])
        .arg(&other)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let o = ghlog(&["info", &s(&other)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("other.db3") && stderr(&o).contains("not a ROS 2 bag"),
        "{}",
        stderr(&o)
    );
    // A `.db3` cut to its first page.
    let db3 = std::fs::read(b.get("db3").join("db3_bag.db3")).unwrap();
    let cut = d.join("cut.db3");
    std::fs::write(&cut, &db3[..4096.min(db3.len())]).unwrap();
    let o = ghlog(&["info", &s(&cut)]);
    assert!(matches!(code(&o), 1 | 3), "{}", stderr(&o));
    assert!(stderr(&o).contains("cut.db3"), "{}", stderr(&o));
}
