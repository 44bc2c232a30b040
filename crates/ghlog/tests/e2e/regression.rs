//! Regression tests, each named after the defect it holds down and each failing before its
//! fix: defects an adversarial run found (never destroy an input, never report success for a
//! failure, bounded memory on hostile logs), holes a code review found, and one that CI's build
//! cache found.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common::{
    code, expect, ghlog, kill_once_written, runtime_available, s, stderr, tmp_files, walk,
    workspace,
};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::{encode_image, Family, ImageKind, ImageMessage, ImagePayload, Stamp};

fn sha(path: &Path) -> Vec<u8> {
    use sha2::Digest as _;
    sha2::Sha256::digest(std::fs::read(path).unwrap()).to_vec()
}

fn small_log(dir: &Path, name: &str, frames: u32) -> PathBuf {
    let log = dir.join(name);
    write_log(
        &log,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(frames)
            .size(64, 48),
    )
    .unwrap();
    log
}

/// Top-level records of an MCAP file: (offset, opcode, body length).
fn records(bytes: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap());
        out.push((at, op, len));
        if op == 0x02 {
            break;
        }
        at += 9 + len as usize;
    }
    out
}

/// A ROS 2 log of compressed frames with the given payloads (one message each).
fn log_of_payloads(path: &Path, payloads: &[Vec<u8>]) {
    let schema = ghlog_mcap::schemas::image_schema(
        Family::Ros2,
        ghlog_mcap::image_msg::ImageKind::Compressed,
    );
    let mut w = mcap::WriteOptions::new()
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let sid = w
        .add_schema(schema.name, schema.encoding, &schema.data)
        .unwrap();
    let ch = w
        .add_channel(
            sid,
            "/camera/image_raw/compressed",
            schema.message_encoding,
            &Default::default(),
        )
        .unwrap();
    for (i, data) in payloads.iter().enumerate() {
        let msg = ImageMessage {
            stamp: Stamp { sec: 1, nsec: 0 },
            frame_id: "cam".into(),
            payload: ImagePayload::Compressed {
                format: "png".into(),
                data: data.as_slice().into(),
            },
        };
        let t = 1_700_000_000_000_000_000 + i as u64 * 100_000_000;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: t,
                publish_time: t,
            },
            &encode_image(Family::Ros2, &msg),
        )
        .unwrap();
    }
    w.finish().unwrap();
}

fn png(w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(w, h, image::Rgb([0, 200, 0])))
        .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .unwrap();
    out
}

/// A PNG whose header says 30000x30000 (900 Mpx) in a few bytes: a decompression bomb.
fn bomb_png() -> Vec<u8> {
    let mut small = png(8, 8);
    // IHDR's width and height are at bytes 16..24; its CRC (bytes 29..33) is recomputed.
    small[16..20].copy_from_slice(&30000u32.to_be_bytes());
    small[20..24].copy_from_slice(&30000u32.to_be_bytes());
    let crc = crc32(&small[12..29]);
    small[29..33].copy_from_slice(&crc.to_be_bytes());
    small
}

fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xedb8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn plan_never_writes_over_an_input_or_an_existing_file() {
    let dir = tempfile::tempdir().unwrap();
    let a = small_log(dir.path(), "a.mcap", 2);
    let b = small_log(dir.path(), "b.mcap", 2);
    let (ha, hb) = (sha(&a), sha(&b));
    // The log as its own manifest, with and without --overwrite.
    for extra in [&[][..], &["--overwrite"][..]] {
        let mut args = vec!["plan", a.to_str().unwrap(), "-o", a.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = ghlog(&args);
        expect(&o, 1, "one of the inputs");
    }
    // `ghlog plan -o logs/*.mcap`: the shell made a log the output.
    let o = ghlog(&["plan", "-o", &s(&a), &s(&b), "--overwrite"]);
    expect(&o, 1, "is an MCAP log");
    assert_eq!((sha(&a), sha(&b)), (ha, hb));
    // An existing unrelated file: refused without --overwrite, replaced with it.
    let m = dir.path().join("manifest.jsonl");
    std::fs::write(&m, b"keep me").unwrap();
    let o = ghlog(&["plan", &s(&a), "-o", &s(&m)]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert_eq!(std::fs::read(&m).unwrap(), b"keep me");
    let o = ghlog(&["plan", &s(&a), "-o", &s(&m), "--overwrite"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(std::fs::read_to_string(&m).unwrap().contains("sha256"));
}

#[test]
fn a_bad_models_config_fails_the_shard_before_any_log() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let good = small_log(dir.path(), "good.mcap", 2);
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not a log at all").unwrap();
    let manifest = dir.path().join("m.jsonl");
    let out = dir.path().join("out");
    let o = ghlog(&[
        "plan",
        &s(&good),
        &s(&bad),
        "-o",
        &s(&manifest),
        "--out-dir",
        &s(&out),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let configs: [(&str, String); 3] = [
        ("missing file", s(&dir.path().join("nope.json"))),
        ("invalid json", {
            let p = dir.path().join("broken.json");
            std::fs::write(&p, "{ not json").unwrap();
            s(&p)
        }),
        ("wrong input size", {
            let text = std::fs::read_to_string(&models).unwrap();
            let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
            v["sources"][0]["input"]["width"] = 999.into();
            let p = dir.path().join("models/wrong.json");
            std::fs::write(&p, v.to_string()).unwrap();
            s(&p)
        }),
    ];
    for (what, config) in configs {
        let o = ghlog(&[
            "pseudolabel",
            "--manifest",
            &s(&manifest),
            "--models",
            &config,
        ]);
        assert_eq!(code(&o), 1, "{what}: {}", stderr(&o));
        // No log was touched: no result record anywhere.
        let records: Vec<_> = walk(&out)
            .into_iter()
            .filter(|p| p.to_string_lossy().ends_with(".result.json"))
            .collect();
        assert!(records.is_empty(), "{what}: {records:?}");
    }
}

#[test]
fn decompression_bombs_are_skipped_from_the_header_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("bomb.mcap");
    log_of_payloads(&log, &[png(16, 12), bomb_png(), png(16, 12)]);
    assert!(std::fs::metadata(&log).unwrap().len() < 4096);
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&dir.path().join("x")),
        "--format",
        "png",
    ]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("over the limit"), "{err}");
    assert!(
        err.contains("1700000000100000000"),
        "names the log time: {err}"
    );
    assert!(
        err.contains("/camera/image_raw/compressed"),
        "names the topic: {err}"
    );
    // The limit is the user's: a smaller one skips the small frames too.
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&dir.path().join("y")),
        "--format",
        "png",
        "--max-pixels",
        "100",
    ]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    assert_eq!(
        stderr(&o).matches("over the limit").count(),
        3,
        "{}",
        stderr(&o)
    );
    // A label PNG bomb in score.
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::write(gt.join("5.png"), bomb_png()).unwrap();
    let o = ghlog(&["score", "--gt", &s(&gt), "--pred", &format!("p={}", s(&gt))]);
    expect(&o, 1, "over the limit");
    if !runtime_available() {
        return;
    }
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("p.mcap")),
    ]);
    expect(&o, 3, "over the limit");
}

