//! Target-model training (paper stage 3, Algorithm 1): ESPNetv2 with the auxiliary branch,
//! trained on frames and pseudo-labels for rounds of epochs with [`crate::loss::rect_loss`],
//! the pseudo-labels updated by [`crate::proto`] between rounds, a checkpoint after every
//! epoch, validation IoU per round through `ghlog-score`, and an ONNX export at the end.
//!
//! Layout of the output directory:
//!
//! - `checkpoint.json`: the job, the epochs done, the current label set and the history; the
//!   file a resumed run starts from. It is replaced (temp file and rename) only after the
//!   files it names are complete, so a run killed at any moment resumes from the last epoch.
//! - `checkpoints/epoch-NNNN.{model,optim}.bpk`: weights and Adam state (burnpack).
//! - `labels/round-RR/<sample>.png`: updated pseudo-labels (at the input size).
//! - `val/round-RR/<log_time_ns>.png`: validation predictions, scored by `ghlog-score`.
//! - `target.onnx` (with ghlog's models config in its metadata), `target.models.json` and
//!   `train.json` (the report) when training ends.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use ghlog_infer::config::{ColorOrder, InputSpec, ModelsConfig, ResizeMode, SourceConfig};
use serde::{Deserialize, Serialize};

use crate::data::{self, Augment, Dataset, LabelGrid, IGNORE};
use crate::espnetv2::{self, EspNetV2};
use crate::layers::{resize_bilinear, Init};
use crate::loss::{rect_loss, Targets};
use crate::proto::{update_labels, PrototypeSum, UpdateRule};
use crate::rng::stream;
use crate::weights::{LoadReport, Weights};
use crate::{write_atomic, ModelError};

/// When the pseudo-labels are updated (paper section 5.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateStrategy {
    /// Never: the initial pseudo-labels throughout.
    Initial,
    /// Once, before round `update_after` (default: after three rounds).
    Once,
    /// Before every round from `update_after` on.
    EveryRound,
}

/// Where training runs. The GPU backend is a cargo feature of this crate (`wgpu`); the default
/// build trains on the CPU (burn's `flex` backend).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TrainDevice {
    /// The CPU.
    #[default]
    Cpu,
    /// The default wgpu adapter (feature `wgpu`).
    Wgpu,
}

