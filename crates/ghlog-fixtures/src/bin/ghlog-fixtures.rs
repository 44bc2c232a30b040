//! Writes the synthetic greenhouse logs: `ghlog-fixtures --out DIR`.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;
use ghlog_fixtures::{log_file_name, write_labels, write_log, FrameEncoding, LogSpec};
use ghlog_mcap::image_msg::Family;

/// Generate deterministic synthetic greenhouse MCAP logs and their hand labels.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// Output directory (created).
    #[arg(short, long)]
    out: PathBuf,
    /// Frames per log.
    #[arg(long, default_value_t = 20)]
    frames: u32,
    /// Frame width.
    #[arg(long, default_value_t = 160)]
    width: u32,
    /// Frame height.
    #[arg(long, default_value_t = 120)]
    height: u32,
    /// Scene seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Write every family and encoding instead of one ROS 2 JPEG log.
    #[arg(long)]
    all: bool,
    /// Family of the single log (`ros2`, `ros1`, `foxglove-protobuf`, `foxglove-json`).
    #[arg(long, default_value = "ros2")]
    family: String,
    /// Encoding of the single log (`jpeg`, `png`, `webp`, `rgb8`, `bgr8`, ...).
    #[arg(long, default_value = "jpeg")]
    encoding: String,
    /// Write uncompressed chunks (zstd otherwise).
    #[arg(long)]
    uncompressed: bool,
    /// Also write the bench models (the colour classifiers with a convolution trunk, at the
    /// real models' input sizes) to `OUT/bench-models/`.
    #[arg(long)]
    bench_models: bool,
}

fn parse_family(s: &str) -> anyhow::Result<Family> {
    Ok(match s {
        "ros2" => Family::Ros2,
        "ros1" => Family::Ros1,
        "foxglove-protobuf" => Family::FoxgloveProtobuf,
        "foxglove-json" => Family::FoxgloveJson,
        other => anyhow::bail!("unknown family `{other}`"),
    })
}

fn parse_encoding(s: &str) -> anyhow::Result<FrameEncoding> {
    FrameEncoding::ALL
        .into_iter()
        .find(|e| e.name() == s)
        .with_context(|| format!("unknown encoding `{s}`"))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    fs_err::create_dir_all(&args.out)?;
    let mut jobs = Vec::new();
    if args.all {
        for family in [
            Family::Ros2,
            Family::Ros1,
            Family::FoxgloveProtobuf,
            Family::FoxgloveJson,
        ] {
            for encoding in FrameEncoding::ALL {
                jobs.push((family, encoding));
            }
        }
    } else {
        jobs.push((parse_family(&args.family)?, parse_encoding(&args.encoding)?));
    }
    let mut labels = None;
    for (family, encoding) in jobs {
        let mut spec = LogSpec::new(family, encoding)
            .frames(args.frames)
            .size(args.width, args.height)
            .seed(args.seed);
        if args.uncompressed {
            spec.compression = None;
        }
        let path = args.out.join(log_file_name(family, encoding));
        labels = Some(write_log(&path, &spec)?);
        println!("wrote {}", path.display());
    }
    let config = ghlog_fixtures::models::write_test_models(&args.out.join("models"))?;
    println!("wrote test models and {}", config.display());
    if args.bench_models {
        let config = ghlog_fixtures::models::write_bench_models(&args.out.join("bench-models"))?;
        println!("wrote bench models and {}", config.display());
    }
    if let Some(labels) = labels {
        let dir = args.out.join("labels");
        write_labels(&dir, &labels)?;
        println!("wrote {} labels to {}", labels.len(), dir.display());
    }
    Ok(())
}
