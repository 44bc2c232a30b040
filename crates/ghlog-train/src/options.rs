//! What a training run is asked to do: the options of Algorithm 1 and the job, checked in one
//! place ([`TrainOptions::validate`]) before anything is read.

use std::path::PathBuf;

use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode};
use serde::{Deserialize, Serialize};

use crate::data::Augment;
use crate::error::TrainError;
use crate::proto::UpdateRule;
pub use crate::schedule::{LrSchedule, UpdateStrategy};

/// Which round's weights become the trained model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Keep {
    /// The last round's (the paper's Algorithm 1).
    #[default]
    Last,
    /// The round with the best validation mIoU (needs a validation set); the last round's on
    /// a tie.
    Best,
}

/// What the network learns from at each labelled pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Targets {
    /// The pseudo-label's class (the paper's cross entropy).
    #[default]
    Hard,
    /// The fused class distribution (MS2PL's soft targets, `ghlog pseudolabel --fusion soft`):
    /// the cross entropy with it in place of the class. Hand-labelled frames and labels after
    /// an update are their class's certainty.
    Soft,
}

/// Everything that determines the result of a training run (compared on `--resume`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// ESPNetv2 scale `s`.
    pub scale: f32,
    /// Input width (a multiple of 32).
    pub width: u32,
    /// Input height (a multiple of 32).
    pub height: u32,
    /// Pretrained weights (safetensors) to start from; the classifiers start fresh.
    pub init: Option<PathBuf>,
    /// Rounds.
    pub rounds: usize,
    /// Epochs per round.
    pub epochs: usize,
    /// Images per step.
    pub batch: usize,
    /// Adam's learning rate (at the start, with a decaying `lr_schedule`).
    pub lr: f64,
    /// How the learning rate moves over the run (a job written before it: fixed).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Seed of the initialisation, the shuffles and the augmentation.
    pub seed: u64,
    /// Label update strategy.
    pub update: UpdateStrategy,
    /// First round that starts with updated labels.
    pub update_after: usize,
    /// Uncertainty-based loss weighting (eq. 7).
    pub loss_weighting: bool,
    /// The label update.
    pub rule: UpdateRule,
    /// Augmentation.
    pub augment: Augment,
    /// Input normalisation mean (RGB, of pixel / 255).
    pub mean: [f32; 3],
    /// Input normalisation std.
    pub std: [f32; 3],
    /// Which round's weights are exported.
    #[serde(default)]
    pub keep: Keep,
    /// Hard labels or soft targets (a job written before them: hard).
    #[serde(default)]
    pub targets: Targets,
}

impl Default for TrainOptions {
    fn default() -> Self {
        let schedule = crate::schedule::Schedule::default().settings();
        Self {
            scale: 2.0,
            width: 480,
            height: 256,
            init: None,
            rounds: schedule.rounds,
            epochs: schedule.epochs,
            batch: 8,
            lr: 5e-4,
            lr_schedule: schedule.lr_schedule,
            seed: 0,
            update: schedule.update,
            update_after: schedule.update_after,
            loss_weighting: true,
            rule: UpdateRule::default(),
            augment: Augment::default(),
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
            keep: Keep::Last,
            targets: Targets::Hard,
        }
    }
}

impl TrainOptions {
    /// The input the network is trained (and later run) with.
    pub fn input(&self) -> InputSpec {
        InputSpec {
            width: self.width,
            height: self.height,
            color: ColorOrder::Rgb,
            scale: 255.0,
            mean: self.mean,
            std: self.std,
            resize: ResizeMode::Bilinear,
        }
    }

    /// Checks that the options can work, before anything is read: an input ESPNetv2 can take
    /// (multiples of 32), a schedule of at least one round, epoch and image per batch, and
    /// every rate, threshold and normalisation within the values it can take. `ghlog train`
    /// and a study's plan (`ghlog experiment`) both ask it.
    pub fn validate(&self) -> Result<(), TrainError> {
        if self.width == 0
            || self.height == 0
            || !self.width.is_multiple_of(32)
            || !self.height.is_multiple_of(32)
        {
            return Err(TrainError::InputSize {
                width: self.width,
                height: self.height,
            });
        }
        if self.rounds == 0 || self.epochs == 0 || self.batch == 0 {
            return Err(TrainError::EmptySchedule);
        }
        let bad = |option: &'static str, value: String, must: &'static str| {
            Err(TrainError::Setting {
                option,
                value,
                must,
            })
        };
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("--lr", self.lr.to_string(), "must be positive");
        }
        let rule = &self.rule;
        for (option, v) in [
            ("--confidence", rule.confidence.unwrap_or(0.0)),
            ("--alpha", rule.alpha),
        ] {
            if !(0.0..1.0).contains(&v) {
                return bad(option, v.to_string(), "must be within 0..1");
            }
        }
        if !(rule.tau > 0.0 && rule.tau.is_finite()) {
            return bad("--tau", rule.tau.to_string(), "must be positive");
        }
        if !(self.augment.zoom_max >= 1.0 && self.augment.zoom_max.is_finite()) {
            return bad(
                "--zoom-max",
                self.augment.zoom_max.to_string(),
                "must be at least 1",
            );
        }
        if self.mean.iter().chain(&self.std).any(|x| !x.is_finite()) {
            return bad(
                "--mean/--std",
                format!("{:?} / {:?}", self.mean, self.std),
                "must be finite",
            );
        }
        if self.std.iter().any(|x| *x <= 0.0) {
            return bad(
                "--std",
                format!("{:?}", self.std),
                "values must be positive",
            );
        }
        Ok(())
    }

    /// Whether the labels are updated before round `r`.
    pub fn updates_before(&self, r: usize) -> bool {
        match self.update {
            UpdateStrategy::Initial => false,
            UpdateStrategy::Once => r == self.update_after && r > 0,
            UpdateStrategy::EveryRound => r >= self.update_after && r > 0,
        }
    }
}

/// A training job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainJob {
    /// The datasets, trained on as one (export directories, pseudo-label MCAPs, folders of
    /// them).
    pub data: Vec<PathBuf>,
    /// Class names overriding the dataset's.
    pub classes: Option<Vec<String>>,
    /// Validation hand labels (what `ghlog score --gt` reads).
    pub val: Option<PathBuf>,
    /// Frames of the validation labels (default: the training dataset's).
    pub val_frames: Option<PathBuf>,
    /// Hand labels that replace the pseudo-labels of their frames (matched by log time) and
    /// are kept through the label updates.
    #[serde(default)]
    pub labels: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// The options.
    pub options: TrainOptions,
    /// Which labelled frames of a pseudo-label MCAP to train on (`extract`'s selection; an
    /// export directory is taken whole).
    #[serde(default)]
    pub selection: ghlog_mcap::select::FrameSelection,
    /// The largest frame or label image read (`--max-pixels`).
    #[serde(default)]
    pub limits: ghlog_mcap::limits::Limits,
}
