//! What the training loop of [`crate::train`] asks of the code that runs the network: a
//! training step on a batch, eval-mode outputs for the label update and validation, the
//! checkpoint of weights and optimizer state, and the trained `state_dict` for the ONNX
//! writer. libtorch implements it (the `ghlog-torch` crate), starting from the `state_dict`
//! of [`Start::weights`].

use std::path::Path;
use std::time::{Duration, Instant};

use ghlog_nets::espnetv2;
use ghlog_nets::fresh::Tensors;

use crate::error::TrainError;

/// A batch of training inputs: normalised images `[n, 3, h, w]` and pseudo-labels `[n, h, w]`
/// (`ghlog_labels::IGNORE` where unlabelled), with soft targets `[n, C, h, w]` (each labelled
/// pixel's distribution, summing to 1) where the run trains on them.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Images, row-major.
    pub x: Vec<f32>,
    /// Label ids, row-major.
    pub labels: Vec<u8>,
    /// Soft targets, row-major (`--targets soft`).
    pub soft: Option<Vec<f32>>,
    /// Images in the batch.
    pub n: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
}

impl Batch {
    /// The batch's images, for [`Engine::eval`].
    pub fn images(&self) -> Images {
        Images {
            x: self.x.clone(),
            n: self.n,
            h: self.h,
            w: self.w,
        }
    }
}

/// Normalised images `[n, 3, h, w]`, row-major: what [`Engine::eval`] runs the network on.
#[derive(Debug, Clone)]
pub struct Images {
    /// The pixels.
    pub x: Vec<f32>,
    /// Images.
    pub n: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
}

impl Images {
    /// Whole frames resized to the input of `spec` (no augmentation), for validation and label
    /// updates.
    #[allow(
        clippy::indexing_slicing,
        reason = "`x` holds `frames.len()` images of `3 * plane` values and `k` counts the frames"
    )]
    pub fn whole(frames: &[&crate::data::RgbFrame], spec: &ghlog_infer::config::InputSpec) -> Self {
        let (w, h) = (spec.width as usize, spec.height as usize);
        let size = 3 * w * h;
        let mut x = vec![0.0f32; frames.len() * size];
        for (k, frame) in frames.iter().enumerate() {
            let out = &mut x[k * size..(k + 1) * size];
            ghlog_infer::process::preprocess(&frame.data, frame.width, frame.height, spec, out);
        }
        Self {
            x,
            n: frames.len(),
            h,
            w,
        }
    }
}

/// Eval-mode outputs of a batch.
pub struct EvalOut {
    /// Main-branch softmax `[n, C, H, W]`.
    pub probs: Vec<f32>,
    /// Decoder features at the input size `[n, D, H, W]` (bilinear, as the logits are
    /// upsampled), when asked for.
    pub feat: Option<Vec<f32>>,
    /// `D`.
    pub dim: usize,
}

/// What a training step measured.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepFigures {
    /// The batch's loss before the update.
    pub loss: f32,
    /// Time in the network's forward pass.
    pub forward: Duration,
    /// Time computing the loss.
    pub loss_time: Duration,
    /// Time in the backward pass.
    pub backward: Duration,
    /// Time in the optimizer step.
    pub step: Duration,
}

impl StepFigures {
    /// The figures of a step whose parts began at `t[0]` (forward), `t[1]` (loss), `t[2]`
    /// (backward), `t[3]` (optimizer) and ended at `t[4]`.
    pub fn timed(loss: f32, t: [Instant; 5]) -> Self {
        Self {
            loss,
            forward: t[1] - t[0],
            loss_time: t[2] - t[1],
            backward: t[3] - t[2],
            step: t[4] - t[3],
        }
    }
}

/// What an engine is built from.
#[derive(Debug, Clone)]
pub struct Start {
    /// The network.
    pub config: espnetv2::Config,
    /// Its full `state_dict` under EdgeNets' key names (fresh draws and pretrained tensors).
    pub weights: Tensors,
    /// Adam's learning rate.
    pub lr: f64,
}

/// A training engine.
pub trait Engine {
    /// Its name, kept in `checkpoint.json` (a run resumes on the engine that wrote it).
    fn name(&self) -> &'static str;
    /// Trainable parameters.
    fn parameters(&self) -> usize;
    /// Sets Adam's learning rate for the steps that follow.
    fn set_lr(&mut self, lr: f64);
    /// One step: forward (train mode), the paper's loss (eq. 6-7; with the batch's soft targets
    /// their cross entropy in place of the label's), backward, Adam.
    fn step(&mut self, batch: &Batch, weighting: bool) -> Result<StepFigures, TrainError>;
    /// Eval-mode softmax (and decoder features at the input size when `want_feat`).
    fn eval(&self, images: Images, want_feat: bool) -> Result<EvalOut, TrainError>;
    /// Writes the weights to `model` and the optimizer state to `optim` (each complete
    /// before it has its name).
    fn save(&self, model: &Path, optim: &Path) -> Result<(), TrainError>;
    /// Reads what [`Engine::save`] wrote.
    fn load(&mut self, model: &Path, optim: &Path) -> Result<(), TrainError>;
    /// The network's `state_dict` as it is now, under EdgeNets' key names (the run exports
    /// it as `target.onnx` and `target.safetensors`, which PyTorch and `ghlog model import`
    /// read).
    fn state_dict(&self) -> Result<Tensors, TrainError>;
}

/// Builds an engine from a [`Start`].
pub type MakeEngine<'a> = dyn FnMut(Start) -> Result<Box<dyn Engine>, TrainError> + 'a;
