//! Fault injection for the `ghlog` binary's writing commands: a full file system, a read-only
//! output file system, SIGKILL at random points, two writers racing for one output, and outputs
//! that name an input.
//!
//! Proves that a failed write is an error (exit 1, never 3) that names the path and leaves no
//! temporary or partial file; that a killed run never changes its inputs and leaves each output
//! either absent or byte-identical to an uninterrupted run's, and that a plain rerun succeeds and
//! removes what the killed run left; that of two writers on one output exactly one wins and the
//! other fails saying the output exists; and that no command writes over its input or, without
//! `--overwrite`, over an existing file. The file-system tests need root (to mount a tmpfs) and
//! say `SKIPPED` otherwise.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Instant;

use crate::common::{runtime_available, s, workspace};
use ghlog_fixtures::models::write_test_models;
use ghlog_fixtures::{write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;
use sha2::{Digest as _, Sha256};

/// Interrupted runs per command in the kill test.
const KILLS: usize = 5;

fn ghlog() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ghlog"));
    c.current_dir(workspace()).stdin(Stdio::null());
    c
}

fn run(args: &[&str]) -> Output {
    ghlog().args(args).output().unwrap()
}

fn run_owned(args: &[String]) -> Output {
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    run(&refs)
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

fn code(o: &Output) -> Option<i32> {
    o.status.code()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sha256(path: &Path) -> String {
    Sha256::digest(fs::read(path).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn is_tmp(path: &Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with(".tmp"))
}

/// Every file under `dir`, recursively, sorted; nothing if `dir` does not exist.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else {
            continue;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Every file under `dir` (recursively) whose name ends in `.tmp`.
fn tmp_files(dir: &Path) -> Vec<PathBuf> {
    files_under(dir).into_iter().filter(|p| is_tmp(p)).collect()
}

/// The sha256 of every file under `dir`.
fn digests(dir: &Path) -> BTreeMap<PathBuf, String> {
    files_under(dir)
        .into_iter()
        .map(|p| {
            let d = sha256(&p);
            (p, d)
        })
        .collect()
}

/// The final (not temporary) files of an output, by path relative to it: the files under a
/// directory, or the file itself; nothing if it is absent.
fn snapshot(output: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    if output.is_dir() {
        files_under(output)
            .into_iter()
            .filter(|p| !is_tmp(p))
            .map(|p| {
                let bytes = fs::read(&p).unwrap();
                (p.strip_prefix(output).unwrap().to_path_buf(), bytes)
            })
            .collect()
    } else if output.exists() {
        BTreeMap::from([(
            PathBuf::from(output.file_name().unwrap()),
            fs::read(output).unwrap(),
        )])
    } else {
        BTreeMap::new()
    }
}

/// Whether a killed run left its output in place (for a directory: anything but temporary files).
fn left_output(output: &Path) -> bool {
    if output.is_dir() {
        fs::read_dir(output)
            .unwrap()
            .any(|e| !is_tmp(&e.unwrap().path()))
    } else {
        output.exists()
    }
}

fn remove(output: &Path) {
    if output.is_dir() {
        fs::remove_dir_all(output).unwrap();
    } else if output.exists() {
        fs::remove_file(output).unwrap();
    }
}

/// SplitMix64: fixed-seed kill delays without an RNG crate.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A tmpfs mounted on a directory, unmounted when dropped (also when the test fails).
struct Tmpfs {
    dir: PathBuf,
}

impl Tmpfs {
    /// Mounts one (`options` as for `mount -o`); `None` where that is not possible (not root).
    fn mount(dir: &Path, options: &str) -> Option<Self> {
        fs::create_dir_all(dir).unwrap();
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|st| st.success());
        mounted.then(|| Self {
            dir: dir.to_path_buf(),
        })
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let unmounted = Command::new("umount")
            .arg(&self.dir)
            .status()
            .is_ok_and(|st| st.success());
        if !unmounted {
            let _ = Command::new("umount").arg("-l").arg(&self.dir).status();
        }
    }
}

/// What a failed extract left in `out` is whole: every frame decodes, and every manifest line
/// parses and names a file that is there.
fn assert_whole_extract(out: &Path) {
    for f in files_under(out) {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if name.ends_with(".png") {
            assert!(
                image::open(&f).is_ok(),
                "a partial frame was left: {}",
                f.display()
            );
        }
        if name == "manifest.jsonl" {
            for line in fs::read_to_string(&f).unwrap().lines() {
                let v: serde_json::Value = serde_json::from_str(line)
                    .unwrap_or_else(|e| panic!("a partial manifest line was left: {line:?}: {e}"));
                let file = v["file"].as_str().unwrap();
                assert!(
                    out.join(file).is_file(),
                    "the manifest names `{file}`, which is not there"
                );
            }
        }
    }
}

/// A log of 40 frames of 160x120 raw RGB, uncompressed (2.3 MB): far more than 200 KiB.
fn big_log(dir: &Path) -> PathBuf {
    fs::create_dir_all(dir).unwrap();
    let mut spec = LogSpec::new(Family::Ros2, FrameEncoding::Raw("rgb8"))
        .frames(40)
        .size(160, 120);
    spec.compression = None;
    let log = dir.join("big.mcap");
    write_log(&log, &spec).unwrap();
    let size = fs::metadata(&log).unwrap().len();
    assert!(
        size > 2_000_000,
        "the log ({size} bytes) must be far larger than the 200 KiB file system"
    );
    log
}

#[test]
fn a_full_file_system_leaves_no_partial_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let log = big_log(&input);

    let full = dir.path().join("full-extract");
    let Some(mount) = Tmpfs::mount(&full, "size=200k") else {
        eprintln!("SKIPPED: cannot mount tmpfs");
        return;
    };
    let out = full.join("x");
    let o = run(&["extract", &s(&log), "-o", &s(&out), "--format", "png"]);
    let err = stderr(&o);
    assert_eq!(
        code(&o),
        Some(1),
        "a failed write is an error, not a warning: {err}"
    );
    assert!(
        err.contains(&s(&full)) || err.contains("No space"),
        "the error names neither the path nor the cause: {err}"
    );
    assert_eq!(tmp_files(&full), Vec::<PathBuf>::new(), "{err}");
    assert_whole_extract(&out);
    drop(mount);

    if !runtime_available() {
        return;
    }
    let models = write_test_models(&input.join("models")).unwrap();
    let full = dir.path().join("full-pseudolabel");
    let Some(_mount) = Tmpfs::mount(&full, "size=200k") else {
        eprintln!("SKIPPED: cannot mount tmpfs");
        return;
    };
    let out = full.join("out.mcap");
    let o = run(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
    ]);
    let err = stderr(&o);
    assert_eq!(code(&o), Some(1), "{err}");
    assert!(
        err.contains(&s(&full)) || err.contains("No space"),
        "the error names neither the path nor the cause: {err}"
    );
    assert!(!out.exists(), "a partial output was left: {err}");
    assert_eq!(
        files_under(&full),
        Vec::<PathBuf>::new(),
        "files were left on the full file system: {err}"
    );
}

