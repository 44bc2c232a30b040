//! The contract between `ghlog train` and the libtorch trainer process (`ghlog-torch-train`,
//! a separate executable so that `ghlog` itself never loads libtorch): one [`Request`] as a
//! JSON line on the trainer's standard input, which the caller then keeps open (the trainer
//! ends at once when it closes: a killed `ghlog train` takes its trainer with it), and
//! [`Message`]s as JSON lines on its standard output, the last a [`Message::Done`] or a
//! [`Message::Error`]. Standard error passes through (libtorch's own warnings).

use serde::{Deserialize, Serialize};

use crate::device::TrainDevice;
use crate::error::TrainError;
use crate::options::TrainJob;
use crate::report::{Progress, TrainReport};

/// The name of the trainer executable, beside `ghlog`'s.
pub const TRAINER_EXE: &str = "ghlog-torch-train";

/// What to train.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Request {
    /// The job.
    pub job: TrainJob,
    /// Continue an interrupted run.
    pub resume: bool,
    /// Where to train.
    pub device: TrainDevice,
    /// libtorch's intra-op threads (0: its default, one per core).
    pub threads: usize,
}

/// Which errors the caller words differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorKind {
    /// The output directory holds a run (`--resume` continues it).
    RunExists,
    /// `--resume` with another job.
    ResumeMismatch,
    /// The request itself is malformed (a bug of the caller's).
    Request,
    /// Anything else.
    Other,
}

impl ErrorKind {
    /// The kind of a training error.
    pub fn of(e: &TrainError) -> Self {
        match e {
            TrainError::RunExists(_) => ErrorKind::RunExists,
            TrainError::ResumeMismatch { .. } => ErrorKind::ResumeMismatch,
            _ => ErrorKind::Other,
        }
    }
}

/// One line of the trainer's output.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Message {
    /// Progress as it happens.
    Progress(Progress),
    /// The run finished.
    Done(TrainReport),
    /// The run failed.
    Error {
        /// What went wrong, in full.
        message: String,
        /// Its kind.
        kind: ErrorKind,
    },
}
