//! The `ghlog` command line: parses arguments, resolves them into validated settings, runs a
//! library job and maps its outcome to an exit code (0 ok, 1 error, 2 usage, 3 finished with
//! warnings).

#[macro_use]
mod output;
mod cli;
mod commands;

use std::process::ExitCode;

use clap::Parser as _;

/// How a command finished.
pub enum Outcome {
    /// Everything done.
    Ok,
    /// Done, but something was skipped or cut short (reported on stderr).
    Warnings,
    /// A sharded run's code: 75 retry, 65 bad input, 1 other failures (see `commands::fleet`).
    Exit(u8),
}

/// An error with an optional hint for the user.
#[derive(Debug)]
pub struct Hinted {
    error: anyhow::Error,
    hint: Option<String>,
    usage: bool,
}

impl<E: Into<anyhow::Error>> From<E> for Hinted {
    fn from(e: E) -> Self {
        Self {
            error: e.into(),
            hint: None,
            usage: false,
        }
    }
}

impl Hinted {
    /// An error with a hint line.
    pub fn with_hint(error: impl Into<anyhow::Error>, hint: impl Into<String>) -> Self {
        Self {
            error: error.into(),
            hint: Some(hint.into()),
            usage: false,
        }
    }

    /// A usage error (exit code 2).
    pub fn usage(error: impl Into<anyhow::Error>) -> Self {
        Self {
            error: error.into(),
            hint: None,
            usage: true,
        }
    }
}

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    ghlog_mcap::frame::set_max_pixels(args.max_pixels);
    let result = match args.command {
        cli::Command::Info(a) => commands::info::run(a),
        cli::Command::Extract(a) => commands::extract::run(a),
        cli::Command::Score(a) => commands::score::run(a),
        cli::Command::Plan(a) => commands::fleet::plan(a),
        cli::Command::Pseudolabel(a) => commands::pseudolabel::run(a),
        #[cfg(feature = "train")]
        cli::Command::Model(cli::ModelCommand::Import(a)) => commands::model::import(a),
        #[cfg(feature = "train")]
        cli::Command::Train(a) => commands::train::run(a),
        cli::Command::Segment(a) => commands::segment::run(a),
    };
    match result {
        Ok(Outcome::Ok) => ExitCode::SUCCESS,
        Ok(Outcome::Warnings) => ExitCode::from(3),
        Ok(Outcome::Exit(code)) => ExitCode::from(code),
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
