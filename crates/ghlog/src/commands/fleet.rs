//! The binary's side of the fleet contract (`ghlog-fleet`): `ghlog plan`, the shard options,
//! and the per-log loop with records printed on stdout.

pub use ghlog_fleet::LogResult;
use ghlog_fleet::{Entry, FleetError, LogFailure};

use crate::cli::{PlanArgs, ShardArgs};
use crate::{Hinted, Outcome};

fn fleet_err(e: FleetError) -> Hinted {
    match e {
        FleetError::Usage(_) => Hinted::usage(e),
        FleetError::BadManifest { .. } => Hinted::with_hint(
            e,
            "write manifests with `ghlog plan LOGS... -o manifest.jsonl`",
        ),
        FleetError::Output(ghlog_output::OutputError::Exists(_)) => Hinted::with_hint(
            e,
            "pass `--overwrite` to replace it, or choose another `-o`",
        ),
        other => other.into(),
    }
}

/// `ghlog plan`.
pub fn plan(args: PlanArgs) -> Result<Outcome, Hinted> {
    let out_dir = match &args.out_dir {
        Some(d) => {
            fs_err::create_dir_all(d)?;
            std::fs::canonicalize(d)?
        }
        None => std::env::current_dir()?.join("ghlog-out"),
    };
    let entries = ghlog_fleet::plan(&args.logs, &out_dir).map_err(fleet_err)?;
    ghlog_fleet::plan::write_manifest(&args.output, &entries, args.overwrite).map_err(fleet_err)?;
    if args.json {
        let report = serde_json::json!({
            "manifest": args.output,
            "out_dir": out_dir,
            "logs": entries.len(),
            "bytes": entries.iter().map(|e| e.size).sum::<u64>(),
        });
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "planned {} logs ({:.1} MB) into `{}`; outputs under `{}`",
        entries.len(),
        entries.iter().map(|e| e.size).sum::<u64>() as f64 / 1e6,
        args.output.display(),
        out_dir.display()
    );
    Ok(Outcome::Ok)
}

/// The entries of this shard, or `None` without `--manifest`.
pub fn shard(args: &ShardArgs) -> Result<Option<Vec<Entry>>, Hinted> {
    let Some(manifest) = &args.manifest else {
        if args.shard_index.is_some() || args.shard_count.is_some() {
            return Err(Hinted::usage(anyhow::anyhow!(
                "`--shard-index` and `--shard-count` need `--manifest`"
            )));
        }
        return Ok(None);
    };
    ghlog_fleet::shard::select(manifest, args.shard_index, args.shard_count)
        .map(Some)
        .map_err(fleet_err)
}

/// Runs `one` on each entry of the shard not done yet, printing each record as a JSON line on
/// stdout.
pub fn run_shard(
    command: &str,
    job: &str,
    entries: &[Entry],
    mut one: impl FnMut(&Entry) -> Result<LogResult, Hinted>,
) -> Result<Outcome, Hinted> {
    let summary = ghlog_fleet::run_shard(
        command,
        job,
        entries,
        |e| {
            one(e).map_err(|h| LogFailure {
                failure: h.failure(),
                message: h.one_line(),
            })
        },
        |line| outln!("{line}"),
        |note| errln!("{note}"),
    )
    .map_err(fleet_err)?;
    Ok(Outcome::Shard(summary))
}

/// The file stem of an entry's log.
pub fn stem(e: &Entry) -> String {
    ghlog_fleet::plan::file_stem(&e.path)
}
