//! Helpers shared by the end-to-end tests of the `ghlog` binary.

use std::path::{Path, PathBuf};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// Whether the ONNX Runtime library is there; without it the test skips, saying so, unless
/// `GHLOG_REQUIRE_INTEROP=1` (as `scripts/test.sh` sets), where that is a failure.
pub fn runtime_available() -> bool {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(ghlog_infer::runtime::WHEEL_LIB));
    if lib.is_file() {
        return true;
    }
    assert!(
        std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
        "no ONNX Runtime at {}",
        lib.display()
    );
    eprintln!(
        "SKIPPED: no ONNX Runtime at {} (run scripts/setup.sh)",
        lib.display()
    );
    false
}

/// The interpreter of a Python environment of the workspace (`.venv`, `.venv-labelstudio`, ...)
/// when it imports `module`; without it `None` (the test skips, saying so), unless
/// `GHLOG_REQUIRE_INTEROP=1`, where that is a failure.
pub fn tool_python(venv: &str, module: &str) -> Option<PathBuf> {
    let p = workspace().join(venv).join("bin/python");
    let ok = std::process::Command::new(&p)
        .args(["-c", &format!("import {module}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(p);
    }
    assert!(
        std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
        "GHLOG_REQUIRE_INTEROP=1 but `{venv}` has no `{module}`; run scripts/setup.sh"
    );
    eprintln!("SKIPPED: no `{module}` in `{venv}` (run scripts/setup.sh)");
    None
}

/// The class ids of a label PNG (grey or palette: the pixel values, not the colours), as a
/// grey image.
pub fn label_png(path: &Path) -> image::GrayImage {
    let bytes = std::fs::read(path).unwrap();
    let m = ghlog_labels::png::decode_ids(&bytes, u64::MAX).unwrap();
    image::GrayImage::from_raw(m.width, m.height, m.ids).unwrap()
}

/// A path as a string argument.
/// The one export that `--export dir` of one log wrote: `dir/<log stem>/`, the layout for every
/// input.
pub fn only_export(dir: &Path, stem: &str) -> PathBuf {
    let found = ghlog_labels::dataset::exports_in(dir);
    assert_eq!(
        found,
        vec![dir.join(stem)],
        "the exports in {}",
        dir.display()
    );
    dir.join(stem)
}

pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// Runs `ghlog` with arguments from the workspace root and waits for it.
pub fn ghlog(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .current_dir(workspace())
        .output()
        .unwrap()
}

/// [`ghlog`], which must succeed (exit 0; its standard error in the failure).
pub fn ghlog_ok(args: &[&str]) -> std::process::Output {
    let out = ghlog(args);
    assert_eq!(
        out.status.code(),
        Some(0),
        "ghlog {args:?}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A finished process's exit code (-1 for a signal).
pub fn code(o: &std::process::Output) -> i32 {
    o.status.code().unwrap_or(-1)
}

/// A finished process's stderr as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every file under `dir`, recursively (empty when it does not exist).
pub fn walk(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The `.tmp` files under `dir`.
pub fn tmp_files(dir: &Path) -> Vec<PathBuf> {
    walk(dir)
        .into_iter()
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect()
}

/// Asserts a finished run's exit code and that its stderr says `needle`.
pub fn expect(o: &std::process::Output, want: i32, needle: &str) {
    let err = stderr(o);
    assert_eq!(code(o), want, "{err}");
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
}

/// Runs ghlog with `args` (in the workspace, its output discarded) and kills it once a
/// temporary file of its output (`.<name>.*.tmp` in `dir`) holds at least `bytes` (a killed run
/// with that much written), failing the test when that does not happen within a minute or the
/// run finishes first.
pub fn kill_once_written<S: AsRef<std::ffi::OsStr>>(
    args: &[S],
    dir: &Path,
    name: &str,
    bytes: u64,
) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ghlog"))
        .args(args)
        .current_dir(workspace())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let prefix = format!(".{name}.");
    let written = || {
        std::fs::read_dir(dir).unwrap().flatten().any(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            n.starts_with(&prefix)
                && n.ends_with(".tmp")
                && e.metadata().is_ok_and(|m| m.len() >= bytes)
        })
    };
    let start = std::time::Instant::now();
    while !written() && start.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    assert!(
        written(),
        "the run wrote {bytes} bytes of `{name}` within 60 s"
    );
    assert!(
        child.try_wait().unwrap().is_none(),
        "the run finished before it could be killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

/// Per topic: log time -> (width, height, pixels).
pub type RawTopics =
    std::collections::BTreeMap<String, std::collections::BTreeMap<u64, (u32, u32, Vec<u8>)>>;

/// The raw image topics of a log and the label topics ghlog writes (compressed ones decoded):
/// per topic, per log time, the image's size and its pixels (rows without padding).
pub fn raw_topics(path: &Path) -> RawTopics {
    let set = ghlog_mcap::read::LogSet::open(&[path.to_path_buf()]).unwrap();
    let mut out: RawTopics = std::collections::BTreeMap::new();
    for ev in set.read(&ghlog_mcap::read::ReadFilter::default()).unwrap() {
        let ghlog_mcap::read::ReadEvent::Message(m) = ev.unwrap() else {
            continue;
        };
        let Some(s) = m.channel.schema.as_ref() else {
            continue;
        };
        let Some(schema) =
            ghlog_mcap::image_msg::classify(&m.channel.message_encoding, &s.name, &s.encoding)
        else {
            continue;
        };
        // The camera frames of a deliberately broken log do not decode: they are not labels.
        let Ok(msg) = ghlog_mcap::image_msg::decode_image(schema, &m.data) else {
            continue;
        };
        // Label images and views ghlog writes compressed (PNG ids, JPEG views): their pixels.
        if let ghlog_mcap::image_msg::ImagePayload::Compressed { .. } = &msg.payload {
            if ghlog_labels::topic::is_label_topic(&m.channel.topic) {
                let img =
                    ghlog_frames::decode_payload(&msg.payload, ghlog_frames::Limits::default())
                        .unwrap();
                let (w, h) = (img.width(), img.height());
                let px = match img.color() {
                    image::ColorType::L8 => img.into_luma8().into_raw(),
                    _ => img.into_rgb8().into_raw(),
                };
                out.entry(m.channel.topic.clone())
                    .or_default()
                    .insert(m.log_time, (w, h, px));
            }
            continue;
        }
        if let ghlog_mcap::image_msg::ImagePayload::Raw(raw) = msg.payload {
            let bpp = if raw.encoding == "rgb8" { 3 } else { 1 };
            let mut px = Vec::new();
            for y in 0..raw.height as usize {
                px.extend_from_slice(
                    &raw.data[y * raw.step as usize..][..raw.width as usize * bpp],
                );
            }
            out.entry(m.channel.topic.clone())
                .or_default()
                .insert(m.log_time, (raw.width, raw.height, px));
        }
    }
    out
}

/// `DIR/<name>.mcap` (`frames` frames of 96x72 raw RGB, 10 a second) pseudo-labelled by the
/// test models into `DIR/<name>.pseudo.mcap` (majority fusion, sources and maps kept, PNG
/// views).
pub fn labelled(dir: &Path, name: &str, frames: u32, seed: u64) -> PathBuf {
    let models = ghlog_fixtures::models::write_test_models(&dir.join("models")).unwrap();
    let log = dir.join(format!("{name}.mcap"));
    let mut spec = ghlog_fixtures::LogSpec::new(
        ghlog_mcap::image_msg::Family::Ros2,
        ghlog_fixtures::FrameEncoding::Raw("rgb8"),
    )
    .frames(frames)
    .size(96, 72);
    spec.seed = seed;
    ghlog_fixtures::write_log(&log, &spec).unwrap();
    let out = dir.join(format!("{name}.pseudo.mcap"));
    let o = ghlog(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
        "--fusion",
        "majority",
        "--keep-sources",
        "--maps",
        // Lossless views: tests compare their pixels.
        "--view-format",
        "png",
    ]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    out
}

/// Fresh ESPNetv2 weights (3 classes) at `scale` under `seed`, as safetensors, as `ghlog train
/// --init` reads them.
pub fn fresh_weights(path: &Path, scale: f32, seed: u64) {
    let opts = ghlog_train::train::TrainOptions {
        scale,
        seed,
        ..Default::default()
    };
    let (start, _) = ghlog_train::train::initial_state(&opts, 3).unwrap();
    std::fs::write(
        path,
        ghlog_nets::weights::safetensors_bytes(&start.weights).unwrap(),
    )
    .unwrap();
}

/// Every file under `p` (or `p` itself when it is a file), sorted, with its SHA-256: what a
/// test compares to see that an input was left as it was.
pub fn digests(p: &Path) -> Vec<(PathBuf, String)> {
    let mut files = if p.is_dir() {
        walk(p)
    } else {
        vec![p.to_path_buf()]
    };
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let d = ghlog_output::digest::sha256_file(&f).unwrap();
            (f, d)
        })
        .collect()
}
