//! Target-model training, the paper's stage 3 (Algorithm 1): the training loop ([`train`]) over
//! frames and pseudo-labels ([`data`]), the label update between rounds ([`proto`],
//! [`relabel`]), validation, checkpoints, and the ONNX export of the trained network (through
//! `ghlog_nets`). The network's arithmetic is an [`engine::Engine`]'s: libtorch, in the trainer
//! process of the `ghlog-torch` crate, which `ghlog train` talks to through [`remote`].
//!
//! This crate links no framework: `ghlog` uses it for the job's types and the trainer
//! contract.
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]
#![deny(missing_docs)]

use std::path::Path;

mod checkpoint;
pub mod data;
mod device;
pub mod engine;
mod epoch;
mod error;
mod options;
pub mod proto;
pub mod relabel;
pub mod remote;
mod report;
mod schedule;
pub mod train;
mod validation;

pub use error::{ck_file, TrainError};

/// Writes a file through a temporary sibling and a rename (`ghlog_output::write_file`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), TrainError> {
    ghlog_output::write_file(path, bytes, true)?;
    Ok(())
}
