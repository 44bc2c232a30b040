//! What a training run reports: the figures of each epoch and round, the progress as it
//! happens, and the final report (`train.json`).

use std::collections::BTreeMap;
use std::path::PathBuf;

use ghlog_nets::weights::LoadReport;
use serde::{Deserialize, Serialize};

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Round (1-based, as the console and `labels/round-RR` number it).
    pub round: usize,
    /// Epoch within the round (1-based).
    pub epoch: usize,
    /// Mean loss over the epoch's steps.
    pub loss: f64,
    /// Images trained on.
    pub images: usize,
    /// Wall time of the epoch.
    pub seconds: f64,
    /// Of which in the network's forward pass.
    pub forward_seconds: f64,
    /// Of which computing the loss (softmax, KL, cross entropy; forward).
    pub loss_seconds: f64,
    /// Of which in the backward pass (loss and network).
    pub backward_seconds: f64,
    /// Of which in the optimizer step (Adam).
    pub step_seconds: f64,
    /// Of which waiting for the next batch (the loader thread fell behind the step).
    pub data_seconds: f64,
    /// Time the loader thread spent making the epoch's batches (crop, resize, normalise,
    /// flip), beside the step: its images/s is `images / loader_seconds`.
    #[serde(default)]
    pub loader_seconds: f64,
    /// Of which writing the checkpoint (and validating, at a round's end).
    pub checkpoint_seconds: f64,
}

/// One round's validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    /// Round (1-based, as the console and `val/round-RR` number it).
    pub round: usize,
    /// Labelled share of the training labels the round trained on (a fraction).
    pub label_coverage: f64,
    /// Validation mIoU (a fraction, as `ghlog score --json` gives it), when there is a
    /// validation set.
    pub val_miou: Option<f64>,
    /// Validation IoU by class name (fractions; empty without a validation set).
    pub val_iou: BTreeMap<String, Option<f64>>,
}

/// Progress, as it happens.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Progress {
    /// The network was built.
    Built {
        /// What the pretrained weights gave (when `init` is set).
        init: Option<LoadReport>,
        /// Trainable parameters.
        parameters: usize,
        /// Training samples whose labels are hand labels (`labels`).
        hand_labelled: usize,
        /// Training samples.
        samples: usize,
        /// The engine (`libtorch`).
        engine: String,
    },
    /// Continuing from a checkpoint.
    Resumed {
        /// Epochs already done.
        epochs_done: usize,
    },
    /// The labels were updated before a round.
    LabelsUpdated {
        /// The round (1-based).
        round: usize,
        /// Labelled share after the update.
        coverage: f64,
        /// Labelled share before.
        before: f64,
    },
    /// A training step ended.
    Step {
        /// Round (1-based).
        round: usize,
        /// Epoch within the round (1-based).
        epoch: usize,
        /// Steps done in this epoch.
        step: usize,
        /// Steps in the epoch.
        steps: usize,
        /// Images trained on in this epoch so far.
        images: usize,
        /// Seconds since the epoch began.
        seconds: f64,
        /// Mean loss of the epoch so far.
        loss: f64,
    },
    /// An epoch ended (and was checkpointed).
    Epoch(EpochRecord),
    /// A round ended.
    Round(RoundRecord),
}

/// What a finished run wrote.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainReport {
    /// The ONNX model.
    pub onnx: PathBuf,
    /// Its models config (for `ghlog pseudolabel --models` and `ghlog segment`).
    pub models_config: PathBuf,
    /// Epochs.
    pub history: Vec<EpochRecord>,
    /// Rounds.
    pub rounds: Vec<RoundRecord>,
    /// Classes.
    pub classes: Vec<String>,
    /// What was wrong with the training data but did not stop the run (a log cut short, a
    /// damaged summary).
    pub warnings: Vec<String>,
    /// Which round's weights the model is, and why.
    #[serde(default)]
    pub kept: Option<KeptRound>,
}

/// The round a run exported, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeptRound {
    /// The round (1-based).
    pub round: usize,
    /// Its validation mIoU, when there was a validation set.
    pub val_miou: Option<f64>,
    /// Why this round: `last round` (the paper's), or the comparison that picked it.
    pub reason: String,
}
