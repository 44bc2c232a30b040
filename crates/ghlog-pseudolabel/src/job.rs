//! The pseudo-labelling job: everything checked before a frame is read, then the threads of
//! the pipeline wired together (`stages` decode and infer, `post` fuses, `writer` copies and
//! writes labels), then the provenance record and the export manifest.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

use ghlog_infer::config::ModelsConfig;
use ghlog_infer::runtime::{init_runtime, SourceModel};
use ghlog_mcap::image_msg::Family;
use ghlog_mcap::progress::Progress;
use ghlog_mcap::read::RecordReader;
use ghlog_mcap::write::LogWriter;
use ghlog_mcap::ReadError;
use ghlog_output::digest::sha256_file;

pub use crate::error::PseudolabelError;
pub use crate::report::{ClassSurvival, PseudolabelReport, SkippedFrame};
pub use crate::resume::job_digest;
pub use crate::settings::{
    BadMinConfidence, LabelFormat, MinConfidence, PseudolabelSettings, ViewFormat,
    VIEW_JPEG_QUALITY,
};
pub use ghlog_labels::topic::label_base;

use crate::export::write_export_manifest;
use crate::messages::{Inferred, Prepared, ToDecode};
use crate::post::{postprocess, FuseSettings, Labels};
use crate::resume::{job_tag, load_partial, Partial};
use crate::stages::{decode_stage, infer_stage, yield_to_models};
use crate::writer::{copy_and_label, LabelWriter, IN_FLIGHT};

/// The channel ids and topics the input's summary names, if it has one.
/// The input's channel ids and topics (from its summary, when it has one) and its profile.
fn input_channels(input: &Path) -> (Vec<u16>, Vec<String>, String) {
    let Ok(f) = ghlog_mcap::read::LogFile::open(input) else {
        return Default::default();
    };
    let (ids, topics) = f
        .summary()
        .map(|s| {
            (
                s.channels.keys().copied().collect(),
                s.channels.values().map(|c| c.topic.clone()).collect(),
            )
        })
        .unwrap_or_default();
    (ids, topics, f.profile().to_string())
}

/// Checks the models config and every model (files, shapes, the runtime) without reading a
/// log: what a sharded run checks once before its first log, so a bad config fails the shard
/// (exit 1) instead of failing every log.
pub fn check_models(settings: &PseudolabelSettings) -> Result<(), PseudolabelError> {
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let sources = config.validate(base)?;
    init_runtime(settings.ort_lib.as_deref(), settings.threads)?;
    for s in sources {
        SourceModel::load_on(s, settings.device)?;
    }
    Ok(())
}

/// Runs the job.
pub fn run(settings: &PseudolabelSettings) -> Result<PseudolabelReport, PseudolabelError> {
    run_with_progress(settings, &Progress::default())
}

