//! `ghlog info`.

use ghlog_extract::info::inspect;

use crate::cli::InfoArgs;
use crate::commands::seconds;
use crate::{Hinted, Outcome};

pub fn run(args: InfoArgs) -> Result<Outcome, Hinted> {
    let info = inspect(&args.logs).map_err(|e| {
        let hint = match &e {
            ghlog_mcap::ReadError::NotMcap { .. } => {
                Some("ghlog reads MCAP files; convert ROS 1 `.bag` or ROS 2 `.db3` bags with `mcap convert` first")
            }
            _ => None,
        };
        match hint {
            Some(h) => Hinted::with_hint(e, h),
            None => e.into(),
        }
    })?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        for f in &info.files {
            outln!(
                "file     {} ({} bytes, {})",
                f.path.display(),
                f.size,
                if f.indexed {
                    "indexed"
                } else {
                    "no index: scanned"
                }
            );
        }
        match (info.start_ns, info.end_ns) {
            (Some(s), Some(e)) => outln!(
                "time     {} .. {} ({:.3} s), {} messages",
                seconds(s),
                seconds(e),
                (e - s) as f64 / 1e9,
                info.message_count
            ),
            _ => outln!("time     no messages"),
        }
        let width = info
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        outln!(
            "\n{:width$}  {:>9}  {:<36} encoding",
            "topic",
            "messages",
            "schema"
        );
        for c in &info.channels {
            outln!(
                "{:width$}  {:>9}  {:<36} {}/{}",
                c.topic,
                c.message_count,
                c.schema_name,
                c.message_encoding,
                c.schema_encoding
            );
        }
        let images: Vec<_> = info
            .channels
            .iter()
            .filter_map(|c| c.image.as_ref().map(|i| (c, i)))
            .collect();
        outln!("\nimage topics ({})", images.len());
        for (c, i) in images {
            let size = match (i.width, i.height) {
                (Some(w), Some(h)) => format!("{w}x{h}"),
                _ => "?".into(),
            };
            let kind = match i.kind {
                ghlog_mcap::image_msg::ImageKind::Raw => "raw",
                ghlog_mcap::image_msg::ImageKind::Compressed => "compressed",
            };
            out!(
                "  {:width$}  {} {}  {}  {}",
                c.topic,
                i.family.as_str(),
                kind,
                size,
                i.encoding.as_deref().unwrap_or("?")
            );
            match &i.error {
                Some(e) => outln!("  (first frame unreadable: {e})"),
                None => outln!(),
            }
        }
    }
    for w in &info.warnings {
        errln!("warning: {w}");
    }
    Ok(if info.warnings.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    })
}
