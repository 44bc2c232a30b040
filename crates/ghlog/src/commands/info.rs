//! `ghlog info`.

use anyhow::anyhow;
use ghlog_extract::info::{inspect, metadata};

use crate::cli::InfoArgs;
use crate::commands::seconds;
use crate::{Hinted, Outcome};

fn read_error(e: ghlog_mcap::ReadError) -> Hinted {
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
}

/// `ghlog info --metadata [NAME]`.
fn print_metadata(args: &InfoArgs, name: &str) -> Result<Outcome, Hinted> {
    let want = (!name.is_empty()).then_some(name);
    let records = metadata(&args.logs, want).map_err(read_error)?;
    if records.is_empty() {
        if let Some(n) = want {
            let all = metadata(&args.logs, None).map_err(read_error)?;
            let mut names: Vec<&str> = all.iter().map(|r| r.name.as_str()).collect();
            names.dedup();
            return Err(anyhow!(
                "no metadata record named `{n}` (the log has {})",
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            )
            .into());
        }
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&records)?);
        return Ok(Outcome::Ok);
    }
    if records.is_empty() {
        outln!("no metadata records");
    }
    for r in &records {
        outln!("metadata {} ({})", r.name, r.file.display());
        for (k, v) in &r.values {
            outln!("  {k}: {v}");
        }
    }
    Ok(Outcome::Ok)
}

pub fn run(args: InfoArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    if let Some(name) = &args.metadata {
        return print_metadata(&args, name);
    }
    let found = ghlog_mcap::inputs::expand(&args.logs);
    let recordings = match &found {
        Ok(f) => recordings(&args.logs, f),
        Err(_) => Vec::new(),
    };
    if recordings.len() < 2 {
        // One recording (or an input the read reports).
        let info = inspect(&crate::commands::log_files(&args.logs), limits).map_err(read_error)?;
        if args.json {
            outln!("{}", serde_json::to_string_pretty(&info)?);
        } else {
            print_text(&info);
        }
        return finish(&info.warnings);
    }
    // Several recordings: each on its own timeline, then the total.
    if let Ok(f) = &found {
        for l in &f.left_out {
            errln!("{}", l.note());
        }
    }
    let mut infos = Vec::new();
    for (path, files) in &recordings {
        infos.push((path, inspect(files, limits).map_err(read_error)?));
    }
    let messages: u64 = infos.iter().map(|(_, i)| i.message_count).sum();
    let duration: f64 = infos
        .iter()
        .filter_map(|(_, i)| Some((i.end_ns? - i.start_ns?) as f64 / 1e9))
        .sum();
    let warnings: Vec<ghlog_extract::Warning> = infos
        .iter()
        .flat_map(|(_, i)| i.warnings.iter().cloned())
        .collect();
    if args.json {
        let out = serde_json::json!({
            "recordings": infos
                .iter()
                .map(|(p, i)| serde_json::json!({"path": p, "info": i}))
                .collect::<Vec<_>>(),
            "total": {"recordings": infos.len(), "message_count": messages, "duration_s": duration},
        });
        outln!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for (k, (path, info)) in infos.iter().enumerate() {
            outln!("recording {} of {}: {}", k + 1, infos.len(), path.display());
            print_text(info);
            outln!();
        }
        outln!(
            "total    {}, {} messages, {duration:.3} s recorded (each recording on its own timeline)",
            crate::commands::count(infos.len() as u64, "recording"),
            messages
        );
    }
    finish(&warnings)
}

/// The recordings `info` reports one by one: each file named, each bag directory, and the
/// `.mcap` files directly in a folder named as one recording (a split log, as a bag without
/// its `metadata.yaml`), each bag or sub-folder inside it on its own.
fn recordings(
    logs: &[std::path::PathBuf],
    found: &ghlog_mcap::inputs::Inputs,
) -> Vec<(std::path::PathBuf, Vec<std::path::PathBuf>)> {
    let mut out: Vec<(std::path::PathBuf, Vec<std::path::PathBuf>)> = Vec::new();
    for r in &found.recordings {
        let folder = r
            .path
            .parent()
            .filter(|p| !r.bag && logs.iter().any(|l| l.is_dir() && l.as_path() == *p));
        match (folder, out.last_mut()) {
            (Some(f), Some((last, files))) if last.as_path() == f => {
                files.extend(r.files.iter().cloned())
            }
            (Some(f), _) => out.push((f.to_path_buf(), r.files.clone())),
            (None, _) => out.push((r.path.clone(), r.files.clone())),
        }
    }
    out
}