#[test]
fn a_read_only_output_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    fs::create_dir_all(&input).unwrap();
    let log = input.join("run.mcap");
    write_log(
        &log,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(3)
            .size(64, 48),
    )
    .unwrap();
    // As root, permission bits do not stop a write: a read-only mount does.
    let ro = dir.path().join("ro");
    let Some(_mount) = Tmpfs::mount(&ro, "ro") else {
        eprintln!("SKIPPED: cannot mount tmpfs");
        return;
    };
    if fs::write(ro.join("probe"), b"x").is_ok() {
        eprintln!("SKIPPED: a read-only tmpfs took a write");
        return;
    }

    let out = ro.join("x");
    let o = run(&["extract", &s(&log), "-o", &s(&out), "--format", "png"]);
    let err = stderr(&o);
    assert_eq!(code(&o), Some(1), "{err}");
    assert!(
        err.contains(&s(&out)),
        "the error does not name `{}`: {err}",
        out.display()
    );
    assert_eq!(files_under(&ro), Vec::<PathBuf>::new());

    if !runtime_available() {
        return;
    }
    let models = write_test_models(&input.join("models")).unwrap();
    let out = ro.join("out.mcap");
    let o = run(&[
        "pseudolabel",
        &s(&log),
        "--models",
        &s(&models),
        "-o",
        &s(&out),
    ]);
    let err = stderr(&o);
    assert_eq!(code(&o), Some(1), "{err}");
    assert!(
        err.contains(&s(&ro)) && err.contains("out.mcap"),
        "the error does not name `{}`: {err}",
        out.display()
    );
    assert_eq!(files_under(&ro), Vec::<PathBuf>::new());
}

