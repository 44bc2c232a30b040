//! `ghlog segment`: one trained model over a log, through the pseudolabel pipeline (a single
//! source whose classes are the target classes, so its label is the model's argmax).

use ghlog_infer::embedded::{embedded_config, EmbeddedError};
use ghlog_infer::runtime::init_runtime;
use ghlog_pseudolabel::job::PseudolabelSettings;

use crate::cli::SegmentArgs;
use std::path::PathBuf;

use crate::commands::fleet::{run_shard, shard, stem, LogResult};
use crate::commands::pseudolabel::{execute, hint, run_all, with_pipeline};
use crate::{Hinted, Outcome};

pub fn run(args: SegmentArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    execute_args(args, limits).map(|(o, _)| o)
}

/// [`run`], also giving the report of a single log's run (`None` with `--manifest`).
pub fn execute_args(
    args: SegmentArgs,
    limits: ghlog_mcap::limits::Limits,
) -> Result<(Outcome, Option<ghlog_pseudolabel::job::PseudolabelReport>), Hinted> {
    let entries = shard(&args.shard)?;
    if entries.is_some() && (!args.logs.is_empty() || args.out.is_some() || args.export.is_some()) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "with `--manifest`, outputs go to each log's manifest directory: drop the log, `-o` and `--export`"
        )));
    }
    ghlog_infer::embedded::check_model_path(&args.model).map_err(Hinted::from)?;
    init_runtime(args.run.ort_lib.as_deref(), args.run.threads).map_err(|e| {
        Hinted::with_hint(
            e,
            "run `bash scripts/setup.sh` (it installs the onnxruntime wheel into `.ort/`), or pass `--ort-lib PATH` / set `ORT_DYLIB_PATH`",
        )
    })?;
    let config = embedded_config(&args.model).map_err(|e| match e {
        EmbeddedError::Missing(_) => Hinted::with_hint(
            e,
            "`ghlog segment` runs models written by `ghlog train`; for another ONNX model write a models config with one source and run `ghlog pseudolabel --models`",
        ),
        other => other.into(),
    })?;
    let base = with_pipeline(
        PseudolabelSettings {
            topics: args.topics.clone(),
            maps: args.maps,
            export: args.export.clone(),
            config: Some(config),
            label_name: "segmentation".into(),
            ..PseudolabelSettings::new(PathBuf::new(), PathBuf::new(), args.model.clone())
        },
        &args.run,
        limits,
    )?;
    let settings =
        |input: PathBuf, output: PathBuf, overwrite: bool, resume: bool| PseudolabelSettings {
            input,
            output,
            overwrite,
            resume,
            ..base.clone()
        };
    if let Some(entries) = entries {
        // One model for every log: checked once, before any log is touched.
        let mut job = String::new();
        if let Some(first) = entries.first() {
            let s = settings(first.path.clone(), first.output.join("check"), true, true);
            ghlog_pseudolabel::job::check_models(&s).map_err(hint)?;
            job = ghlog_pseudolabel::job::job_digest(&s).map_err(hint)?;
        }
        return run_shard("segment", &job, &entries, |e| {
            let name = format!("{}.segment.mcap", stem(e));
            let s = settings(e.path.clone(), e.output.join(&name), true, true);
            let (outcome, report) = execute(&s, false)?;
            Ok(LogResult {
                warnings: matches!(outcome, Outcome::Warnings),
                report: serde_json::to_value(&report)?,
                outputs: vec![name],
            })
        })
        .map(|o| (o, None));
    }
    let outputs = crate::commands::outputs::plan(
        &args.logs,
        args.out.as_deref(),
        args.export.as_deref(),
        "segment",
    )?;
    let (outcome, mut reports) = run_all(&outputs, args.run.json, |r| {
        Ok(PseudolabelSettings {
            export: r.export.clone(),
            ..settings(
                r.input.clone(),
                r.output.clone(),
                args.run.overwrite,
                args.run.resume,
            )
        })
    })?;
    // One report for one input (what `experiment` reads back).
    let report = (reports.len() == 1).then(|| reports.remove(0));
    Ok((outcome, report))
}
