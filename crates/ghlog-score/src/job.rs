//! `ghlog score`: matching prediction frames to ground-truth frames by log time and
//! accumulating confusion matrices, decoding in parallel.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ghlog_mcap::image_msg::decode_image;
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};
use rayon::prelude::*;
use serde::Serialize;

use crate::confusion::{ConfusionMatrix, Metrics};
use ghlog_labels::colors::ColorTable;
use ghlog_labels::png::Decoded;
use ghlog_mcap::label_msg::decode_label_message;

/// Where label frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameSource {
    /// A directory of `<log_time_ns>.png`.
    Dir(PathBuf),
    /// A JSON-lines manifest whose lines have `log_time_ns` and `file` (relative to it), like
    /// the one `ghlog extract` writes.
    Manifest(PathBuf),
    /// An image topic of an MCAP log (mono8 label messages, as ghlog writes them).
    Mcap {
        /// The log.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
}

impl FrameSource {
    /// Parses `PATH`, `LOG.mcap:TOPIC`, or `LOG:/TOPIC` for a bag directory or another log file
    /// (`.db3`, `.bag`).
    pub fn parse(spec: &str) -> FrameSource {
        if let Some((path, topic)) = spec.split_once(".mcap:") {
            return FrameSource::Mcap {
                path: PathBuf::from(format!("{path}.mcap")),
                topic: topic.to_string(),
            };
        }
        // `BAG_DIR:/topic`, `run.db3:/topic`, `run.bag:/topic`: a log named with a topic (a
        // ROS topic starts with `/`).
        if let Some((path, topic)) = spec.split_once(":/") {
            let log = Path::new(path);
            if ghlog_mcap::bag::is_bag(log) || ghlog_mcap::inputs::is_log_name(log) {
                return FrameSource::Mcap {
                    path: log.to_path_buf(),
                    topic: format!("/{topic}"),
                };
            }
        }
        let p = PathBuf::from(spec);
        if p.extension().is_some_and(|e| e == "jsonl") {
            FrameSource::Manifest(p)
        } else {
            FrameSource::Dir(p)
        }
    }

    /// The source as it is given on the command line (`PATH` or `LOG.mcap:TOPIC`): what a
    /// score partial names a prediction's frames by.
    pub fn spec(&self) -> String {
        match self {
            FrameSource::Dir(p) | FrameSource::Manifest(p) => p.display().to_string(),
            FrameSource::Mcap { path, topic } => format!("{}:{topic}", path.display()),
        }
    }

    fn describe(&self) -> String {
        match self {
            FrameSource::Dir(p) | FrameSource::Manifest(p) => format!("`{}`", p.display()),
            FrameSource::Mcap { path, topic } => format!("topic `{topic}` of `{}`", path.display()),
        }
    }
}

/// Validated settings of a scoring run.
#[derive(Debug, Clone)]
pub struct ScoreSettings {
    /// Ground truth.
    pub gt: FrameSource,
    /// Named predictions.
    pub preds: Vec<(String, FrameSource)>,
    /// Target class names, ids `0..n`.
    pub classes: Vec<String>,
    /// Ignore id (default 255).
    pub ignore: u8,
    /// Colour table for RGB ground truth.
    pub gt_colors: Option<ColorTable>,
    /// A size mismatch is an error instead of a resize with a warning.
    pub strict: bool,
    /// Keep per-frame figures.
    pub per_frame: bool,
    /// The largest label frame read (`--max-pixels`).
    pub limits: ghlog_mcap::limits::Limits,
}