/// A writing command of the kill test.
struct Writer {
    name: &'static str,
    args: Vec<String>,
    /// Its output: a file, or (extract) a directory.
    output: PathBuf,
    /// Whether it takes `--overwrite` to replace an existing output.
    has_overwrite: bool,
}

/// Runs `w` uninterrupted, then [`KILLS`] times killed (SIGKILL) after a random share of the
/// uninterrupted run's duration, each followed by a plain rerun.
fn kill_and_rerun(
    w: &Writer,
    out_dir: &Path,
    inputs_dir: &Path,
    inputs: &BTreeMap<PathBuf, String>,
    rng: &mut SplitMix64,
) {
    // Two uninterrupted runs: the same bytes (else "identical to an uninterrupted run" means
    // nothing), and the warm one's duration bounds the kill delays (the first may be slow
    // loading the binary and libraries).
    let mut reference = BTreeMap::new();
    let mut normal = std::time::Duration::MAX;
    for round in 0..2 {
        remove(&w.output);
        let started = Instant::now();
        let o = run_owned(&w.args);
        normal = normal.min(started.elapsed());
        assert_eq!(code(&o), Some(0), "{}: {}", w.name, stderr(&o));
        let output = snapshot(&w.output);
        assert!(!output.is_empty(), "{}: no output", w.name);
        assert_eq!(tmp_files(out_dir), Vec::<PathBuf>::new(), "{}", w.name);
        if round == 0 {
            reference = output;
        } else {
            assert!(
                output == reference,
                "{}: two uninterrupted runs gave different bytes",
                w.name
            );
        }
    }

    let mut killed = 0;
    for attempt in 0..KILLS {
        remove(&w.output);
        let delay = normal.mul_f64(rng.unit());
        let mut child = ghlog()
            .args(&w.args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(delay);
        let _ = child.kill();
        let status = child.wait().unwrap();
        if status.code().is_none() {
            killed += 1;
        }
        let what = format!(
            "{} killed after {delay:?} (attempt {attempt}; an uninterrupted run takes {normal:?})",
            w.name
        );
        assert_eq!(&digests(inputs_dir), inputs, "{what}: an input changed");
        for (rel, bytes) in snapshot(&w.output) {
            assert!(
                reference.get(&rel) == Some(&bytes),
                "{what}: `{}` is neither absent nor the uninterrupted run's",
                rel.display()
            );
        }
        let mut args = w.args.clone();
        if w.has_overwrite && left_output(&w.output) {
            args.push("--overwrite".into());
        }
        let o = run_owned(&args);
        assert_eq!(
            code(&o),
            Some(0),
            "{what}: the rerun {args:?} failed: {}",
            stderr(&o)
        );
        assert!(
            snapshot(&w.output) == reference,
            "{what}: the rerun's output differs from the uninterrupted run's"
        );
        assert_eq!(
            tmp_files(out_dir),
            Vec::<PathBuf>::new(),
            "{what}: the rerun left temporary files"
        );
    }
    eprintln!(
        "{}: {killed} of {KILLS} runs killed mid-run (an uninterrupted run takes {normal:?})",
        w.name
    );
    // These two run long enough that a kill before their end always lands; plan and score
    // may finish first.
    if matches!(w.name, "extract" | "pseudolabel") {
        assert!(killed > 0, "{}: no run was killed mid-run", w.name);
    }
}

#[test]
fn sigkill_at_random_points_leaves_inputs_intact_and_outputs_complete_or_absent() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let out = dir.path().join("out");
    fs::create_dir_all(&input).unwrap();
    fs::create_dir_all(&out).unwrap();
    let log = input.join("run.mcap");
    let labels = write_log(
        &log,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(24)
            .size(96, 72),
    )
    .unwrap();
    let label_dir = input.join("labels");
    write_labels(&label_dir, &labels).unwrap();
    let frames = out.join("frames");
    let manifest = out.join("manifest.jsonl");
    let csv = out.join("scores.csv");
    let pred = format!("a={}", s(&label_dir));
    let mut writers = vec![
        Writer {
            name: "extract",
            args: strings(&["extract", &s(&log), "-o", &s(&frames), "--format", "png"]),
            output: frames.clone(),
            has_overwrite: true,
        },
        Writer {
            name: "plan",
            args: strings(&[
                "plan",
                &s(&log),
                "-o",
                &s(&manifest),
                "--out-dir",
                &s(&dir.path().join("plan-out")),
            ]),
            output: manifest.clone(),
            has_overwrite: true,
        },
        Writer {
            name: "score",
            args: strings(&[
                "score",
                "--gt",
                &s(&label_dir),
                "--pred",
                &pred,
                "--csv",
                &s(&csv),
            ]),
            output: csv.clone(),
            has_overwrite: true,
        },
    ];
    if runtime_available() {
        let models = write_test_models(&input.join("models")).unwrap();
        let mcap = out.join("out.mcap");
        writers.push(Writer {
            name: "pseudolabel",
            args: strings(&[
                "pseudolabel",
                &s(&log),
                "--models",
                &s(&models),
                "-o",
                &s(&mcap),
            ]),
            output: mcap,
            has_overwrite: true,
        });
    }
    let inputs = digests(&input);
    let mut rng = SplitMix64(0x6b69_6c6c_0000_0005);
    for w in &writers {
        kill_and_rerun(w, &out, &input, &inputs, &mut rng);
    }
}

