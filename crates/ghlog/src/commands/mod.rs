//! One module per subcommand, each with one `run(args)`.

pub mod experiment;
pub mod extract;
pub mod fleet;
pub mod info;
pub mod labels;
pub mod layout;
pub mod model;
pub mod outputs;
pub mod pseudolabel;
pub mod score;
pub mod segment;
pub mod select;
pub mod train;

/// The files of `logs` as `ghlog_mcap::inputs` expands them (bag directories in their
/// `metadata.yaml`'s order), printing a note for each of ghlog's own outputs a folder held and
/// that is left out. An input that cannot be expanded is passed on as given, for the read to
/// report.
pub fn log_files(logs: &[std::path::PathBuf]) -> Vec<std::path::PathBuf> {
    match ghlog_mcap::inputs::expand(logs) {
        Ok(found) => {
            for l in &found.left_out {
                errln!("{}", l.note());
            }
            found.files()
        }
        Err(_) => logs.to_vec(),
    }
}

/// `1 frame`, `2 frames`: a count with its noun.
pub fn count(n: u64, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

/// Formats a log time as seconds with nanosecond digits.
pub fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// The frame selection of `--start`, `--end`, `--every` and `--hz` (checked by their parsers).
pub fn selection(a: &crate::cli::SelectionArgs) -> ghlog_mcap::select::FrameSelection {
    ghlog_mcap::select::FrameSelection {
        start: a.start,
        end: a.end,
        every: a.every,
        hz: a.hz,
    }
}