impl TrainDevice {
    /// The burn device (with autodiff), or why this build cannot use it.
    pub fn device(self) -> Result<Device, TrainError> {
        match self {
            TrainDevice::Cpu => Ok(Device::flex().autodiff()),
            #[cfg(feature = "wgpu")]
            TrainDevice::Wgpu => {
                Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice).autodiff())
            }
            #[cfg(not(feature = "wgpu"))]
            TrainDevice::Wgpu => Err(TrainError::NoWgpu),
        }
    }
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
    /// Adam learning rate (fixed).
    pub lr: f64,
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
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            scale: 2.0,
            width: 480,
            height: 256,
            init: None,
            rounds: 10,
            epochs: 5,
            batch: 8,
            lr: 5e-4,
            seed: 0,
            update: UpdateStrategy::Once,
            update_after: 3,
            loss_weighting: true,
            rule: UpdateRule::default(),
            augment: Augment::default(),
            mean: [0.485, 0.456, 0.406],
            std: [0.229, 0.224, 0.225],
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
    /// The dataset (export directory or pseudo-label MCAP).
    pub data: PathBuf,
    /// Class names overriding the dataset's.
    pub classes: Option<Vec<String>>,
    /// Validation hand labels (what `ghlog score --gt` reads).
    pub val: Option<PathBuf>,
    /// Frames of the validation labels (default: the training dataset's).
    pub val_frames: Option<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// The options.
    pub options: TrainOptions,
}

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The dataset cannot be read.
    #[error(transparent)]
    Data(#[from] data::DataError),
    /// The network cannot be built, loaded or exported.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Scoring the validation set failed.
    #[error("validation: {0}")]
    Score(#[from] ghlog_score::job::ScoreError),
    /// A checkpoint cannot be written or read.
    #[error("{}: {reason}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// `--device wgpu` in a build without burn's wgpu backend.
    #[error("`--device wgpu`: this ghlog was built without burn's wgpu backend (rebuild with `cargo build --release -p ghlog --features train-wgpu`)")]
    NoWgpu,
    /// `--init` weights that do not fit the encoder at this scale.
    #[error("{}: the checkpoint does not fit an ESPNetv2 encoder at scale {scale} ({loaded} tensors loaded, {missing} encoder tensors missing or of another shape, first: {first})", path.display())]
    InitMismatch {
        /// The weights.
        path: PathBuf,
        /// The network scale.
        scale: f32,
        /// Tensors loaded.
        loaded: usize,
        /// Encoder tensors missing or of another shape.
        missing: usize,
        /// The first of them.
        first: String,
    },
    /// The training set is empty.
    #[error("the training data holds no sample")]
    NoSamples,
    /// No training frame has a validation label.
    #[error("no frame of {} has a validation label in `{}` (labels are matched by log time)", frames.display(), labels.display())]
    NoValidationFrames {
        /// The frames looked at.
        frames: PathBuf,
        /// The labels.
        labels: PathBuf,
    },
    /// Validation scored nothing.
    #[error("validation produced no score")]
    NoValidationScore,
    /// An input size ESPNetv2 cannot take.
    #[error("input {width}x{height}: ESPNetv2 needs a width and height that are multiples of 32")]
    InputSize {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// Rounds, epochs or batch of 0.
    #[error("rounds, epochs and batch size must be at least 1")]
    EmptySchedule,
    /// The output directory holds a run and `--resume` was not given.
    #[error("`{}` holds a training run; pass `--resume` to continue it or choose another output directory", .0.display())]
    RunExists(PathBuf),
    /// `--resume` with other options than the interrupted run's.
    #[error("`--resume` needs the same job as the interrupted run\n  was: {was}\n  now: {now}")]
    ResumeMismatch {
        /// The interrupted run's job.
        was: String,
        /// This one's.
        now: String,
    },
    /// The loss is NaN or infinite.
    #[error("the loss became {value} in round {round} epoch {epoch}; try a lower `--lr`")]
    Diverged {
        /// The loss.
        value: f32,
        /// Round.
        round: usize,
        /// Epoch.
        epoch: usize,
    },
}

fn ck_err(path: &Path, reason: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Round (0-based).
    pub round: usize,
    /// Epoch within the round (0-based).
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
    /// Of which preparing batches (crop, resize, normalise, flip, tensors).
    pub data_seconds: f64,
    /// Of which writing the checkpoint (and validating, at a round's end).
    pub checkpoint_seconds: f64,
}

/// One round's validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    /// Round (0-based).
    pub round: usize,
    /// Labelled share of the training labels the round trained on.
    pub label_coverage: f64,
    /// Validation mIoU (percent), when there is a validation set.
    pub val_miou: Option<f64>,
    /// Validation IoU per class (percent).
    pub val_iou: Vec<Option<f64>>,
}

/// What `checkpoint.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Checkpoint {
    version: u32,
    job: TrainJob,
    epochs_done: usize,
    model: Option<String>,
    optim: Option<String>,
    /// The round whose updated labels are current (`labels/round-RR`), if any.
    labels_round: Option<usize>,
    history: Vec<EpochRecord>,
    rounds: Vec<RoundRecord>,
}

/// Progress, as it happens.
#[derive(Debug, Clone)]
pub enum Progress {
    /// The network was built.
    Built {
        /// What the pretrained weights gave (when `init` is set).
        init: Option<LoadReport>,
        /// Trainable parameters.
        parameters: usize,
        /// Training samples.
        samples: usize,
    },
    /// Continuing from a checkpoint.
    Resumed {
        /// Epochs already done.
        epochs_done: usize,
    },
    /// The labels were updated before a round.
    LabelsUpdated {
        /// The round.
        round: usize,
        /// Labelled share after the update.
        coverage: f64,
        /// Labelled share before.
        before: f64,
    },
    /// An epoch ended (and was checkpointed).
    Epoch(EpochRecord),
    /// A round ended.
    Round(RoundRecord),
}

