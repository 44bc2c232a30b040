//! `ghlog score`.

use ghlog_labels::colors::parse_color_table;
use ghlog_mcap::limits::Limits;
use ghlog_score::job::{score, FrameSource, ScoreSettings};
use ghlog_score::report;

use std::path::{Path, PathBuf};

use crate::cli::{ScoreArgs, ScoreCommand, ScoreMergeArgs, ScoreOutputs};
use crate::{Hinted, Outcome};

/// The mono8 label topics of a log (those `ghlog pseudolabel` and `segment` write), for a
/// message that names them.
fn label_topics(log: &Path) -> String {
    let set = match ghlog_mcap::read::LogSet::open(&[log.to_path_buf()]) {
        Ok(s) => s,
        Err(e) => return format!("(cannot read the log: {e})"),
    };
    let mut topics: Vec<String> = set
        .summary_channels()
        .into_iter()
        .map(|(_, c)| c.topic.clone())
        .filter(|t| {
            let last = t.rsplit('/').next().unwrap_or("");
            matches!(last, "pseudolabel" | "segmentation")
                || (t.contains("/source/") && last != "color")
        })
        .collect();
    topics.sort();
    topics.dedup();
    if topics.is_empty() {
        "none found (label topics end in `/pseudolabel` or `/segmentation`)".into()
    } else {
        topics.join(", ")
    }
}

fn settings(args: &ScoreArgs, limits: Limits) -> Result<ScoreSettings, Hinted> {
    if args.classes.is_empty() || args.classes.iter().any(|c| c.trim().is_empty()) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`--classes` needs class names separated by commas (e.g. `plant,artificial_object,ground`), without empty names"
        )));
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = args.classes.iter().find(|c| !seen.insert(c.as_str())) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`--classes` names `{dup}` twice; each id needs its own name"
        )));
    }
    if args.classes.len() > usize::from(args.ignore) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "{} classes need ids up to {}, which reaches the ignore id {} (`--ignore`)",
            args.classes.len(),
            args.classes.len() - 1,
            args.ignore
        )));
    }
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
        let log = std::path::Path::new(path);
        if ghlog_mcap::inputs::is_log_name(log) || ghlog_mcap::bag::is_bag(log) {
            return Err(Hinted::usage(anyhow::anyhow!(
                "`--pred {p}` names a log without a topic: use `{name}={path}:TOPIC`, where TOPIC is one of its label topics: {}",
                label_topics(log)
            )));
        }
        let src = FrameSource::parse(path);
        if let FrameSource::Mcap { path: log, .. } = &src {
            if !log.exists() {
                // A missing input is exit 1, as in every command.
                return Err(
                    anyhow::anyhow!("`--pred {p}`: `{}` does not exist", log.display()).into(),
                );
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
        limits,
    })
}

/// The files a score run writes besides stdout: checked before any scoring (never an input,
/// never an existing file without `--overwrite`), each written atomically.
struct ReportFiles<'a> {
    csv: Option<&'a Path>,
    plot: Option<&'a Path>,
    partial: Option<&'a Path>,
    reliability: Option<&'a Path>,
    overwrite: bool,
}

impl<'a> ReportFiles<'a> {
    fn of(out: &'a ScoreOutputs) -> Self {
        Self {
            csv: out.csv.as_deref(),
            plot: out.plot.as_deref(),
            partial: out.partial.as_deref(),
            reliability: out.reliability_out.as_deref(),
            overwrite: out.overwrite,
        }
    }

    fn check(&self, inputs: &[PathBuf]) -> Result<(), Hinted> {
        for p in [self.csv, self.plot, self.partial, self.reliability]
            .into_iter()
            .flatten()
        {
            ghlog_output::check_dest(p, inputs, self.overwrite)?;
        }
        Ok(())
    }

    fn write(&self, path: &Path, bytes: &[u8]) -> Result<(), Hinted> {
        // What a killed run left for this file goes first.
        ghlog_output::remove_stale(path);
        ghlog_output::write_file(path, bytes, self.overwrite)?;
        Ok(())
    }

    fn write_partial(&self, p: &ghlog_score::partial::Partial) -> Result<(), Hinted> {
        if let Some(path) = self.partial {
            self.write(path, (serde_json::to_string_pretty(p)? + "\n").as_bytes())?;
        }
        Ok(())
    }

