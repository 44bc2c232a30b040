//! Why training stopped, each cause its own variant.

use std::path::{Path, PathBuf};

use ghlog_nets::ModelError;

use crate::data;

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
    /// A checkpoint file (or a file of the run's directory) cannot be read, written or parsed.
    #[error("cannot {action} `{}`", path.display())]
    CheckpointFile {
        /// The file.
        path: PathBuf,
        /// What was done: `read`, `write`, `parse`, `create`.
        action: &'static str,
        /// Why not.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] ghlog_output::OutputError),
    /// `--init` weights that do not fit the encoder at this scale.
    #[error(
        "`{}` does not fit an ESPNetv2 encoder at `--scale {scale}`: {missing} of its encoder tensors are missing or of another shape (the first, `{first_key}`: {first_why}); {}",
        path.display(),
        match fits {
            Some(s) => format!("they are the weights of an ESPNetv2 at scale {s}: pass `--scale {s}`"),
            None => "they fit no ESPNetv2 scale ghlog trains (0.5, 1, 1.25, 1.5, 2): `--init` takes an ESPNetv2 (EdgeNets or MS2PL key names), such as a source model's weights".into(),
        }
    )]
    InitMismatch {
        /// The weights.
        path: PathBuf,
        /// The network scale.
        scale: f32,
        /// Encoder tensors missing or of another shape.
        missing: usize,
        /// The first of them.
        first_key: String,
        /// Why it does not fit.
        first_why: String,
        /// The scale the weights fit, if one does.
        fits: Option<f32>,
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
    /// Validation labels matched by log time to training frames of several recordings that
    /// share the time: which recording they label cannot be told.
    #[error("the validation label of log time {log_time_ns} in `{}` matches frames of {} recordings ({}) at that time: validation labels are matched by log time, so pass `--val-frames` with the recording they label", labels.display(), recordings.len(), recordings.join(", "))]
    ValidationAmbiguous {
        /// The labels.
        labels: PathBuf,
        /// The time.
        log_time_ns: u64,
        /// The recordings with a frame at it.
        recordings: Vec<String>,
    },
    /// A hand label trained on (`labels`) is also a validation label.
    #[error("the frame at log time {log_time_ns} has a hand label in `{}` (trained on) and a validation label: validation would score labels the model was trained on; keep the two sets apart", labels.display())]
    ValidatesOnTraining {
        /// The hand labels.
        labels: PathBuf,
        /// A frame in both.
        log_time_ns: u64,
    },
    /// `--targets soft` on frames without them.
    #[error("the frame at log time {log_time_ns} in {} has no soft targets for its {classes} classes (`<camera>/pseudolabel/distribution`, which `ghlog pseudolabel --fusion soft` writes into its log; an export holds hard labels only): make the labels with `--fusion soft`, or train with `--targets hard`", data.iter().map(|p| format!("`{}`", p.display())).collect::<Vec<_>>().join(", "))]
    NoSoftTargets {
        /// The training data.
        data: Vec<PathBuf>,
        /// The first frame without them.
        log_time_ns: u64,
        /// The dataset's classes.
        classes: usize,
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
    /// A setting outside the values it can take.
    #[error("`{option} {value}` {must}")]
    Setting {
        /// The option, as `ghlog train` spells it.
        option: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        must: &'static str,
    },
    /// `keep: best` without a validation set to pick by.
    #[error("keeping the best round needs a validation set (`--val`): the rounds are compared by its mIoU")]
    KeepBestWithoutVal,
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
    /// `--resume` of a run another engine wrote (the pure-Rust `burn` engine, retired).
    #[error("`--resume`: the run was trained on the `{was}` engine, which this ghlog no longer has (it trains on libtorch); train into a new directory")]
    OtherEngine {
        /// The run's engine.
        was: String,
    },
    /// The batch loader thread stopped (it panicked).
    #[error("the batch loader stopped")]
    Loader,
    /// `--device cuda[:N]` on a machine where libtorch finds no GPU.
    #[error("`--device {0}`: no CUDA device is usable here (libtorch finds no NVIDIA GPU, or no driver for one); train on `--device cpu`, or on a machine with a GPU")]
    NoCuda(crate::device::TrainDevice),
    /// `--device cuda:N` past the GPUs there are.
    #[error("`--device {device}`: there are {available} CUDA devices (0..{})", .available.saturating_sub(1))]
    CudaIndex {
        /// The device asked for.
        device: crate::device::TrainDevice,
        /// How many there are.
        available: usize,
    },
    /// A network the engine does not train.
    #[error("the libtorch engine trains MS2PL's ESPNetv2 (with the auxiliary decoder), not {0}")]
    Unsupported(&'static str),
    /// The network lacks an output the loss needs.
    #[error("the network has no {0}")]
    NoOutput(&'static str),
    /// libtorch raised an exception (a CUDA runtime missing, a device out of memory): its
    /// message, without the C++ backtrace.
    #[error("libtorch: {during}: {message}")]
    Torch {
        /// What the engine was doing.
        during: &'static str,
        /// libtorch's message.
        message: String,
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

/// A run-directory file that cannot be read, written or parsed (`action`), with the cause.
pub fn ck_file(
    path: &Path,
    action: &'static str,
    source: impl std::error::Error + Send + Sync + 'static,
) -> TrainError {
    TrainError::CheckpointFile {
        path: path.to_path_buf(),
        action,
        source: Box::new(source),
    }
}

pub(crate) fn ck_err(path: &Path, reason: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}