/// The end of a report: its warnings printed (each names its file), exit 3 when there are some.
fn finish(warnings: &[ghlog_extract::Warning]) -> Result<Outcome, Hinted> {
    for w in warnings {
        errln!("warning: {w}");
    }
    Ok(if warnings.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    })
}

/// The text report of one recording.
fn print_text(info: &ghlog_extract::info::LogInfo) {
    for f in &info.files {
        outln!(
            "file     {} ({} bytes, {})",
            f.path.display(),
            f.size,
            match f.format.as_str() {
                "ros2-sqlite3" => "a ROS 2 bag in sqlite3 storage",
                "ros1-bag" => "a ROS 1 bag",
                _ if f.indexed => "indexed",
                _ => "no index: scanned",
            }
        );
        let or_none = |s: &str| {
            if s.is_empty() {
                "(none)".to_string()
            } else {
                s.to_string()
            }
        };
        outln!(
            "         profile {}, library {}",
            or_none(&f.profile),
            or_none(&f.library)
        );
        let (m, a) = (f.metadata, f.attachments);
        let count = crate::commands::count;
        let records = format!(
            "{}, {}",
            count(m as u64, "metadata record"),
            count(a as u64, "attachment")
        );
        match f.chunks {
            Some(c) => {
                let comp: Vec<&str> = f
                    .compression
                    .iter()
                    .map(|c| if c.is_empty() { "uncompressed" } else { c })
                    .collect();
                outln!(
                    "         {}{}, {records}",
                    count(c as u64, "chunk"),
                    if comp.is_empty() {
                        String::new()
                    } else {
                        format!(" ({})", comp.join(", "))
                    }
                );
            }
            None => outln!("         {records}"),
        }
    }
    match (info.start_ns, info.end_ns) {
        (Some(s), Some(e)) => {
            outln!(
                "time     {} .. {} ({:.3} s), {} messages",
                seconds(s),
                seconds(e),
                (e - s) as f64 / 1e9,
                info.message_count
            );
            outln!(
                "         {} .. {}",
                info.start.as_deref().unwrap_or("?"),
                info.end.as_deref().unwrap_or("?")
            );
        }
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
        "\n{:width$}  {:>9}  {:>8}  {:<36} encoding",
        "topic",
        "messages",
        "rate",
        "schema"
    );
    for c in &info.channels {
        outln!(
            "{:width$}  {:>9}  {:>8}  {:<36} {}/{}",
            c.topic,
            c.message_count,
            c.rate_hz
                .map_or_else(|| "-".to_string(), |r| format!("{r:.2} Hz")),
            c.schema_name,
            c.message_encoding,
            c.schema_encoding
        );
    }
    // ghlog's own outputs name their classes in their metadata.
    let classes: Vec<String> = info
        .files
        .iter()
        .find_map(|f| {
            ["pseudolabel", "segmentation"].iter().find_map(|label| {
                ghlog_review::frames::log_labels(&f.path, label)
                    .ok()
                    .map(|l| l.classes)
                    .filter(|c| !c.is_empty())
            })
        })
        .unwrap_or_default()
        .iter()
        .enumerate()
        .map(|(i, c)| format!("{i} {c}"))
        .collect();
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
            ghlog_mcap::image_msg::ImageKind::Video => "video",
        };
        out!(
            "  {:width$}  {} {}  {}  {}",
            c.topic,
            i.family.as_str(),
            kind,
            size,
            i.encoding.as_deref().unwrap_or("?")
        );
        if let Some(v) = &i.video {
            out!(
                " {}{}",
                v.profile.as_deref().unwrap_or("(profile unknown)"),
                match v.keyframe_interval {
                    Some(1) => ", every frame a keyframe".to_string(),
                    Some(n) => format!(", a keyframe every {n} frames"),
                    None => ", one keyframe or none in its first frames".to_string(),
                }
            );
            if v.before_first_keyframe > 0 {
                out!(
                    ", starts {} frames before its first keyframe",
                    v.before_first_keyframe
                );
            }
        }
        if let Some(what) = ghlog_labels::topic::describe_label_topic(&c.topic) {
            let classes = if what.contains("class ids") && !classes.is_empty() {
                format!(": {}", classes.join(", "))
            } else {
                String::new()
            };
            outln!("  ({what}{classes}; not a camera)");
            continue;
        }
        match (&i.error, i.content) {
            (Some(e), _) => outln!("  (first frame unreadable: {e})"),
            (None, Some(c)) if !c.labelled_by_default() => {
                outln!(
                    "  ({}: not labelled unless named with `--topic`)",
                    c.describe()
                )
            }
            _ => outln!(),
        }
    }
}
