//! `ghlog pseudolabel`.

use ghlog_fuse::Fusion;
use ghlog_infer::runtime::Device;
use ghlog_mcap::image_msg::Family;
use ghlog_pseudolabel::job::{
    run_with_progress as run_job, LabelFormat, PseudolabelError, PseudolabelSettings, ViewFormat,
};

use std::path::PathBuf;

use crate::cli::{
    DeviceArg, EncodingArg, FusionArg, LabelFormatArg, PipelineArgs, PseudolabelArgs,
    ReliabilityMetricArg, ViewFormatArg,
};
use crate::commands::fleet::{run_shard, shard, stem, LogResult};
use crate::{Hinted, Outcome};

pub fn device(arg: DeviceArg) -> Result<Device, Hinted> {
    let device = match arg {
        DeviceArg::Cpu => Device::Cpu,
        DeviceArg::Cuda => Device::Cuda,
    };
    if !device.available() {
        return Err(Hinted::with_hint(
            anyhow::anyhow!("`--device cuda`: this ghlog was built without the CUDA execution provider"),
            "rebuild with `cargo build --release -p ghlog --features cuda` and run it with a CUDA build of libonnxruntime (`--ort-lib`)",
        ));
    }
    Ok(device)
}

/// The `--fusion` strategy.
pub fn fusion(f: FusionArg) -> Fusion {
    match f {
        FusionArg::Unanimity => Fusion::Unanimity,
        FusionArg::Majority => Fusion::Majority,
        FusionArg::Soft => Fusion::Soft,
        FusionArg::Weighted => Fusion::Weighted,
    }
}

/// The `--encoding` family.
pub fn family(e: EncodingArg) -> Family {
    match e {
        EncodingArg::Ros2 => Family::Ros2,
        EncodingArg::Ros1 => Family::Ros1,
        EncodingArg::FoxgloveProtobuf => Family::FoxgloveProtobuf,
        EncodingArg::FoxgloveJson => Family::FoxgloveJson,
    }
}

/// `settings` with what the pipeline options decide (`--encoding`, `--batch`, `--threads`,
/// `--ort-lib`, `--device`, `--overwrite`, `--resume`, the frame selection): the same for
/// `pseudolabel` and `segment`.
pub(crate) fn with_pipeline(
    settings: PseudolabelSettings,
    run: &PipelineArgs,
    limits: ghlog_mcap::limits::Limits,
) -> Result<PseudolabelSettings, Hinted> {
    Ok(PseudolabelSettings {
        encoding: run.encoding.map(family),
        batch: run.batch as usize,
        threads: run.threads,
        ort_lib: run.ort_lib.clone(),
        device: device(run.device)?,
        overwrite: run.overwrite,
        resume: run.resume,
        selection: crate::commands::selection(&run.select),
        label_format: match run.label_format {
            LabelFormatArg::Png => LabelFormat::Png,
            LabelFormatArg::Raw => LabelFormat::Raw,
        },
        view_format: match run.view_format {
            ViewFormatArg::Jpeg => ViewFormat::Jpeg,
            ViewFormatArg::Png => ViewFormat::Png,
            ViewFormatArg::Raw => ViewFormat::Raw,
            ViewFormatArg::None => ViewFormat::None,
        },
        view_quality: run.view_quality,
        limits,
        ..settings
    })
}

pub(crate) fn settings(
    args: &PseudolabelArgs,
    input: PathBuf,
    output: PathBuf,
    limits: ghlog_mcap::limits::Limits,
) -> Result<PseudolabelSettings, Hinted> {
    let settings = PseudolabelSettings {
        topics: args.topics.clone(),
        fusion: fusion(args.fusion),
        reliability: args.reliability.clone(),
        reliability_metric: match args.reliability_metric {
            ReliabilityMetricArg::Precision => ghlog_fuse::ReliabilityMetric::Precision,
            ReliabilityMetricArg::Iou => ghlog_fuse::ReliabilityMetric::Iou,
        },
        min_support: args.min_support,
        min_agreement: args.min_agreement,
        min_confidence: args.min_confidence.clone().unwrap_or_default(),
        keep_sources: args.keep_sources,
        maps: args.maps,
        export: args.export.clone(),
        ..PseudolabelSettings::new(input, output, args.models.clone())
    };
    let settings = with_pipeline(settings, &args.run, limits)?;
    settings.validate().map_err(Hinted::usage)?;
    Ok(settings)
}