/// What a finished run wrote.
#[derive(Debug, Clone, Serialize)]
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
}

pub use ghlog_infer::embedded::MODELS_CONFIG_KEY;

/// The fresh layers when starting from pretrained weights: the two classifiers.
pub const CLASSIFIER_PREFIXES: [&str; 2] =
    ["bu_dec_l4.merge_layer.3.", "aux_decoder.merge_layer.3."];

fn coverage(labels: &[LabelGrid]) -> f64 {
    let total: usize = labels.iter().map(|l| l.ids.len()).sum();
    let labelled: usize = labels
        .iter()
        .map(|l| l.ids.iter().filter(|&&c| c != IGNORE).count())
        .sum();
    if total == 0 {
        0.0
    } else {
        labelled as f64 / total as f64
    }
}

fn build(
    opts: &TrainOptions,
    classes: usize,
    device: &Device,
) -> Result<(EspNetV2, Option<LoadReport>), TrainError> {
    device.seed(opts.seed);
    let weights = match &opts.init {
        Some(p) => Some(Weights::open(p)?.partial(&CLASSIFIER_PREFIXES)),
        None => None,
    };
    let init = Init {
        device: device.clone(),
        weights: weights.as_ref(),
    };
    let model = EspNetV2::new(
        &init,
        espnetv2::Config {
            scale: opts.scale,
            classes,
            variant: espnetv2::Variant::Ms2pl,
        },
    )?;
    let report = weights.as_ref().map(|w| w.report());
    if let (Some(r), Some(p)) = (&report, &opts.init) {
        let encoder_fresh = r
            .fresh
            .iter()
            .filter(|(k, _)| k.starts_with("base_net."))
            .count();
        if r.loaded == 0 || encoder_fresh > 0 {
            return Err(TrainError::InitMismatch {
                path: p.to_path_buf(),
                scale: opts.scale,
                loaded: r.loaded,
                missing: encoder_fresh,
                first: format!(
                    "{:?}",
                    r.fresh.iter().find(|(k, _)| k.starts_with("base_net."))
                ),
            });
        }
    }
    Ok((model, report))
}

/// Eval-mode outputs of a batch.
struct EvalOut {
    /// Main-branch softmax `[n, C, H, W]`.
    probs: Vec<f32>,
    /// Decoder features at the input size `[n, D, H, W]` (bilinear, as the logits are
    /// upsampled), when asked for.
    feat: Option<Vec<f32>>,
    /// `D`.
    dim: usize,
}

fn eval_batch(
    model: &EspNetV2,
    x: Vec<f32>,
    n: usize,
    h: usize,
    w: usize,
    want_feat: bool,
) -> Result<EvalOut, ModelError> {
    let device = model
        .devices()
        .into_iter()
        .next()
        .unwrap_or_else(Device::flex);
    let x = Tensor::<4>::from_data(TensorData::new(x, [n, 3, h, w]), &device);
    let o = model.forward(x);
    let probs = burn::tensor::activation::softmax(o.out, 1);
    let dim = o.feat.dims()[1];
    let feat = if want_feat {
        Some(crate::export::host(resize_bilinear(o.feat, h, w))?)
    } else {
        None
    };
    Ok(EvalOut {
        probs: crate::export::host(probs)?,
        feat,
        dim,
    })
}

fn argmax_planes(probs: &[f32], classes: usize, plane: usize) -> Vec<u8> {
    (0..plane)
        .map(|i| {
            let mut best = 0;
            for c in 1..classes {
                if probs[c * plane + i] > probs[best * plane + i] {
                    best = c;
                }
            }
            best as u8
        })
        .collect()
}

