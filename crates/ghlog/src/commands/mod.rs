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

/// Formats a log time as seconds with nanosecond digits.
pub fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// The frame selection of `--start`, `--end`, `--every` and `--hz`, checked.
pub fn selection(
    a: &crate::cli::SelectionArgs,
) -> Result<ghlog_mcap::select::FrameSelection, crate::Hinted> {
    use ghlog_mcap::time::TimeBound;
    let bound = |name: &str, v: &Option<String>| -> Result<Option<TimeBound>, crate::Hinted> {
        v.as_deref()
            .map(TimeBound::parse)
            .transpose()
            .map_err(|e| crate::Hinted::usage(anyhow::anyhow!("invalid `--{name}`: {e}")))
    };
    if let Some(hz) = a.hz {
        if !(hz.is_finite() && hz > 0.0) {
            return Err(crate::Hinted::usage(anyhow::anyhow!(
                "invalid `--hz {hz}`: must be a positive rate"
            )));
        }
    }
    Ok(ghlog_mcap::select::FrameSelection {
        start: bound("start", &a.start)?,
        end: bound("end", &a.end)?,
        every: a.every,
        hz: a.hz,
    })
}
