//! Why a review job stopped, each cause its own variant.

use std::path::PathBuf;

/// Why the job stopped.
#[derive(Debug, thiserror::Error)]
pub enum ReviewError {
    /// A log cannot be read.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
    /// A labelled log's frames cannot be read (a message that does not decode, no labels of the
    /// kind asked for): the frame layer's reader says which.
    #[error(transparent)]
    Labelled(#[from] ghlog_frames::labelled::LabelledError),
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
    /// An input that is not there.
    #[error("`{}` does not exist", .0.display())]
    Missing(PathBuf),
    /// An annotation file (a manifest, a CVAT or Label Studio export) is wrong.
    #[error("`{}`: {reason}", path.display())]
    Annotation {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}