fn save_png_atomic(path: &Path, l: &LabelGrid) -> Result<(), TrainError> {
    let img = image::GrayImage::from_raw(l.width, l.height, l.ids.clone())
        .ok_or_else(|| ck_err(path, "label size"))?;
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| ck_err(path, e))?;
    write_atomic(path, &bytes)?;
    Ok(())
}

fn write_json_atomic<T: Serialize>(path: &Path, v: &T) -> Result<(), TrainError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| ck_err(path, e))? + "\n";
    write_atomic(path, text.as_bytes())?;
    Ok(())
}

fn rel(out: &Path, p: &Path) -> String {
    p.strip_prefix(out).unwrap_or(p).display().to_string()
}

/// The label update before round `round` (eq. 8-10 over the whole training set, eval mode).
fn relabel(
    model: &EspNetV2,
    ds: &Dataset,
    labels: &[LabelGrid],
    opts: &TrainOptions,
) -> Result<Vec<LabelGrid>, TrainError> {
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    let classes = ds.classes.len();
    let batch = opts.batch.max(1);
    let current: Vec<Vec<u8>> = labels
        .iter()
        .map(|l| l.resize_nearest(opts.width, opts.height).ids)
        .collect();
    // Pass 1: prototypes under the current labels. Pass 2: the update. The outputs are
    // recomputed rather than kept (a dataset's worth of features does not fit in memory).
    let mut sums: Option<PrototypeSum> = None;
    let run = |start: usize, n: usize| -> Result<(Vec<f32>, Vec<f32>, usize), TrainError> {
        let mut x = vec![0.0f32; n * 3 * plane];
        for (k, s) in ds.samples[start..start + n].iter().enumerate() {
            data::whole(&s.image, &spec, &mut x[k * 3 * plane..(k + 1) * 3 * plane]);
        }
        let o = eval_batch(model, x, n, h, w, true)?;
        Ok((o.probs, o.feat.unwrap_or_default(), o.dim))
    };
    for start in (0..ds.samples.len()).step_by(batch) {
        let n = batch.min(ds.samples.len() - start);
        let (_, feat, dim) = run(start, n)?;
        let acc = sums.get_or_insert_with(|| PrototypeSum::new(dim, classes));
        for k in 0..n {
            acc.add(
                &feat[k * dim * plane..(k + 1) * dim * plane],
                &current[start + k],
            );
        }
    }
    let protos = sums.map(|s| s.finish()).ok_or(TrainError::NoSamples)?;
    let mut out = Vec::with_capacity(ds.samples.len());
    for start in (0..ds.samples.len()).step_by(batch) {
        let n = batch.min(ds.samples.len() - start);
        let (probs, feat, dim) = run(start, n)?;
        for k in 0..n {
            let mut ids = vec![IGNORE; plane];
            update_labels(
                &probs[k * classes * plane..(k + 1) * classes * plane],
                &feat[k * dim * plane..(k + 1) * dim * plane],
                &protos,
                &opts.rule,
                &mut ids,
            );
            out.push(LabelGrid {
                width: opts.width,
                height: opts.height,
                ids,
            });
        }
    }
    Ok(out)
}

struct Validation {
    gt: ghlog_score::job::FrameSource,
    /// (log time, frame) pairs with a hand label.
    frames: Vec<(u64, data::RgbFrame)>,
}

fn validation(job: &TrainJob, ds: &Dataset) -> Result<Option<Validation>, TrainError> {
    let Some(val) = &job.val else {
        return Ok(None);
    };
    let gt = ghlog_score::job::FrameSource::parse(&val.display().to_string());
    let times = ghlog_score::job::label_times(&gt)?;
    let pool: Vec<(u64, data::RgbFrame)> = match &job.val_frames {
        Some(p) => data::load(p, Some(&ds.classes))?
            .samples
            .into_iter()
            .map(|s| (s.log_time_ns, s.image))
            .collect(),
        None => ds
            .samples
            .iter()
            .map(|s| (s.log_time_ns, s.image.clone()))
            .collect(),
    };
    let mut frames: Vec<(u64, data::RgbFrame)> = Vec::new();
    for (t, img) in pool {
        if times.contains(&t) && !frames.iter().any(|(u, _)| *u == t) {
            frames.push((t, img));
        }
    }
    if frames.is_empty() {
        return Err(TrainError::NoValidationFrames {
            frames: job.val_frames.as_ref().unwrap_or(&job.data).clone(),
            labels: val.to_path_buf(),
        });
    }
    Ok(Some(Validation { gt, frames }))
}

