//! One module per subcommand, each with one `run(args)`.

pub mod extract;
pub mod fleet;
pub mod info;
#[cfg(feature = "train")]
pub mod model;
pub mod pseudolabel;
pub mod score;
pub mod segment;
#[cfg(feature = "train")]
pub mod train;

/// Formats a log time as seconds with nanosecond digits.
pub fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}