/// Why scoring failed.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    /// A source cannot be listed or read.
    #[error("cannot read {what}")]
    Source {
        /// The source.
        what: String,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A label frame cannot be decoded.
    #[error("{what} frame at log time {log_time} does not decode as a label")]
    Frame {
        /// The source.
        what: String,
        /// The frame.
        log_time: u64,
        /// Why.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Sizes differ under `--strict`.
    #[error("prediction `{name}` at log time {log_time} is {pw}x{ph} but the label is {gw}x{gh}")]
    SizeMismatch {
        /// The prediction.
        name: String,
        /// The frame.
        log_time: u64,
        /// Prediction width.
        pw: u32,
        /// Prediction height.
        ph: u32,
        /// Label width.
        gw: u32,
        /// Label height.
        gh: u32,
    },
    /// The matched ground truth holds no pixel of a target class: nothing to score.
    #[error("prediction `{name}`: the {frames} matched ground-truth frames hold no pixel of a target class ({classes}): nothing can be scored")]
    NothingScored {
        /// The prediction.
        name: String,
        /// Frames matched.
        frames: usize,
        /// The classes.
        classes: String,
    },
    /// Two label files of one log time.
    #[error("{what}: two files for log time {log_time}, `{}` and `{}`; frames are matched by log time, so keep one", first.display(), second.display())]
    DuplicateTime {
        /// The source.
        what: String,
        /// The log time.
        log_time: u64,
        /// The first file.
        first: PathBuf,
        /// The second.
        second: PathBuf,
    },
    /// Labels of several recordings (a folder each) with frames at one log time.
    #[error("`{}` holds the labels of several recordings, a folder each, with frames at one log time ({log_time}: `{}` and `{}`); frames are matched by log time, so score each prediction against the folder of its recording (`--gt {}`)", dir.display(), first.display(), second.display(), recording_folder(dir, first).display())]
    SeveralRecordings {
        /// The folder given.
        dir: PathBuf,
        /// The log time.
        log_time: u64,
        /// The first file.
        first: PathBuf,
        /// The second, in another folder.
        second: PathBuf,
    },
    /// No frame in common.
    #[error("prediction `{name}` shares no log time with the ground truth ({pred} prediction frames, {gt} labels)")]
    NoOverlap {
        /// The prediction.
        name: String,
        /// Its frames.
        pred: usize,
        /// Label frames.
        gt: usize,
    },
}

/// The folder under `dir` that holds `file` (the folder of its recording).
fn recording_folder(dir: &Path, file: &Path) -> PathBuf {
    file.strip_prefix(dir)
        .ok()
        .and_then(|rel| rel.components().next())
        .map_or_else(|| file.to_path_buf(), |c| dir.join(c))
}

/// Figures of one frame, with `--per-frame`.
#[derive(Debug, Clone, Serialize)]
pub struct FrameScore {
    /// Log time.
    pub log_time_ns: u64,
    /// Its figures.
    pub metrics: Metrics,
}

/// The score of one prediction.
#[derive(Debug, Clone, Serialize)]
pub struct PredictionScore {
    /// Its name.
    pub name: String,
    /// The confusion matrix over all matched frames.
    #[serde(skip)]
    pub matrix: ConfusionMatrix,
    /// The figures.
    pub metrics: Metrics,
    /// Frames scored.
    pub frames: u64,
    /// Prediction frames without a label, by log time.
    pub unmatched_pred: Vec<u64>,
    /// Label frames without a prediction, by log time.
    pub unmatched_gt: Vec<u64>,
    /// Frames whose prediction was resized to the label.
    pub resized: Vec<u64>,
    /// The prediction's source ([`FrameSource::spec`]) and the log times of its scored frames,
    /// for the partials (a merge tells a frame counted twice).
    #[serde(skip)]
    pub scored: Option<(String, Vec<u64>)>,
    /// Per-frame figures, when asked for.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_frame: Vec<FrameScore>,
}

/// Everything a scoring run found.
#[derive(Debug, Clone, Serialize)]
pub struct ScoreReport {
    /// Class names.
    pub classes: Vec<String>,
    /// One entry per prediction, in the order given.
    pub predictions: Vec<PredictionScore>,
    /// Ground-truth pixels with colours missing from the colour table (scored as ignore).
    pub unknown_gt_colors: u64,
    /// PNG files of the label or prediction directories not named `<log_time_ns>.png`: not
    /// scored.
    pub ignored_files: Vec<PathBuf>,
}

fn source_err(what: &FrameSource, e: impl std::error::Error + Send + Sync + 'static) -> ScoreError {
    ScoreError::Source {
        what: what.describe(),
        source: Box::new(e),
    }
}

/// Label files by log time, for directory and manifest sources.
/// Label files by log time; PNG files not named `<log_time_ns>.png` go to `ignored`. Two files
/// of one log time (extract names a second frame of a topic at the same log time `<t>-1.png`)
/// are an error: frames are matched by log time, so which one is meant cannot be told.
fn list_files(
    src: &FrameSource,
    ignored: &mut Vec<PathBuf>,
) -> Result<BTreeMap<u64, PathBuf>, ScoreError> {
    let mut out: BTreeMap<u64, PathBuf> = BTreeMap::new();
    // A folder given: two files of one time in different sub-folders are two recordings'.
    let folder = match src {
        FrameSource::Dir(d) => Some(d),
        _ => None,
    };
    let mut add = |t: u64, path: PathBuf| match (out.get(&t), folder) {
        (Some(first), Some(dir)) if first.parent() != path.parent() => {
            Err(ScoreError::SeveralRecordings {
                dir: dir.clone(),
                log_time: t,
                first: first.clone(),
                second: path,
            })
        }
        (Some(first), _) => Err(ScoreError::DuplicateTime {
            what: src.describe(),
            log_time: t,
            first: first.clone(),
            second: path,
        }),
        (None, _) => {
            out.insert(t, path);
            Ok(())
        }
    };
    match src {
        FrameSource::Dir(dir)
            if !ghlog_labels::dataset::exports_in(dir).is_empty() && !holds_png(dir) =>
        {
            // An export, or the folder given to `--export` (one export per recording): their
            // sample lists, whose `file` is the label.
            for export in ghlog_labels::dataset::exports_in(dir) {
                let manifest = export.join(ghlog_labels::dataset::SAMPLES_FILE);
                manifest_files(src, &manifest, &mut add)?;
            }
        }
        FrameSource::Dir(dir) => {
            let mut paths = Vec::new();
            for entry in fs_err::read_dir(dir).map_err(|e| source_err(src, e))? {
                paths.push(entry.map_err(|e| source_err(src, e))?.path());
            }
            paths.sort();
            for path in paths {
                if path.extension().is_none_or(|e| e != "png") {
                    continue;
                }
                let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
                let time = stem.parse::<u64>().ok().or_else(|| {
                    // `<t>-<n>`: another frame at log time t.
                    let (t, n) = stem.split_once('-')?;
                    n.parse::<u32>().ok()?;
                    t.parse::<u64>().ok()
                });
                match time {
                    Some(t) => add(t, path)?,
                    None => ignored.push(path),
                }
            }
        }
        FrameSource::Manifest(manifest) => manifest_files(src, manifest, &mut add)?,
        FrameSource::Mcap { .. } => {}
    }
    Ok(out)
}

/// Whether a folder holds a `.png` file (a folder of label PNGs, not of exports).
pub fn holds_png(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .filter_map(Result::ok)
            .any(|e| e.path().extension().is_some_and(|x| x == "png"))
    })
}

