//! The training dataset a run exports (`--export DIR`): frames and pseudo-labels as PNG, a
//! manifest of this run's samples and `dataset.json`.

use std::path::Path;

use ghlog_labels::dataset::{DatasetInfo, SampleLine, INFO_FILE, SAMPLES_FILE};
use ghlog_labels::IGNORE;

use crate::error::PseudolabelError;
use crate::messages::Frame;
use crate::report::PseudolabelReport;
use crate::settings::PseudolabelSettings;

/// The export's sample line of a frame: `images/<slug>_<log time>.png` and
/// `labels/<slug>_<log time>.png`.
pub(crate) fn sample_line(f: &Frame) -> SampleLine {
    SampleLine::new(&ghlog_output::name::topic_slug(&f.topic), f.log_time)
}

fn save_atomic(path: &Path, img: image::DynamicImage) -> Result<(), PseudolabelError> {
    ghlog_output::write_png(path, &img, true).map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })
}

/// One file of the export, atomically (the directory was checked empty, or `--overwrite`).
fn write_export_file(path: &Path, bytes: &[u8]) -> Result<(), PseudolabelError> {
    ghlog_output::write_file(path, bytes, true).map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })
}

/// Writes a frame and its pseudo-label; returns its sample line.
pub(crate) fn export_frame(
    dir: &Path,
    f: &Frame,
    fused: &[u8],
) -> Result<SampleLine, PseudolabelError> {
    let line = sample_line(f);
    let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone())
        .ok_or_else(|| PseudolabelError::Internal("frame size".into()))?;
    save_atomic(&dir.join(&line.image), image::DynamicImage::ImageRgb8(rgb))?;
    let path = dir.join(&line.label);
    ghlog_labels::png::write(&path, (f.width, f.height), fused, true).map_err(|e| {
        PseudolabelError::Export {
            path: path.clone(),
            source: std::io::Error::other(e),
        }
    })?;
    Ok(line)
}

/// `DIR/manifest.jsonl`: one line per exported frame (`image`, `label` relative to DIR, topic,
/// log time, size), and `DIR/dataset.json` with the classes and the run's provenance.
pub(crate) fn write_export_manifest(
    dir: &Path,
    report: &PseudolabelReport,
    settings: &PseudolabelSettings,
    classes: &[String],
) -> Result<(), PseudolabelError> {
    let mut exported = report.exported.clone();
    exported.sort_by(|a, b| a.image.cmp(&b.image));
    let mut text = String::new();
    for line in &exported {
        text.push_str(
            &serde_json::to_string(line).map_err(|e| PseudolabelError::Export {
                path: dir.join(SAMPLES_FILE),
                source: std::io::Error::other(e),
            })?,
        );
        text.push('\n');
    }
    write_export_file(&dir.join(SAMPLES_FILE), text.as_bytes())?;
    let info = DatasetInfo {
        source_log: settings.input.display().to_string(),
        pseudolabel_log: report.output.display().to_string(),
        classes: classes.to_vec(),
        colors: ghlog_labels::palette::colours(classes.len()),
        ignore_id: IGNORE,
        frames: report.frames.clone(),
        pixel_counts: report.pixel_counts_by_class.clone(),
    };
    write_export_file(
        &dir.join(INFO_FILE),
        (serde_json::to_string_pretty(&info).unwrap_or_default() + "\n").as_bytes(),
    )
}
