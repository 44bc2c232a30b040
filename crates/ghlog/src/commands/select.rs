//! `ghlog select`.

use std::sync::Arc;

use ghlog_mcap::progress::Progress;
use ghlog_review::error::ReviewError;
use ghlog_review::select::{run as select, SelectSettings};

use crate::cli::SelectArgs;
use crate::{Hinted, Outcome};

pub fn run(args: SelectArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    if args.count == 0 {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`--count 0` chooses nothing"
        )));
    }
    if !(args.min_gap.is_finite() && args.min_gap >= 0.0) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`--min-gap {}` must be a number of seconds, at least 0",
            args.min_gap
        )));
    }
    // Logs as the user has them: files, bag directories, folders.
    let mut inputs = crate::commands::log_files(&args.logs);
    let mut overwrite = args.overwrite;
    if let Some(models) = &args.models {
        inputs = pseudolabel_first(&args, &inputs, models, limits)?;
        // The directory was new or empty; what is in it now is this run's.
        overwrite = true;
    }
    let settings = SelectSettings {
        inputs,
        output: args.out.clone(),
        count: args.count,
        min_gap_s: args.min_gap,
        weights: args.weights.unwrap_or_default(),
        label: if args.segmentation {
            "segmentation".into()
        } else {
            "pseudolabel".into()
        },
        random: args.random,
        overwrite,
        limits,
    };
    let progress = Arc::new(Progress::default());
    let meter = crate::progress::Meter::start("select", progress.clone());
    let result = select(&settings, &progress);
    meter.finish();
    let report = result.map_err(|e| match e {
        ReviewError::NotEmpty(_) => Hinted::with_hint(
            e,
            "pass `--overwrite` to write into it anyway, or choose another `-o`",
        ),
        ReviewError::Labelled(ghlog_frames::labelled::LabelledError::NoLabels { .. }) => {
            Hinted::with_hint(
                e,
                "`ghlog select` ranks the frames of `ghlog pseudolabel` output logs",
            )
        }
        other => other.into(),
    })?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "chose {} of {} labelled frames into `{}` in {:.2} s",
        report.chosen.len(),
        report.frames,
        settings.output.display(),
        report.elapsed_s
    );
    for c in report.chosen.iter().take(10) {
        errln!(
            "  {:>2}. {} {} at {}: score {:.3}",
            c.rank,
            c.log.display(),
            c.topic,
            crate::commands::seconds(c.log_time_ns),
            c.score
        );
    }
    if report.chosen.len() < settings.count && (report.chosen.len() as u64) < report.frames {
        errln!(
            "notice: only {} frames are at least {} s apart on each camera; lower `--min-gap` for more",
            report.chosen.len(),
            settings.min_gap_s
        );
    }
    if report.chosen.len() > 10 {
        errln!("  ... manifest.jsonl lists all {}", report.chosen.len());
    }
    for m in &report.missing {
        errln!("notice: no {m}");
    }
    for w in &report.warnings {
        errln!("warning: {w}");
    }
    Ok(if report.warnings.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    })
}

/// `--models`: each log pseudo-labelled (sources and maps kept) into `OUT/pseudolabel/`, after
/// the same check of OUT that select makes; returns the pseudo-label logs.
fn pseudolabel_first(
    args: &SelectArgs,
    logs: &[std::path::PathBuf],
    models: &std::path::Path,
    limits: ghlog_mcap::limits::Limits,
) -> Result<Vec<std::path::PathBuf>, Hinted> {
    let holds_files = std::fs::read_dir(&args.out).is_ok_and(|mut rd| rd.next().is_some());
    if holds_files && !args.overwrite {
        return Err(Hinted::with_hint(
            ReviewError::NotEmpty(args.out.clone()),
            "pass `--overwrite` to write into it anyway, or choose another `-o`",
        ));
    }
    let dir = args.out.join("pseudolabel");
    let mut stems = std::collections::HashSet::new();
    let mut out = Vec::new();
    for log in logs {
        let stem = log
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut name = stem.clone();
        let mut n = 1;
        while !stems.insert(name.clone()) {
            n += 1;
            name = format!("{stem}-{n}");
        }
        let output = dir.join(format!("{name}.pseudo.mcap"));
        std::fs::create_dir_all(&dir)?;
        let settings = ghlog_pseudolabel::job::PseudolabelSettings {
            fusion: crate::commands::pseudolabel::fusion(args.fusion),
            keep_sources: true,
            maps: true,
            overwrite: args.overwrite,
            limits,
            ..ghlog_pseudolabel::job::PseudolabelSettings::new(
                log.clone(),
                output.clone(),
                models.to_path_buf(),
            )
        };
        if settings.fusion == ghlog_fuse::Fusion::Weighted {
            return Err(Hinted::usage(anyhow::anyhow!(
                "`--fusion weighted` needs a reliability file: run `ghlog pseudolabel --fusion weighted` first and select from its output"
            )));
        }
        crate::commands::pseudolabel::execute(&settings, false)?;
        out.push(output);
    }
    Ok(out)
}
