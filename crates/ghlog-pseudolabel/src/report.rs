//! What a run did: per-topic frames, skipped frames, pixel counts, coverage, timings.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Serialize;

/// A frame skipped, with where it was.
#[derive(Debug, Clone, Serialize)]
pub struct SkippedFrame {
    /// Camera topic.
    pub topic: String,
    /// Log time.
    pub log_time_ns: u64,
    /// Why.
    pub reason: String,
}

/// What a class's threshold cost.
#[derive(Debug, Clone, Serialize)]
pub struct ClassSurvival {
    /// The target class.
    pub class: String,
    /// Its threshold (0: none).
    pub threshold: f64,
    /// Pixels fused to the class without thresholds.
    pub before: u64,
    /// Of those, the pixels still of the class with the thresholds.
    pub kept: u64,
    /// `before - kept`: what the thresholds removed.
    pub removed: u64,
    /// `kept / before` (`null` when the class had no pixel).
    pub survival: Option<f64>,
}

/// What a run did.
#[derive(Debug, Default, Serialize)]
pub struct PseudolabelReport {
    /// Frames labelled per camera topic.
    pub frames: BTreeMap<String, u64>,
    /// The label topics written per camera topic (the labels, their colour view, the maps and
    /// the sources' topics asked for), in the order each frame's messages are written.
    pub topics_written: BTreeMap<String, Vec<String>>,
    /// The frame selection that ran (time bounds as log times), when frames were selected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub selection: Option<ghlog_mcap::select::ResolvedSelection>,
    /// Camera frames the selection left out (copied without labels).
    pub unselected_frames: u64,
    /// Frames that could not be decoded (camera message still copied, no label).
    pub skipped: Vec<SkippedFrame>,
    /// Fused label pixels per target class id, then unlabelled (last); serialized as
    /// [`Self::pixel_counts_by_class`].
    #[serde(skip)]
    pub pixel_counts: Vec<u64>,
    /// Fused label pixels by class name, and `unlabelled` (as `dataset.json` and the metadata
    /// record give them).
    #[serde(rename = "pixel_counts")]
    pub pixel_counts_by_class: BTreeMap<String, u64>,
    /// With thresholds (`min_confidence`): per target class, the pixels the fusion gave that
    /// class without them, and how many kept it with them (over the frames run through the
    /// models in this run).
    pub survival: Vec<ClassSurvival>,
    /// The sums behind `survival`, per target class: (without thresholds, kept).
    #[serde(skip)]
    pub survival_counts: Vec<(u64, u64)>,
    /// Labelled share of all pixels of the labelled frames (a fraction; `ghlog score`'s
    /// coverage is the labelled share of the hand-labelled pixels).
    pub coverage: f64,
    /// The input was cut short after this many bytes.
    pub truncated_at: Option<u64>,
    /// The input's summary or chunk index is damaged (what is wrong): it was read by a linear
    /// scan, which it always is here, so nothing was lost, but the file needs repair.
    pub damaged: Option<String>,
    /// The output file.
    pub output: PathBuf,
    /// Seconds spent in model runs (all sources).
    pub inference_s: f64,
    /// Wall time.
    pub elapsed_s: f64,
    /// Frames whose labels were taken from a killed run's partial output (`resume`): not run
    /// through the models again.
    pub resumed_frames: u64,
    /// Frames run through the models in this run (`frames` = this + `resumed_frames`, less the
    /// skipped ones).
    pub inferred_frames: u64,
    /// Samples written to the export directory by this run: its sample list names these,
    /// never files an earlier run left there.
    #[serde(skip)]
    pub exported: Vec<ghlog_infer::dataset::SampleLine>,
}
