//! What a study found: `results.json` (every cell's settings, digests, validation, scores,
//! timings), read back by `ghlog experiment merge` and by reruns.

use std::collections::BTreeMap;
use std::path::Path;

use ghlog_score::confusion::ConfusionMatrix;
use serde::{Deserialize, Serialize};

use crate::error::ExperimentError;
use crate::spec::{CellKind, Options};

/// The name of the results file in a study's directory.
pub const RESULTS_FILE: &str = "results.json";

/// Figures of one prediction over every test log.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Score {
    /// IoU per class (0..1; `null` where a class is in neither labels nor prediction).
    pub iou: Vec<Option<f64>>,
    /// Mean of the defined IoUs.
    pub miou: Option<f64>,
    /// IoU per class over the labelled pixels only.
    pub labelled_iou: Vec<Option<f64>>,
    /// Mean of those.
    pub labelled_miou: Option<f64>,
    /// Labelled share of the scored pixels.
    pub coverage: Option<f64>,
    /// Frames scored.
    pub frames: u64,
    /// The confusion matrix (rows: true class; columns: predicted class, then unlabelled).
    pub confusion: Vec<Vec<u64>>,
}

impl Score {
    /// The figures of a confusion matrix.
    pub fn of(matrix: &ConfusionMatrix, frames: u64) -> Self {
        let m = matrix.metrics();
        Self {
            iou: m.iou,
            miou: m.miou,
            labelled_iou: m.labelled_iou,
            labelled_miou: m.labelled_miou,
            coverage: m.coverage,
            frames,
            confusion: matrix.rows(),
        }
    }
}

/// Validation after one training round (on the test logs' hand labels; reported, never used
/// to pick a model).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RoundValidation {
    /// The round (1-based).
    pub round: usize,
    /// Its mIoU (0..1, as `ghlog train` and the scores give it).
    pub miou: Option<f64>,
    /// IoU by class name (0..1).
    pub iou: std::collections::BTreeMap<String, Option<f64>>,
}

/// Seconds each part of a cell took (0 for parts it reused).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Timings {
    /// Building its pseudo-labels (fused from the kept predictions, or a pseudolabel run).
    pub labels_s: f64,
    /// Training.
    pub train_s: f64,
    /// Segmenting the test logs.
    pub segment_s: f64,
    /// Scoring.
    pub score_s: f64,
}

/// One cell's result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CellResult {
    /// The row's label.
    pub name: String,
    /// Digest of everything the cell depends on (its directory's name).
    pub key: String,
    /// What it did.
    pub kind: CellKind,
    /// Its sources.
    pub sources: Vec<String>,
    /// Its yes/no entries.
    #[serde(default)]
    pub marks: Vec<bool>,
    /// Its `ghlog pseudolabel` options.
    #[serde(default)]
    pub pseudolabel: Options,
    /// How its pseudo-labels were made: `fused from the kept predictions` or a pseudolabel run.
    #[serde(default)]
    pub labels_from: String,
    /// Its `ghlog train` options.
    #[serde(default)]
    pub train: Options,
    /// The commands it ran (after `ghlog`), to rerun a cell by hand.
    #[serde(default)]
    pub commands: Vec<String>,
    /// The test score.
    pub score: Score,
    /// The quality of its pseudo-labels themselves on the test logs' hand-labelled frames.
    #[serde(default)]
    pub pseudo_labels: Option<Score>,
    /// Validation after each round.
    #[serde(default)]
    pub validation: Vec<RoundValidation>,
    /// Where the time went.
    #[serde(default)]
    pub timings: Timings,
}

/// One input file and its digest.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InputFile {
    /// As given.
    pub path: String,
    /// SHA-256 of its bytes (of the sorted file list and their digests, for a directory).
    pub sha256: String,
    /// The frame selection (`--start`, `--end` arguments) applied to it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub selection: Vec<String>,
}

/// Everything the study was run on.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Inputs {
    /// Training logs.
    pub train: Vec<InputFile>,
    /// Test logs.
    pub test: Vec<InputFile>,
    /// The test logs' hand labels.
    pub gt: InputFile,
    /// The models config.
    pub models: InputFile,
    /// Per source, the SHA-256 of its model.
    pub model_sha256: BTreeMap<String, String>,
    /// Camera topic globs (empty: every image topic).
    #[serde(default)]
    pub topics: Vec<String>,
    /// The pretrained weights the trained cells start from (`--init`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<InputFile>,
    /// The training logs' hand labels of the supervised row (`--train-gt`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_gt: Option<InputFile>,
}