pub fn run(args: PseudolabelArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    if let Some(entries) = shard(&args.shard)? {
        if !args.logs.is_empty() || args.out.is_some() || args.export.is_some() {
            return Err(Hinted::usage(anyhow::anyhow!(
                "with `--manifest`, outputs go to each log's manifest directory: drop the log, `-o` and `--export`"
            )));
        }
        // The models are the same for every log: a bad config fails the shard here, once,
        // before any log is touched (exit 1, not a per-log failure).
        let mut job = String::new();
        if let Some(first) = entries.first() {
            let s = settings(
                &args,
                first.path.clone(),
                first.output.join("check"),
                limits,
            )?;
            ghlog_pseudolabel::job::check_models(&s).map_err(hint)?;
            job = ghlog_pseudolabel::job::job_digest(&s).map_err(hint)?;
        }
        return run_shard("pseudolabel", &job, &entries, |e| {
            let name = format!("{}.pseudo.mcap", stem(e));
            let mut s = settings(&args, e.path.clone(), e.output.join(&name), limits)?;
            // A killed shard leaves no record: its log is redone, from the last complete frame.
            s.overwrite = true;
            s.resume = true;
            let (outcome, report) = execute(&s, false)?;
            Ok(LogResult {
                warnings: matches!(outcome, Outcome::Warnings),
                report: serde_json::to_value(&report)?,
                outputs: vec![name],
            })
        });
    }
    let outputs = crate::commands::outputs::plan(
        &args.logs,
        args.out.as_deref(),
        args.export.as_deref(),
        "pseudo",
    )?;
    run_all(&outputs, args.run.json, |r| {
        let mut s = settings(&args, r.input.clone(), r.output.clone(), limits)?;
        s.export = r.export.clone();
        Ok(s)
    })
    .map(|(o, _)| o)
}

/// Runs the job over every input of `outputs` (`settings` of each run), then writes the
/// output bags' descriptions; `--json` prints one report, or an array of them for several.
pub(crate) fn run_all(
    outputs: &crate::commands::outputs::Outputs,
    json: bool,
    settings: impl Fn(&crate::commands::outputs::Run) -> Result<PseudolabelSettings, Hinted>,
) -> Result<(Outcome, Vec<ghlog_pseudolabel::job::PseudolabelReport>), Hinted> {
    let made = crate::commands::outputs::missing_dirs(outputs);
    let run = || -> Result<_, Hinted> {
        crate::commands::outputs::create_dirs(outputs)?;
        let mut outcome = Outcome::Ok;
        let mut reports = Vec::with_capacity(outputs.runs.len());
        for r in &outputs.runs {
            let (o, report) = execute(&settings(r)?, false)?;
            if matches!(o, Outcome::Warnings) {
                outcome = Outcome::Warnings;
            }
            reports.push(report);
        }
        crate::commands::outputs::finish_bags(outputs)?;
        Ok((outcome, reports))
    };
    let (outcome, reports) =
        run().inspect_err(|_| crate::commands::outputs::remove_empty(&made))?;
    if json {
        match reports.as_slice() {
            [one] => outln!("{}", serde_json::to_string_pretty(one)?),
            many => outln!("{}", serde_json::to_string_pretty(many)?),
        }
    }
    Ok((outcome, reports))
}

/// A job's error with the hint that helps with it.
pub fn hint(e: PseudolabelError) -> Hinted {
    use ghlog_mcap::write::WriteError;
    let failure = e.failure();
    let hinted = match e {
        PseudolabelError::Infer(ghlog_infer::runtime::InferError::NoRuntime { .. }) => Hinted::with_hint(
            e,
            "run `bash scripts/setup.sh` (it installs the onnxruntime wheel into `.ort/`), or pass `--ort-lib PATH` / set `ORT_DYLIB_PATH`",
        ),
        PseudolabelError::OutputExists(_) | PseudolabelError::Write(WriteError::Exists(_)) => {
            Hinted::with_hint(e, "pass `--overwrite` to replace it, or choose another `-o`")
        }
        PseudolabelError::ExportNotEmpty(_) => Hinted::with_hint(
            e,
            "choose an empty `--export` directory, or pass `--overwrite` to write into this one",
        ),
        PseudolabelError::NoImageTopic { .. } => Hinted::with_hint(e, "`ghlog info LOG` lists the image topics"),
        other => other.into(),
    };
    hinted.failing(failure)
}