/// [`run`], counting the frames labelled into `progress` (and the frames expected, when the
/// input's summary tells).
pub fn run_with_progress(
    settings: &PseudolabelSettings,
    progress: &Progress,
) -> Result<PseudolabelReport, PseudolabelError> {
    let started = Instant::now();
    // Everything that can be checked before a frame is read, is.
    settings.validate()?;
    let globs: Vec<globset::GlobMatcher> = settings
        .topics
        .iter()
        .map(|p| {
            globset::Glob::new(p)
                .map(|g| g.compile_matcher())
                .map_err(|_| PseudolabelError::BadGlob(p.clone()))
        })
        .collect::<Result<_, _>>()?;
    // The cameras first: decided from the log alone, before the models are looked at.
    let set = ghlog_mcap::read::LogSet::open(std::slice::from_ref(&settings.input))?;
    let cameras = crate::cameras::choose(&set, &globs)?;
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let sources = config.validate(base)?;
    let how = FuseSettings {
        fusion: settings.fusion,
        thresholds: settings
            .min_confidence
            .per_class(&config.target_classes)
            .map_err(|class| PseudolabelError::UnknownThresholdClass {
                class,
                known: config
                    .target_classes
                    .iter()
                    .map(|c| format!("`{c}`"))
                    .collect::<Vec<_>>()
                    .join(", "),
            })?,
        maps: settings.maps,
        weights: weights(settings, &config.target_classes, &sources)?,
        min_support: settings.min_support,
    };
    let in_abs = std::fs::canonicalize(&settings.input).map_err(|source| ReadError::Open {
        path: settings.input.clone(),
        source,
    })?;
    if std::fs::canonicalize(&settings.output).is_ok_and(|o| o == in_abs) {
        return Err(PseudolabelError::OutputIsInput(settings.output.clone()));
    }
    if ghlog_output::same_file(&settings.output, &settings.input) {
        return Err(PseudolabelError::OutputIsInput(settings.output.clone()));
    }
    if settings.output.exists() && !settings.overwrite {
        return Err(PseudolabelError::OutputExists(settings.output.clone()));
    }
    if settings.resume && settings.export.is_some() {
        return Err(PseudolabelError::ResumeWithExport);
    }
    if let Some(dir) = &settings.export {
        let holds_files = std::fs::read_dir(dir).is_ok_and(|mut rd| rd.next().is_some());
        if holds_files && !settings.overwrite {
            return Err(PseudolabelError::ExportNotEmpty(dir.clone()));
        }
        if ghlog_output::same_file(dir, &settings.input) {
            return Err(PseudolabelError::OutputIsInput(dir.clone()));
        }
    }
    // The cameras, and the frame selection's bounds against the log's own times: decided
    // before a model is loaded. With a summary, a log without a camera to label fails here.
    let selection = {
        if set.all_summarized() {
            let expected: u64 = set
                .summary_channels()
                .into_iter()
                .filter(|(_, c)| cameras.labelled.contains(&c.topic))
                .filter_map(|(i, c)| {
                    let stats = set.files().get(i)?.summary()?.stats.as_ref()?;
                    stats.channel_message_counts.get(&c.id).copied()
                })
                .sum();
            progress.expect(expected);
            if cameras.labelled.is_empty() {
                return Err(no_camera(settings, &cameras));
            }
        }
        let start = set.start_time()?.unwrap_or(0);
        settings
            .selection
            .resolve(start, || set.end_time().map(|e| e.unwrap_or(start)))?
    };
    init_runtime(settings.ort_lib.as_deref(), settings.threads)?;
    let mut models = Vec::with_capacity(sources.len());
    for s in &sources {
        models.push(SourceModel::load_on(s.clone(), settings.device)?);
    }
    let mut hashes = BTreeMap::new();
    for s in &sources {
        let h = sha256_file(&s.model).map_err(|source| ReadError::Io {
            path: s.model.clone(),
            source,
        })?;
        hashes.insert(s.name.clone(), h);
    }
    if let Some(dir) = &settings.export {
        for sub in ["images", "labels"] {
            let d = dir.join(sub);
            fs_err::create_dir_all(&d).map_err(|source| PseudolabelError::Export {
                path: d.clone(),
                source,
            })?;
        }
    }

    let n_targets = config.target_classes.len();
    let job = job_tag(settings, &config, &hashes, &selection)?;
    if settings.resume {
        job.check_resume(&settings.output)?;
    }
    let tag = job.full();
    let (mut cache, partials) = if settings.resume {
        load_partial(settings, &tag, &sources)
    } else {
        // Not resuming: what killed runs left is of no use.
        ghlog_output::remove_stale(&settings.output);
        (Partial::none(), Vec::new())
    };
    let (input_ids, input_topics, profile) = input_channels(&settings.input);
    // A profile promises the encoding of every channel: the input's holds for the copy when
    // the label channels are of its family (the camera's, by default); otherwise none.
    let keeps = match (profile.as_str(), settings.encoding) {
        (_, None) => true,
        ("ros2", Some(f)) => f == Family::Ros2,
        ("ros1", Some(f)) => f == Family::Ros1,
        _ => false,
    };
    let profile = if keeps { profile } else { String::new() };
    let mut writer =
        LogWriter::create_tagged(&settings.output, &tag, settings.overwrite, &profile)?;
    writer.reserve_input_channels(input_ids);
    let mut report = PseudolabelReport {
        pixel_counts: vec![0; n_targets + 1],
        ..PseudolabelReport::default()
    };
    let mut reader = RecordReader::open(&settings.input)?;

    // Short queues between the stages (frames, tensors and logits are megabytes each); the
    // labels' queue holds every frame that can be in flight, so the post stage never waits on
    // the writer while the writer waits on the pipeline.
    let batch = settings.batch.max(1);
    let (dec_tx, dec_rx) = sync_channel::<ToDecode>(2);
    let (inf_tx, inf_rx) = sync_channel::<Result<Prepared, crate::messages::Failed>>(batch + 1);
    let (post_tx, post_rx) = sync_channel::<Result<Inferred, crate::messages::Failed>>(batch);
    let (lab_tx, lab_rx) = sync_channel::<Labels>(IN_FLIGHT);

    let result = std::thread::scope(|scope| -> Result<(Duration, u64), PseudolabelError> {
        let sources_ref = &sources;
        // Decoder: camera message -> RGB frame -> one input tensor per source.
        let limits = settings.limits;
        scope.spawn(move || decode_stage(dec_rx, inf_tx, sources_ref, limits));
        // Inference: batches through every model.
        let needs = how.needs();
        let infer = scope.spawn(move || infer_stage(inf_rx, post_tx, models, batch, needs));
        // Post-processing: conversion, fusion.
        let how = &how;
        scope.spawn(move || {
            yield_to_models();
            for item in post_rx {
                let labels = match item {
                    Ok(inf) => {
                        let seq = inf.frame.seq;
                        Labels {
                            seq,
                            result: Ok(postprocess(inf, sources_ref, how, n_targets)),
                        }
                    }
                    Err(failed) => Labels {
                        seq: failed.seq,
                        result: Err(failed.error),
                    },
                };
                if lab_tx.send(labels).is_err() {
                    return;
                }
            }
        });
        // Reading and writing on a thread of their own, so that it can yield to the models too.
        // The labels' receiver ends with the thread, so the stages end.
        let (reader, writer, report) = (&mut reader, &mut writer, &mut report);
        let labelled = &cameras.labelled;
        let cache = &mut cache;
        let out = scope
            .spawn(move || {
                yield_to_models();
                let mut labels =
                    LabelWriter::new(writer, &lab_rx, settings, sources_ref, report, cache);
                labels.input_topics.extend(input_topics);
                labels.progress = Some(progress);
                labels.selector = Some(ghlog_mcap::select::Selector::new(selection));
                copy_and_label(reader, dec_tx, labelled, &mut labels)
            })
            .join()
            .map_err(|_| PseudolabelError::Internal("writer thread panicked".into()))
            .and_then(|r| r);
        // An inference error first: it explains the rest.
        let infer_result = infer
            .join()
            .map_err(|_| PseudolabelError::Internal("inference thread panicked".into()))?;
        let inference = infer_result?;
        out.map(|()| inference)
    });
    let (inference, inferred) = result?;
    report.inferred_frames = inferred;
    report.skipped_topics = cameras.skipped.clone();

    let labelled: u64 = report.pixel_counts.iter().take(n_targets).sum();
    let total: u64 = report.pixel_counts.iter().sum();
    report.coverage = if total == 0 {
        0.0
    } else {
        labelled as f64 / total as f64
    };
    let suffixes = crate::topics::frame_suffixes(settings, &sources);
    report.topics_written = report
        .frames
        .keys()
        .map(|camera| {
            let base = label_base(camera);
            let topics = suffixes.iter().map(|s| format!("{base}{s}")).collect();
            (camera.clone(), topics)
        })
        .collect();
    report.pixel_counts_by_class =
        ghlog_labels::dataset::pixel_counts_by_class(&config.target_classes, &report.pixel_counts);
    // A log cut before its first frame is a cut log (a warning, like `extract`'s), not one
    // without cameras.
    if report.frames.is_empty() && report.skipped.is_empty() && report.truncated_at.is_none() {
        return Err(no_camera(settings, &cameras));
    }
    // Provenance in the log itself; nothing time-dependent, so reruns give the same bytes.
    let mut meta = BTreeMap::new();
    meta.insert("ghlog_version".into(), env!("CARGO_PKG_VERSION").into());
    meta.insert(
        "config".into(),
        serde_json::to_string(&config).unwrap_or_default(),
    );
    meta.insert(
        "model_sha256".into(),
        serde_json::to_string(&hashes).unwrap_or_default(),
    );
    meta.insert(
        "fusion".into(),
        serde_json::to_string(&settings.fusion).unwrap_or_default(),
    );
    meta.insert(
        "min_confidence".into(),
        match &settings.min_confidence {
            MinConfidence::Off => "none".to_string(),
            other => other.to_json().to_string(),
        },
    );
    report.agreement = report
        .agreement_counts
        .figures(&config.target_classes, settings.min_agreement);
    if settings.min_confidence.is_set() {
        report.survival = survival_table(&report, &config.target_classes, &how.thresholds);
        meta.insert(
            "survival".into(),
            serde_json::to_string(&report.survival).unwrap_or_default(),
        );
    }
    meta.insert("maps".into(), settings.maps.to_string());
    if settings.fusion == ghlog_fuse::Fusion::Weighted {
        meta.insert(
            "weights".into(),
            serde_json::to_string(&how.weights).unwrap_or_default(),
        );
        meta.insert("min_support".into(), settings.min_support.to_string());
    }
    meta.insert(
        "pixel_counts".into(),
        serde_json::to_string(&report.pixel_counts_by_class).unwrap_or_default(),
    );
    meta.insert("coverage".into(), format!("{:.6}", report.coverage));
    meta.insert(
        "frames".into(),
        serde_json::to_string(&report.frames).unwrap_or_default(),
    );
    meta.insert("skipped_frames".into(), report.skipped.len().to_string());
    if !selection.is_all() {
        report.selection = Some(selection);
        meta.insert(
            "selection".into(),
            serde_json::to_string(&selection).unwrap_or_default(),
        );
        meta.insert(
            "unselected_frames".into(),
            report.unselected_frames.to_string(),
        );
    }
    writer.metadata(&format!("ghlog.{}", settings.label_name), meta)?;
    report.output = writer.finish()?;
    // What a killed run left is now part of a complete output.
    for p in partials {
        let _ = std::fs::remove_file(p);
    }
    ghlog_output::remove_stale(&settings.output);
    if let Some(dir) = &settings.export {
        write_export_manifest(dir, &report, settings, &config.target_classes)?;
    }
    report.inference_s = inference.as_secs_f64();
    report.elapsed_s = started.elapsed().as_secs_f64();
    // Never faster than the models allow: frames they ran over the time they took.
    let model_bound = (report.inference_s > 0.0 && report.inferred_frames > 0)
        .then(|| report.inferred_frames as f64 / report.inference_s);
    report.steady_frames_per_s = match (report.pace.rate(), model_bound) {
        (Some(r), Some(b)) => Some(r.min(b)),
        (r, _) => r,
    };
    Ok(report)
}

