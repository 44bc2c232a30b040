//! `ghlog segment`: one trained model over a log, through the pseudolabel pipeline (a single
//! source whose classes are the target classes, so its label is the model's argmax).

use ghlog_fuse::Fusion;
use ghlog_infer::config::ModelsConfig;
use ghlog_infer::runtime::{init_runtime, model_metadata};
use ghlog_pseudolabel::job::PseudolabelSettings;
use ghlog_train::train::MODELS_CONFIG_KEY;

use crate::cli::SegmentArgs;
use std::path::PathBuf;

use crate::commands::fleet::{beside, run_shard, shard, stem, LogResult};
use crate::commands::pseudolabel::{device, execute, family, hint, run_settings};
use crate::{Hinted, Outcome};

pub fn run(args: SegmentArgs) -> Result<Outcome, Hinted> {
    let entries = shard(&args.shard)?;
    if entries.is_some() && (args.log.is_some() || args.out.is_some() || args.export.is_some()) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "with `--manifest`, outputs go to each log's manifest directory: drop the log, `-o` and `--export`"
        )));
    }
    let device = device(args.run.device)?;
    init_runtime(args.run.ort_lib.as_deref(), args.run.threads).map_err(|e| {
        Hinted::with_hint(
            e,
            "run `bash scripts/setup.sh` (it installs the onnxruntime wheel into `.ort/`), or pass `--ort-lib PATH` / set `ORT_DYLIB_PATH`",
        )
    })?;
    let text = model_metadata(&args.model, MODELS_CONFIG_KEY)?.ok_or_else(|| {
        Hinted::with_hint(
            anyhow::anyhow!(
                "`{}` carries no `{MODELS_CONFIG_KEY}` metadata (its input size, normalisation and classes)",
                args.model.display()
            ),
            "`ghlog segment` runs models written by `ghlog train`; for another ONNX model write a models config with one source and run `ghlog pseudolabel --models`",
        )
    })?;
    let mut config: ModelsConfig = serde_json::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "`{}`: metadata `{MODELS_CONFIG_KEY}` is not a models config: {e}",
            args.model.display()
        )
    })?;
    if config.sources.len() != 1 {
        return Err(anyhow::anyhow!(
            "`{}`: metadata `{MODELS_CONFIG_KEY}` must name exactly one source, it names {}",
            args.model.display(),
            config.sources.len()
        )
        .into());
    }
    // The file as given, whatever it was called when it was trained.
    let file = args
        .model
        .file_name()
        .ok_or_else(|| anyhow::anyhow!("`{}` is not a file", args.model.display()))?;
    config.sources[0].model = file.into();
    let settings =
        |input: PathBuf, output: PathBuf, overwrite: bool, resume: bool| PseudolabelSettings {
            input,
            output,
            models: args.model.clone(),
            topics: args.topics.clone(),
            fusion: Fusion::Unanimity,
            min_confidence: None,
            keep_sources: false,
            export: args.export.clone(),
            encoding: args.run.encoding.map(family),
            batch: args.run.batch as usize,
            threads: args.run.threads,
            ort_lib: args.run.ort_lib.clone(),
            device,
            overwrite,
            config: Some(config.clone()),
            label_name: "segmentation".into(),
            resume,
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
        });
    }
    let input = args.log.clone().unwrap_or_default();
    let output = match &args.out {
        Some(o) => o.clone(),
        None => beside(&input, "segment"),
    };
    run_settings(
        &settings(input, output, args.run.overwrite, args.run.resume),
        args.run.json,
    )
}
