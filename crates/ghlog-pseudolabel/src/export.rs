//! The training dataset a run exports (`--export DIR`): frames and pseudo-labels as PNG, a
//! manifest of this run's samples and `dataset.json`.

use std::path::Path;

use ghlog_fuse::IGNORE;

use crate::error::PseudolabelError;
use crate::report::PseudolabelReport;
use crate::settings::PseudolabelSettings;
use crate::stages::Frame;

pub(crate) fn export_name(f: &Frame) -> String {
    format!(
        "{}_{}",
        ghlog_mcap::write::sample_slug(&f.topic),
        f.log_time
    )
}

fn save_atomic(path: &Path, img: image::DynamicImage) -> Result<(), PseudolabelError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })?;
    write_export_file(path, &bytes)
}

/// One file of the export, atomically (the directory was checked empty, or `--overwrite`).
fn write_export_file(path: &Path, bytes: &[u8]) -> Result<(), PseudolabelError> {
    ghlog_mcap::output::write_file(path, bytes, true).map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })
}

pub(crate) fn export_frame(dir: &Path, f: &Frame, fused: &[u8]) -> Result<(), PseudolabelError> {
    let name = export_name(f);
    let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone())
        .ok_or_else(|| PseudolabelError::Internal("frame size".into()))?;
    save_atomic(
        &dir.join("images").join(format!("{name}.png")),
        image::DynamicImage::ImageRgb8(rgb),
    )?;
    let label = image::GrayImage::from_raw(f.width, f.height, fused.to_vec())
        .ok_or_else(|| PseudolabelError::Internal("label size".into()))?;
    save_atomic(
        &dir.join("labels").join(format!("{name}.png")),
        image::DynamicImage::ImageLuma8(label),
    )?;
    Ok(())
}

/// `DIR/manifest.jsonl`: one line per exported frame (`image`, `label` relative to DIR, topic,
/// log time, size), and `DIR/dataset.json` with the classes and the run's provenance.
pub(crate) fn write_export_manifest(
    dir: &Path,
    report: &PseudolabelReport,
    settings: &PseudolabelSettings,
    classes: &[String],
) -> Result<(), PseudolabelError> {
    let mut lines = Vec::new();
    let mut exported = report.exported.clone();
    exported.sort();
    for (stem, t) in exported {
        let topic_slug = stem.rsplit_once('_').map_or(stem.as_str(), |(s, _)| s);
        lines.push(
            serde_json::json!({
                "log_time_ns": t,
                "topic_slug": topic_slug,
                "image": format!("images/{stem}.png"),
                "label": format!("labels/{stem}.png"),
                "file": format!("labels/{stem}.png"),
            })
            .to_string(),
        );
    }
    write_export_file(
        &dir.join("manifest.jsonl"),
        (lines.join("\n") + if lines.is_empty() { "" } else { "\n" }).as_bytes(),
    )?;
    let info = serde_json::json!({
        "source_log": settings.input.display().to_string(),
        "pseudolabel_log": report.output.display().to_string(),
        "classes": classes,
        "ignore_id": IGNORE,
        "frames": report.frames,
        "pixel_counts": report.pixel_counts,
    });
    write_export_file(
        &dir.join("dataset.json"),
        (serde_json::to_string_pretty(&info).unwrap_or_default() + "\n").as_bytes(),
    )
}
