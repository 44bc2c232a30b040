//! A cell's pseudo-labels from the predictions the shared pass kept (`--keep-sources`): the
//! sources of the cell fused again, by the fusion `ghlog pseudolabel` runs, so a subset costs
//! no inference. Written as a training dataset (`manifest.jsonl`, `dataset.json`,
//! `labels/`, the frames shared with the pass's export) and, for the test logs'
//! hand-labelled frames, as `<log_time_ns>.png` label files to score.

use ghlog_mcap::limits::Limits;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use ghlog_fuse::{fuse_majority, fuse_unanimous, Fusion};
use ghlog_labels::dataset::{DatasetInfo, SampleLine, INFO_FILE, SAMPLES_FILE};
use ghlog_labels::IGNORE;
use ghlog_output::name::topic_slug;

use crate::error::ExperimentError;

/// The fusions a cell's labels can be made with from the kept predictions (hard labels of
/// each source; soft and weighted fusion and thresholds need the models' probabilities).
pub fn reusable(fusion: Fusion) -> bool {
    matches!(fusion, Fusion::Unanimity | Fusion::Majority)
}

/// One source pass of a training log: its pseudo-label MCAP (with the kept predictions) and its
/// export directory (the frames), relative to the study directory.
#[derive(Debug, Clone)]
pub struct TrainPass {
    /// The pass's MCAP.
    pub mcap: PathBuf,
    /// Its export directory, as seen from a label set's directory.
    pub images_from_labels: PathBuf,
}

/// A frame's labels fused again.
struct Fused<'a> {
    topic: &'a str,
    log_time_ns: u64,
    width: u32,
    height: u32,
    ids: Vec<u8>,
}

