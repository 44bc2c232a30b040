//! The libtorch trainer process that `ghlog train` runs (see `ghlog_train::remote`): a
//! request as the first line of standard input, JSON lines on standard output; it ends when
//! its standard input closes.

fn main() -> std::process::ExitCode {
    ghlog_torch::worker::serve(
        Box::new(std::io::BufReader::new(std::io::stdin())),
        &mut std::io::stdout().lock(),
        true,
    )
}
