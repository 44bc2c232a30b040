//! `ghlog pseudolabel`: every camera frame of a log goes through the source models, each
//! prediction is converted to the target classes and the predictions are fused; the labels go
//! into a new MCAP beside every original record, synced to the camera (same log time, header
//! stamp and frame id), and optionally into a training dataset on disk.
//!
//! The work is a pipeline of threads so that the models are not kept waiting: the reading and
//! writing thread (`writer`) streams the log's records and copies each into the output; camera
//! messages go to a decoder (`stages`) that turns them into model inputs; the inference thread
//! runs every model on batches; a post-processor (`post`) converts and fuses. Each frame's label
//! messages are written by the reading and writing thread once 16 later camera frames have been
//! copied (or at the end of the log), not right after the camera message: a fixed place, so the
//! output is the same bytes on every run whatever the threads' timing. `job` wires the threads;
//! `resume` picks up what a killed run wrote; `export` writes the training dataset.
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod agreement;
pub mod cameras;
mod error;
mod export;
pub mod job;
mod messages;
mod post;
mod report;
mod resume;
mod settings;
mod stages;
mod topics;
mod writer;
