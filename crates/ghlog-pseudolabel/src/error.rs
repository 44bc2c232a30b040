//! Why a run stopped, each cause its own variant, and how an engine should treat it.

use std::path::PathBuf;

use ghlog_infer::runtime::InferError;
use ghlog_mcap::write::WriteError;
use ghlog_mcap::ReadError;

/// Why the job stopped.
#[derive(Debug, thiserror::Error)]
pub enum PseudolabelError {
    /// The models config is wrong.
    #[error(transparent)]
    Config(#[from] ghlog_infer::config::ConfigError),
    /// ONNX Runtime or a model failed.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// The input cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// A setting outside the values it can take.
    #[error("`{option} {value}` {must}")]
    Setting {
        /// The option, as `ghlog pseudolabel` spells it.
        option: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        must: &'static str,
    },
    /// Weighted fusion without its reliability file, or the file without weighted fusion.
    #[error("`--fusion weighted` and `--reliability FILE` go together (the file: `ghlog score --reliability-out FILE` on hand-labelled frames)")]
    WeightedNeedsReliability,
    /// The output exists.
    #[error("output `{0}` exists")]
    OutputExists(PathBuf),
    /// A model produced NaN or infinite logits.
    #[error("source `{source_name}` produced NaN or infinite logits for the frame of `{topic}` at log time {log_time_ns}: the model (or its export) is broken")]
    NonFinite {
        /// The source.
        source_name: String,
        /// Camera topic.
        topic: String,
        /// Log time of the frame.
        log_time_ns: u64,
    },
    /// The input already has the label topic this run would write (it was labelled before).
    #[error("the input already has `{0}`: it was labelled before; label the original log, or write other topics (`ghlog segment` writes `/segmentation`)")]
    LabelsExist(String),
    /// Two camera topics would write one label topic.
    #[error("camera topics `{first}` and `{second}` would both be labelled on `{base}/...`; pick one with `--topic`")]
    LabelTopicClash {
        /// The first camera.
        first: String,
        /// The second.
        second: String,
        /// Their label base.
        base: String,
    },
    /// `resume` where the interrupted run labelled another frame selection.
    #[error("`--resume`: the interrupted run of `{}` labelled another frame selection (`--start`, `--end`, `--every`, `--hz`); resume it with the same options, or run without `--resume` to start afresh", .0.display())]
    ResumeSelection(PathBuf),
    /// `resume` and `export` together (the export needs every frame decoded again).
    #[error("`--resume` cannot be combined with `--export`: the export needs every frame decoded, so nothing could be resumed")]
    ResumeWithExport,
    /// The export directory holds files and `overwrite` was not given.
    #[error("export directory `{0}` is not empty")]
    ExportNotEmpty(PathBuf),
    /// The output would replace the input.
    #[error("output `{0}` is the input; ghlog never modifies an input log")]
    OutputIsInput(PathBuf),
    /// No camera topic.
    #[error("no image topic to label in `{path}`{}", if .selected.is_empty() { String::new() } else { format!(" matching {}", .selected.join(", ")) })]
    NoImageTopic {
        /// The log.
        path: PathBuf,
        /// The globs.
        selected: Vec<String>,
    },
    /// Image topics, but none a colour camera (and no `--topic`).
    #[error("no colour camera to label in `{}`: {skipped}", path.display())]
    NoColourCamera {
        /// The log.
        path: PathBuf,
        /// The image topics and why each is not labelled by default.
        skipped: String,
    },
    /// `--min-confidence` names a class the models config does not have.
    #[error(
        "`--min-confidence`: `{class}` is not a target class of the models config (it has {known})"
    )]
    UnknownThresholdClass {
        /// The class named.
        class: String,
        /// The target classes, listed.
        known: String,
    },
    /// The reliability file of weighted fusion cannot be used.
    #[error("reliability file `{}`: {reason}", path.display())]
    Reliability {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The reliability file cannot be read.
    #[error("cannot read the reliability file `{}`", path.display())]
    ReliabilityIo {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The reliability file is not one.
    #[error("`{}` is not a reliability file (`ghlog score --reliability-out` writes them)", path.display())]
    ReliabilityJson {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// A bad glob.
    #[error("`--topic {0}` is not a valid glob")]
    BadGlob(String),
    /// The export directory cannot be written.
    #[error("cannot write `{path}`")]
    Export {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A pipeline thread stopped unexpectedly.
    #[error("internal error: {0}")]
    Internal(String),
}

impl PseudolabelError {
    /// How this failure should be treated (`docs/fleet.md`).
    pub fn failure(&self) -> ghlog_mcap::Failure {
        use ghlog_mcap::Failure;
        match self {
            PseudolabelError::Read(r) => r.failure(),
            PseudolabelError::Write(w) => w.failure(),
            PseudolabelError::Export { .. } => Failure::Retry,
            PseudolabelError::NoImageTopic { .. }
            | PseudolabelError::NoColourCamera { .. }
            | PseudolabelError::LabelTopicClash { .. } => Failure::BadInput,
            PseudolabelError::Infer(InferError::Run { .. }) => Failure::Retry,
            _ => Failure::Error,
        }
    }
}
