//! What survives a killed run: `checkpoint.json` (the job, the epochs done, the current label
//! set, the history), the weights and Adam state of the last complete epoch, the updated labels,
//! each written completely before the checkpoint that names them.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data::Dataset;
use crate::error::{ck_err, ck_file, TrainError};
use crate::options::{TrainJob, TrainOptions};
use crate::report::{EpochRecord, RoundRecord};
use crate::write_atomic;
use ghlog_labels::LabelMap;

/// What `checkpoint.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct Checkpoint {
    pub(crate) version: u32,
    pub(crate) job: TrainJob,
    /// The engine that wrote the weights (absent: a run of the pure-Rust `burn` engine, from
    /// before engines were named, which this ghlog no longer has).
    #[serde(default)]
    pub(crate) engine: Option<String>,
    pub(crate) epochs_done: usize,
    pub(crate) model: Option<String>,
    pub(crate) optim: Option<String>,
    /// The round whose updated labels are current (`labels/round-RR`), if any.
    pub(crate) labels_round: Option<usize>,
    pub(crate) history: Vec<EpochRecord>,
    pub(crate) rounds: Vec<RoundRecord>,
    /// With `keep: best`, the best round so far and its saved weights.
    #[serde(default)]
    pub(crate) best: Option<BestRound>,
}

/// The best round so far of a `keep: best` run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct BestRound {
    /// The round (1-based).
    pub(crate) round: usize,
    /// Its validation mIoU.
    pub(crate) miou: f64,
    /// Its weights and optimizer state (relative to the output directory).
    pub(crate) model: String,
    pub(crate) optim: String,
}

/// The folder of round `round`'s (0-based) updated labels or validation predictions:
/// `<out>/<kind>/round-RR`, numbered from 1 as the console and `train.json` number rounds.
pub(crate) fn round_dir(out: &Path, kind: &str, round: usize) -> PathBuf {
    out.join(kind).join(format!("round-{:02}", round + 1))
}

pub(crate) fn save_png_atomic(path: &Path, l: &LabelMap) -> Result<(), TrainError> {
    let bytes = ghlog_labels::png::encode(l.width, l.height, &l.ids)
        .ok_or_else(|| ck_err(path, "label size"))?;
    write_atomic(path, &bytes)?;
    Ok(())
}

pub(crate) fn write_json_atomic<T: Serialize>(path: &Path, v: &T) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| ck_file(path, "write", e))? + "\n";
    write_atomic(path, text.as_bytes())?;
    Ok(())
}

pub(crate) fn rel(out: &Path, p: &Path) -> String {
    p.strip_prefix(out).unwrap_or(p).display().to_string()
}

pub(crate) fn load_labels(
    out: &Path,
    round: usize,
    ds: &Dataset,
    opts: &TrainOptions,
) -> Result<Vec<LabelMap>, TrainError> {
    let dir = round_dir(out, "labels", round);
    ds.samples
        .iter()
        .map(|s| {
            let p = dir.join(format!("{}.png", s.name));
            let bytes = fs_err::read(&p).map_err(|e| ck_file(&p, "read", e))?;
            let g = ghlog_labels::png::decode_ids(
                &bytes,
                u64::from(opts.width) * u64::from(opts.height),
            )
            .map_err(|e| ck_file(&p, "read", e))?;
            if (g.width, g.height) != (opts.width, opts.height) {
                return Err(ck_err(&p, "updated label of another size than the input"));
            }
            Ok(LabelMap {
                width: g.width,
                height: g.height,
                ids: g.ids,
            })
        })
        .collect::<Result<_, _>>()
        .map_err(|e| match e {
            TrainError::Checkpoint { path, reason } => TrainError::Checkpoint {
                path,
                reason: format!("{reason} (updated labels of {})", rel(out, &dir)),
            },
            other => other,
        })
}
