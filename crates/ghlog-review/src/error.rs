//! Why a review job stopped, each cause its own variant.

use std::path::{Path, PathBuf};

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
    /// A file that cannot be read.
    #[error("cannot read `{}`", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A frame or a mask that does not decode as an image.
    #[error("`{}` does not decode as an image", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: image::ImageError,
    },
    /// A pseudo-label that is not a class-id label PNG.
    #[error("`{}` is not a class-id label PNG", path.display())]
    Label {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: ghlog_labels::png::LabelError,
    },
    /// A JSON file (or a line of a JSON-lines file) that does not parse as what it must be.
    #[error("`{}`{}: not {what}", path.display(), line.map(|n| format!(" line {n}")).unwrap_or_default())]
    Json {
        /// The file.
        path: PathBuf,
        /// The line, in a JSON-lines file.
        line: Option<usize>,
        /// What it must be.
        what: &'static str,
        /// Why not.
        #[source]
        source: serde_json::Error,
    },
    /// An annotation file (a manifest, a CVAT or Label Studio export) is wrong.
    #[error("`{}`: {reason}", path.display())]
    Annotation {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

impl ReviewError {
    /// A file that cannot be read.
    pub(crate) fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A file that does not decode as an image.
    pub(crate) fn image(path: &Path, source: image::ImageError) -> Self {
        Self::Image {
            path: path.to_path_buf(),
            source,
        }
    }

    /// JSON (at `line` of a JSON-lines file) that is not `what`.
    pub(crate) fn json(
        path: &Path,
        line: Option<usize>,
        what: &'static str,
        source: serde_json::Error,
    ) -> Self {
        Self::Json {
            path: path.to_path_buf(),
            line,
            what,
            source,
        }
    }
}
