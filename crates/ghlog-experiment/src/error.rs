//! Why a study cannot run or be assembled.

use std::path::PathBuf;

/// Why a command a study runs failed: the command's own error, with its causes.
pub type StepError = Box<dyn std::error::Error + Send + Sync>;

/// A study's error.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A spec that cannot be run.
    #[error("study spec {origin}: {reason}")]
    Spec {
        /// The file, or the named study.
        origin: String,
        /// What is wrong.
        reason: String,
    },
    /// A spec file that is not valid JSON of the spec schema.
    #[error("study spec {origin} is not valid JSON of the spec schema (`schemas/experiment-spec.schema.json`)")]
    SpecJson {
        /// The file.
        origin: String,
        /// Why not.
        #[source]
        source: serde_json::Error,
    },
    /// The test data overlaps the training data.
    #[error("{0}")]
    Overlap(String),
    /// A command a cell runs failed.
    #[error("cell `{cell}`: `ghlog {command}` failed")]
    Step {
        /// The cell (or `sources` for the shared inference pass).
        cell: String,
        /// The command line after `ghlog`.
        command: String,
        /// Its error.
        #[source]
        source: StepError,
    },
    /// Scoring failed.
    #[error("cell `{cell}`: scoring: {source}")]
    Score {
        /// The cell.
        cell: String,
        /// Why.
        #[source]
        source: ghlog_score::job::ScoreError,
    },
    /// A log or label file cannot be read.
    #[error("`{path}`: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// An output cannot be written.
    #[error("cannot write `{path}`: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// An input the study names is not there.
    #[error("`{}` ({what}) does not exist", path.display())]
    Missing {
        /// The path given.
        path: PathBuf,
        /// Which input (`--models`, `--train`, ...).
        what: &'static str,
    },
    /// The output directory holds something else.
    #[error("`{0}` holds files that are not a ghlog experiment's; choose a new or empty directory (or the `-o` of an earlier run of the study to resume it)")]
    NotAnExperiment(PathBuf),
    /// Shard results that do not make one study.
    #[error("{0}")]
    Merge(String),
}

impl ExperimentError {
    /// A read error.
    pub fn read(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Self::Read {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }

    /// A write error.
    pub fn write(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Self::Write {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}