/// The frames of a manifest (JSON lines with `log_time_ns` and `file`), handed to `add`.
fn manifest_files(
    src: &FrameSource,
    manifest: &Path,
    add: &mut impl FnMut(u64, PathBuf) -> Result<(), ScoreError>,
) -> Result<(), ScoreError> {
    let text = fs_err::read_to_string(manifest).map_err(|e| source_err(src, e))?;
    let base = manifest.parent().unwrap_or(Path::new("."));
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| ScoreError::Source {
            what: format!("{} line {}", src.describe(), i + 1),
            source: Box::new(e),
        })?;
        let t = v.get("log_time_ns").and_then(serde_json::Value::as_u64);
        let file = v.get("file").and_then(serde_json::Value::as_str);
        let (Some(t), Some(file)) = (t, file) else {
            return Err(ScoreError::Source {
                what: format!("{} line {}", src.describe(), i + 1),
                source: "a manifest line needs `log_time_ns` and `file`".into(),
            });
        };
        add(t, base.join(file))?;
    }
    Ok(())
}

fn read_png(
    src: &FrameSource,
    t: u64,
    path: &Path,
    colors: Option<&ColorTable>,
    ignore: u8,
    limits: ghlog_mcap::limits::Limits,
) -> Result<Decoded, ScoreError> {
    let bytes = fs_err::read(path).map_err(|e| source_err(src, e))?;
    ghlog_labels::png::decode(&bytes, colors, ignore, limits.max_pixels).map_err(|e| {
        ScoreError::Frame {
            what: format!("`{}`", path.display()),
            log_time: t,
            source: Box::new(e),
        }
    })
}