/// Fuses `sources` of every frame of `mcap` and calls `each` with the labels.
fn fused_frames(
    mcap: &Path,
    sources: &[String],
    fusion: Fusion,
    limits: Limits,
    each: &mut dyn FnMut(Fused<'_>) -> Result<(), ExperimentError>,
) -> Result<(), ExperimentError> {
    let mut failure: Option<ExperimentError> = None;
    let read = ghlog_review::frames::read_frames::<ghlog_review::error::ReviewError>(
        mcap,
        "pseudolabel",
        limits,
        ghlog_review::frames::Cameras::None,
        &mut |f| {
            let preds: Vec<&[u8]> = match sources
                .iter()
                .map(|s| f.sources.get(s).map(Vec::as_slice))
                .collect::<Option<Vec<_>>>()
            {
                Some(p) => p,
                None => {
                    failure = Some(ExperimentError::read(
                    mcap,
                    format!(
                        "topic `{}` at log time {}: the frame lacks a kept prediction of {} (it has {})",
                        f.topic,
                        f.log_time_ns,
                        sources.join(", "),
                        f.sources.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
                    return Ok(());
                }
            };
            let mut out = vec![IGNORE; f.fused.len()];
            if preds.iter().any(|p| p.len() != out.len()) {
                failure = Some(ExperimentError::read(
                    mcap,
                    format!(
                    "topic `{}` at log time {}: a kept prediction's size differs from the label's",
                    f.topic, f.log_time_ns
                ),
                ));
                return Ok(());
            }
            match fusion {
                Fusion::Majority => fuse_majority(&preds, &[], &[], &mut out),
                _ => fuse_unanimous(&preds, &[], &[], &mut out),
            }
            if failure.is_none() {
                let fused = Fused {
                    topic: &f.topic,
                    log_time_ns: f.log_time_ns,
                    width: f.width,
                    height: f.height,
                    ids: out,
                };
                if let Err(e) = each(fused) {
                    failure = Some(e);
                }
            }
            Ok(())
        },
    );
    read.map_err(|e| ExperimentError::read(mcap, e))?;
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

fn save_png(path: &Path, width: u32, height: u32, ids: Vec<u8>) -> Result<(), ExperimentError> {
    ghlog_labels::png::write(path, (width, height), &ids, true)
        .map_err(|e| ExperimentError::write(path, e))
}

/// The sample lines of an export directory's `manifest.jsonl`.
pub fn read_samples(dir: &Path) -> Result<Vec<SampleLine>, ExperimentError> {
    let path = dir.join(SAMPLES_FILE);
    let text = fs_err::read_to_string(&path).map_err(|e| ExperimentError::read(&path, e))?;
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).map_err(|e| ExperimentError::read(&path, e)))
        .collect()
}

/// Writes `dir/manifest.jsonl` of `lines`.
pub fn write_samples(dir: &Path, lines: &[SampleLine]) -> Result<(), ExperimentError> {
    let mut text = String::new();
    for l in lines {
        text.push_str(&serde_json::to_string(l).map_err(|e| ExperimentError::write(dir, e))?);
        text.push('\n');
    }
    let manifest = dir.join(SAMPLES_FILE);
    ghlog_output::write_file(&manifest, text.as_bytes(), true)
        .map_err(|e| ExperimentError::write(&manifest, e))
}

/// Writes the training dataset of `sources` fused by `fusion` into `dir` (new): a label per
/// frame of every pass, its frame the pass exported. Returns the frames written.
pub fn write_dataset(
    dir: &Path,
    passes: &[TrainPass],
    sources: &[String],
    fusion: Fusion,
    classes: &[String],
    limits: Limits,
) -> Result<u64, ExperimentError> {
    let labels = dir.join("labels");
    fs_err::create_dir_all(&labels).map_err(|e| ExperimentError::write(&labels, e))?;
    let mut lines = Vec::new();
    let mut pixel_counts = vec![0u64; classes.len() + 1];
    for (i, pass) in passes.iter().enumerate() {
        fused_frames(&pass.mcap, sources, fusion, limits, &mut |f| {
            let (topic, t, w, h, ids) = (f.topic, f.log_time_ns, f.width, f.height, f.ids);
            let slug = topic_slug(topic);
            let image = SampleLine::new(&slug, t).image;
            let frame = pass.images_from_labels.join(&image);
            if !dir.join(&frame).is_file() {
                return Err(ExperimentError::read(
                    &dir.join(&frame),
                    format!("the pass exported no frame for topic `{topic}` at log time {t}"),
                ));
            }
            for &l in &ids {
                if let Some(n) = pixel_counts.get_mut(usize::from(l).min(classes.len())) {
                    *n += 1;
                }
            }
            // The log's index keeps frames of two logs at one log time apart.
            let name = format!("{i}_{slug}_{t}");
            let label = format!("labels/{name}.png");
            save_png(&dir.join(&label), w, h, ids)?;
            lines.push(SampleLine {
                log_time_ns: t,
                topic_slug: slug,
                image: frame.to_string_lossy().into_owned(),
                label: label.clone(),
                file: label,
            });
            Ok(())
        })?;
    }
    write_samples(dir, &lines)?;
    let info = DatasetInfo {
        source_log: passes
            .iter()
            .map(|p| p.mcap.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        pseudolabel_log: String::new(),
        classes: classes.to_vec(),
        colors: ghlog_labels::palette::colours(classes.len()),
        ignore_id: IGNORE,
        frames: Default::default(),
        pixel_counts: ghlog_labels::dataset::pixel_counts_by_class(classes, &pixel_counts),
    };
    let path = dir.join(INFO_FILE);
    let json = serde_json::to_string_pretty(&info).map_err(|e| ExperimentError::write(&path, e))?;
    ghlog_output::write_file(&path, (json + "\n").as_bytes(), true)
        .map_err(|e| ExperimentError::write(&path, e))?;
    Ok(lines.len() as u64)
}

/// Writes the fused labels of the frames of `mcap` at the `times` (the hand-labelled ones) as
/// `dir/<log_time_ns>.png`, for `ghlog score`.
pub fn write_scored(
    dir: &Path,
    mcap: &Path,
    sources: &[String],
    fusion: Fusion,
    times: &BTreeSet<u64>,
    limits: Limits,
) -> Result<u64, ExperimentError> {
    fs_err::create_dir_all(dir).map_err(|e| ExperimentError::write(dir, e))?;
    let mut n = 0;
    fused_frames(mcap, sources, fusion, limits, &mut |f| {
        let t = f.log_time_ns;
        if times.contains(&t) {
            save_png(&dir.join(format!("{t}.png")), f.width, f.height, f.ids)?;
            n += 1;
        }
        Ok(())
    })?;
    Ok(n)
}
