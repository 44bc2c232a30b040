//! The `ghlog` command line: parses arguments, resolves them into validated settings, runs a
//! library job and maps its outcome to an exit code (0 ok, 1 error, 2 usage, 3 finished with
//! warnings).
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

#[macro_use]
mod output;
mod cli;
mod commands;
mod interrupt;
mod progress;

use std::process::ExitCode;

use clap::Parser as _;

/// Exit code of a shard where a log failed in a way worth retrying (I/O, a lost file system,
/// an interrupted write): `EX_TEMPFAIL`.
pub const EXIT_RETRY: u8 = 75;
/// Exit code of a shard where a log is bad input (not MCAP, corrupt, no image topic, changed
/// since the plan): retrying cannot help. `EX_DATAERR`.
pub const EXIT_BAD_INPUT: u8 = 65;

/// How a command finished.
pub enum Outcome {
    /// Everything done.
    Ok,
    /// Done, but something was skipped or cut short (reported on stderr).
    Warnings,
    /// A sharded run: its logs' outcomes.
    Shard(ghlog_fleet::Summary),
}

/// An error with an optional hint for the user, and how an engine should treat it.
#[derive(Debug)]
pub struct Hinted {
    error: anyhow::Error,
    hint: Option<String>,
    usage: bool,
    failure: ghlog_mcap::Failure,
}

impl<E: Into<anyhow::Error>> From<E> for Hinted {
    fn from(e: E) -> Self {
        Self {
            error: e.into(),
            hint: None,
            usage: false,
            failure: ghlog_mcap::Failure::Error,
        }
    }
}

impl Hinted {
    /// An error with a hint line.
    pub fn with_hint(error: impl Into<anyhow::Error>, hint: impl Into<String>) -> Self {
        Self {
            hint: Some(hint.into()),
            ..Self::from(error)
        }
    }

    /// A usage error (exit code 2).
    pub fn usage(error: impl Into<anyhow::Error>) -> Self {
        Self {
            usage: true,
            ..Self::from(error)
        }
    }

    /// The same error, classified by the library error it came from.
    pub fn failing(self, failure: ghlog_mcap::Failure) -> Self {
        Self { failure, ..self }
    }

    /// The error and its causes on one line.
    pub fn one_line(&self) -> String {
        let mut msg = self.error.to_string();
        for c in self.error.chain().skip(1) {
            msg.push_str(&format!(": {c}"));
        }
        msg
    }

    /// How an engine should treat it.
    pub fn failure(&self) -> ghlog_mcap::Failure {
        self.failure
    }
}

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    let limits = ghlog_mcap::limits::Limits::new(args.max_pixels);
    progress::set_quiet(args.quiet);
    progress::set_verbose(args.verbose);
    interrupt::install(&args.command);
    let result = match args.command {
        cli::Command::Info(a) => commands::info::run(a, limits),
        cli::Command::Completions(a) => {
            let mut cmd = <cli::Cli as clap::CommandFactory>::command();
            let mut script = Vec::new();
            clap_complete::generate(a.shell, &mut cmd, "ghlog", &mut script);
            out!("{}", String::from_utf8_lossy(&script));
            Ok(Outcome::Ok)
        }
        cli::Command::Extract(a) => commands::extract::run(a, limits),
        cli::Command::Score(a) => commands::score::run(a, limits),
        cli::Command::Plan(a) => commands::fleet::plan(a),
        cli::Command::Pseudolabel(a) => commands::pseudolabel::run(a, limits),
        cli::Command::Model(cli::ModelCommand::Import(a)) => commands::model::import(a),
        cli::Command::Train(a) => commands::train::run(a, limits),
        cli::Command::Segment(a) => commands::segment::run(a, limits),
        cli::Command::Select(a) => commands::select::run(a, limits),
        cli::Command::ExportLabels(a) => commands::labels::export(a, limits),
        cli::Command::ImportLabels(a) => commands::labels::import(a),
        cli::Command::Layout(a) => commands::layout::run(a),
        cli::Command::Experiment(a) => commands::experiment::run(a, limits),
    };
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::Warnings) => ExitCode::from(3),
        // The worst log decides: retry before bad input before other failures.
        Ok(Outcome::Shard(s)) => ExitCode::from(if s.retry > 0 {
            EXIT_RETRY
        } else if s.bad_input > 0 {
            EXIT_BAD_INPUT
        } else if s.other > 0 {
            1
        } else if s.warnings {
            3
        } else {
            0
        }),
        Err(h) => {
            errln!("error: {}", h.error);
            let mut chain = h.error.chain().skip(1).peekable();
            if chain.peek().is_some() {
                errln!("\nCaused by:");
                for cause in chain {
                    errln!("  {cause}");
                }
            }
            if let Some(hint) = h.hint {
                errln!("\nhint: {hint}");
            }
            ExitCode::from(if h.usage { 2 } else { 1 })
        }
    }
}
