//! The contract with a distributed engine (Ray, Kubernetes Indexed Jobs, Slurm arrays, AWS
//! Batch): `ghlog plan` writes a manifest of input logs; every per-log command runs the shard
//! `--shard-index I --shard-count N` of it (lines `k` with `k % N == I`), skips logs whose
//! result record says they are done for the same input digest, writes its outputs atomically and
//! one result record per log, and exits with a code the engine can act on.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::anyhow;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::Digest as _;

use ghlog_mcap::write::write_atomic;

use crate::cli::{PlanArgs, ShardArgs};
use crate::{Hinted, Outcome};

/// Exit code of a shard where a log failed in a way worth retrying (I/O, a lost file system,
/// an interrupted write): `EX_TEMPFAIL`.
pub const EXIT_RETRY: u8 = 75;
/// Exit code of a shard where a log is bad input (not MCAP, corrupt, no image topic, changed
/// since the plan): retrying cannot help. `EX_DATAERR`.
pub const EXIT_BAD_INPUT: u8 = 65;

/// One line of a manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Entry {
    /// Position in the manifest (shard `k % N`).
    pub index: usize,
    /// The input log (absolute).
    pub path: PathBuf,
    /// Its size in bytes.
    pub size: u64,
    /// SHA-256 of its content (hex).
    pub sha256: String,
    /// The directory its outputs go to.
    pub output: PathBuf,
}

fn mcap_files(p: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if p.is_dir() {
        let mut children: Vec<PathBuf> = fs_err::read_dir(p)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        children.sort();
        for c in children {
            if c.is_dir() || c.extension().is_some_and(|e| e == "mcap") {
                mcap_files(&c, out)?;
            }
        }
    } else {
        out.push(p.to_path_buf());
    }
    Ok(())
}

fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut f = fs_err::File::open(path)?;
    let mut h = sha2::Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// Whether a file starts with the MCAP magic.
fn is_mcap(path: &Path) -> bool {
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| &head == b"\x89MCAP0\r\n")
}

/// `ghlog plan`.
pub fn plan(args: PlanArgs) -> Result<Outcome, Hinted> {
    let mut files = Vec::new();
    for p in &args.logs {
        if !p.exists() {
            return Err(anyhow!("`{}` does not exist", p.display()).into());
        }
        mcap_files(p, &mut files)?;
    }
    let mut files: Vec<PathBuf> = files
        .into_iter()
        .map(|f| std::fs::canonicalize(&f).map_err(|e| anyhow!("`{}`: {e}", f.display())))
        .collect::<Result<_, _>>()?;
    files.sort();
    files.dedup();
    if files.is_empty() {
        return Err(anyhow!("no `.mcap` file in {:?}", args.logs).into());
    }
    // Before any work: the manifest is never one of the logs (`ghlog plan a.mcap -o a.mcap`,
    // or a shell glob that made a log the `-o`), and never replaces a file unasked.
    ghlog_mcap::output::check_dest(&args.output, &files, args.overwrite)?;
    if is_mcap(&args.output) {
        return Err(anyhow!(
            "`{}` is an MCAP log: ghlog never writes a manifest over a log, even with `--overwrite` (did the shell expand `-o logs/*.mcap`?)",
            args.output.display()
        )
        .into());
    }
    for f in &files {
        ghlog_mcap::require_file(f)?;
    }
    let out_dir = match &args.out_dir {
        Some(d) => {
            fs_err::create_dir_all(d)?;
            std::fs::canonicalize(d)?
        }
        None => std::env::current_dir()?.join("ghlog-out"),
    };
    let digests: Vec<(u64, String)> = files
        .par_iter()
        .map(|f| -> anyhow::Result<(u64, String)> {
            let size = fs_err::metadata(f)?.len();
            Ok((size, sha256_file(f)?))
        })
        .collect::<Result<_, _>>()?;
    let mut lines = String::new();
    let mut used = std::collections::BTreeSet::new();
    for (i, (f, (size, sha))) in files.iter().zip(digests).enumerate() {
        let stem = file_stem(f);
        // The same stem twice (two directories' `run.mcap`) still gets two directories.
        let mut name = format!("{stem}-{}", &sha[..12]);
        if !used.insert(name.clone()) {
            name = format!("{name}-{i}");
            used.insert(name.clone());
        }
        let e = Entry {
            index: i,
            path: f.clone(),
            size,
            sha256: sha,
            output: out_dir.join(name),
        };
        lines.push_str(&serde_json::to_string(&e)?);
        lines.push('\n');
    }
    ghlog_mcap::output::remove_stale(&args.output);
    ghlog_mcap::output::write_file(&args.output, lines.as_bytes(), args.overwrite)?;
    errln!(
        "planned {} logs ({:.1} MB) into `{}`; outputs under `{}`",
        files.len(),
        files
            .iter()
            .filter_map(|f| fs_err::metadata(f).ok())
            .map(|m| m.len())
            .sum::<u64>() as f64
            / 1e6,
        args.output.display(),
        out_dir.display()
    );
    Ok(Outcome::Ok)
}