fn validate(
    model: &EspNetV2,
    v: &Validation,
    opts: &TrainOptions,
    classes: &[String],
    dir: &Path,
) -> Result<ghlog_score::confusion::Metrics, TrainError> {
    fs_err::create_dir_all(dir).map_err(|e| ck_err(dir, e))?;
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    for chunk in v.frames.chunks(opts.batch.max(1)) {
        let mut x = vec![0.0f32; chunk.len() * 3 * plane];
        for (k, (_, img)) in chunk.iter().enumerate() {
            data::whole(img, &spec, &mut x[k * 3 * plane..(k + 1) * 3 * plane]);
        }
        let probs = eval_batch(model, x, chunk.len(), h, w, false)?.probs;
        for (k, (t, img)) in chunk.iter().enumerate() {
            let c = classes.len();
            let ids = argmax_planes(&probs[k * c * plane..(k + 1) * c * plane], c, plane);
            let pred = LabelGrid {
                width: opts.width,
                height: opts.height,
                ids,
            }
            .resize_nearest(img.width, img.height);
            save_png_atomic(&dir.join(format!("{t}.png")), &pred)?;
        }
    }
    let report = ghlog_score::job::score(&ghlog_score::job::ScoreSettings {
        gt: v.gt.clone(),
        preds: vec![(
            "target".into(),
            ghlog_score::job::FrameSource::Dir(dir.to_path_buf()),
        )],
        classes: classes.to_vec(),
        ignore: IGNORE,
        gt_colors: None,
        strict: false,
        per_frame: false,
    })?;
    report
        .predictions
        .into_iter()
        .next()
        .map(|p| p.metrics)
        .ok_or(TrainError::NoValidationScore)
}

fn percent(v: Option<f64>) -> Option<f64> {
    v.map(|x| (x * 1e4).round() / 1e2)
}

/// The models config of a trained model: one source whose classes are the target classes.
pub fn models_config(classes: &[String], model_file: &str, input: InputSpec) -> ModelsConfig {
    ModelsConfig {
        target_classes: classes.to_vec(),
        sources: vec![SourceConfig {
            name: "target".into(),
            model: PathBuf::from(model_file),
            preset: None,
            input,
            classes: classes.to_vec(),
            to_target: classes.iter().map(|c| (c.clone(), c.clone())).collect(),
            output: Some("logits".into()),
            aux_output: Some("aux".into()),
        }],
    }
}