/// Runs a command under an address-space limit (so an allocation of a record's claimed length
/// fails the process instead of passing unnoticed).
fn ghlog_limited(limit_bytes: u64, args: &[&str]) -> Output {
    Command::new("prlimit")
        .arg(format!("--as={limit_bytes}"))
        .arg("--")
        .arg(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .current_dir(workspace())
        .output()
        .unwrap()
}

#[test]
fn a_huge_record_length_is_corruption_not_an_allocation() {
    if Command::new("prlimit").arg("--version").output().is_err() {
        eprintln!("SKIPPED: no prlimit");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 4);
    let bytes = std::fs::read(&log).unwrap();
    let chunk = records(&bytes).into_iter().find(|r| r.1 == 0x06).unwrap();
    for len in [(1u64 << 30) - 9, 900 << 20, 40 << 20] {
        let mut edited = bytes.clone();
        edited[chunk.0 + 1..chunk.0 + 9].copy_from_slice(&len.to_le_bytes());
        let bad = dir.path().join(format!("len-{len}.mcap"));
        std::fs::write(&bad, &edited).unwrap();
        for cmd in [
            vec!["info".to_string(), s(&bad)],
            vec![
                "extract".to_string(),
                s(&bad),
                "-o".to_string(),
                s(&dir.path().join(format!("x-{len}"))),
            ],
        ] {
            let args: Vec<&str> = cmd.iter().map(String::as_str).collect();
            // 512 MiB of address space: far below the claimed record.
            let o = ghlog_limited(512 << 20, &args);
            assert!(
                o.status.code().is_some(),
                "{cmd:?} died by a signal: {}",
                stderr(&o)
            );
            let err = stderr(&o);
            assert!(
                !err.contains("panicked") && !err.contains("memory allocation"),
                "{err}"
            );
            assert!(matches!(code(&o), 1 | 3), "{cmd:?}: {err}");
        }
        let o = ghlog(&[
            "extract",
            &s(&bad),
            "-o",
            &s(&dir.path().join(format!("z-{len}"))),
        ]);
        expect(&o, 1, "corrupt near byte");
    }
}

#[test]
fn a_closed_stdout_is_the_end_of_output_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 2);
    for args in [
        vec!["info".to_string(), s(&log)],
        vec!["info".to_string(), s(&log), "--json".to_string()],
        vec![
            "extract".to_string(),
            s(&log),
            "-o".to_string(),
            s(&dir.path().join("x")),
            "--json".to_string(),
        ],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Closed before ghlog writes anything: like `| head -0`.
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(code(&o), 0, "{args:?}: {err}");
    }
    assert!(dir.path().join("x/manifest.jsonl").exists());
}

#[test]
fn a_closed_stdout_does_not_stop_a_shard() {
    let dir = tempfile::tempdir().unwrap();
    let a = small_log(dir.path(), "a.mcap", 2);
    let b = small_log(dir.path(), "b.mcap", 3);
    let manifest = dir.path().join("m.jsonl");
    let out = dir.path().join("out");
    let o = ghlog(&[
        "plan",
        &s(&a),
        &s(&b),
        "-o",
        &s(&manifest),
        "--out-dir",
        &s(&out),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(["extract", "--manifest", &s(&manifest)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let records = walk(&out)
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with("extract.result.json"))
        .count();
    assert_eq!(records, 2, "both logs done");
}

#[test]
fn a_bad_length_inside_a_crc_protected_chunk_is_corruption_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(6)
        .size(32, 24);
    spec.compression = None;
    let log = dir.path().join("a.mcap");
    write_log(&log, &spec).unwrap();
    let mut bytes = std::fs::read(&log).unwrap();
    let (at, _, len) = records(&bytes).into_iter().find(|r| r.1 == 0x06).unwrap();
    // Chunk body: start, end, uncompressed size, crc, compression "" (u32 0), records length.
    let body = at + 9;
    let inner_start = body + 8 + 8 + 8 + 4 + 4 + 8;
    let inner_end = at + 9 + len as usize;
    let mut p = inner_start;
    let mut messages = 0;
    while p + 9 <= inner_end {
        let op = bytes[p];
        let l = u64::from_le_bytes(bytes[p + 1..p + 9].try_into().unwrap());
        if op == 0x05 {
            messages += 1;
            if messages == 2 {
                // The second message claims more than its chunk holds.
                let claim = (inner_end - p) as u64 + 1000;
                bytes[p + 1..p + 9].copy_from_slice(&claim.to_le_bytes());
                break;
            }
        }
        p += 9 + l as usize;
    }
    assert_eq!(messages, 2, "the chunk holds two frames");
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let x = dir.path().join("x");
    let o = ghlog(&["extract", &s(&bad), "-o", &s(&x)]);
    expect(&o, 1, "corrupt near byte");
    // The frame before the fault is written, with its manifest line.
    let manifest = std::fs::read_to_string(x.join("manifest.jsonl")).unwrap();
    assert_eq!(manifest.lines().count(), 1, "{manifest}");
    if !runtime_available() {
        return;
    }
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let out = dir.path().join("p.mcap");
    let o = ghlog(&[
        "pseudolabel",
        &s(&bad),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("corrupt near byte"), "{err}");
    assert!(!err.contains("truncated"), "{err}");
    assert!(!out.exists());
}

#[test]
fn a_damaged_summary_or_a_cut_footer_gives_one_verdict_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 5);
    let bytes = std::fs::read(&log).unwrap();
    let footer = bytes.len() - 8 - 29;
    assert_eq!(bytes[footer], 0x02);
    let summary_start =
        u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap()) as usize;
    // A chunk index that points one byte off, and no summary CRC to catch it.
    let mut damaged = bytes.clone();
    damaged[footer + 25..footer + 29].copy_from_slice(&0u32.to_le_bytes());
    let mut p = summary_start;
    let mut found = false;
    while p < footer {
        let op = damaged[p];
        let l = u64::from_le_bytes(damaged[p + 1..p + 9].try_into().unwrap()) as usize;
        if op == 0x08 {
            let off = p + 9 + 16;
            let v = u64::from_le_bytes(damaged[off..off + 8].try_into().unwrap()) + 1;
            damaged[off..off + 8].copy_from_slice(&v.to_le_bytes());
            found = true;
            break;
        }
        p += 9 + l;
    }
    assert!(found, "a chunk index record");
    let bad_index = dir.path().join("bad-index.mcap");
    std::fs::write(&bad_index, &damaged).unwrap();
    // Cut before the footer.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..footer]).unwrap();
    let models =
        runtime_available().then(|| write_test_models(&dir.path().join("models")).unwrap());
    for (f, expect) in [(&bad_index, "linear scan"), (&cut, "truncated")] {
        let o = ghlog(&["info", &s(f)]);
        assert_eq!(code(&o), 3, "info {}: {}", f.display(), stderr(&o));
        let x = dir
            .path()
            .join(format!("x-{}", f.file_name().unwrap().to_string_lossy()));
        let o = ghlog(&["extract", &s(f), "-o", &s(&x)]);
        assert_eq!(code(&o), 3, "extract {}: {}", f.display(), stderr(&o));
        assert!(stderr(&o).contains(expect), "{}", stderr(&o));
        let lines = std::fs::read_to_string(x.join("manifest.jsonl")).unwrap();
        assert_eq!(lines.lines().count(), 5, "every frame is read");
        if let Some(models) = &models {
            let out = dir
                .path()
                .join(format!("p-{}", f.file_name().unwrap().to_string_lossy()));
            let o = ghlog(&["pseudolabel", &s(f), "--models", &s(models), "-o", &s(&out)]);
            assert_eq!(code(&o), 3, "pseudolabel {}: {}", f.display(), stderr(&o));
            assert!(stderr(&o).contains(expect), "{}", stderr(&o));
        }
    }
}