/// Reads a manifest.
pub fn read_manifest(path: &Path) -> Result<Vec<Entry>, Hinted> {
    let text = fs_err::read_to_string(path)?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str::<Entry>(l).map_err(|e| {
                Hinted::with_hint(
                    anyhow!("manifest `{}` line {}: {e}", path.display(), i + 1),
                    "write manifests with `ghlog plan LOGS... -o manifest.jsonl`",
                )
            })
        })
        .collect()
}

/// The shard index: the flag, else the array index an engine sets.
pub const INDEX_VARS: [&str; 3] = [
    "JOB_COMPLETION_INDEX",
    "SLURM_ARRAY_TASK_ID",
    "AWS_BATCH_JOB_ARRAY_INDEX",
];

/// The entries of this shard.
pub fn shard(args: &ShardArgs) -> Result<Option<Vec<Entry>>, Hinted> {
    let Some(manifest) = &args.manifest else {
        if args.shard_index.is_some() || args.shard_count.is_some() {
            return Err(Hinted::usage(anyhow!(
                "`--shard-index` and `--shard-count` need `--manifest`"
            )));
        }
        return Ok(None);
    };
    let count = args.shard_count.unwrap_or(1);
    if count == 0 {
        return Err(Hinted::usage(anyhow!("`--shard-count` must be at least 1")));
    }
    let index = match args.shard_index {
        Some(i) => i,
        None => {
            let from_env = INDEX_VARS.iter().find_map(|v| {
                std::env::var(v)
                    .ok()
                    .map(|s| (v, s.trim().parse::<usize>().map_err(|_| s)))
            });
            match from_env {
                Some((_, Ok(i))) => i,
                Some((v, Err(s))) => {
                    return Err(Hinted::usage(anyhow!("`{v}={s}` is not a shard index")))
                }
                None if count == 1 => 0,
                None => {
                    return Err(Hinted::usage(anyhow!(
                        "no shard index: pass `--shard-index I` or set one of {}",
                        INDEX_VARS.join(", ")
                    )))
                }
            }
        }
    };
    if index >= count {
        return Err(Hinted::usage(anyhow!(
            "shard index {index} is not below the shard count {count}"
        )));
    }
    let all = read_manifest(manifest)?;
    Ok(Some(
        all.into_iter()
            .filter(|e| e.index % count == index)
            .collect(),
    ))
}

/// How a log failed, for the shard's exit code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Failure {
    /// Retrying can help.
    Retry,
    /// The log is bad.
    BadInput,
    /// Anything else (a wrong models config, a missing runtime): not retried.
    Error,
}

fn classify_read(e: &ghlog_mcap::ReadError) -> Failure {
    use ghlog_mcap::ReadError as R;
    match e {
        R::Open { .. } | R::Io { .. } => Failure::Retry,
        _ => Failure::BadInput,
    }
}

/// Classifies an error by its type.
pub fn classify(e: &anyhow::Error) -> Failure {
    if let Some(e) = e.downcast_ref::<ghlog_pseudolabel::job::PseudolabelError>() {
        use ghlog_pseudolabel::job::PseudolabelError as P;
        return match e {
            P::Read(r) => classify_read(r),
            P::Write(_) | P::Export { .. } => Failure::Retry,
            P::NoImageTopic { .. } => Failure::BadInput,
            P::Infer(ghlog_infer::runtime::InferError::Run { .. }) => Failure::Retry,
            _ => Failure::Error,
        };
    }
    if let Some(e) = e.downcast_ref::<ghlog_extract::extract::ExtractError>() {
        use ghlog_extract::extract::ExtractError as X;
        return match e {
            X::Read(r) => classify_read(r),
            X::Write { .. } => Failure::Retry,
            X::NoImageTopic { .. } | X::NoMatch { .. } => Failure::BadInput,
            _ => Failure::Error,
        };
    }
    if let Some(r) = e.downcast_ref::<ghlog_mcap::ReadError>() {
        return classify_read(r);
    }
    if e.downcast_ref::<std::io::Error>().is_some() {
        return Failure::Retry;
    }
    Failure::Error
}

/// What a per-log run reports for its record.
pub struct LogResult {
    /// Finished with warnings.
    pub warnings: bool,
    /// The command's report (counts, per-class pixels, timings).
    pub report: serde_json::Value,
    /// Files the record vouches for (relative to the entry's output directory).
    pub outputs: Vec<String>,
}