/// Runs (or, with `resume`, continues) a training job, reporting progress to `progress`.
pub fn train(
    job: &TrainJob,
    resume: bool,
    on: TrainDevice,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport, TrainError> {
    let opts = &job.options;
    let device = on.device()?;
    if opts.width == 0
        || opts.height == 0
        || !opts.width.is_multiple_of(32)
        || !opts.height.is_multiple_of(32)
    {
        return Err(TrainError::InputSize {
            width: opts.width,
            height: opts.height,
        });
    }
    if opts.rounds == 0 || opts.epochs == 0 || opts.batch == 0 {
        return Err(TrainError::EmptySchedule);
    }
    let out = &job.out;
    let ck_path = out.join("checkpoint.json");
    let previous: Option<Checkpoint> = if ck_path.exists() {
        if !resume {
            return Err(TrainError::RunExists(out.to_path_buf()));
        }
        let text = fs_err::read_to_string(&ck_path).map_err(|e| ck_err(&ck_path, e))?;
        let ck: Checkpoint = serde_json::from_str(&text).map_err(|e| ck_err(&ck_path, e))?;
        if ck.job != *job {
            let was = serde_json::to_string(&ck.job).unwrap_or_default();
            let now = serde_json::to_string(job).unwrap_or_default();
            return Err(TrainError::ResumeMismatch { was, now });
        }
        Some(ck)
    } else {
        None
    };
    let ds = data::load(&job.data, job.classes.as_deref())?;
    let classes = ds.classes.clone();
    let val = validation(job, &ds)?;
    for d in ["checkpoints", "labels", "val"] {
        fs_err::create_dir_all(out.join(d)).map_err(|e| ck_err(&out.join(d), e))?;
    }

    let (mut model, init_report) = build(opts, classes.len(), &device)?;
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let mut ck = Checkpoint {
        version: 1,
        job: job.clone(),
        epochs_done: 0,
        model: None,
        optim: None,
        labels_round: None,
        history: Vec::new(),
        rounds: Vec::new(),
    };
    progress(&Progress::Built {
        init: init_report,
        parameters: model.num_params(),
        samples: ds.samples.len(),
    });
    let mut labels: Vec<LabelGrid> = ds.samples.iter().map(|s| s.label.clone()).collect();
    if let Some(prev) = previous {
        if let (Some(m), Some(o)) = (&prev.model, &prev.optim) {
            let (mp, op) = (out.join(m), out.join(o));
            let record =
                burn::store::ModuleRecord::load(&mp).map_err(|e| ck_err(&mp, format!("{e:?}")))?;
            model = model
                .try_load_record(record)
                .map_err(|e| ck_err(&mp, format!("{e:?}")))?;
            optim = optim.load(&op).map_err(|e| ck_err(&op, format!("{e:?}")))?;
        }
        if let Some(r) = prev.labels_round {
            labels = load_labels(out, r, &ds, opts)?;
        }
        ck = prev;
        progress(&Progress::Resumed {
            epochs_done: ck.epochs_done,
        });
    }

    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    let total = opts.rounds * opts.epochs;
    for e in ck.epochs_done..total {
        let (round, epoch) = (e / opts.epochs, e % opts.epochs);
        if epoch == 0 && opts.updates_before(round) && ck.labels_round != Some(round) {
            let before = coverage(&labels);
            let updated = relabel(&model.valid(), &ds, &labels, opts)?;
            let dir = out.join("labels").join(format!("round-{round:02}"));
            fs_err::create_dir_all(&dir).map_err(|e| ck_err(&dir, e))?;
            for (s, l) in ds.samples.iter().zip(&updated) {
                save_png_atomic(&dir.join(format!("{}.png", s.name)), l)?;
            }
            labels = updated;
            ck.labels_round = Some(round);
            write_json_atomic(&ck_path, &ck)?;
            progress(&Progress::LabelsUpdated {
                round,
                coverage: coverage(&labels),
                before,
            });
        }
        // One epoch: a shuffle of its own, an augmentation stream per (epoch, sample).
        let started = Instant::now();
        let mut order: Vec<usize> = (0..ds.samples.len()).collect();
        stream(opts.seed, &[1, e as u64]).shuffle(&mut order);
        let (mut loss_sum, mut steps, mut images) = (0.0f64, 0usize, 0usize);
        let mut times = [Duration::ZERO; 5]; // data, forward, loss, backward, step
        for chunk in order.chunks(opts.batch) {
            let t0 = Instant::now();
            let n = chunk.len();
            let mut x = vec![0.0f32; n * 3 * plane];
            let mut y = vec![IGNORE; n * plane];
            for (k, &i) in chunk.iter().enumerate() {
                let mut rng = stream(opts.seed, &[2, e as u64, i as u64]);
                data::augmented(
                    &ds.samples[i].image,
                    &labels[i],
                    &spec,
                    &opts.augment,
                    &mut rng,
                    &mut x[k * 3 * plane..(k + 1) * 3 * plane],
                    &mut y[k * plane..(k + 1) * plane],
                );
            }
            let xt = Tensor::<4>::from_data(TensorData::new(x, [n, 3, h, w]), &device);
            let targets = Targets::new(&y, n, h, w, &device);
            let t1 = Instant::now();
            let o = model.forward(xt);
            let t2 = Instant::now();
            let loss = rect_loss(o.out, o.aux, &targets, opts.loss_weighting);
            let value = loss.clone().into_scalar::<f32>();
            let t3 = Instant::now();
            let grads = loss.backward();
            let grads = GradientsParams::from_grads(grads, &model);
            let t4 = Instant::now();
            model = optim.step(opts.lr, model, grads);
            let t5 = Instant::now();
            for (acc, d) in times
                .iter_mut()
                .zip([t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4])
            {
                *acc += d;
            }
            if !value.is_finite() {
                return Err(TrainError::Diverged {
                    value,
                    round,
                    epoch,
                });
            }
            loss_sum += f64::from(value);
            steps += 1;
            images += n;
        }
        let trained = Instant::now();
        let mut record = EpochRecord {
            round,
            epoch,
            loss: loss_sum / steps.max(1) as f64,
            images,
            seconds: 0.0,
            forward_seconds: times[1].as_secs_f64(),
            loss_seconds: times[2].as_secs_f64(),
            backward_seconds: times[3].as_secs_f64(),
            step_seconds: times[4].as_secs_f64(),
            data_seconds: times[0].as_secs_f64(),
            checkpoint_seconds: 0.0,
        };
        let round_record = if epoch + 1 == opts.epochs {
            let metrics = match &val {
                Some(v) => Some(validate(
                    &model.valid(),
                    v,
                    opts,
                    &classes,
                    &out.join("val").join(format!("round-{round:02}")),
                )?),
                None => None,
            };
            let r = RoundRecord {
                round,
                label_coverage: coverage(&labels),
                val_miou: percent(metrics.as_ref().and_then(|m| m.miou)),
                val_iou: metrics
                    .map(|m| m.iou.into_iter().map(percent).collect())
                    .unwrap_or_default(),
            };
            ck.rounds.push(r.clone());
            Some(r)
        } else {
            None
        };
        // The checkpoint: weights and optimizer state under new names, then the pointer.
        let stem = format!("checkpoints/epoch-{:04}", e + 1);
        let (m_rel, o_rel) = (format!("{stem}.model.bpk"), format!("{stem}.optim.bpk"));
        save_record(&model, &out.join(&m_rel))?;
        save_optim(&optim, &out.join(&o_rel))?;
        let old = (ck.model.take(), ck.optim.take());
        ck.model = Some(m_rel);
        ck.optim = Some(o_rel);
        ck.epochs_done = e + 1;
        record.checkpoint_seconds = trained.elapsed().as_secs_f64();
        record.seconds = started.elapsed().as_secs_f64();
        ck.history.push(record.clone());
        write_json_atomic(&ck_path, &ck)?;
        for f in [old.0, old.1].into_iter().flatten() {
            let _ = fs_err::remove_file(out.join(f));
        }
        progress(&Progress::Epoch(record));
        if let Some(r) = round_record {
            progress(&Progress::Round(r));
        }
    }

    // Export: the trained network (eval mode) with its models config in the metadata.
    let onnx_path = out.join("target.onnx");
    let cfg = models_config(&classes, "target.onnx", spec.clone());
    let cfg_text = serde_json::to_string_pretty(&cfg).map_err(|e| ck_err(&onnx_path, e))?;
    let (mut b, x) = crate::export::OnnxBuilder::new("espnetv2", h, w);
    model.valid().onnx(&mut b, &x)?;
    b.metadata(MODELS_CONFIG_KEY, &cfg_text);
    // The job without its output directory: the same training gives the same bytes anywhere.
    let mut provenance = job.clone();
    provenance.out = PathBuf::new();
    b.metadata(
        "ghlog.train",
        &serde_json::to_string(&provenance).unwrap_or_default(),
    );
    write_atomic(&onnx_path, &b.finish("ghlog-train"))?;
    let cfg_path = out.join("target.models.json");
    write_atomic(&cfg_path, (cfg_text + "\n").as_bytes())?;
    let report = TrainReport {
        onnx: onnx_path,
        models_config: cfg_path,
        history: ck.history.clone(),
        rounds: ck.rounds.clone(),
        classes,
        warnings: ds.warnings.clone(),
    };
    write_json_atomic(&out.join("train.json"), &report)?;
    Ok(report)
}

fn tmp_of(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

fn save_record(model: &EspNetV2, path: &Path) -> Result<(), TrainError> {
    let tmp = tmp_of(path);
    // Batch norm's running statistics hold their latest update pending per thread; `valid()`
    // folds it in (as the next training step would), so the record has the current values.
    let _ = model.valid();
    model
        .clone()
        .into_record()
        .save(&tmp)
        .map_err(|e| ck_err(path, format!("{e:?}")))?;
    fs_err::rename(&tmp, path).map_err(|e| ck_err(path, e))
}

fn save_optim(optim: &burn::optim::ModuleOptimizer, path: &Path) -> Result<(), TrainError> {
    let tmp = tmp_of(path);
    optim
        .save(&tmp)
        .map_err(|e| ck_err(path, format!("{e:?}")))?;
    fs_err::rename(&tmp, path).map_err(|e| ck_err(path, e))
}

fn load_labels(
    out: &Path,
    round: usize,
    ds: &Dataset,
    opts: &TrainOptions,
) -> Result<Vec<LabelGrid>, TrainError> {
    let dir = out.join("labels").join(format!("round-{round:02}"));
    ds.samples
        .iter()
        .map(|s| {
            let p = dir.join(format!("{}.png", s.name));
            let bytes = fs_err::read(&p).map_err(|e| ck_err(&p, e))?;
            let g = image::load_from_memory(&bytes)
                .map_err(|e| ck_err(&p, e))?
                .to_luma8();
            if (g.width(), g.height()) != (opts.width, opts.height) {
                return Err(ck_err(&p, "updated label of another size than the input"));
            }
            Ok(LabelGrid {
                width: g.width(),
                height: g.height(),
                ids: g.into_raw(),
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

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn update_strategies_follow_the_paper() {
        let at = |update, after| {
            let o = TrainOptions {
                update,
                update_after: after,
                ..TrainOptions::default()
            };
            (0..10).filter(|&r| o.updates_before(r)).collect::<Vec<_>>()
        };
        // Once after three rounds (15 epochs), every round after the first three, or never.
        assert_eq!(at(UpdateStrategy::Once, 3), vec![3]);
        assert_eq!(
            at(UpdateStrategy::EveryRound, 3),
            (3..10).collect::<Vec<_>>()
        );
        assert_eq!(at(UpdateStrategy::Initial, 3), Vec::<usize>::new());
        // Round 0 always trains on the initial labels.
        assert_eq!(
            at(UpdateStrategy::EveryRound, 0),
            (1..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_trained_models_config_is_an_identity_mapping() {
        let classes: Vec<String> = ["plant", "artificial_object", "ground"]
            .map(String::from)
            .to_vec();
        let cfg = models_config(&classes, "target.onnx", TrainOptions::default().input());
        let dir = std::env::temp_dir();
        // validate() checks the model file; write a stub that starts like an ONNX ModelProto.
        let stub = dir.join(format!("ghlog-cfg-{}.onnx", std::process::id()));
        std::fs::write(&stub, [0x08, 0x08, 0x12, 0x00]).unwrap();
        let mut cfg2 = cfg.clone();
        cfg2.sources[0].model = stub.clone();
        let sources = cfg2.validate(&dir);
        std::fs::remove_file(&stub).unwrap();
        let sources = sources.unwrap();
        assert_eq!(sources.len(), 1);
        assert_eq!(sources[0].to_target, vec![0, 1, 2]);
        assert_eq!(sources[0].input.width, 480);
    }
}
