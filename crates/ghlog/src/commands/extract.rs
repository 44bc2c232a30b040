//! `ghlog extract`.

use std::sync::Arc;

use ghlog_extract::extract::{extract, ExtractError, ExtractSettings, OutputFormat, Progress};

use crate::cli::{ExtractArgs, FormatArg};
use crate::commands::fleet::{run_shard, shard, LogResult};
use crate::{Hinted, Outcome};

fn settings(
    args: &ExtractArgs,
    inputs: Vec<std::path::PathBuf>,
    out: std::path::PathBuf,
    limits: ghlog_mcap::limits::Limits,
) -> Result<ExtractSettings, Hinted> {
    let sel = crate::commands::selection(&args.select);
    Ok(ExtractSettings {
        inputs,
        out,
        topics: args.topics.clone(),
        start: sel.start,
        end: sel.end,
        every: sel.every,
        hz: sel.hz,
        format: match args.format {
            FormatArg::Keep => OutputFormat::Keep,
            FormatArg::Png => OutputFormat::Png,
            FormatArg::Jpeg => OutputFormat::Jpeg,
            FormatArg::Pnm => OutputFormat::Pnm,
        },
        jpeg_quality: args.jpeg_quality,
        overwrite: args.overwrite,
        // Frame threads, one more than FFmpeg's own choice (a core each, and one): decoding is
        // the extraction's work, and while frames are written the extra one keeps the cores
        // busy (docs/benchmarks.md, "Video": 4 against 3 on 2 cores, 69.4 against 66.6 frames/s).
        video_threads: std::thread::available_parallelism().map_or(0, |n| (n.get() + 2).min(16)),
        limits,
    })
}

pub fn run(args: ExtractArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    if let Some(entries) = shard(&args.shard)? {
        if !args.logs.is_empty() || args.out.is_some() {
            return Err(Hinted::usage(anyhow::anyhow!(
                "with `--manifest`, frames go to each log's manifest directory (`frames/`): drop the logs and `-o`"
            )));
        }
        // Everything but the input and output that decides the frames written.
        let probe = settings(&args, Vec::new(), std::path::PathBuf::new(), limits)?;
        let job = ghlog_fleet::settings_digest(&(
            &probe.topics,
            probe.start,
            probe.end,
            probe.every,
            probe.hz,
            probe.format,
            probe.jpeg_quality,
        ));
        return run_shard("extract", &job, &entries, |e| {
            let mut s = settings(&args, vec![e.path.clone()], e.output.join("frames"), limits)?;
            // A killed shard leaves no record; its partial frames are rewritten.
            s.overwrite = true;
            let (outcome, report) = execute(&s, false)?;
            Ok(LogResult {
                warnings: matches!(outcome, Outcome::Warnings),
                report,
                outputs: vec!["frames/manifest.jsonl".into()],
            })
        });
    }
    let settings = settings(
        &args,
        crate::commands::log_files(&args.logs),
        args.out.clone().unwrap_or_default(),
        limits,
    )?;
    execute(&settings, args.json).map(|(o, _)| o)
}

fn execute(settings: &ExtractSettings, json: bool) -> Result<(Outcome, serde_json::Value), Hinted> {
    let progress = Arc::new(Progress::default());
    let meter = crate::progress::Meter::start("extract", progress.clone());
    let result = extract(settings, &progress);
    meter.finish();
    let report = result.map_err(|e| {
        let failure = e.failure();
        match e {
        ExtractError::NotEmpty(_) => {
            Hinted::with_hint(e, "pass `--overwrite` to write into it anyway, or choose another `--out`")
        }
        ExtractError::NoImageTopic { .. } => Hinted::with_hint(
            e,
            "ghlog reads sensor_msgs/Image and CompressedImage (ROS 1 and 2) and foxglove.RawImage and CompressedImage",
        ),
        ExtractError::NoMatch { .. } => Hinted::with_hint(e, "`ghlog info LOG` lists the image topics"),
        other => other.into(),
        }
        .failing(failure)
    })?;

    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    let secs = report.elapsed.as_secs_f64();
    errln!(
        "extracted {} ({:.1} MB) to `{}` in {:.2} s ({:.1} frames/s)",
        crate::commands::count(report.frames(), "frame"),
        report.bytes_written as f64 / 1e6,
        settings.out.display(),
        secs,
        report.frames() as f64 / secs.max(1e-9)
    );
    for (topic, n) in &report.written {
        errln!("  {topic}: {n} frames");
    }
    if report.subsampled > 0 {
        errln!("  {} frames left out by --every/--hz", report.subsampled);
    }
    for t in &report.unreadable_topics {
        errln!("notice: selected topic {t} is not an image topic ghlog reads; skipped");
    }
    for n in &report.notes {
        errln!("note: {n}");
    }
    const SHOWN: usize = 20;
    for w in report.warnings.iter().take(SHOWN) {
        errln!("warning: {w}");
    }
    if report.warnings.len() > SHOWN {
        errln!("warning: ... and {} more", report.warnings.len() - SHOWN);
    }
    let skipped: u64 = report.skipped.values().sum();
    if skipped > 0 {
        errln!(
            "warning: {} could not be decoded (skipped, each named above)",
            crate::commands::count(skipped, "frame")
        );
    }
    Ok((
        if report.warnings.is_empty() {
            Outcome::Ok
        } else {
            Outcome::Warnings
        },
        serde_json::to_value(&report)?,
    ))
}
