//! End-to-end tests of the `ghlog` binary on generated logs: every family and encoding extracts
//! to exactly the pixels or bytes written, and bad input fails clearly with the right exit code.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ghlog_fixtures::{frame, scene, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::{classify, decode_image, Family, ImagePayload};
use image::DynamicImage;

fn ghlog(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .output()
        .expect("run ghlog")
}

fn code(o: &Output) -> i32 {
    o.status.code().unwrap_or(-1)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn manifest(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("manifest.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

const FAMILIES: [Family; 4] = [
    Family::Ros2,
    Family::Ros1,
    Family::FoxgloveProtobuf,
    Family::FoxgloveJson,
];

/// The pixels a lossless extractor must produce for frame `i` of a fixture log.
fn expected_pixels(spec: &LogSpec, i: u32) -> DynamicImage {
    let (bytes, _) = frame(spec, i).unwrap();
    let schema = ghlog_mcap::image_msg::ImageSchema {
        family: spec.family,
        kind: spec.encoding.kind(),
    };
    let msg = decode_image(schema, &bytes).unwrap();
    let (rgb, _) = scene::render(spec.seed, i, spec.width, spec.height);
    let luma = DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
    match (&msg.payload, spec.encoding) {
        // JPEG is lossy: the reference is the payload decoded by an independent decoder run.
        (ImagePayload::Compressed { data, .. }, FrameEncoding::Jpeg) => {
            image::load_from_memory(data).unwrap()
        }
        (_, FrameEncoding::Png | FrameEncoding::Webp) => DynamicImage::ImageRgb8(rgb),
        (_, FrameEncoding::Raw("rgb8" | "bgr8" | "8UC3")) => DynamicImage::ImageRgb8(rgb),
        (ImagePayload::Raw(raw), FrameEncoding::Raw("rgba8" | "bgra8")) => {
            // Alpha is the fixture's per-pixel pattern; colour from the scene.
            let mut out = image::RgbaImage::new(spec.width, spec.height);
            for (x, y, p) in out.enumerate_pixels_mut() {
                let px = &raw.data[(y * raw.step + x * 4) as usize..][..4];
                let [r, g, b] = rgb.get_pixel(x, y).0;
                *p = image::Rgba([r, g, b, px[3]]);
            }
            DynamicImage::ImageRgba8(out)
        }
        (_, FrameEncoding::Raw("mono8" | "8UC1")) => DynamicImage::ImageLuma8(luma),
        (ImagePayload::Raw(raw), FrameEncoding::Raw("mono16" | "16UC1")) => {
            let mut out =
                image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(spec.width, spec.height);
            for (x, y, p) in out.enumerate_pixels_mut() {
                let b = &raw.data[(y * raw.step + x * 2) as usize..][..2];
                let low = b[if raw.is_bigendian { 1 } else { 0 }];
                *p = image::Luma([u16::from(luma.get_pixel(x, y).0[0]) * 256 + u16::from(low)]);
            }
            DynamicImage::ImageLuma16(out)
        }
        other => panic!("no expectation for {:?}", other.1),
    }
}

#[test]
fn every_family_and_encoding_extracts_to_the_exact_pixels() {
    let dir = tempfile::tempdir().unwrap();
    for family in FAMILIES {
        for encoding in FrameEncoding::ALL {
            let spec = LogSpec::new(family, encoding).frames(3).size(40, 30);
            let log = dir
                .path()
                .join(ghlog_fixtures::log_file_name(family, encoding));
            write_log(&log, &spec).unwrap();
            let out = dir
                .path()
                .join(format!("out-{}-{}", family.as_str(), encoding.name()));
            let o = ghlog(&[
                "extract",
                log.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
                "--format",
                "png",
            ]);
            assert_eq!(code(&o), 0, "{family:?} {encoding:?}: {}", stderr(&o));
            let lines = manifest(&out);
            assert_eq!(lines.len(), 3, "{family:?} {encoding:?}");
            for (i, line) in lines.iter().enumerate() {
                let file = out.join(line["file"].as_str().unwrap());
                let got = image::open(&file).unwrap();
                let want = expected_pixels(&spec, i as u32);
                assert_eq!(
                    got.color(),
                    want.color(),
                    "{family:?} {encoding:?} frame {i}"
                );
                assert!(
                    got == want,
                    "{family:?} {encoding:?} frame {i}: pixels differ"
                );
                assert_eq!(line["log_time_ns"].as_u64(), Some(spec.log_time(i as u32)));
                assert_eq!(
                    line["header_stamp_ns"].as_i64(),
                    Some(spec.log_time(i as u32) as i64)
                );
                assert_eq!(line["frame_id"], "camera");
                assert_eq!(
                    (line["width"].as_u64(), line["height"].as_u64()),
                    (Some(40), Some(30))
                );
                assert_eq!(line["encoding"], encoding.name());
            }
        }
    }
}

#[test]
fn keep_writes_compressed_payloads_byte_for_byte() {
    let dir = tempfile::tempdir().unwrap();
    for family in FAMILIES {
        for encoding in [FrameEncoding::Jpeg, FrameEncoding::Png, FrameEncoding::Webp] {
            let spec = LogSpec::new(family, encoding).frames(4).size(40, 30);
            let log = dir
                .path()
                .join(ghlog_fixtures::log_file_name(family, encoding));
            write_log(&log, &spec).unwrap();
            let out = dir
                .path()
                .join(format!("keep-{}-{}", family.as_str(), encoding.name()));
            let o = ghlog(&[
                "extract",
                log.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ]);
            assert_eq!(code(&o), 0, "{}", stderr(&o));
            for (i, line) in manifest(&out).iter().enumerate() {
                let (bytes, _) = frame(&spec, i as u32).unwrap();
                let schema = classify(
                    ghlog_mcap::schemas::image_schema(family, encoding.kind()).message_encoding,
                    ghlog_mcap::schemas::image_schema(family, encoding.kind()).name,
                    ghlog_mcap::schemas::image_schema(family, encoding.kind()).encoding,
                )
                .unwrap();
                let ImagePayload::Compressed { data, .. } =
                    decode_image(schema, &bytes).unwrap().payload
                else {
                    panic!("not compressed")
                };
                let file = line["file"].as_str().unwrap();
                let ext = match encoding {
                    FrameEncoding::Jpeg => ".jpg",
                    FrameEncoding::Png => ".png",
                    _ => ".webp",
                };
                assert!(file.ends_with(ext), "{file}");
                assert_eq!(
                    std::fs::read(out.join(file)).unwrap(),
                    data.to_vec(),
                    "{family:?} {encoding:?}"
                );
            }
        }
    }
}

fn jpeg_log(dir: &Path, frames: u32) -> (PathBuf, LogSpec) {
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
        .frames(frames)
        .size(40, 30);
    let log = dir.join("cam.mcap");
    write_log(&log, &spec).unwrap();
    (log, spec)
}

#[test]
fn time_range_and_subsampling_select_the_right_frames() {
    let dir = tempfile::tempdir().unwrap();
    let (log, spec) = jpeg_log(dir.path(), 30);
    let log = log.to_str().unwrap();
    let times = |out: &Path| -> Vec<u64> {
        manifest(out)
            .iter()
            .map(|l| l["log_time_ns"].as_u64().unwrap())
            .collect()
    };
    let run = |name: &str, extra: &[&str]| -> PathBuf {
        let out = dir.path().join(name);
        let mut args = vec!["extract", log, "-o", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{name}: {}", stderr(&o));
        out
    };
    // 10 Hz: seconds 1.0 .. 1.5 inclusive are frames 10..=15.
    let out = run("range", &["--start", "1.0", "--end", "1.5"]);
    assert_eq!(
        times(&out),
        (10..=15).map(|i| spec.log_time(i)).collect::<Vec<_>>()
    );
    let abs = spec.log_time(27).to_string();
    let out = run("abs", &["--start", &abs]);
    assert_eq!(
        times(&out),
        (27..30).map(|i| spec.log_time(i)).collect::<Vec<_>>()
    );
    let out = run("every", &["--every", "7"]);
    assert_eq!(
        times(&out),
        [0, 7, 14, 21, 28].map(|i| spec.log_time(i)).to_vec()
    );
    let out = run("hz", &["--hz", "2.5"]);
    assert_eq!(
        times(&out),
        [0, 4, 8, 12, 16, 20, 24, 28]
            .map(|i| spec.log_time(i))
            .to_vec()
    );
    let out = run("glob", &["--topic", "/camera/*"]);
    assert_eq!(times(&out).len(), 30);
    // What `ghlog info` prints and what people type: RFC 3339, epoch seconds, units, and
    // offsets back from the end.
    let rfc = ghlog_mcap::time::rfc3339(spec.log_time(20));
    let epoch = format!("{:.1}", spec.log_time(25) as f64 / 1e9);
    let out = run("rfc", &["--start", &rfc, "--end", &epoch]);
    assert_eq!(
        times(&out),
        (20..=25).map(|i| spec.log_time(i)).collect::<Vec<_>>()
    );
    let out = run("units", &["--start", "1500ms", "--end", "-1s"]);
    assert_eq!(
        times(&out),
        (15..=19).map(|i| spec.log_time(i)).collect::<Vec<_>>()
    );
    let out = run("last", &["--start", "-0.25s"]);
    assert_eq!(
        times(&out),
        (27..30).map(|i| spec.log_time(i)).collect::<Vec<_>>()
    );
    // An empty selection says what it asked for and what the log spans, and leaves no
    // manifest behind.
    let empty = dir.path().join("empty");
    let o = ghlog(&[
        "extract",
        log,
        "-o",
        empty.to_str().unwrap(),
        "--start",
        "1h",
    ]);
    assert_eq!(code(&o), 1, "{}", stderr(&o));
    let span = format!(
        "(the logs span {} .. {})",
        ghlog_mcap::time::rfc3339(spec.log_time(0)),
        ghlog_mcap::time::rfc3339(spec.log_time(29))
    );
    assert!(
        stderr(&o).contains("no frames between") && stderr(&o).contains(&span),
        "{}",
        stderr(&o)
    );
    assert!(!empty.join("manifest.jsonl").exists());
    let o = ghlog(&[
        "extract",
        log,
        "-o",
        empty.to_str().unwrap(),
        "--start",
        "soon",
    ]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(stderr(&o).contains("RFC 3339"), "{}", stderr(&o));
}

#[test]
fn a_truncated_log_extracts_what_precedes_the_cut_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Png)
        .frames(40)
        .size(40, 30);
    spec.chunk_size = 16 * 1024;
    let full = dir.path().join("full.mcap");
    write_log(&full, &spec).unwrap();
    let bytes = std::fs::read(&full).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let out = dir.path().join("out");
    let o = ghlog(&[
        "extract",
        cut.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code(&o), 3, "{}", stderr(&o));
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
    let lines = manifest(&out);
    assert!(lines.len() > 10 && lines.len() < 40, "{}", lines.len());
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["log_time_ns"].as_u64(), Some(spec.log_time(i as u32)));
    }
    // The input is never modified.
    assert_eq!(std::fs::read(&cut).unwrap(), &bytes[..bytes.len() * 2 / 3]);
}

#[test]
fn a_bad_frame_is_named_counted_skipped_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(3)
        .size(8, 6);
    let log = dir.path().join("bad.mcap");
    {
        let schema =
            ghlog_mcap::schemas::image_schema(Family::Ros2, ghlog_mcap::image_msg::ImageKind::Raw);
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&log).unwrap(),
        ))
        .unwrap();
        let sid = w
            .add_schema(schema.name, schema.encoding, &schema.data)
            .unwrap();
        let ch = w
            .add_channel(sid, "/cam", "cdr", &Default::default())
            .unwrap();
        for i in 0..3u32 {
            let (mut bytes, _) = frame(&spec, i).unwrap();
            if i == 1 {
                bytes.truncate(bytes.len() - 10); // data shorter than its sequence length
            }
            let t = spec.log_time(i);
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: i,
                    log_time: t,
                    publish_time: t,
                },
                &bytes,
            )
            .unwrap();
        }
        w.finish().unwrap();
    }
    let out = dir.path().join("out");
    let o = ghlog(&[
        "extract",
        log.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(code(&o), 3, "{err}");
    assert!(
        err.contains("/cam")
            && err.contains(&spec.log_time(1).to_string())
            && err.contains("bad.mcap"),
        "{err}"
    );
    assert!(err.contains("1 frame could not be decoded"), "{err}");
    assert_eq!(manifest(&out).len(), 2);
}

#[test]
fn bad_input_fails_with_its_own_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // Missing file.
    let o = ghlog(&["info", &s(&d("nope.mcap"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("cannot open") && stderr(&o).contains("nope.mcap"),
        "{}",
        stderr(&o)
    );
    // Not an MCAP file / bad magic.
    std::fs::write(d("notes.txt"), "hello").unwrap();
    let o = ghlog(&["info", &s(&d("notes.txt"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("is not an MCAP file") && stderr(&o).contains("a text file, not a log"),
        "{}",
        stderr(&o)
    );
    std::fs::write(d("empty.mcap"), "").unwrap();
    let o = ghlog(&["info", &s(&d("empty.mcap"))]);
    assert!(stderr(&o).contains("the file is empty"), "{}", stderr(&o));
    // Other binary bytes are shown as they are.
    std::fs::write(d("blob.mcap"), [0u8, 1, 2, 3, 0xfe, 5, 6, 7, 8]).unwrap();
    let o = ghlog(&["info", &s(&d("blob.mcap"))]);
    assert!(
        stderr(&o).contains("00 01 02 03 fe 05 06 07"),
        "{}",
        stderr(&o)
    );
    // CRC mismatch.
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(4)
        .size(40, 30);
    spec.compression = None;
    write_log(&d("crc.mcap"), &spec).unwrap();
    let mut bytes = std::fs::read(d("crc.mcap")).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x55;
    std::fs::write(d("crc.mcap"), &bytes).unwrap();
    let o = ghlog(&["extract", &s(&d("crc.mcap")), "-o", &s(&d("crc-out"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("crc.mcap") && stderr(&o).contains("CRC"),
        "{}",
        stderr(&o)
    );
    // No image topic: the topics that exist are listed.
    let only_status = d("status.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&only_status).unwrap(),
        ))
        .unwrap();
        let sid = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
            .unwrap();
        let ch = w
            .add_channel(sid, "/robot/status", "cdr", &Default::default())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 1,
                publish_time: 1,
            },
            &[0, 1, 0, 0, 1, 0, 0, 0, 0],
        )
        .unwrap();
        w.finish().unwrap();
    }
    let o = ghlog(&["extract", &s(&only_status), "-o", &s(&d("status-out"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("no image topic found")
            && stderr(&o).contains("/robot/status (std_msgs/msg/String"),
        "{}",
        stderr(&o)
    );
    assert!(
        !d("status-out").exists(),
        "no output directory for a job that did nothing"
    );
    // A topic glob that matches no image topic names the ones there are.
    let (log, _) = jpeg_log(dir.path(), 2);
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&d("glob-out")),
        "--topic",
        "/lidar/*",
    ]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("/camera/image_raw/compressed"),
        "{}",
        stderr(&o)
    );
    // A selected non-image topic is skipped with a notice.
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&d("mixed-out")),
        "--topic",
        "/camera/*",
        "--topic",
        "/robot/*",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("notice: selected topic /robot/status"),
        "{}",
        stderr(&o)
    );
    // Non-empty output directory.
    let o = ghlog(&["extract", &s(&log), "-o", &s(&d("mixed-out"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("is not empty") && stderr(&o).contains("--overwrite"),
        "{}",
        stderr(&o)
    );
    let o = ghlog(&[
        "extract",
        &s(&log),
        "-o",
        &s(&d("mixed-out")),
        "--overwrite",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    // Unwritable output: a path under a regular file.
    let o = ghlog(&["extract", &s(&log), "-o", &s(&d("notes.txt").join("sub"))]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("cannot write") && stderr(&o).contains("notes.txt"),
        "{}",
        stderr(&o)
    );
    // Usage errors exit 2.
    let o = ghlog(&["extract", &s(&log), "-o", &s(&d("u")), "--start", "soon"]);
    assert_eq!(code(&o), 2, "{}", stderr(&o));
}

#[test]
fn bad_sizes_devices_times_and_rates_are_usage_errors_from_the_parser() {
    // Exit 2 before anything is read (the logs, dataset and weights named here do not exist),
    // the message naming the option and what it takes.
    let cases: [(&[&str], &str); 8] = [
        (
            &["extract", "no-such.mcap", "-o", "out", "--start", "12q"],
            "--start <START>",
        ),
        (
            &["pseudolabel", "no-such.mcap", "--end", "tomorrow"],
            "--end <END>",
        ),
        (
            &["extract", "no-such.mcap", "-o", "out", "--hz", "0"],
            "--hz <HZ>",
        ),
        (
            &[
                "experiment",
                "update",
                "--models",
                "m.json",
                "--train",
                "a.mcap",
                "--test",
                "b.mcap",
                "--gt",
                "gt",
                "-o",
                "out",
                "--train-end",
                "zz",
            ],
            "--train-end <T>",
        ),
        (
            &["train", "no-such-ds", "-o", "out", "--input", "480by256"],
            "--input <WxH>",
        ),
        (
            &["train", "no-such-ds", "-o", "out", "--device", "gpu"],
            "--device <DEVICE>",
        ),
        (
            &["train", "no-such-ds", "-o", "out", "--device", "cuda:x"],
            "--device <DEVICE>",
        ),
        (
            &[
                "model",
                "import",
                "w.pth",
                "--arch",
                "espnetv2",
                "--classes",
                "3",
                "--input",
                "512",
                "-o",
                "m.onnx",
            ],
            "--input <WxH>",
        ),
    ];
    for (args, option) in cases {
        let o = ghlog(args);
        assert_eq!(code(&o), 2, "{args:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains("invalid value") && err.contains(option),
            "{args:?}: {err}"
        );
        assert!(
            err.contains("expected a size `WxH`")
                || err.contains("expected `cpu`, `cuda` or `cuda:N`")
                || err.contains("is not a time: seconds from the log start")
                || err.contains("expected a positive rate"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn a_split_bag_directory_reads_as_one_timeline() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    for k in 0..3u64 {
        let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
            .frames(4)
            .size(40, 30);
        spec.start_ns = ghlog_fixtures::START_NS + k * 400_000_000;
        write_log(&bag.join(format!("bag_{k}.mcap")), &spec).unwrap();
    }
    let out = dir.path().join("out");
    let o = ghlog(&[
        "extract",
        bag.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let lines = manifest(&out);
    let times: Vec<u64> = lines
        .iter()
        .map(|l| l["log_time_ns"].as_u64().unwrap())
        .collect();
    assert_eq!(
        times,
        (0..12)
            .map(|i| ghlog_fixtures::START_NS + i * 100_000_000)
            .collect::<Vec<_>>()
    );
    assert!(lines[11]["source"]
        .as_str()
        .unwrap()
        .ends_with("bag_2.mcap"));
    let o = ghlog(&["info", bag.to_str().unwrap(), "--json"]);
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["files"].as_array().unwrap().len(), 3);
    let cam = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "/camera/image_raw/compressed")
        .unwrap();
    assert_eq!(cam["message_count"], 12);
    assert_eq!(cam["image"]["width"], 40);
}

#[test]
fn info_reports_counts_range_and_image_topics() {
    let dir = tempfile::tempdir().unwrap();
    let spec = LogSpec::new(Family::Ros1, FrameEncoding::Raw("bgr8"))
        .frames(10)
        .size(40, 30);
    let log = dir.path().join("r1.mcap");
    write_log(&log, &spec).unwrap();
    let o = ghlog(&["info", log.to_str().unwrap(), "--json"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["message_count"], 12);
    assert_eq!(info["start_ns"].as_u64(), Some(spec.log_time(0)));
    assert_eq!(info["end_ns"].as_u64(), Some(spec.log_time(9)));
    let chans = info["channels"].as_array().unwrap();
    assert_eq!(chans.len(), 2);
    assert_eq!(chans[0]["topic"], "/camera/image_raw");
    assert_eq!(chans[0]["image"]["encoding"], "bgr8");
    assert_eq!(chans[0]["image"]["family"], "ros1");
    assert_eq!(chans[1]["topic"], "/robot/status");
    assert!(chans[1]["image"].is_null());
    let o = ghlog(&["info", log.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("/camera/image_raw  ros1 raw  40x30  bgr8"),
        "{text}"
    );
}

#[test]
fn info_reports_several_recordings_one_by_one_with_a_total() {
    // Two 10 Hz recordings an hour apart: each keeps its own rate and duration (a merged
    // timeline would give 0.01 Hz over an hour), then the total.
    let dir = tempfile::tempdir().unwrap();
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(10)
        .size(16, 12);
    spec.status_topic = false;
    let a = dir.path().join("a.mcap");
    write_log(&a, &spec).unwrap();
    spec.start_ns += 3_600_000_000_000;
    let b = dir.path().join("b.mcap");
    write_log(&b, &spec).unwrap();
    let o = ghlog(&["info", a.to_str().unwrap(), b.to_str().unwrap()]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("recording 1 of 2: ") && text.contains("recording 2 of 2: "),
        "{text}"
    );
    assert_eq!(text.matches("(0.900 s), 10 messages").count(), 2, "{text}");
    assert_eq!(text.matches("10.00 Hz").count(), 2, "{text}");
    assert!(
        text.contains("total    2 recordings, 20 messages, 1.800 s recorded"),
        "{text}"
    );
    let o = ghlog(&["info", a.to_str().unwrap(), b.to_str().unwrap(), "--json"]);
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["total"]["recordings"], 2);
    assert_eq!(info["recordings"][1]["info"]["message_count"], 10);
}

#[test]
fn info_shows_the_header_chunks_rates_and_rfc3339_times() {
    let dir = tempfile::tempdir().unwrap();
    let spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg)
        .frames(10)
        .size(40, 30);
    let log = dir.path().join("r2.mcap");
    write_log(&log, &spec).unwrap();
    let o = ghlog(&["info", log.to_str().unwrap(), "--json"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = &info["files"][0];
    assert_eq!(f["library"], "ghlog-fixtures");
    assert_eq!(f["profile"], "");
    assert!(f["chunks"].as_u64().unwrap() >= 1, "{f}");
    assert_eq!(f["metadata"], 0);
    assert_eq!(f["attachments"], 0);
    let (t0, t9) = (spec.log_time(0), spec.log_time(9));
    assert_eq!(
        info["start"].as_str().unwrap(),
        ghlog_mcap::time::rfc3339(t0)
    );
    assert!(info["end"].as_str().unwrap().ends_with('Z'));
    let rate = info["channels"][0]["rate_hz"].as_f64().unwrap();
    let want = 9.0 / ((t9 - t0) as f64 / 1e9);
    assert!((rate - want).abs() < 1e-9, "{rate} vs {want}");
    let o = ghlog(&["info", log.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("profile (none), library ghlog-fixtures"),
        "{text}"
    );
    assert!(text.contains(&ghlog_mcap::time::rfc3339(t0)), "{text}");
    assert!(text.contains(&format!("{want:.2} Hz")), "{text}");
}

#[test]
fn info_metadata_prints_the_records_indexed_or_scanned() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("meta.mcap");
    let mut w = ghlog_mcap::write::LogWriter::create(&log).unwrap();
    let kv = |pairs: &[(&str, &str)]| {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    };
    w.metadata(
        "ghlog.pseudolabel",
        kv(&[("coverage", "0.5"), ("fusion", "\"unanimity\"")]),
    )
    .unwrap();
    w.metadata("calibration", kv(&[("fx", "500")])).unwrap();
    w.finish().unwrap();
    let o = ghlog(&["info", log.to_str().unwrap(), "--metadata"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("metadata ghlog.pseudolabel") && text.contains("  coverage: 0.5"),
        "{text}"
    );
    assert!(
        text.contains("metadata calibration") && text.contains("  fx: 500"),
        "{text}"
    );
    let o = ghlog(&[
        "info",
        log.to_str().unwrap(),
        "--metadata",
        "calibration",
        "--json",
    ]);
    let records: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(records.as_array().unwrap().len(), 1);
    assert_eq!(records[0]["values"]["fx"], "500");
    let o = ghlog(&["info", log.to_str().unwrap(), "--metadata", "nosuch"]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains(
            "no metadata record named `nosuch` (the log has ghlog.pseudolabel, calibration)"
        ),
        "{}",
        stderr(&o)
    );
    // Without its summary (cut before the footer) the records are found by a scan.
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() - 40]).unwrap();
    let o = ghlog(&[
        "info",
        cut.to_str().unwrap(),
        "--metadata",
        "ghlog.pseudolabel",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("  coverage: 0.5"));
}

#[test]
fn long_commands_print_progress_lines_off_a_terminal_and_none_with_quiet() {
    let dir = tempfile::tempdir().unwrap();
    let (log, _) = jpeg_log(dir.path(), 30);
    let run = |out: &str, quiet: bool| -> String {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_ghlog"));
        cmd.args(["extract", log.to_str().unwrap(), "-o"])
            .arg(dir.path().join(out))
            .args(["--format", "png"])
            .env("GHLOG_PROGRESS_EVERY", "0.000001");
        if quiet {
            cmd.arg("--quiet");
        }
        let o = cmd.output().unwrap();
        assert_eq!(code(&o), 0, "{}", stderr(&o));
        stderr(&o)
    };
    // stderr is a pipe here: plain lines with the count, the total from the summary, the rate.
    let text = run("a", false);
    let line = text
        .lines()
        .find(|l| l.starts_with("extract: ") && l.contains("/30 frames,"))
        .unwrap_or_else(|| panic!("no progress line with the total in {text}"));
    assert!(
        line.contains("frames/s") && line.ends_with(" left"),
        "{line}"
    );
    let text = run("b", true);
    assert!(!text.contains("extract: "), "{text}");
}

#[test]
fn bash_completions_complete_subcommands_and_options() {
    let o = ghlog(&["completions", "bash"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("ghlog.bash");
    std::fs::write(&script, &o.stdout).unwrap();
    // Bash itself runs the completion function, as a shell does on TAB.
    let complete = |words: &[&str]| -> String {
        let words_sh = words
            .iter()
            .map(|w| format!("'{w}'"))
            .collect::<Vec<_>>()
            .join(" ");
        let cur = words.last().unwrap();
        let prev = words[words.len() - 2];
        let sh = format!(
            "source '{}'; COMP_WORDS=({words_sh}); COMP_CWORD={}; _ghlog ghlog '{cur}' '{prev}'; echo \"${{COMPREPLY[@]}}\"",
            script.display(),
            words.len() - 1
        );
        let o = Command::new("bash").args(["-c", &sh]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    };
    assert_eq!(complete(&["ghlog", "pse"]), "pseudolabel");
    assert_eq!(complete(&["ghlog", "train", "ds", "--devi"]), "--device");
    assert!(complete(&["ghlog", "info", "--"]).contains("--metadata"));
    for shell in ["zsh", "fish"] {
        let o = ghlog(&["completions", shell]);
        assert_eq!(code(&o), 0);
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("pseudolabel"),
            "{shell}"
        );
    }
}

/// Every subcommand's `--help` ends with an example, and every `--flag` an example uses is an
/// option of that subcommand (or, in a second command line of the example, of that one).
#[test]
fn every_subcommand_shows_examples_that_use_its_own_options() {
    let commands: [&[&str]; 14] = [
        &["info"],
        &["completions"],
        &["extract"],
        &["score"],
        &["score", "merge"],
        &["pseudolabel"],
        &["model", "import"],
        &["train"],
        &["segment"],
        &["plan"],
        &["select"],
        &["export-labels"],
        &["import-labels"],
        &["layout"],
    ];
    for cmd in commands {
        let mut args = cmd.to_vec();
        args.push("--help");
        let o = ghlog(&args);
        assert_eq!(code(&o), 0, "{cmd:?}");
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        let (_, examples) = help
            .split_once("Example")
            .unwrap_or_else(|| panic!("{cmd:?} --help has no example:\n{help}"));
        let mut checked = 0;
        for line in examples
            .lines()
            .map(str::trim)
            .filter(|l| l.starts_with("ghlog "))
        {
            // The subcommand the example line runs (its first words that are not paths).
            let words: Vec<&str> = line.split_whitespace().skip(1).collect();
            let sub: Vec<&str> = words
                .iter()
                .take_while(|w| w.chars().all(|c| c.is_ascii_lowercase() || c == '-'))
                .take(2)
                .copied()
                .filter(|w| !w.starts_with('-'))
                .collect();
            let mut h = sub.clone();
            h.push("--help");
            let sub_help = String::from_utf8_lossy(&ghlog(&h).stdout).into_owned();
            for flag in words.iter().filter(|w| w.starts_with("--")) {
                assert!(
                    sub_help.contains(&format!("{flag} "))
                        || sub_help.contains(&format!("{flag}\n")),
                    "{cmd:?}: example `{line}` uses {flag}, which `ghlog {}` does not have",
                    sub.join(" ")
                );
                checked += 1;
            }
        }
        assert!(
            checked > 0 || cmd == ["completions"] || cmd == ["layout"],
            "{cmd:?}: no flag checked"
        );
    }
}

#[test]
fn every_command_that_writes_takes_dash_o_as_output_and_the_old_spelling_too() {
    let mut commands = vec![
        vec!["extract"],
        vec!["pseudolabel"],
        vec!["segment"],
        vec!["select"],
        vec!["plan"],
        vec!["export-labels"],
        vec!["import-labels"],
        vec!["layout"],
    ];
    commands.extend([vec!["train"], vec!["model", "import"], vec!["experiment"]]);
    for c in commands {
        let mut args = c.clone();
        args.push("--help");
        let o = ghlog(&args);
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        assert_eq!(code(&o), 0, "{c:?}");
        assert!(help.contains("-o, --output"), "{c:?}: {help}");
        assert!(help.contains("[alias: --out]"), "{c:?}: {help}");
    }
    {
        // `model import` never replaces a file unless told to.
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("m.onnx");
        std::fs::write(&out, b"kept").unwrap();
        let o = ghlog(&[
            "model",
            "import",
            "w.pth",
            "--arch",
            "espnetv2",
            "--classes",
            "3",
            "--input",
            "64x64",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code(&o), 1, "{}", stderr(&o));
        assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
        assert_eq!(std::fs::read(&out).unwrap(), b"kept");
        // One shard flag pair: `experiment` takes `--shard-index` / `--shard-count`.
        let o = ghlog(&["experiment", "--help"]);
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            help.contains("--shard-index <I>") && help.contains("--shard-count <N>"),
            "{help}"
        );
    }
}

#[test]
fn the_readme_is_short_and_says_where_each_source_models_weights_come_from() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        readme.lines().count() <= 160,
        "README has {} lines",
        readme.lines().count()
    );
    assert!(
        !readme.contains("../shared"),
        "the README names the test data folder"
    );
    for (repo, file) in [
        ("sacmehta/EdgeNets", "espnetv2_s_2.0_city_512x256.pth"),
        ("sacmehta/ESPNet", "espnet_p_2_q_8_camvid.pth"),
        (
            "ShigemichiMatsuzaki/MS2PL",
            "espnetv2_camvid_cityscapes_forest_best_iou_no_norm.pth",
        ),
    ] {
        let row = readme
            .lines()
            .find(|l| l.starts_with('|') && l.contains(repo) && l.contains(file))
            .unwrap_or_else(|| panic!("no README row names {repo} and {file}"));
        let sha = row
            .split('`')
            .any(|c| c.len() == 64 && c.chars().all(|h| h.is_ascii_hexdigit()));
        assert!(sha, "no SHA-256 in: {row}");
        assert!(
            readme.contains(&format!("ghlog model import {file}")),
            "no import line for {file}"
        );
    }
    // The import script wants the folder of downloaded weights, and says so.
    let o = Command::new("bash")
        .arg(root.join("scripts/import-real-models.sh"))
        .output()
        .unwrap();
    assert_eq!(code(&o), 2, "{}", stderr(&o));
    assert!(
        stderr(&o).contains("usage: scripts/import-real-models.sh DIR"),
        "{}",
        stderr(&o)
    );
}
