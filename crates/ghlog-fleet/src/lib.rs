//! The contract with a distributed engine (Ray, Kubernetes Indexed Jobs, Slurm arrays, AWS
//! Batch), as a library: [`plan()`] writes a manifest of input logs; a per-log command runs the
//! shard `--shard-index I --shard-count N` of it ([`shard::select`]: lines `k` with
//! `k % N == I`, the index also from the scheduler's variables), skips logs whose result record
//! says they are done for the same input digest and the same job ([`record::run_shard`]), and
//! writes one result record per log. How each log failed comes from the library error itself
//! ([`ghlog_mcap::Failure`]); the binary maps a shard's [`record::Summary`] to an exit code.
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod plan;
pub mod record;
pub mod shard;

use std::path::PathBuf;

pub use plan::{plan, read_manifest, Entry};
pub use record::{run_shard, settings_digest, LogFailure, LogResult, Summary};

/// Why a manifest or shard cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// An input of `plan` does not exist.
    #[error("`{0}` does not exist")]
    Missing(PathBuf),
    /// `plan` found no log.
    #[error("no `.mcap` file in {0}")]
    NoLogs(String),
    /// A manifest line does not parse.
    #[error("manifest `{path}` line {line} is not a manifest entry")]
    BadManifest {
        /// The manifest.
        path: PathBuf,
        /// Its line (1-based).
        line: usize,
        /// What is wrong.
        #[source]
        source: serde_json::Error,
    },
    /// The manifest would replace an MCAP log.
    #[error("`{}` is an MCAP log: ghlog never writes a manifest over a log, even with `--overwrite` (did the shell expand `-o logs/*.mcap`?)", .0.display())]
    OverLog(PathBuf),
    /// The shard options are wrong (a usage error).
    #[error("{0}")]
    Usage(String),
    /// A file cannot be read or written.
    #[error("`{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The manifest cannot be written (it exists, or is an input).
    #[error(transparent)]
    Output(#[from] ghlog_output::OutputError),
    /// A log cannot be read as a file.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
}

impl FleetError {
    fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
