//! Result records (`<output>/<command>.result.json`, `schemas/result-record.schema.json`), the
//! skip-if-done rule, and the loop of a shard over its logs.

use std::path::PathBuf;
use std::time::Instant;

use ghlog_mcap::Failure;
use serde::{Deserialize, Serialize};

use crate::plan::Entry;
use crate::FleetError;

/// What a per-log run reports for its record.
pub struct LogResult {
    /// Finished with warnings.
    pub warnings: bool,
    /// The command's report (counts, per-class pixels, timings).
    pub report: serde_json::Value,
    /// Files the record vouches for (relative to the entry's output directory).
    pub outputs: Vec<String>,
}

/// Why a per-log run failed, as its library error classified itself.
pub struct LogFailure {
    /// Retry, bad input or other.
    pub failure: Failure,
    /// The error with its causes, on one line.
    pub message: String,
}

/// A result record.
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
    failure: Option<Failure>,
}

/// How a shard went: the binary turns it into an exit code (75 retry before 65 bad input
/// before 1, then 3 for warnings).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Summary {
    /// Logs that failed in a way worth retrying.
    pub retry: usize,
    /// Logs that are bad input.
    pub bad_input: usize,
    /// Logs that failed otherwise.
    pub other: usize,
    /// Some log finished with warnings.
    pub warnings: bool,
}

/// A digest of a job's settings (their `Debug` form and the ghlog version), for records.
pub fn settings_digest(settings: &impl std::fmt::Debug) -> String {
    ghlog_output::digest::sha256_hex(
        format!("{settings:?} {}", env!("CARGO_PKG_VERSION")).as_bytes(),
    )
}

/// Runs `one` on each entry that is not done yet (a record of the same log digest and `job`
/// whose outputs are there), writes a record per log, hands each record's JSON line to `emit`
/// (the binary prints it on stdout) and notes to `note` (stderr), and sums the outcomes.
pub fn run_shard(
    command: &str,
    job: &str,
    entries: &[Entry],
    mut one: impl FnMut(&Entry) -> Result<LogResult, LogFailure>,
    mut emit: impl FnMut(&str),
    mut note: impl FnMut(&str),
) -> Result<Summary, FleetError> {
    let mut summary = Summary::default();
    for e in entries {
        fs_err::create_dir_all(&e.output).map_err(|err| FleetError::io(&e.output, err))?;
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
                note(&format!(
                    "{}: done before (same log and job), skipped",
                    e.path.display()
                ));
                emit(
                    &serde_json::json!({"command": command, "log": e.path, "status": "skipped", "record": record_path})
                        .to_string(),
                );
                summary.warnings |= done.status == "warnings";
                continue;
            }
        }
        let started = Instant::now();
        let result = match fs_err::metadata(&e.path).map(|m| m.len()) {
            Ok(s) if s != e.size => Err(LogFailure {
                failure: Failure::BadInput,
                message: format!(
                    "`{}` is {s} bytes, the manifest says {}: the log changed since `ghlog plan`",
                    e.path.display(),
                    e.size
                ),
            }),
            Err(err) => Err(LogFailure {
                failure: Failure::Retry,
                message: format!("cannot read `{}`: {err}", e.path.display()),
            }),
            Ok(_) => one(e),
        };
        let record = match result {
            Ok(r) => {
                summary.warnings |= r.warnings;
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
            Err(f) => {
                note(&format!("error: {}", f.message));
                match f.failure {
                    Failure::Retry => summary.retry += 1,
                    Failure::BadInput => summary.bad_input += 1,
                    Failure::Error => summary.other += 1,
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
                    error: Some(f.message),
                    failure: Some(f.failure),
                }
            }
        };
        let text = serde_json::to_string_pretty(&record)
            .map_err(|err| FleetError::io(&record_path, err.into()))?
            + "\n";
        ghlog_output::write_file(&record_path, text.as_bytes(), true)?;
        emit(
            &serde_json::to_string(&record)
                .map_err(|err| FleetError::io(&record_path, err.into()))?,
        );
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn entry(dir: &std::path::Path) -> Entry {
        let log = dir.join("a.mcap");
        std::fs::write(&log, b"log bytes").unwrap();
        Entry {
            index: 0,
            path: log,
            size: 9,
            sha256: "0".repeat(64),
            output: dir.join("out"),
        }
    }

    fn ok(_: &Entry) -> Result<LogResult, LogFailure> {
        Ok(LogResult {
            warnings: false,
            report: serde_json::Value::Null,
            outputs: vec![],
        })
    }

    #[test]
    fn a_log_done_by_the_same_job_is_skipped_and_another_job_redoes_it() {
        let d = tempfile::tempdir().unwrap();
        let e = [entry(d.path())];
        let runs = std::cell::Cell::new(0);
        let count = |x: &Entry| {
            runs.set(runs.get() + 1);
            ok(x)
        };
        run_shard("extract", "job-a", &e, count, |_| {}, |_| {}).unwrap();
        run_shard("extract", "job-a", &e, count, |_| {}, |_| {}).unwrap();
        assert_eq!(runs.get(), 1, "the same job is done");
        run_shard("extract", "job-b", &e, count, |_| {}, |_| {}).unwrap();
        assert_eq!(runs.get(), 2, "another job redoes the log");
    }

    #[test]
    fn failures_are_counted_by_their_class_and_recorded() {
        let d = tempfile::tempdir().unwrap();
        let e = [entry(d.path())];
        let s = run_shard(
            "pseudolabel",
            "j",
            &e,
            |_| {
                Err(LogFailure {
                    failure: Failure::BadInput,
                    message: "corrupt".into(),
                })
            },
            |_| {},
            |_| {},
        )
        .unwrap();
        assert_eq!(
            s,
            Summary {
                bad_input: 1,
                ..Summary::default()
            }
        );
        let rec: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.path().join("out/pseudolabel.result.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(rec["failure"], "bad-input");
        assert_eq!(rec["status"], "failed");
    }
}