    fn outputs(&self, report: &ghlog_score::job::ScoreReport, json: bool) -> Result<(), Hinted> {
        if json {
            outln!("{}", serde_json::to_string_pretty(&report::json(report))?);
        } else {
            out!("{}", report::table(report));
        }
        if let Some(path) = self.csv {
            self.write(path, report::csv(report).as_bytes())?;
        }
        if let Some(path) = self.reliability {
            let r = ghlog_score::reliability::of_report(report);
            self.write(path, (serde_json::to_string_pretty(&r)? + "\n").as_bytes())?;
        }
        if let Some(path) = self.plot {
            let plot = image::DynamicImage::ImageRgb8(ghlog_score::plot::plot(report));
            let png = ghlog_output::png_bytes(&plot)
                .map_err(|e| anyhow::anyhow!("cannot encode plot `{}`: {e}", path.display()))?;
            self.write(path, &png)?;
        }
        Ok(())
    }
}

/// `ghlog score merge`.
fn merge(args: &ScoreMergeArgs) -> Result<Outcome, Hinted> {
    let files = ReportFiles::of(&args.out);
    files.check(&args.partials)?;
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
    let twice = ghlog_score::partial::overlaps(&parts);
    // A partial by its position in the command line, as `overlaps` names them.
    let partial = |k: usize| {
        args.partials
            .get(k)
            .map_or("?".into(), |p| p.display().to_string())
    };
    for o in twice.iter().take(20) {
        errln!(
            "warning: frame at log time {} of `{}` (prediction `{}`) is in partials `{}` and `{}`: it is counted twice",
            o.log_time_ns,
            o.source,
            o.name,
            partial(o.partials.0),
            partial(o.partials.1)
        );
    }
    if twice.len() > 20 {
        errln!(
            "warning: ... and {} more frames counted twice",
            twice.len() - 20
        );
    }
    files.write_partial(&merged)?;
    let report = ghlog_score::partial::report(&merged);
    files.outputs(&report, args.out.json)?;
    errln!(
        "merged {} partials: {} frames",
        parts.len(),
        merged
            .predictions
            .iter()
            .map(|p| p.frames)
            .max()
            .unwrap_or(0)
    );
    Ok(if twice.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    })
}

pub fn run(args: ScoreArgs, limits: Limits) -> Result<Outcome, Hinted> {
    if let Some(ScoreCommand::Merge(m)) = &args.command {
        return merge(m);
    }
    let settings = settings(&args, limits)?;
    let files = ReportFiles::of(&args.out);
    let mut inputs: Vec<PathBuf> = args.gt.iter().cloned().collect();
    inputs.extend(args.preds.iter().map(|p| {
        let path = p.split_once('=').map_or(p.as_str(), |(_, v)| v);
        let path = path
            .rsplit_once(".mcap:")
            .map_or(path.to_string(), |(l, _)| format!("{l}.mcap"));
        PathBuf::from(path)
    }));
    files.check(&inputs)?;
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
    files.outputs(&report, args.out.json)?;
    files.write_partial(&ghlog_score::partial::of_report(&report, args.ignore))?;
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
        // A count of frames and the first of them, under `kind` (note, warning).
        let say = |kind: &str, what: &str, times: &[u64]| {
            if !times.is_empty() {
                errln!(
                    "{kind}: `{}`: {} {what}: {}",
                    p.name,
                    times.len(),
                    list(times)
                );
            }
            !times.is_empty()
        };
        // Sparse hand labels are the normal case: prediction frames without one are left out.
        let unlabelled = format!(
            "prediction frames have no label (scored on the {} labelled ones)",
            p.frames
        );
        say("note", &unlabelled, &p.unmatched_pred);
        warned |= say("warning", "labels have no prediction", &p.unmatched_gt);
        warned |= say(
            "warning",
            "predictions differ in size from their label and were resized (nearest)",
            &p.resized,
        );
    }
    if !report.ignored_files.is_empty() {
        let shown: Vec<String> = report
            .ignored_files
            .iter()
            .take(5)
            .map(|p| format!("`{}`", p.display()))
            .collect();
        errln!(
            "warning: {} PNG files are not named `<log_time_ns>.png` and were not scored: {}{}",
            report.ignored_files.len(),
            shown.join(", "),
            if report.ignored_files.len() > 5 {
                ", ..."
            } else {
                ""
            }
        );
        warned = true;
    }
    if report.unknown_gt_colors > 0 {
        errln!("warning: {} ground-truth pixels have colours missing from the colour table; not scored", report.unknown_gt_colors);
        warned = true;
    }
    Ok(if warned {
        Outcome::Warnings
    } else {
        Outcome::Ok
    })
}
