//! What one run is asked to do: its settings, validated by the caller (the binary) before the
//! job starts.

use std::path::PathBuf;

use ghlog_fuse::Fusion;
use ghlog_infer::config::ModelsConfig;
use ghlog_mcap::image_msg::Family;

/// Validated settings of a run.
#[derive(Debug, Clone)]
pub struct PseudolabelSettings {
    /// The input log (never modified).
    pub input: PathBuf,
    /// The output log.
    pub output: PathBuf,
    /// The models config file.
    pub models: PathBuf,
    /// Camera topic globs; empty: every image topic.
    pub topics: Vec<String>,
    /// Fusion strategy.
    pub fusion: Fusion,
    /// A source's vote counts only where its max softmax probability is at least this.
    pub min_confidence: Option<f32>,
    /// Also write each source's converted prediction.
    pub keep_sources: bool,
    /// Also write the training dataset here.
    pub export: Option<PathBuf>,
    /// Family of the label channels (default: the camera's).
    pub encoding: Option<Family>,
    /// Frames per inference batch.
    pub batch: usize,
    /// ONNX Runtime intra-op threads (0: one per core).
    pub threads: usize,
    /// The runtime library (`--ort-lib`).
    pub ort_lib: Option<PathBuf>,
    /// Execution provider.
    pub device: ghlog_infer::runtime::Device,
    /// Replace an existing output.
    pub overwrite: bool,
    /// The models config itself instead of the file `models` (whose directory still resolves
    /// relative model paths): `ghlog segment` builds it from a trained model's metadata.
    pub config: Option<ModelsConfig>,
    /// Name of the label channels under each camera topic: `pseudolabel`, or `segmentation`
    /// for `ghlog segment`; also names the metadata record (`ghlog.<name>`).
    pub label_name: String,
    /// Pick up what a killed run of the same job wrote (its temporary output): frames whose
    /// labels it holds are not run through the models again, and the output is the same bytes
    /// an uninterrupted run writes. Not with `export` (the frames would have to be decoded
    /// anyway).
    pub resume: bool,
    /// Which camera frames to label (time range, rate cap, every N-th; `extract`'s options);
    /// the others are copied unchanged, without labels.
    pub selection: ghlog_mcap::select::FrameSelection,
}