/// What a run did, on stderr (also with `--quiet`, which silences only the progress): frames,
/// time, the topics written per camera, what the coverage is a share of, frames resumed; with
/// `--verbose` the pixel counts.
fn print_summary(report: &ghlog_pseudolabel::job::PseudolabelReport) {
    let frames: u64 = report.frames.values().sum();
    errln!(
        "labelled {frames} frames into `{}` in {:.2} s ({:.1} frames/s; models {:.2} s)",
        report.output.display(),
        report.elapsed_s,
        frames as f64 / report.elapsed_s.max(1e-9),
        report.inference_s,
    );
    if let Some(rate) = report.steady_frames_per_s {
        errln!(
            "  {rate:.1} frames/s once running (start-up and the end left out: the rate on a long log)"
        );
    }
    if !report.skipped.is_empty() {
        errln!(
            "  {} could not be decoded (copied without labels; each named below)",
            crate::commands::count(report.skipped.len() as u64, "frame")
        );
    }
    for t in &report.skipped_topics {
        errln!("  {}: not labelled: {}", t.topic, t.reason);
    }
    for (topic, n) in &report.before_first_keyframe {
        errln!(
            "note: {topic}: the recording starts inside a group of pictures; its first {n} video frames refer to pictures it does not hold (before its first keyframe, or leading pictures of an open one) and have no picture to label"
        );
    }
    if report.resumed_frames > 0 {
        errln!(
            "  {} of them resumed from a killed run's output (not run through the models again), {} inferred",
            report.resumed_frames,
            report.inferred_frames
        );
    }
    if report.unselected_frames > 0 {
        errln!(
            "  {} camera frames outside the selection copied without labels",
            report.unselected_frames
        );
    }
    errln!(
        "  coverage {:.1}%: the share of all pixels of these frames given a target class (`ghlog score`'s coverage is the same share of the hand-labelled pixels only)",
        report.coverage * 100.0
    );
    if let Some(a) = &report.agreement {
        let classes: Vec<String> = a
            .classes
            .iter()
            .filter_map(|c| Some(format!("{} {:.0}%", c.class, c.agreement? * 100.0)))
            .collect();
        errln!(
            "  the sources agree on {:.1}% of the pixels (by class: {})",
            a.overall * 100.0,
            classes.join(", ")
        );
    }
    for (topic, n) in &report.frames {
        let written = report
            .topics_written
            .get(topic)
            .map(|t| t.join(", "))
            .unwrap_or_default();
        errln!("  {topic}: {n} frames -> {written}");
    }
    if crate::progress::verbose() {
        let total: u64 = report.pixel_counts_by_class.values().sum();
        for (class, n) in &report.pixel_counts_by_class {
            errln!(
                "  pixels {class}: {n} ({:.1}%)",
                100.0 * *n as f64 / total.max(1) as f64
            );
        }
    }
}

/// `--verbose`: what the run is about to do.
fn print_settings(settings: &PseudolabelSettings) {
    errln!(
        "{} `{}` -> `{}`",
        if settings.label_name == "segmentation" {
            "segment"
        } else {
            "pseudolabel"
        },
        settings.input.display(),
        settings.output.display()
    );
    if settings.config.is_none() {
        errln!("  models config `{}`", settings.models.display());
    }
    if let Some(c) = &settings.config {
        for s in &c.sources {
            errln!("  model `{}`", s.model.display());
        }
    }
    errln!(
        "  fusion {}, confidence thresholds {}, device {}, ONNX Runtime threads {}, batch {}",
        serde_json::to_value(settings.fusion)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default(),
        settings.min_confidence.to_json(),
        format!("{:?}", settings.device).to_lowercase(),
        if settings.threads == 0 {
            "one per core".to_string()
        } else {
            settings.threads.to_string()
        },
        settings.batch
    );
    errln!(
        "  topics {}, selection {}",
        if settings.topics.is_empty() {
            "every camera".to_string()
        } else {
            settings.topics.join(" ")
        },
        serde_json::to_string(&settings.selection).unwrap_or_default()
    );
}

/// Runs a pseudolabel job (also `ghlog segment`'s), prints its summary and warnings, and gives its
/// report.
pub fn execute(
    settings: &PseudolabelSettings,
    json: bool,
) -> Result<(Outcome, ghlog_pseudolabel::job::PseudolabelReport), Hinted> {
    let progress = std::sync::Arc::new(ghlog_mcap::progress::Progress::default());
    let what = if settings.label_name == "segmentation" {
        "segment"
    } else {
        "pseudolabel"
    };
    if crate::progress::verbose() {
        print_settings(settings);
    }
    let meter = crate::progress::Meter::start(what, progress.clone());
    let result = run_job(settings, &progress);
    meter.finish();
    let report = result.map_err(hint)?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    print_summary(&report);
    let mut warned = false;
    for s in report.skipped.iter().take(20) {
        errln!(
            "warning: `{}` topic `{}` at log time {}: frame skipped: {}",
            settings.input.display(),
            s.topic,
            s.log_time_ns,
            s.reason
        );
        warned = true;
    }
    if report.skipped.len() > 20 {
        errln!(
            "warning: ... and {} more skipped frames",
            report.skipped.len() - 20
        );
    }
    if let Some(reason) = &report.damaged {
        errln!(
            "warning: `{}`: {reason}; read by a linear scan instead",
            settings.input.display()
        );
        warned = true;
    }
    if let Some(at) = report.truncated_at {
        errln!(
            "warning: `{}` is truncated after byte {at}; every complete message before the cut was labelled and copied",
            settings.input.display()
        );
        warned = true;
    }
    if let Some(w) = report.agreement.as_ref().and_then(|a| a.warning()) {
        errln!("warning: `{}`: {w}", settings.input.display());
        warned = true;
    }
    Ok((
        if warned {
            Outcome::Warnings
        } else {
            Outcome::Ok
        },
        report,
    ))
}