/// A result record, `<output>/<command>.result.json`.
#[derive(Debug, Serialize, Deserialize)]
struct Record {
    command: String,
    log: PathBuf,
    sha256: String,
    /// Digest of the job's settings (models, fusion, options...): a record of another job is
    /// not "done" for this one.
    #[serde(default)]
    job: String,
    status: String,
    #[serde(default)]
    outputs: Vec<String>,
    #[serde(default)]
    elapsed_s: f64,
    #[serde(default)]
    report: serde_json::Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    failure: Option<String>,
}

/// Runs `one` on each entry of the shard that is not done yet, writes a record per log and
/// prints it as a JSON line on stdout, and gives the shard's exit code.
pub fn run_shard(
    command: &str,
    job: &str,
    entries: &[Entry],
    mut one: impl FnMut(&Entry) -> Result<LogResult, Hinted>,
) -> Result<Outcome, Hinted> {
    let (mut retry, mut bad, mut other, mut warned) = (0, 0, 0, false);
    for e in entries {
        fs_err::create_dir_all(&e.output)?;
        let record_path = e.output.join(format!("{command}.result.json"));
        if let Some(done) = fs_err::read_to_string(&record_path)
            .ok()
            .and_then(|t| serde_json::from_str::<Record>(&t).ok())
        {
            let complete = done.status != "failed"
                && done.sha256 == e.sha256
                && done.job == job
                && done.outputs.iter().all(|o| e.output.join(o).exists());
            if complete {
                errln!(
                    "{}: done before (same log and job), skipped",
                    e.path.display()
                );
                outln!(
                    "{}",
                    serde_json::json!({"command": command, "log": e.path, "status": "skipped", "record": record_path})
                );
                warned |= done.status == "warnings";
                continue;
            }
        }
        let started = Instant::now();
        let size = fs_err::metadata(&e.path).map(|m| m.len());
        let result = match size {
            Ok(s) if s != e.size => Err((
                Failure::BadInput,
                format!(
                    "`{}` is {s} bytes, the manifest says {}: the log changed since `ghlog plan`",
                    e.path.display(),
                    e.size
                ),
            )),
            Err(err) => Err((
                Failure::Retry,
                format!("cannot read `{}`: {err}", e.path.display()),
            )),
            Ok(_) => one(e).map_err(|h| {
                let mut msg = h.error.to_string();
                for c in h.error.chain().skip(1) {
                    msg.push_str(&format!(": {c}"));
                }
                (classify(&h.error), msg)
            }),
        };
        let record = match result {
            Ok(r) => {
                warned |= r.warnings;
                Record {
                    command: command.into(),
                    log: e.path.clone(),
                    sha256: e.sha256.clone(),
                    job: job.into(),
                    status: if r.warnings { "warnings" } else { "ok" }.into(),
                    outputs: r.outputs,
                    elapsed_s: started.elapsed().as_secs_f64(),
                    report: r.report,
                    error: None,
                    failure: None,
                }
            }
            Err((class, msg)) => {
                errln!("error: {msg}");
                match class {
                    Failure::Retry => retry += 1,
                    Failure::BadInput => bad += 1,
                    Failure::Error => other += 1,
                }
                Record {
                    command: command.into(),
                    log: e.path.clone(),
                    sha256: e.sha256.clone(),
                    job: job.into(),
                    status: "failed".into(),
                    outputs: Vec::new(),
                    elapsed_s: started.elapsed().as_secs_f64(),
                    report: serde_json::Value::Null,
                    error: Some(msg),
                    failure: serde_json::to_value(class)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from)),
                }
            }
        };
        let text = serde_json::to_string_pretty(&record)? + "\n";
        write_atomic(&record_path, text.as_bytes())?;
        outln!("{}", serde_json::to_string(&record)?);
    }
    Ok(if retry > 0 {
        Outcome::Exit(EXIT_RETRY)
    } else if bad > 0 {
        Outcome::Exit(EXIT_BAD_INPUT)
    } else if other > 0 {
        Outcome::Exit(1)
    } else if warned {
        Outcome::Warnings
    } else {
        Outcome::Ok
    })
}

/// A digest of a job's settings (their `Debug` form and the ghlog version), for
/// [`run_shard`]'s records.
pub fn settings_digest(settings: &impl std::fmt::Debug) -> String {
    let text = format!("{settings:?} {}", env!("CARGO_PKG_VERSION"));
    format!("{:x}", sha2::Sha256::digest(text.as_bytes()))
}

/// The file stem of a log (`log` for a path without one).
pub fn file_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into())
}

/// The file stem of an entry's log.
pub fn stem(e: &Entry) -> String {
    file_stem(&e.path)
}

/// `<input stem>.<suffix>.mcap` beside the input: the default output of a single-log run.
pub fn beside(input: &Path, suffix: &str) -> PathBuf {
    input.with_file_name(format!("{}.{suffix}.mcap", file_stem(input)))
}