/// A models config whose first source (`camvid`) is replaced by a model built here.
fn models_with(dir: &Path, model: Vec<u8>, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let models = write_test_models(dir).unwrap();
    let text = std::fs::read_to_string(&models).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let name = v["sources"][0]["model"].as_str().unwrap().to_string();
    std::fs::write(dir.join(&name), model).unwrap();
    // The model built here has one output.
    v["sources"][0]
        .as_object_mut()
        .unwrap()
        .remove("aux_output");
    v["sources"][0].as_object_mut().unwrap().remove("output");
    edit(&mut v);
    let p = dir.join("edited.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

/// The camvid test model's input size and class count.
fn camvid() -> (i64, i64, i64) {
    let m = ghlog_fixtures::models::test_models()
        .into_iter()
        .find(|m| m.name == "camvid")
        .unwrap();
    (
        i64::from(m.width),
        i64::from(m.height),
        m.prototypes.len() as i64,
    )
}

/// `input [b,3,H,W]` -> zero 1x1 conv -> times `factor`: logits of `c` classes.
fn scaled_model(factor: f32, int_input: bool) -> Vec<u8> {
    use ghlog_infer::onnx::{model_bytes, Attr, Dim, Graph};
    let (w, h, c) = camvid();
    let mut g = Graph {
        name: "test".into(),
        ..Graph::default()
    };
    let shape = |ch: i64| {
        vec![
            Dim::Param("batch".into()),
            Dim::Fixed(ch),
            Dim::Fixed(h),
            Dim::Fixed(w),
        ]
    };
    g.inputs.push(("input".into(), shape(3)));
    let mut x = "input";
    if int_input {
        g.node("Cast", &["input"], &["x"], vec![("to", Attr::Int(1))]);
        x = "x";
    }
    g.constant("w", &[c, 3, 1, 1], vec![0.0; (c * 3) as usize]);
    g.constant("b", &[c], (0..c).map(|i| i as f32).collect());
    g.node(
        "Conv",
        &[x, "w", "b"],
        &["pre"],
        vec![("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    g.constant("k", &[1], vec![factor]);
    g.node("Mul", &["pre", "k"], &["logits"], vec![]);
    g.outputs.push(("logits".into(), shape(c)));
    let mut bytes = model_bytes(&g, "ghlog-tests");
    if int_input {
        // The writer declares float inputs; the graph input's (field 11, a ValueInfoProto named
        // `input`) elem_type 1 (FLOAT) becomes 7 (INT64).
        let key = b"\x0a\x05input\x12";
        let at = (2..bytes.len() - key.len())
            .find(|&i| bytes[i - 2] == 0x5a && &bytes[i..i + key.len()] == key)
            .unwrap();
        let ty = (at + key.len()..at + key.len() + 8)
            .find(|&i| bytes[i] == 0x08 && bytes[i + 1] == 0x01)
            .unwrap();
        bytes[ty + 1] = 0x07;
    }
    bytes
}

#[test]
fn nan_logits_are_a_model_error_naming_the_source_and_frame() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 3);
    for factor in [f32::NAN, f32::INFINITY] {
        let models = models_with(
            &dir.path().join("models"),
            scaled_model(factor, false),
            |_| {},
        );
        let out = dir.path().join("p.mcap");
        let o = ghlog(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "-o",
            &s(&out),
            "--min-confidence",
            "0.5",
        ]);
        assert_eq!(code(&o), 1, "{}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains("`camvid`") && err.contains("NaN or infinite"),
            "{err}"
        );
        assert!(err.contains("log time 1700000000000000000"), "{err}");
        assert!(!out.exists());
    }
}

/// Frames, resumed frames and inferred frames of a `--json` report.
fn counts(o: &Output) -> (u64, u64, u64) {
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let frames: u64 = v["frames"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    (
        frames,
        v["resumed_frames"].as_u64().unwrap(),
        v["inferred_frames"].as_u64().unwrap(),
    )
}

#[test]
fn resumed_frames_are_not_run_through_the_models_again() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let log = dir.path().join("long.mcap");
    write_log(
        &log,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(300)
            .size(320, 240),
    )
    .unwrap();
    let out = dir.path().join("long.pseudo.mcap");
    let args = [
        "pseudolabel",
        log.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--resume",
        "--json",
        "--threads",
        "1",
    ];
    // Kill it once its partial output holds a good share of the frames.
    let log_size = std::fs::metadata(&log).unwrap().len();
    kill_once_written(&args, dir.path(), "long.pseudo.mcap", log_size / 2);
    let o = ghlog(&args);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let (frames, resumed, inferred) = counts(&o);
    assert_eq!(frames, 300);
    assert!(resumed > 0, "nothing resumed");
    assert_eq!(
        resumed + inferred,
        frames,
        "every frame is either resumed or inferred"
    );
    assert!(inferred < frames);
}

#[test]
fn export_never_writes_into_a_non_empty_directory() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 2);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    // The folder given to `--export` holds an export of this log already (`hand/a/`).
    let exports = dir.path().join("hand");
    let export = exports.join("a");
    std::fs::create_dir_all(export.join("labels")).unwrap();
    std::fs::write(export.join("labels/1.png"), b"hand label").unwrap();
    std::fs::write(export.join("manifest.jsonl"), b"mine\n").unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&dir.path().join("p.mcap")),
        "--export",
        &s(&exports),
    ]);
    expect(&o, 1, "not empty");
    assert_eq!(
        std::fs::read(export.join("manifest.jsonl")).unwrap(),
        b"mine\n"
    );
    assert_eq!(walk(&export).len(), 2);
    assert!(!dir.path().join("p.mcap").exists());
}