/// Starts two runs of `args` at once: exactly one succeeds, the other fails saying the output
/// exists, and neither leaves a temporary file in `out_dir`.
fn race(name: &str, args: &[String], out_dir: &Path) {
    let spawn = || {
        ghlog()
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (a, b) = (spawn(), spawn());
    let outputs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
    let codes: Vec<Option<i32>> = outputs.iter().map(code).collect();
    let all = format!(
        "{name}: exits {codes:?}\nfirst: {}\nsecond: {}",
        stderr(&outputs[0]),
        stderr(&outputs[1])
    );
    assert_eq!(
        codes.iter().filter(|c| **c == Some(0)).count(),
        1,
        "exactly one writer wins: {all}"
    );
    let loser = outputs.iter().find(|o| code(o) != Some(0)).unwrap();
    assert_eq!(code(loser), Some(1), "{all}");
    assert!(
        stderr(loser).contains("exists"),
        "the loser must say the output exists: {all}"
    );
    assert_eq!(tmp_files(out_dir), Vec::<PathBuf>::new(), "{all}");
}

/// The lines of a manifest written by `ghlog plan` for the one log `log`.
fn assert_manifest_of(manifest: &Path, log: &Path) {
    let text = fs::read_to_string(manifest).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 1, "{text}");
    let want = s(&fs::canonicalize(log).unwrap());
    assert_eq!(lines[0]["path"].as_str(), Some(want.as_str()), "{text}");
}

#[test]
fn two_writers_on_one_output_one_wins_the_other_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    let out = dir.path().join("out");
    fs::create_dir_all(&input).unwrap();
    fs::create_dir_all(&out).unwrap();
    let log = input.join("run.mcap");
    write_log(
        &log,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(6)
            .size(64, 48),
    )
    .unwrap();

    let manifest = out.join("manifest.jsonl");
    race(
        "plan",
        &strings(&[
            "plan",
            &s(&log),
            "-o",
            &s(&manifest),
            "--out-dir",
            &s(&dir.path().join("plan-out")),
        ]),
        &out,
    );
    assert_manifest_of(&manifest, &log);

    if !runtime_available() {
        return;
    }
    let models = write_test_models(&input.join("models")).unwrap();
    let mcap = out.join("out.mcap");
    race(
        "pseudolabel",
        &strings(&[
            "pseudolabel",
            &s(&log),
            "--models",
            &s(&models),
            "-o",
            &s(&mcap),
        ]),
        &out,
    );
    let o = run(&["info", &s(&mcap)]);
    assert_eq!(
        code(&o),
        Some(0),
        "the winner's output is not whole: {}",
        stderr(&o)
    );
}