/// The error of a run with no camera to label: no image topic, or (without `--topic`) none
/// in colour.
fn no_camera(
    settings: &PseudolabelSettings,
    cameras: &crate::cameras::CameraChoice,
) -> PseudolabelError {
    if cameras.skipped.is_empty() {
        return PseudolabelError::NoImageTopic {
            path: settings.input.clone(),
            selected: settings.topics.clone(),
        };
    }
    PseudolabelError::NoColourCamera {
        path: settings.input.clone(),
        skipped: cameras
            .skipped
            .iter()
            .map(|s| format!("`{}`: {}", s.topic, s.reason))
            .collect::<Vec<_>>()
            .join("; "),
    }
}

/// The thresholds' toll per class from the counts the writer summed.
fn survival_table(
    report: &PseudolabelReport,
    classes: &[String],
    thresholds: &[f32],
) -> Vec<crate::report::ClassSurvival> {
    classes
        .iter()
        .enumerate()
        .map(|(i, class)| {
            let (before, kept) = report.survival_counts.get(i).copied().unwrap_or((0, 0));
            crate::report::ClassSurvival {
                class: class.clone(),
                // As given (`0.6`, not the f32's `0.6000000238418579`).
                threshold: thresholds
                    .get(i)
                    .map_or(0.0, |t| t.to_string().parse().unwrap_or(0.0)),
                before,
                kept,
                removed: before - kept,
                survival: (before > 0).then(|| kept as f64 / before as f64),
            }
        })
        .collect()
}