/// A planned cell: its row and key, so a merge knows the whole table.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PlannedCell {
    /// The row's label.
    pub name: String,
    /// Its key.
    pub key: String,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Results {
    /// The ghlog that ran it.
    pub ghlog_version: String,
    /// The study.
    pub study: String,
    /// What it asks.
    pub title: String,
    /// The paper's table it reruns.
    #[serde(default)]
    pub paper: Option<String>,
    /// Yes/no columns.
    #[serde(default)]
    pub columns: Vec<String>,
    /// Target classes.
    pub classes: Vec<String>,
    /// Digest of the expanded cells and inputs: shards of one study share it.
    pub study_digest: String,
    /// `--quick`: the training options it set (in every cell's `train` too).
    pub quick: Option<Options>,
    /// Whether test frames were allowed in the training data.
    pub allow_overlap: bool,
    /// Test frames that were also training frames (only with `allow_overlap`).
    pub overlap_frames: u64,
    /// What the study ran on.
    pub inputs: Inputs,
    /// Every cell of the study, in the table's order.
    pub plan: Vec<PlannedCell>,
    /// `[index, count]` of a shard's run; `None` for the whole study (or a merge).
    #[serde(default)]
    pub shard: Option<[usize; 2]>,
    /// The results of the cells run (all of the plan's, but for a shard).
    pub cells: Vec<CellResult>,
    /// Cells skipped in this run because an earlier one finished them.
    #[serde(default)]
    pub cached: Vec<String>,
    /// Seconds of the shared inference pass (the sources' predictions on every log), as
    /// recorded when each log's pass ran (also when this run reused it).
    #[serde(default)]
    pub sources_pass_s: f64,
    /// Seconds of the whole run.
    pub wall_s: f64,
}

impl Results {
    /// Reads `DIR/results.json`.
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let path = dir.join(RESULTS_FILE);
        let text = fs_err::read_to_string(&path).map_err(|e| ExperimentError::read(&path, e))?;
        serde_json::from_str(&text).map_err(|e| ExperimentError::read(&path, e))
    }

    /// The cells of the plan that have no result.
    pub fn missing(&self) -> Vec<&PlannedCell> {
        self.plan
            .iter()
            .filter(|p| !self.cells.iter().any(|c| c.key == p.key))
            .collect()
    }
}

/// One study from the results of its shards: every planned cell once (in the plan's order).
pub fn merge(parts: Vec<Results>) -> Result<Results, ExperimentError> {
    let mut parts = parts.into_iter();
    let Some(mut out) = parts.next() else {
        return Err(ExperimentError::Merge("no results to merge".into()));
    };
    for p in parts {
        if p.study_digest != out.study_digest {
            return Err(ExperimentError::Merge(format!(
                "the results of study `{}` ({}) and `{}` ({}) are of different studies or inputs: shards of one study run one spec on the same logs, models and options",
                out.study, out.study_digest, p.study, p.study_digest
            )));
        }
        for c in p.cells {
            if !out.cells.iter().any(|o| o.key == c.key) {
                out.cells.push(c);
            }
        }
        out.wall_s = out.wall_s.max(p.wall_s);
        out.sources_pass_s = out.sources_pass_s.max(p.sources_pass_s);
        out.cached.extend(p.cached);
    }
    let missing: Vec<String> = out
        .missing()
        .iter()
        .map(|p| format!("`{}`", p.name))
        .collect();
    if !missing.is_empty() {
        return Err(ExperimentError::Merge(format!(
            "no result for {} of the study's {} cells: {} (run the shards that hold them)",
            missing.len(),
            out.plan.len(),
            missing.join(", ")
        )));
    }
    let order: Vec<String> = out.plan.iter().map(|p| p.key.clone()).collect();
    out.cells
        .sort_by_key(|c| order.iter().position(|k| *k == c.key).unwrap_or(usize::MAX));
    out.shard = None;
    out.cached.sort();
    out.cached.dedup();
    Ok(out)
}
