//! Progress of a long job as counters the job bumps and a caller polls (for a progress bar
//! or periodic lines): the same type for every command that works through frames.

use std::sync::atomic::{AtomicU64, Ordering};

/// Frames done, and frames expected when the logs' summaries tell.
#[derive(Debug, Default)]
pub struct Progress {
    /// Frames done so far.
    pub done: AtomicU64,
    /// Frames expected (0: unknown).
    pub expected: AtomicU64,
}

impl Progress {
    /// One more frame done.
    pub fn tick(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
    }

    /// Sets the frames expected.
    pub fn expect(&self, n: u64) {
        self.expected.store(n, Ordering::Relaxed);
    }

    /// (done, expected; 0 when unknown).
    pub fn get(&self) -> (u64, u64) {
        (
            self.done.load(Ordering::Relaxed),
            self.expected.load(Ordering::Relaxed),
        )
    }
}
