//! `ghlog score`.

use ghlog_score::job::{score, FrameSource, ScoreSettings};
use ghlog_score::labels::parse_color_table;
use ghlog_score::report;

use crate::cli::{ScoreArgs, ScoreCommand, ScoreMergeArgs};
use crate::{Hinted, Outcome};

fn settings(args: &ScoreArgs) -> Result<ScoreSettings, Hinted> {
    let mut preds = Vec::new();
    for p in &args.preds {
        let Some((name, path)) = p.split_once('=') else {
            return Err(Hinted::usage(anyhow::anyhow!(
                "`--pred {p}` needs a name: `NAME=DIR`, `NAME=manifest.jsonl` or `NAME=LOG.mcap:TOPIC`"
            )));
        };
        if name.is_empty() || preds.iter().any(|(n, _): &(String, FrameSource)| n == name) {
            return Err(Hinted::usage(anyhow::anyhow!(
                "`--pred {p}`: names must be non-empty and distinct"
            )));
        }
        let src = FrameSource::parse(path);
        if let FrameSource::Mcap { path: log, .. } = &src {
            if !log.exists() {
                return Err(Hinted::usage(anyhow::anyhow!(
                    "`--pred {p}`: `{}` does not exist",
                    log.display()
                )));
            }
        }
        preds.push((name.to_string(), src));
    }
    if args.classes.is_empty() || args.classes.len() > 255 {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`--classes` needs 1 to 255 names"
        )));
    }
    let gt_colors = match &args.gt_colors {
        Some(path) => {
            let text = fs_err::read_to_string(path)?;
            Some(
                parse_color_table(&text)
                    .map_err(|e| anyhow::anyhow!("colour table `{}`: {e}", path.display()))?,
            )
        }
        None => None,
    };
    Ok(ScoreSettings {
        gt: FrameSource::parse(&args.gt.clone().unwrap_or_default().to_string_lossy()),
        preds,
        classes: args.classes.clone(),
        ignore: args.ignore,
        gt_colors,
        strict: args.strict,
        per_frame: args.per_frame,
    })
}

fn write_partial(path: &std::path::Path, p: &ghlog_score::partial::Partial) -> Result<(), Hinted> {
    let tmp = path.with_extension("json.tmp");
    fs_err::write(&tmp, serde_json::to_string_pretty(p)? + "\n")?;
    fs_err::rename(&tmp, path)?;
    Ok(())
}

fn outputs(
    report: &ghlog_score::job::ScoreReport,
    json: bool,
    csv: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
) -> Result<(), Hinted> {
    if json {
        println!("{}", serde_json::to_string_pretty(&report::json(report))?);
    } else {
        print!("{}", report::table(report));
    }
    if let Some(path) = csv {
        let tmp = path.with_extension("csv.tmp");
        fs_err::write(&tmp, report::csv(report))?;
        fs_err::rename(&tmp, path)?;
    }
    if let Some(path) = plot {
        let tmp = path.with_extension("png.tmp");
        ghlog_score::plot::plot(report)
            .save_with_format(&tmp, image::ImageFormat::Png)
            .map_err(|e| anyhow::anyhow!("cannot write plot `{}`: {e}", tmp.display()))?;
        fs_err::rename(&tmp, path)?;
    }
    Ok(())
}

/// `ghlog score merge`.
fn merge(args: &ScoreMergeArgs) -> Result<Outcome, Hinted> {
    let mut parts = Vec::new();
    for p in &args.partials {
        let text = fs_err::read_to_string(p)?;
        let part: ghlog_score::partial::Partial = serde_json::from_str(&text).map_err(|e| {
            Hinted::with_hint(
                anyhow::anyhow!("`{}` is not a score partial: {e}", p.display()),
                "partials are written by `ghlog score ... --partial FILE.json`",
            )
        })?;
        parts.push(part);
    }
    let merged = ghlog_score::partial::merge(&parts)?;
    if let Some(path) = &args.partial {
        write_partial(path, &merged)?;
    }
    let report = ghlog_score::partial::report(&merged);
    outputs(
        &report,
        args.json,
        args.csv.as_deref(),
        args.plot.as_deref(),
    )?;
    eprintln!(
        "merged {} partials: {} frames",
        parts.len(),
        merged
            .predictions
            .iter()
            .map(|p| p.frames)
            .max()
            .unwrap_or(0)
    );
    Ok(Outcome::Ok)
}

pub fn run(args: ScoreArgs) -> Result<Outcome, Hinted> {
    if let Some(ScoreCommand::Merge(m)) = &args.command {
        return merge(m);
    }
    let settings = settings(&args)?;
    let report = score(&settings).map_err(|e| match e {
        ghlog_score::job::ScoreError::SizeMismatch { .. } => {
            Hinted::with_hint(e, "without `--strict` the prediction is resized to the label (nearest)")
        }
        ghlog_score::job::ScoreError::NoOverlap { .. } => Hinted::with_hint(
            e,
            "frames are matched by log time: label files are named `<log_time_ns>.png`, as `ghlog extract` names frames",
        ),
        other => other.into(),
    })?;
    outputs(
        &report,
        args.json,
        args.csv.as_deref(),
        args.plot.as_deref(),
    )?;
    if let Some(path) = &args.partial {
        write_partial(path, &ghlog_score::partial::of_report(&report, args.ignore))?;
    }
    let mut warned = false;
    for p in &report.predictions {
        let list = |v: &[u64]| {
            let shown: Vec<String> = v.iter().take(5).map(u64::to_string).collect();
            format!(
                "{}{}",
                shown.join(", "),
                if v.len() > 5 {
                    format!(", ... ({} in all)", v.len())
                } else {
                    String::new()
                }
            )
        };
        if !p.unmatched_pred.is_empty() {
            eprintln!(
                "warning: `{}`: {} prediction frames have no label: {}",
                p.name,
                p.unmatched_pred.len(),
                list(&p.unmatched_pred)
            );
            warned = true;
        }
        if !p.unmatched_gt.is_empty() {
            eprintln!(
                "warning: `{}`: {} labels have no prediction: {}",
                p.name,
                p.unmatched_gt.len(),
                list(&p.unmatched_gt)
            );
            warned = true;
        }
        if !p.resized.is_empty() {
            eprintln!(
                "warning: `{}`: {} predictions differ in size from their label and were resized (nearest): {}",
                p.name,
                p.resized.len(),
                list(&p.resized)
            );
            warned = true;
        }
    }
    if report.unknown_gt_colors > 0 {
        eprintln!("warning: {} ground-truth pixels have colours missing from the colour table; not scored", report.unknown_gt_colors);
        warned = true;
    }
    Ok(if warned {
        Outcome::Warnings
    } else {
        Outcome::Ok
    })
}
