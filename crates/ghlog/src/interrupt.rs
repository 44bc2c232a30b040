//! Ctrl-C (SIGINT) and a scheduler's SIGTERM: the command stops at once with exit code 130,
//! saying what of its work is kept and how to continue it. Every output is published under its
//! name only when it is whole (`ghlog-output`), so an interrupt never leaves a half-written
//! output under a final name; what it leaves is the dot-named temporary file of the output
//! being written, which `--resume` continues from and a run without it removes.

use crate::cli::Command;

/// The exit code of an interrupted command (128 + SIGINT's number, as shells report it).
pub const EXIT_INTERRUPTED: i32 = 130;

/// What an interrupted `command` says: what is kept, and the command that continues.
fn message(command: &Command) -> String {
    match command {
        Command::Train(a) => format!(
            "the epochs checkpointed in `{}` are kept: the same command with `--resume` continues after the last complete one",
            a.out.display()
        ),
        Command::Pseudolabel(_) | Command::Segment(_) => "outputs finished before it are complete; \
             the one being written stays as a dot-named `.tmp` file beside it: the same command \
             with `--resume` continues from its last complete frame, and one without `--resume` \
             removes it"
            .into(),
        Command::Experiment(a) => format!(
            "the finished cells in `{}` are kept: the same command continues from them (a cell's killed training resumes)",
            a.out.as_deref().unwrap_or(std::path::Path::new(".")).display()
        ),
        _ => "outputs finished before it are complete, and none is left half-written under its \
             name; a dot-named `.tmp` file beside one is what the interrupted write left, removed \
             by the next run that writes there"
            .into(),
    }
}

/// Installs the handler for `command`. A failure to install it leaves the default behaviour
/// (the process ends with the signal), which loses nothing either.
pub fn install(command: &Command) {
    let text = message(command);
    let _ = ctrlc::set_handler(move || {
        eprintln!("\ninterrupted: ghlog stopped; {text}");
        // The libraries' threads (ONNX Runtime's) still run while the process exits, and their
        // complaints about it would only bury the message above: standard error goes quiet.
        if let Ok(null) = std::fs::OpenOptions::new().write(true).open("/dev/null") {
            let _ = nix::unistd::dup2_stderr(&null);
        }
        std::process::exit(EXIT_INTERRUPTED);
    });
}
