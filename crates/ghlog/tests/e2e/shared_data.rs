//! Every real MCAP file in `../shared/data/mcap` is read by `info` and `extract` without a
//! panic, and each outcome is the one that file calls for. Skips, saying so, when `../shared` is
//! not there.

use std::path::{Path, PathBuf};
use std::process::Command;

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mcap");
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} not found", p.display());
        None
    }
}

fn mcap_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            mcap_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "mcap") {
            out.push(p);
        }
    }
}

#[test]
fn every_shared_log_is_read_without_a_panic() {
    let Some(dir) = shared() else { return };
    let mut files = Vec::new();
    mcap_files(&dir, &mut files);
    files.sort();
    assert!(files.len() >= 15, "{files:?}");
    let tmp = tempfile::tempdir().unwrap();
    for (i, f) in files.iter().enumerate() {
        let info = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args(["info", "--json"])
            .arg(f)
            .output()
            .unwrap();
        let code = info.status.code();
        // 101 would be a Rust panic; signals give None.
        assert!(
            matches!(code, Some(0 | 1 | 3)),
            "info {}: {code:?}\n{}",
            f.display(),
            String::from_utf8_lossy(&info.stderr)
        );
        let out = tmp.path().join(i.to_string());
        let ex = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .arg("extract")
            .arg(f)
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&ex.stderr);
        let name = f.file_name().unwrap().to_string_lossy();
        match ex.status.code() {
            Some(0) => assert!(name.starts_with("camvid"), "{name} has images? {stderr}"),
            // The rosbags-rs bag: its Image claims 640x480 but carries 30 bytes.
            Some(3) => {
                assert_eq!(name, "test_bag_mcap.mcap", "{stderr}");
                assert!(
                    stderr.contains("image data is 30 bytes but 480 rows of step 1920 need 921600"),
                    "{stderr}"
                );
                assert!(stderr.contains("/test/sensor_msgs/image"), "{stderr}");
            }
            // rosbag2's bags hold no image topic: the error lists what they do hold.
            Some(1) => assert!(stderr.contains("no image topic found"), "{name}: {stderr}"),
            other => panic!("extract {name}: {other:?}\n{stderr}"),
        }
    }
}

#[test]
fn camvid_logs_extract_every_frame_with_its_stamps() {
    let Some(dir) = shared() else { return };
    let tmp = tempfile::tempdir().unwrap();
    for (log, frames, w, h) in [
        ("camvid_seq05vd_ros2_jpeg.mcap", 60, 480, 360),
        ("camvid_seq05vd_ros2_rgb8.mcap", 12, 480, 360),
    ] {
        let out = tmp.path().join(log);
        let o = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .arg("extract")
            .arg(dir.join(log))
            .arg("-o")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = std::fs::read_to_string(out.join("manifest.jsonl")).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), frames);
        for (i, l) in lines.iter().enumerate() {
            let t = 1_700_000_000_000_000_000u64 + i as u64 * 100_000_000;
            assert_eq!(l["log_time_ns"].as_u64(), Some(t), "{log} frame {i}");
            assert_eq!(
                l["header_stamp_ns"].as_i64(),
                Some(t as i64),
                "{log} frame {i}"
            );
            assert_eq!(l["frame_id"], "camera");
            assert_eq!(
                (l["width"].as_u64(), l["height"].as_u64()),
                (Some(w), Some(h))
            );
        }
    }
}
