//! What a run did: per-topic frames, skipped frames, pixel counts, coverage, timings.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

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
    /// Per video topic whose recording starts between keyframes: the messages before its first
    /// keyframe (copied, no labels: there is no picture to label).
    pub before_first_keyframe: BTreeMap<String, u64>,
    /// Image topics not labelled (depth, infrared, the compressed twin of a raw camera), each
    /// with its reason; copied unchanged.
    pub skipped_topics: Vec<crate::cameras::SkippedTopic>,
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
    /// How far the sources agree on the frames run through the models (`null` with one
    /// source, as in `segment`).
    pub agreement: Option<crate::agreement::Agreement>,
    /// The sums behind `agreement`.
    #[serde(skip)]
    pub agreement_counts: crate::agreement::AgreementCounts,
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
    /// Frames written per second once the pipeline runs: the frames run through the models
    /// after the first, over the time from the first one's labels being written to the last
    /// one's. Start-up (the runtime, the sessions, the first runs) and the end (the summary,
    /// the export's sample list) are left out, so this is the rate a long log runs at; `null`
    /// under two frames.
    pub steady_frames_per_s: Option<f64>,
    /// When this run's inferred frames were written, for `steady_frames_per_s`.
    #[serde(skip)]
    pub(crate) pace: Pace,
    /// Frames whose labels were taken from a killed run's partial output (`resume`): not run
    /// through the models again.
    pub resumed_frames: u64,
    /// Frames run through the models in this run (`frames` = this + `resumed_frames`, less the
    /// skipped ones).
    pub inferred_frames: u64,
    /// Samples written to the export directory by this run: its sample list names these,
    /// never files an earlier run left there.
    #[serde(skip)]
    pub exported: Vec<ghlog_labels::dataset::SampleLine>,
}

/// When the first and the last of a run's inferred frames were written, and how many were.
#[derive(Debug, Default)]
pub(crate) struct Pace {
    first: Option<Instant>,
    last: Option<Instant>,
    frames: u64,
}

impl Pace {
    /// One more frame written, now.
    pub(crate) fn frame(&mut self) {
        let now = Instant::now();
        self.first.get_or_insert(now);
        self.last = Some(now);
        self.frames += 1;
    }

    /// Frames per second after the first: `None` under two frames.
    pub(crate) fn rate(&self) -> Option<f64> {
        let (first, last) = (self.first?, self.last?);
        let secs = last.duration_since(first).as_secs_f64();
        (self.frames >= 2 && secs > 0.0).then(|| (self.frames - 1) as f64 / secs)
    }
}

#[cfg(test)]
mod tests {
    use super::Pace;

    #[test]
    fn pace_counts_the_frames_after_the_first_over_their_time() {
        let mut pace = Pace::default();
        assert_eq!(pace.rate(), None);
        pace.frame();
        assert_eq!(pace.rate(), None, "one frame has no rate");
        std::thread::sleep(std::time::Duration::from_millis(20));
        pace.frame();
        std::thread::sleep(std::time::Duration::from_millis(20));
        pace.frame();
        let rate = pace.rate().expect("three frames have a rate");
        // Two frames after the first in at least 40 ms: at most 50 frames/s.
        assert!(rate > 0.0 && rate <= 50.0, "rate {rate}");
    }
}
