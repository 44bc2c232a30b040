//! `ghlog-mcap`'s integration tests, one test binary: reading generated logs (`read`) and
//! mutated messages of every family (`mutations`).

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

mod mutations;
mod read;