#[test]
fn config_checks_refuse_bad_input_before_any_frame() {
    if !runtime_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 2);
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let text = std::fs::read_to_string(&models).unwrap();
    let base: serde_json::Value = serde_json::from_str(&text).unwrap();
    let variant = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = base.clone();
        edit(&mut v);
        let p = dir.path().join("models").join(format!("{name}.json"));
        std::fs::write(&p, v.to_string()).unwrap();
        p
    };
    std::fs::create_dir_all(dir.path().join("models/adir.onnx")).unwrap();
    let cases: Vec<(PathBuf, &str)> = vec![
        (
            variant("dup", &|v| {
                v["target_classes"] = serde_json::json!(["plant", "plant", "ground"])
            }),
            "twice",
        ),
        (
            variant("aux", &|v| v["sources"][0]["aux_output"] = "nope".into()),
            "aux_output",
        ),
        (
            variant("dir", &|v| v["sources"][0]["model"] = "adir.onnx".into()),
            "directory",
        ),
        (
            models_with(
                &dir.path().join("int-models"),
                scaled_model(1.0, true),
                |_| {},
            ),
            "float32",
        ),
    ];
    for (config, expect) in cases {
        let out = dir.path().join("p.mcap");
        let o = ghlog(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&config),
            "-o",
            &s(&out),
        ]);
        assert_eq!(code(&o), 1, "{}: {}", config.display(), stderr(&o));
        assert!(stderr(&o).contains(expect), "{expect}: {}", stderr(&o));
        assert!(!out.exists());
    }
}

