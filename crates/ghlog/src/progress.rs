//! Progress of the long commands (`extract`, `pseudolabel`, `segment`), from the counters the
//! job bumps (`ghlog_mcap::progress::Progress`): on a terminal a live bar with the rate and the
//! time left; otherwise (a log file, a scheduler) a plain line every
//! [`LINE_EVERY`]; with `--quiet`, nothing.

use std::io::IsTerminal as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ghlog_mcap::progress::Progress;

static QUIET: AtomicBool = AtomicBool::new(false);
static VERBOSE: AtomicBool = AtomicBool::new(false);

/// Between two plain progress lines (`GHLOG_PROGRESS_EVERY` seconds overrides it).
pub const LINE_EVERY: Duration = Duration::from_secs(30);

/// `--quiet`: no progress, no summary lines.
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether `--quiet` is set.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// `--verbose`: details besides the progress.
pub fn set_verbose(verbose: bool) {
    VERBOSE.store(verbose, Ordering::Relaxed);
}

/// Whether `--verbose` is set.
pub fn verbose() -> bool {
    VERBOSE.load(Ordering::Relaxed)
}

/// A running display of a job's progress; [`Meter::finish`] ends it.
pub struct Meter {
    stop: Arc<AtomicBool>,
    ticker: Option<std::thread::JoinHandle<()>>,
}

fn eta(done: u64, expected: u64, elapsed: f64) -> String {
    if done == 0 || expected <= done {
        return "-".into();
    }
    let left = elapsed / done as f64 * (expected - done) as f64;
    let s = left.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

impl Meter {
    /// Shows the progress of `counters` in `unit`s (`frames`) until finished.
    pub fn start(what: &'static str, counters: Arc<Progress>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        if quiet() {
            return Self { stop, ticker: None };
        }
        let terminal = std::io::stderr().is_terminal();
        let every = std::env::var("GHLOG_PROGRESS_EVERY")
            .ok()
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|s| s.is_finite() && *s > 0.0)
            .map_or(LINE_EVERY, Duration::from_secs_f64);
        let flag = stop.clone();
        let ticker = std::thread::spawn(move || {
            let started = Instant::now();
            let bar = terminal.then(|| {
                let bar = indicatif::ProgressBar::with_draw_target(
                    None,
                    indicatif::ProgressDrawTarget::stderr(),
                );
                bar.set_style(
                    indicatif::ProgressStyle::with_template(&format!(
                        "{{spinner}} {what}: {{pos}}/{{len}} frames  {{per_sec}}  eta {{eta}}"
                    ))
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                );
                bar
            });
            let mut last_line = Instant::now();
            while !flag.load(Ordering::Relaxed) {
                let (done, expected) = counters.get();
                match &bar {
                    Some(bar) => {
                        if expected > 0 {
                            bar.set_length(expected);
                        }
                        bar.set_position(done);
                    }
                    None if last_line.elapsed() >= every => {
                        last_line = Instant::now();
                        let secs = started.elapsed().as_secs_f64();
                        let total = if expected > 0 {
                            format!("/{expected}")
                        } else {
                            String::new()
                        };
                        errln!(
                            "{what}: {done}{total} frames, {:.1} frames/s, {} left",
                            done as f64 / secs.max(1e-9),
                            eta(done, expected, secs)
                        );
                    }
                    None => {}
                }
                std::thread::sleep(every.min(Duration::from_millis(100)));
            }
            if let Some(bar) = bar {
                bar.finish_and_clear();
            }
        });
        Self {
            stop,
            ticker: Some(ticker),
        }
    }

    /// Ends the display (a bar is cleared; the command's summary follows).
    pub fn finish(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.ticker.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Meter {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eta_is_the_rate_so_far_over_what_is_left() {
        assert_eq!(eta(0, 10, 5.0), "-");
        assert_eq!(eta(5, 10, 5.0), "5s");
        assert_eq!(eta(10, 100, 10.0), "1m30s");
        assert_eq!(eta(1, 1000, 10.0), "2h46m");
        assert_eq!(eta(5, 0, 5.0), "-");
    }
}
