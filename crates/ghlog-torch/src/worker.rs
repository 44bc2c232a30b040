//! The trainer process's side of `ghlog_train::remote`: read the request, train on the
//! libtorch engine, write progress and the outcome as JSON lines.

use std::io::{BufRead, BufWriter, Read, Write};
use std::process::ExitCode;

use ghlog_train::remote::{ErrorKind, Message, Request};
use ghlog_train::train::{train_with, TrainError};

use crate::{device, TorchEngine};

/// The exit code when the caller went away.
pub const CALLER_GONE: i32 = 143;

fn send(out: &mut dyn Write, m: &Message) -> bool {
    match serde_json::to_string(m) {
        Ok(line) => writeln!(out, "{line}").and_then(|()| out.flush()).is_ok(),
        Err(_) => false,
    }
}

/// Serves one request, the first line of `input`, writing to `output`; the exit code is 0
/// when the run finished, 1 when it failed (the error is the last line). When `watch` is set,
/// the rest of `input` is watched on a thread of its own: its end (the caller died, or closed
/// it) ends the process at once, so that a killed `ghlog train` leaves no trainer behind to
/// write into the run (the files are written atomically, so this is as safe as a kill).
pub fn serve(input: Box<dyn BufRead + Send>, output: &mut dyn Write, watch: bool) -> ExitCode {
    let mut input = input;
    let mut out = BufWriter::new(output);
    let mut text = String::new();
    let read = input.read_line(&mut text);
    let request: Request = match read
        .map_err(|e| e.to_string())
        .and_then(|_| serde_json::from_str(&text).map_err(|e| e.to_string()))
    {
        Ok(r) => r,
        Err(e) => {
            send(
                &mut out,
                &Message::Error {
                    message: format!("malformed request on standard input: {e}"),
                    kind: ErrorKind::Request,
                },
            );
            return ExitCode::FAILURE;
        }
    };
    if watch {
        std::thread::spawn(move || {
            let mut rest = Vec::new();
            let _ = input.read_to_end(&mut rest);
            std::process::exit(CALLER_GONE);
        });
    }
    if request.threads > 0 {
        tch::set_num_threads(request.threads as i32);
    }
    let result = device(request.device).and_then(|d| {
        train_with(
            &request.job,
            request.resume,
            &mut |start| Ok(Box::new(TorchEngine::new(start, d)?)),
            &mut |p| {
                send(&mut out, &Message::Progress(p.clone()));
            },
        )
    });
    match result {
        Ok(report) => {
            send(&mut out, &Message::Done(report));
            ExitCode::SUCCESS
        }
        Err(e) => {
            let kind = ErrorKind::of(&e);
            send(
                &mut out,
                &Message::Error {
                    message: error_chain(&e),
                    kind,
                },
            );
            ExitCode::FAILURE
        }
    }
}

fn error_chain(e: &TrainError) -> String {
    let mut msg = e.to_string();
    let mut source = std::error::Error::source(e);
    while let Some(s) = source {
        let s_text = s.to_string();
        if !msg.contains(&s_text) {
            msg.push_str(": ");
            msg.push_str(&s_text);
        }
        source = s.source();
    }
    msg
}