#[test]
fn score_refuses_ambiguous_classes_colours_and_unscorable_labels() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    image::GrayImage::from_pixel(4, 4, image::Luma([0]))
        .save(gt.join("1.png"))
        .unwrap();
    let pred = format!("p={}", s(&gt));
    for classes in ["", "a,a,b", "a,,b"] {
        let o = ghlog(&[
            "score",
            "--gt",
            &s(&gt),
            "--pred",
            &pred,
            "--classes",
            classes,
        ]);
        assert_eq!(code(&o), 2, "`{classes}`: {}", stderr(&o));
    }
    let colors = dir.path().join("c.json");
    std::fs::write(&colors, r##"{"#00ff00": 0, "0,255,0": 1}"##).unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &pred,
        "--gt-colors",
        &s(&colors),
    ]);
    expect(&o, 1, "mapped twice");
    std::fs::write(&colors, r##"{"#00ff00": 0, "#00ff00": 1}"##).unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &pred,
        "--gt-colors",
        &s(&colors),
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    // Ground truth of nothing but ignored pixels.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    image::GrayImage::from_pixel(4, 4, image::Luma([255]))
        .save(empty.join("1.png"))
        .unwrap();
    let o = ghlog(&["score", "--gt", &s(&empty), "--pred", &pred]);
    expect(&o, 1, "nothing can be scored");
}

