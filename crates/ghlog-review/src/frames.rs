//! A pseudo-label MCAP's labels: the classes and counts of its metadata, and its frames with
//! their labels (read by the frame layer, `ghlog_frames::labelled`, the one reader of the pair
//! for every command).

use std::path::Path;

use ghlog_mcap::read::LogFile;

use crate::error::ReviewError;

pub use ghlog_frames::labelled::{read_frames, Cameras, LabelledFrame};

/// What a log's metadata record says about its labels.
#[derive(Debug, Clone, Default)]
pub struct LogLabels {
    /// The target classes (ids 0..).
    pub classes: Vec<String>,
    /// Labelled pixels per target class over the whole log.
    pub pixel_counts: Option<Vec<u64>>,
}

/// The classes and pixel counts of `ghlog.<label>` in a log's metadata.
pub fn log_labels(path: &Path, label: &str) -> Result<LogLabels, ReviewError> {
    let meta = LogFile::open(path)?.metadata(&format!("ghlog.{label}"))?;
    let Some(meta) = meta else {
        return Ok(LogLabels::default());
    };
    let classes: Vec<String> = meta
        .get("config")
        .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
        .and_then(|v| {
            v.get("target_classes")?.as_array().map(|a| {
                a.iter()
                    .filter_map(|c| c.as_str().map(str::to_string))
                    .collect()
            })
        })
        .unwrap_or_default();
    let pixel_counts = meta
        .get("pixel_counts")
        .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
        .and_then(|v| {
            classes
                .iter()
                .map(|c| v.get(c.as_str())?.as_u64())
                .collect::<Option<Vec<u64>>>()
        });
    Ok(LogLabels {
        classes,
        pixel_counts,
    })
}
