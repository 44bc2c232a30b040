//! `ghlog pseudolabel`: every camera frame of a log goes through the source models, each
//! prediction is converted to the target classes and the predictions are fused; the labels go
//! into a new MCAP beside every original record, synced to the camera (same log time, header
//! stamp and frame id), and optionally into a training dataset on disk.
//!
//! The work is a pipeline of threads so that the models are not kept waiting: a reader streams
//! the log's records; a decoder turns camera messages into model inputs; the inference thread
//! runs every model on batches; a post-processor converts, fuses and encodes the labels; the
//! writer (the calling thread) copies records in their original order and writes each frame's
//! labels right after its camera message, so the output is the same bytes on every run.
#![deny(missing_docs)]

pub mod job;
pub mod palette;