#[test]
fn pipes_are_refused_at_once_instead_of_hanging() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("log.mcap");
    let made = Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("SKIPPED: cannot make a FIFO");
        return;
    }
    for cmd in ["info", "extract"] {
        let mut args = vec![cmd.to_string(), s(&fifo)];
        if cmd == "extract" {
            args.extend(["-o".to_string(), s(&dir.path().join("x"))]);
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_ghlog"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while child.try_wait().unwrap().is_none() {
            if start.elapsed() > std::time::Duration::from_secs(10) {
                child.kill().unwrap();
                panic!("`ghlog {cmd}` on a FIFO hangs");
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let o = child.wait_with_output().unwrap();
        expect(&o, 1, "pipe (FIFO), not a file");
    }
}

#[test]
fn stale_and_failed_temporary_files_are_removed() {
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 2);
    // A killed extract's leftovers do not make the directory "not empty", and go.
    let x = dir.path().join("x");
    std::fs::create_dir_all(x.join("camera_image_raw")).unwrap();
    std::fs::write(x.join("camera_image_raw/.5.png.4242.tmp"), b"half").unwrap();
    std::fs::write(x.join(".manifest.jsonl.tmp"), b"half").unwrap();
    let o = ghlog(&["extract", &s(&log), "-o", &s(&x)]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(tmp_files(&x).is_empty(), "{:?}", tmp_files(&x));
    // A failed score output leaves nothing behind.
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    image::GrayImage::from_pixel(4, 4, image::Luma([1]))
        .save(gt.join("1.png"))
        .unwrap();
    let csv_dir = dir.path().join("reports");
    std::fs::create_dir_all(&csv_dir).unwrap();
    // The destination is a directory: the rename fails after the temporary file was written.
    std::fs::create_dir_all(csv_dir.join("t.csv")).unwrap();
    std::fs::write(csv_dir.join("t.csv/keep"), b"x").unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("p={}", s(&gt)),
        "--csv",
        &s(&csv_dir.join("t.csv")),
        "--overwrite",
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    assert!(tmp_files(&csv_dir).is_empty(), "{:?}", tmp_files(&csv_dir));
    if !runtime_available() {
        return;
    }
    // A killed pseudolabel's partial output goes with a plain rerun.
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let out = dir.path().join("a.pseudo.mcap");
    let stale = dir
        .path()
        .join(".a.pseudo.mcap.0123456789abcdef.999999.tmp");
    std::fs::write(&stale, vec![0u8; 4096]).unwrap();
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(!stale.exists());
    assert!(
        tmp_files(dir.path()).is_empty(),
        "{:?}",
        tmp_files(dir.path())
    );
}

#[test]
fn messages_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let log = small_log(dir.path(), "a.mcap", 3);
    // An empty time range.
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&dir.path().join("x")),
        "--start",
        "1000",
    ]);
    expect(&o, 1, "no frames between");
    assert!(!stderr(&o).contains("no topics at all"), "{}", stderr(&o));
    // A 0x0 raw frame.
    let raw = dir.path().join("empty.mcap");
    {
        let schema =
            ghlog_mcap::schemas::image_schema(Family::Ros2, ghlog_mcap::image_msg::ImageKind::Raw);
        let mut w = mcap::WriteOptions::new()
            .create(std::io::BufWriter::new(
                std::fs::File::create(&raw).unwrap(),
            ))
            .unwrap();
        let sid = w
            .add_schema(schema.name, schema.encoding, &schema.data)
            .unwrap();
        let ch = w
            .add_channel(sid, "/cam", schema.message_encoding, &Default::default())
            .unwrap();
        let msg = ImageMessage {
            stamp: Stamp { sec: 1, nsec: 0 },
            frame_id: "cam".into(),
            payload: ImagePayload::Raw(ghlog_mcap::image_msg::RawImage {
                width: 0,
                height: 0,
                encoding: "rgb8".into(),
                is_bigendian: false,
                step: 0,
                data: (&[][..]).into(),
            }),
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 5,
                publish_time: 5,
            },
            &encode_image(Family::Ros2, &msg),
        )
        .unwrap();
        w.finish().unwrap();
    }
    let o = ghlog(&["extract", &s(&raw), "-o", &s(&dir.path().join("y"))]);
    expect(&o, 3, "the image is empty (0x0)");
    assert!(
        !stderr(&o).contains("PNG encoding failed"),
        "{}",
        stderr(&o)
    );
    // A summary that does not parse: one plain line, no backtrace, no colour codes.
    let bytes = std::fs::read(&log).unwrap();
    let footer = bytes.len() - 8 - 29;
    let summary_start =
        u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap()) as usize;
    let mut bad = bytes.clone();
    // The first summary record's length field claims 3 bytes (a schema needs more).
    bad[summary_start + 1..summary_start + 9].copy_from_slice(&3u64.to_le_bytes());
    bad[footer + 25..footer + 29].copy_from_slice(&0u32.to_le_bytes());
    let f = dir.path().join("bad-summary.mcap");
    std::fs::write(&f, &bad).unwrap();
    let o = ghlog(&["info", &s(&f)]);
    let err = stderr(&o);
    assert!(!err.contains('\u{1b}'), "{err}");
    assert!(!err.contains("backtrace") && !err.contains(".rs:"), "{err}");
    // `--pred NAME=LOG.mcap` without a topic lists the label topics.
    let gt = dir.path().join("gt");
    std::fs::create_dir_all(&gt).unwrap();
    let o = ghlog(&[
        "score",
        "--gt",
        &s(&gt),
        "--pred",
        &format!("p={}", s(&log)),
    ]);
    expect(&o, 2, ":TOPIC");
    assert!(!stderr(&o).contains("Not a directory"), "{}", stderr(&o));
}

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
    let exports = dir.path().join("ds");
    let export = exports.join("a");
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
        &s(&exports),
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
    let ds = ghlog_train::data::load(
        &cut,
        Some(&classes),
        &Default::default(),
        Default::default(),
    )
    .unwrap();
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