/// Frames of a prediction, loaded in batches by log time.
enum PredFrames {
    Files(BTreeMap<u64, PathBuf>),
    Mcap(BTreeMap<u64, Vec<u8>>, ghlog_mcap::image_msg::ImageSchema),
}

fn load_pred(src: &FrameSource, ignored: &mut Vec<PathBuf>) -> Result<PredFrames, ScoreError> {
    match src {
        FrameSource::Mcap { path, topic } => {
            let set = LogSet::open(std::slice::from_ref(path)).map_err(|e| source_err(src, e))?;
            let wanted = topic.clone();
            let filter = ReadFilter {
                channels: Some(Arc::new(move |c: &mcap::Channel<'_>| c.topic == wanted)),
                ..ReadFilter::default()
            };
            let mut frames = BTreeMap::new();
            let mut schema = None;
            for ev in set.read(&filter).map_err(|e| source_err(src, e))? {
                let ReadEvent::Message(m) = ev.map_err(|e| source_err(src, e))? else {
                    continue;
                };
                let Some(s) = ghlog_mcap::image_msg::channel_schema(&m.channel) else {
                    return Err(ScoreError::Source {
                        what: src.describe(),
                        source: "the topic does not carry image messages".into(),
                    });
                };
                schema = Some(s);
                // Label messages are small (one byte per pixel); a log's worth fits in memory
                // only while logs are short, so frames are decoded lazily from the bytes.
                frames.insert(m.log_time, m.data);
            }
            let Some(schema) = schema else {
                return Err(ScoreError::Source {
                    what: src.describe(),
                    source: "no message on this topic".into(),
                });
            };
            Ok(PredFrames::Mcap(frames, schema))
        }
        _ => Ok(PredFrames::Files(list_files(src, ignored)?)),
    }
}

/// The log times of a label source's frames (a directory or a manifest of label PNGs).
pub fn label_times(src: &FrameSource) -> Result<BTreeSet<u64>, ScoreError> {
    Ok(label_files(src)?.into_keys().collect())
}

/// The label PNGs of a label source (a directory or a manifest) by log time.
pub fn label_files(src: &FrameSource) -> Result<BTreeMap<u64, PathBuf>, ScoreError> {
    list_files(src, &mut Vec::new())
}

/// Runs a scoring job.
#[allow(
    clippy::indexing_slicing,
    reason = "`matched` holds only log times that are keys of `gt_files`"
)]
pub fn score(settings: &ScoreSettings) -> Result<ScoreReport, ScoreError> {
    let n = settings.classes.len();
    let mut ignored_files = Vec::new();
    let gt_files = list_files(&settings.gt, &mut ignored_files)?;
    if let FrameSource::Mcap { .. } = settings.gt {
        return Err(ScoreError::Source {
            what: settings.gt.describe(),
            source: "ground truth is read from label PNGs (a directory or a manifest)".into(),
        });
    }
    let mut predictions = Vec::new();
    let mut unknown_gt_colors = 0;
    for (name, src) in &settings.preds {
        let pred = load_pred(src, &mut ignored_files)?;
        let pred_times: BTreeSet<u64> = match &pred {
            PredFrames::Files(f) => f.keys().copied().collect(),
            PredFrames::Mcap(f, _) => f.keys().copied().collect(),
        };
        let matched: Vec<u64> = pred_times
            .iter()
            .filter(|t| gt_files.contains_key(t))
            .copied()
            .collect();
        if matched.is_empty() {
            return Err(ScoreError::NoOverlap {
                name: name.clone(),
                pred: pred_times.len(),
                gt: gt_files.len(),
            });
        }
        let per_frame: Vec<Result<(u64, ConfusionMatrix, bool, u64), ScoreError>> = matched
            .par_iter()
            .map(|&t| {
                let gt = read_png(
                    &settings.gt,
                    t,
                    &gt_files[&t],
                    settings.gt_colors.as_ref(),
                    settings.ignore,
                    settings.limits,
                )?;
                let (gt, unknown_colors) = (gt.map, gt.unknown_colors);
                let p = match &pred {
                    PredFrames::Files(f) => {
                        read_png(src, t, &f[&t], None, settings.ignore, settings.limits)?.map
                    }
                    PredFrames::Mcap(f, schema) => {
                        let bad =
                            |source: Box<dyn std::error::Error + Send + Sync>| ScoreError::Frame {
                                what: src.describe(),
                                log_time: t,
                                source,
                            };
                        let msg = decode_image(*schema, &f[&t]).map_err(|e| bad(Box::new(e)))?;
                        decode_label_message(&msg, settings.limits).map_err(|e| bad(Box::new(e)))?
                    }
                };
                let mut resized = false;
                let p = if (p.width, p.height) != (gt.width, gt.height) {
                    if settings.strict {
                        return Err(ScoreError::SizeMismatch {
                            name: name.clone(),
                            log_time: t,
                            pw: p.width,
                            ph: p.height,
                            gw: gt.width,
                            gh: gt.height,
                        });
                    }
                    resized = true;
                    p.resize_nearest(gt.width, gt.height)
                } else {
                    p
                };
                let mut m = ConfusionMatrix::new(n, settings.ignore);
                m.add_frame(&gt.ids, &p.ids);
                Ok((t, m, resized, unknown_colors))
            })
            .collect();
        let mut total = ConfusionMatrix::new(n, settings.ignore);
        let mut resized = Vec::new();
        let mut frames = Vec::new();
        unknown_gt_colors = 0;
        for r in per_frame {
            let (t, m, was_resized, unknown) = r?;
            total.merge(&m);
            unknown_gt_colors += unknown;
            if was_resized {
                resized.push(t);
            }
            if settings.per_frame {
                frames.push(FrameScore {
                    log_time_ns: t,
                    metrics: m.metrics(),
                });
            }
        }
        if total.rows().iter().flatten().all(|&c| c == 0) {
            return Err(ScoreError::NothingScored {
                name: name.clone(),
                frames: matched.len(),
                classes: settings.classes.join(", "),
            });
        }
        predictions.push(PredictionScore {
            name: name.clone(),
            metrics: total.metrics(),
            matrix: total,
            frames: matched.len() as u64,
            unmatched_pred: pred_times
                .iter()
                .filter(|t| !gt_files.contains_key(t))
                .copied()
                .collect(),
            unmatched_gt: gt_files
                .keys()
                .filter(|t| !pred_times.contains(t))
                .copied()
                .collect(),
            resized,
            per_frame: frames,
            scored: Some((src.spec(), matched.clone())),
        });
    }
    Ok(ScoreReport {
        classes: settings.classes.clone(),
        predictions,
        unknown_gt_colors,
        ignored_files,
    })
}