#[test]
fn no_command_writes_over_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    write_log(
        &a,
        &LogSpec::new(Family::Ros2, FrameEncoding::Png)
            .frames(3)
            .size(40, 30),
    )
    .unwrap();
    let models = write_test_models(&dir.path().join("models")).unwrap();
    let before = sha256(&a);
    let (a_owned, models_owned) = (s(&a), s(&models));
    let plan_owned = s(&dir.path().join("plan-out"));
    // The same file spelled another way: a check that compares paths unresolved misses it.
    let alias_owned = format!("{}/models/../a.mcap", s(dir.path()));
    let (a_s, models_s) = (a_owned.as_str(), models_owned.as_str());
    let (plan_out, alias) = (plan_owned.as_str(), alias_owned.as_str());
    let have_runtime = runtime_available();

    let refused: [(Vec<&str>, bool); 5] = [
        (vec!["plan", a_s, "-o", a_s, "--out-dir", plan_out], false),
        (
            vec!["plan", a_s, "-o", a_s, "--out-dir", plan_out, "--overwrite"],
            true,
        ),
        (
            vec![
                "plan",
                a_s,
                "-o",
                alias,
                "--out-dir",
                plan_out,
                "--overwrite",
            ],
            true,
        ),
        (
            vec![
                "pseudolabel",
                a_s,
                "--models",
                models_s,
                "-o",
                a_s,
                "--overwrite",
            ],
            have_runtime,
        ),
        (
            vec![
                "pseudolabel",
                a_s,
                "--models",
                models_s,
                "-o",
                alias,
                "--overwrite",
            ],
            have_runtime,
        ),
    ];
    for (args, says_input) in &refused {
        let o = run(args);
        let err = stderr(&o);
        assert!(
            matches!(code(&o), Some(c) if c != 0),
            "{args:?} must fail: {err}"
        );
        if *says_input {
            assert!(err.contains("input"), "{args:?}: {err}");
        }
        assert_eq!(sha256(&a), before, "{args:?} changed the input");
    }
    // A relative `-o` that is the input given by its absolute path.
    let o = ghlog()
        .current_dir(dir.path())
        .args([
            "plan",
            a_s,
            "-o",
            "a.mcap",
            "--out-dir",
            plan_out,
            "--overwrite",
        ])
        .output()
        .unwrap();
    assert!(
        matches!(code(&o), Some(c) if c != 0),
        "a relative -o naming the input must fail: {}",
        stderr(&o)
    );
    assert_eq!(sha256(&a), before);

    // An existing unrelated file: kept without `--overwrite`, replaced with it.
    let existing = dir.path().join("existing.txt");
    fs::write(&existing, "unrelated notes\n").unwrap();
    let existing_owned = s(&existing);
    let existing_s = existing_owned.as_str();
    let o = run(&["plan", a_s, "-o", existing_s, "--out-dir", plan_out]);
    let err = stderr(&o);
    assert!(matches!(code(&o), Some(c) if c != 0), "{err}");
    assert!(err.contains("exists"), "{err}");
    assert_eq!(fs::read_to_string(&existing).unwrap(), "unrelated notes\n");
    let o = run(&[
        "plan",
        a_s,
        "-o",
        existing_s,
        "--out-dir",
        plan_out,
        "--overwrite",
    ]);
    assert_eq!(code(&o), Some(0), "{}", stderr(&o));
    assert_manifest_of(&existing, &a);
    assert_eq!(sha256(&a), before);
    assert_eq!(tmp_files(dir.path()), Vec::<PathBuf>::new());
}