/// Weighted fusion's weights, per source and class, from the reliability file (empty for the
/// other fusions).
fn weights(
    settings: &PseudolabelSettings,
    classes: &[String],
    sources: &[ghlog_infer::config::Source],
) -> Result<Vec<Vec<f32>>, PseudolabelError> {
    let Some(path) = &settings.reliability else {
        if settings.fusion == ghlog_fuse::Fusion::Weighted {
            return Err(PseudolabelError::Reliability {
                path: Default::default(),
                reason: "weighted fusion needs one (`--reliability FILE`)".into(),
            });
        }
        return Ok(Vec::new());
    };
    let bad = |reason: String| PseudolabelError::Reliability {
        path: path.clone(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|source| PseudolabelError::ReliabilityIo {
        path: path.clone(),
        source,
    })?;
    let r: ghlog_fuse::Reliability =
        serde_json::from_str(&text).map_err(|source| PseudolabelError::ReliabilityJson {
            path: path.clone(),
            source,
        })?;
    if r.classes != classes {
        return Err(bad(format!(
            "its classes are {}, the models config's {}",
            r.classes.join(", "),
            classes.join(", ")
        )));
    }
    sources
        .iter()
        .map(|s| {
            r.weights(&s.name, settings.reliability_metric).ok_or_else(|| {
                bad(format!(
                    "no figures for source `{}` (it has {}): score each source under its name in the models config",
                    s.name,
                    r.sources.keys().map(|k| format!("`{k}`")).collect::<Vec<_>>().join(", ")
                ))
            })
        })
        .collect()
}
