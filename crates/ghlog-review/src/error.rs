//! Why a review job stopped, each cause its own variant.

use std::path::PathBuf;

/// Why the job stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    /// A log cannot be read.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
    /// A message of a log cannot be decoded.
    #[error("`{}`: topic `{topic}` at log time {log_time_ns}: {reason}", path.display())]
    Frame {
        /// The log.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's log time.
        log_time_ns: u64,
        /// Why.
        reason: String,
    },
    /// A log holds no labels of the kind asked for.
    #[error("`{}` has no `<camera>/{label}` topic: is it the output of `ghlog {label}`?", path.display())]
    NoLabels {
        /// The log.
        path: PathBuf,
        /// The label name (`pseudolabel`).
        label: String,
    },
    /// Two inputs disagree on the target classes.
    #[error("`{}` labels the classes {theirs}, but `{}` labels {ours}: select from logs of one models config", second.display(), first.display())]
    Classes {
        /// The first log.
        first: PathBuf,
        /// Its classes.
        ours: String,
        /// The log that differs.
        second: PathBuf,
        /// Its classes.
        theirs: String,
    },
    /// The output cannot be written.
    #[error(transparent)]
    Output(#[from] ghlog_output::OutputError),
    /// The output directory holds files.
    #[error("output directory `{}` is not empty (pass `--overwrite` to write into it)", .0.display())]
    NotEmpty(PathBuf),
    /// An annotation file (a manifest, a CVAT or Label Studio export) is wrong.
    #[error("`{}`: {reason}", path.display())]
    Annotation {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl From<ghlog_frames::labelled::LabelledError> for ReviewError {
    fn from(e: ghlog_frames::labelled::LabelledError) -> Self {
        use ghlog_frames::labelled::LabelledError;
        match e {
            LabelledError::Read(e) => ReviewError::Read(e),
            LabelledError::Frame {
                path,
                topic,
                log_time_ns,
                reason,
            } => ReviewError::Frame {
                path,
                topic,
                log_time_ns,
                reason,
            },
            LabelledError::NoLabels { path, label } => ReviewError::NoLabels { path, label },
        }
    }
}
