//! One module per subcommand, each with one `run(args)`.

#[cfg(feature = "train")]
pub mod experiment;
pub mod extract;
pub mod fleet;
pub mod info;
pub mod labels;
pub mod layout;
#[cfg(feature = "train")]
pub mod model;
pub mod outputs;
pub mod pseudolabel;
pub mod score;
pub mod segment;
pub mod select;
#[cfg(feature = "train")]
pub mod train;

/// Prints a note for each of ghlog's own outputs that the directories among `logs` hold and
/// that the read leaves out (`ghlog_mcap::inputs`); a bad input is reported by the read itself.
pub fn note_left_out(logs: &[std::path::PathBuf]) {
    if let Ok(found) = ghlog_mcap::inputs::expand(logs) {
        for l in &found.left_out {
            errln!("{}", l.note());
        }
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
