//! Command-line types (clap derive), kept apart from the validated settings the jobs run on.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Turn recorded robot logs (MCAP) into segmentation training data without hand labelling.
#[derive(Parser)]
#[command(name = "ghlog", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Show channels, schemas, counts, time range and the image topics of logs.
    Info(InfoArgs),
    /// Write the camera frames of logs to files, with a manifest.
    Extract(ExtractArgs),
    /// Score predictions against coarse hand labels: per-class IoU, mIoU, coverage.
    Score(ScoreArgs),
}

#[derive(Args)]
pub struct ScoreArgs {
    /// Ground truth: a directory of `<log_time_ns>.png` class-id labels, or a manifest
    /// (`.jsonl` with `log_time_ns` and `file`).
    #[arg(long)]
    pub gt: PathBuf,
    /// A prediction, repeatable: `NAME=DIR`, `NAME=manifest.jsonl` or `NAME=LOG.mcap:TOPIC`.
    #[arg(long = "pred", value_name = "NAME=PATH[:TOPIC]", required = true)]
    pub preds: Vec<String>,
    /// Target class names, ids 0, 1, 2, ... in order.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "plant,artificial_object,ground"
    )]
    pub classes: Vec<String>,
    /// Label id of pixels that are not scored (ground truth) or unlabelled (prediction).
    #[arg(long, default_value_t = 255)]
    pub ignore: u8,
    /// Colour table for RGB ground-truth masks: JSON from `#rrggbb` (or `r,g,b`) to class id.
    #[arg(long, value_name = "FILE.json")]
    pub gt_colors: Option<PathBuf>,
    /// A prediction whose size differs from its label is an error (default: resized, nearest).
    #[arg(long)]
    pub strict: bool,
    /// Include per-frame figures in `--json`.
    #[arg(long)]
    pub per_frame: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write the table as CSV to this file.
    #[arg(long, value_name = "FILE.csv")]
    pub csv: Option<PathBuf>,
}

#[derive(Args)]
pub struct InfoArgs {
    /// MCAP files or directories of them (a split bag), read as one timeline.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// Compressed payloads byte for byte; raw frames as PNG.
    Keep,
    /// PNG for everything (lossless).
    Png,
    /// JPEG (JPEG payloads byte for byte, everything else encoded, lossy).
    Jpeg,
}

#[derive(Args)]
pub struct ExtractArgs {
    /// MCAP files or directories of them (a split bag), read as one timeline.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Output directory (must be empty unless `--overwrite`).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Topics to extract, glob patterns (repeatable); default: every image topic.
    #[arg(long = "topic", value_name = "GLOB")]
    pub topics: Vec<String>,
    /// First frame time: seconds from the log start (`12.5`) or log time in ns (`1700000000000000000`).
    #[arg(long)]
    pub start: Option<String>,
    /// Last frame time (inclusive), same forms as `--start`.
    #[arg(long)]
    pub end: Option<String>,
    /// Keep every N-th frame of each topic.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub every: u32,
    /// Keep at most F frames per second of each topic.
    #[arg(long)]
    pub hz: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = FormatArg::Keep)]
    pub format: FormatArg,
    /// JPEG quality when frames are encoded as JPEG.
    #[arg(long, default_value_t = 95, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Write into a non-empty output directory, replacing files of the same name.
    #[arg(long)]
    pub overwrite: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}
