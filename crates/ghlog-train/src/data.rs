//! Training data: camera frames and their pseudo-labels, read from the dataset that
//! `ghlog pseudolabel --export DIR` writes (`manifest.jsonl`, `dataset.json`, `images/`,
//! `labels/`) or straight from a pseudo-label MCAP (the camera topics and their
//! `<camera>/pseudolabel` channels), and the augmentation of a training sample.

use std::path::{Path, PathBuf};

use ghlog_frames::compressed::decode_compressed;
use ghlog_frames::labelled::{read_frames, Cameras, FrameFault, LabelledError, LabelledFrame};
use ghlog_infer::config::InputSpec;
use ghlog_infer::process::preprocess;
use ghlog_mcap::limits::Limits;
use ghlog_mcap::read::{LogFile, LogSet};
use ghlog_mcap::select::{FrameSelection, Selector, Verdict};
use ghlog_output::name::topic_slug;

use ghlog_labels::{LabelMap, SoftTargets, IGNORE};
use ghlog_nets::rng::Rng;

/// An RGB frame, 3 bytes per pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbFrame {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Pixels.
    pub data: Vec<u8>,
}

/// One training frame.
#[derive(Debug, Clone)]
pub struct Sample {
    /// A name unique in the dataset (`<topic-slug>_<log_time_ns>`).
    pub name: String,
    /// Log time of the camera message.
    pub log_time_ns: u64,
    /// The recording it is of: its dataset's name among those read together
    /// ([`ghlog_labels::dataset::recording_names`]), which `--labels` folders are matched by.
    pub recording: String,
    /// The frame.
    pub image: RgbFrame,
    /// Its pseudo-label.
    pub label: LabelMap,
    /// Its soft targets, at the label's size, where the log has them (`--fusion soft`; never
    /// for a hand label).
    pub soft: Option<SoftTargets>,
}

/// Frames, labels and the class names (ids are positions).
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Target class names.
    pub classes: Vec<String>,
    /// The frames, in a fixed order (by name).
    pub samples: Vec<Sample>,
    /// Where it was read from.
    pub source: PathBuf,
    /// What was wrong with the input but did not stop reading (a log cut short, a damaged
    /// summary), to be reported.
    pub warnings: Vec<String>,
}

/// Why a dataset cannot be read: the file, the frame, and what is wrong (whose own causes
/// are this error's causes).
#[derive(Debug)]
pub struct DataError {
    /// The file.
    pub path: PathBuf,
    /// The frame's log time, where one frame is at fault.
    pub at: Option<u64>,
    /// Why (boxed: the error stays small on the happy path's `Result`).
    pub reason: Box<DataFault>,
}

impl std::fmt::Display for DataError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.path.display())?;
        if let Some(t) = self.at {
            write!(f, " (log time {t})")?;
        }
        write!(f, ": {}", self.reason)
    }
}

impl std::error::Error for DataError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        // The reason is in the message already; its causes are not.
        std::error::Error::source(self.reason.as_ref())
    }
}

/// What is wrong with a dataset's file, with the cause where a library gave one.
#[derive(Debug, thiserror::Error)]
pub enum DataFault {
    /// What ghlog found wrong, in words.
    #[error("{0}")]
    Invalid(String),
    /// The file cannot be read.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A JSON file does not parse.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A line of the export's sample list is not a sample line.
    #[error(
        "line {line} is not a sample line of an export (`schemas/dataset-sample.schema.json`)"
    )]
    SampleLine {
        /// The line (from 1).
        line: usize,
        /// Why not.
        #[source]
        source: serde_json::Error,
    },
    /// The log cannot be read.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
    /// An image does not decode.
    #[error(transparent)]
    Decode(#[from] ghlog_mcap::DecodeError),
    /// A label image does not decode.
    #[error(transparent)]
    Label(#[from] ghlog_labels::png::LabelError),
    /// The hand labels cannot be listed.
    #[error(transparent)]
    HandLabels(#[from] ghlog_score::job::ScoreError),
    /// A frame of a labelled log, or its labels, cannot be read.
    #[error("topic `{topic}`: {reason}")]
    Frame {
        /// The topic.
        topic: String,
        /// Why (in the message, so not a cause of its own).
        reason: FrameFault,
    },
}

impl From<String> for DataFault {
    fn from(s: String) -> Self {
        DataFault::Invalid(s)
    }
}

impl From<&str> for DataFault {
    fn from(s: &str) -> Self {
        DataFault::Invalid(s.to_string())
    }
}

fn data_err(path: &Path, reason: impl Into<DataFault>) -> DataError {
    DataError {
        path: path.to_path_buf(),
        at: None,
        reason: Box::new(reason.into()),
    }
}

/// Reads several datasets as one training set, in order: each as [`load`] reads it, a folder
/// of exports (the folder given to `pseudolabel --export`, one export per recording) as its
/// exports ([`ghlog_labels::dataset::exports_in`]), and a folder of pseudo-label MCAPs (a bag
/// directory `ghlog pseudolabel` wrote, or any folder of them) as its files, in the bag's
/// order. Their classes must agree. Frame names are a topic and a log time; where two datasets
/// hold a frame of one name (two simulated runs whose clocks start at zero, two robots with the
/// same topics), every frame's name is prefixed with its dataset's (`<dataset>__<frame>`), so
/// both are trained on.
pub fn load_all(
    paths: &[PathBuf],
    classes: Option<&[String]>,
    selection: &FrameSelection,
    limits: Limits,
) -> Result<Dataset, DataError> {
    let mut parts = Vec::new();
    for p in paths {
        if !p.exists() {
            return Err(data_err(p, "does not exist"));
        }
        let exports = ghlog_labels::dataset::exports_in(p);
        if p.is_dir() && exports.is_empty() {
            let found = ghlog_mcap::inputs::expand_all(std::slice::from_ref(p))
                .map_err(|e| data_err(p, e))?;
            parts.extend(found.files());
        } else if p.is_dir() {
            parts.extend(exports);
        } else {
            parts.push(p.clone());
        }
    }
    let mut loaded = Vec::new();
    for p in &parts {
        loaded.push((p.clone(), load(p, classes, selection, limits)?));
    }
    let mut seen = std::collections::HashSet::new();
    let clash = loaded
        .iter()
        .flat_map(|(_, ds)| ds.samples.iter())
        .any(|s| !seen.insert(s.name.clone()));
    let labels = ghlog_labels::dataset::recording_names(&parts);
    for ((_, ds), label) in loaded.iter_mut().zip(labels) {
        for s in &mut ds.samples {
            if clash {
                s.name = format!("{label}__{}", s.name);
            }
            s.recording.clone_from(&label);
        }
    }
    let mut all: Option<Dataset> = None;
    for (p, ds) in loaded {
        match &mut all {
            None => all = Some(ds),
            Some(a) => {
                if a.classes != ds.classes {
                    return Err(data_err(
                        &p,
                        format!(
                            "its classes are {}, those of `{}` {}",
                            ds.classes.join(", "),
                            a.source.display(),
                            a.classes.join(", ")
                        ),
                    ));
                }
                a.samples.extend(ds.samples);
                a.warnings.extend(ds.warnings);
            }
        }
    }
    let mut ds = all.ok_or_else(|| data_err(Path::new(""), "no training data given"))?;
    ds.samples.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(ds)
}

/// Reads a dataset: a directory written by `ghlog pseudolabel --export`, or a pseudo-label
/// MCAP (`ghlog pseudolabel`'s output log). `classes` overrides the class names the dataset
/// records (needed for an MCAP without ghlog's metadata).
pub fn load(
    path: &Path,
    classes: Option<&[String]>,
    selection: &FrameSelection,
    limits: Limits,
) -> Result<Dataset, DataError> {
    if !path.exists() {
        return Err(data_err(path, "does not exist"));
    }
    if path.is_dir() && !path.join(ghlog_labels::dataset::SAMPLES_FILE).is_file() {
        // A folder of exports or of pseudo-label MCAPs.
        return load_all(&[path.to_path_buf()], classes, selection, limits);
    }
    let mut ds = if path.is_dir() {
        if !selection.is_all() {
            return Err(data_err(
                path,
                "`--start`, `--end`, `--every` and `--hz` select frames of a pseudo-label MCAP; \
                 an export directory holds the frames its `pseudolabel --export` run selected",
            ));
        }
        load_export(path, limits)?
    } else if path.extension().is_some_and(|e| e == "mcap") {
        load_mcap(path, selection, limits)?
    } else if path.file_name().is_some_and(|n| {
        n == ghlog_labels::dataset::SAMPLES_FILE || n == ghlog_labels::dataset::INFO_FILE
    }) {
        return Err(data_err(
            path,
            "the list of an export's frames, not the export: pass its folder",
        ));
    } else {
        return Err(data_err(
            path,
            "not a dataset directory (`ghlog pseudolabel --export DIR`) or a pseudo-label `.mcap`",
        ));
    };
    if let Some(c) = classes {
        ds.classes = c.to_vec();
    }
    if ds.classes.is_empty() {
        return Err(data_err(
            path,
            "the dataset names no classes; pass `--classes plant,artificial_object,ground`",
        ));
    }
    if ds.samples.is_empty() {
        return Err(data_err(path, "the dataset holds no labelled frame"));
    }
    let n = ds.classes.len();
    for s in &ds.samples {
        if let Some(bad) = s
            .label
            .ids
            .iter()
            .find(|&&c| c != IGNORE && c as usize >= n)
        {
            return Err(DataError {
                path: ds.source.clone(),
                at: Some(s.log_time_ns),
                reason: Box::new(DataFault::Invalid(format!(
                    "frame `{}` has label id {bad}, but the dataset has {n} classes ({}) and \
                     ignore {IGNORE}",
                    s.name,
                    ds.classes.join(", ")
                ))),
            });
        }
    }
    Ok(ds)
}

fn decode_png_rgb(path: &Path, limits: Limits) -> Result<RgbFrame, DataError> {
    let bytes = std::fs::read(path).map_err(|e| data_err(path, e))?;
    let img = decode_compressed(&bytes, "png", limits).map_err(|e| data_err(path, e))?;
    let rgb = img.to_rgb8();
    Ok(RgbFrame {
        width: rgb.width(),
        height: rgb.height(),
        data: rgb.into_raw(),
    })
}

fn decode_png_label(path: &Path, limits: Limits) -> Result<LabelMap, DataError> {
    let bytes = std::fs::read(path).map_err(|e| data_err(path, e))?;
    ghlog_labels::png::decode_ids(&bytes, limits.max_pixels).map_err(|e| data_err(path, e))
}

/// Replaces the labels of the samples that `labels` (hand labels: a directory of
/// `<log_time_ns>.png` or a manifest, as `ghlog import-labels` writes) has a label for, matched
/// by log time; returns the indices of those samples. A label of another size than its frame,
/// or a log time several samples share, is an error naming the file.
pub fn override_labels(
    ds: &mut Dataset,
    labels: &Path,
    limits: Limits,
) -> Result<Vec<usize>, DataError> {
    let sets = hand_label_sets(labels)?;
    if sets.iter().all(|(r, _)| r.is_some())
        && !sets.is_empty()
        && !sets
            .iter()
            .any(|(r, _)| ds.samples.iter().any(|s| Some(&s.recording) == r.as_ref()))
    {
        let ours: std::collections::BTreeSet<&str> =
            ds.samples.iter().map(|s| s.recording.as_str()).collect();
        return Err(data_err(
            labels,
            format!(
                "holds the labels of recordings {} (a folder each), but the training frames are of {}: a folder of labels is matched to the recording of its name",
                sets.iter().filter_map(|(r, _)| r.as_deref()).collect::<Vec<_>>().join(", "),
                ours.into_iter().collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    let mut out = Vec::new();
    for (t, file, recording) in sets
        .into_iter()
        .flat_map(|(r, files)| files.into_iter().map(move |(t, f)| (t, f, r.clone())))
    {
        let at: Vec<usize> = ds
            .samples
            .iter()
            .enumerate()
            .filter(|(_, s)| {
                s.log_time_ns == t && recording.as_ref().is_none_or(|r| *r == s.recording)
            })
            .map(|(i, _)| i)
            .collect();
        let i = match at[..] {
            [] => continue,
            [i] => i,
            _ => {
                let recordings: std::collections::BTreeSet<&str> = at
                    .iter()
                    .filter_map(|&i| ds.samples.get(i))
                    .map(|s| s.recording.as_str())
                    .collect();
                let why = if recordings.len() > 1 {
                    format!(
                        "frames of {} recordings ({}) have this log time: which one it labels cannot be told; put each recording's labels in a folder of its name (`{}/<recording>/<log_time_ns>.png`, as `ghlog import-labels` writes the labels of an export of several recordings)",
                        recordings.len(),
                        recordings.into_iter().collect::<Vec<_>>().join(", "),
                        labels.display()
                    )
                } else {
                    format!(
                        "{} frames of the dataset have this log time (several cameras): which one it labels cannot be told",
                        at.len()
                    )
                };
                return Err(DataError {
                    path: file,
                    at: Some(t),
                    reason: Box::new(DataFault::Invalid(why)),
                });
            }
        };
        let grid = decode_png_label(&file, limits)?;
        let Some(s) = ds.samples.get_mut(i) else {
            continue;
        };
        if (grid.width, grid.height) != (s.image.width, s.image.height) {
            return Err(DataError {
                path: file,
                at: Some(t),
                reason: Box::new(DataFault::Invalid(format!(
                    "the label is {}x{} but frame `{}` is {}x{}",
                    grid.width, grid.height, s.name, s.image.width, s.image.height
                ))),
            });
        }
        s.label = grid;
        s.soft = None;
        out.push(i);
    }
    Ok(out)
}

/// Hand labels by recording: `None` for labels of any recording, matched by log time alone;
/// `Some(name)` for the labels in a folder of that recording's name (`LABELS/<recording>/`, as
/// `import-labels` writes an export of several recordings), where `LABELS` holds no label of
/// its own.
type HandLabelSets = Vec<(Option<String>, std::collections::BTreeMap<u64, PathBuf>)>;

fn hand_label_sets(labels: &Path) -> Result<HandLabelSets, DataError> {
    use ghlog_score::job::{holds_png, label_files, FrameSource};
    // A folder of labels: a manifest or label PNGs of its own.
    let own = |p: &Path| p.join(ghlog_labels::dataset::SAMPLES_FILE).is_file() || holds_png(p);
    let folders: Vec<PathBuf> = if labels.is_dir() && !own(labels) {
        ghlog_labels::dataset::sub_folders(labels)
            .into_iter()
            .filter(|p| own(p))
            .collect()
    } else {
        Vec::new()
    };
    if folders.is_empty() {
        let src = FrameSource::parse(&labels.display().to_string());
        return Ok(vec![(
            None,
            label_files(&src).map_err(|e| data_err(labels, e))?,
        )]);
    }
    let names = ghlog_labels::dataset::recording_names(&folders);
    folders
        .into_iter()
        .zip(names)
        .map(|(dir, name)| {
            let files =
                label_files(&FrameSource::Dir(dir.clone())).map_err(|e| data_err(&dir, e))?;
            Ok((Some(name), files))
        })
        .collect()
}

/// The recording a dataset read alone is of.
fn recording_of(path: &Path) -> String {
    ghlog_labels::dataset::recording_names(&[path.to_path_buf()])
        .pop()
        .unwrap_or_default()
}

fn load_export(dir: &Path, limits: Limits) -> Result<Dataset, DataError> {
    use ghlog_labels::dataset::{DatasetInfo, SampleLine, INFO_FILE, SAMPLES_FILE};
    let info_path = dir.join(INFO_FILE);
    let classes = match fs_err::read_to_string(&info_path) {
        Ok(text) => {
            let info: DatasetInfo =
                serde_json::from_str(&text).map_err(|e| data_err(&info_path, e))?;
            info.classes
        }
        Err(_) => Vec::new(),
    };
    let manifest = dir.join(SAMPLES_FILE);
    let text = std::fs::read_to_string(&manifest).map_err(|e| data_err(&manifest, e))?;
    let recording = recording_of(dir);
    let mut samples = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let SampleLine {
            log_time_ns: t,
            image,
            label,
            ..
        } = serde_json::from_str(line).map_err(|source| DataError {
            path: manifest.clone(),
            at: None,
            reason: Box::new(DataFault::SampleLine {
                line: i + 1,
                source,
            }),
        })?;
        let (image, label) = (image.as_str(), label.as_str());
        let image_path = dir.join(image);
        let label_path = dir.join(label);
        let name = Path::new(label)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or(label)
            .to_string();
        samples.push(Sample {
            name,
            log_time_ns: t,
            recording: recording.clone(),
            image: decode_png_rgb(&image_path, limits)?,
            label: decode_png_label(&label_path, limits)?,
            soft: None,
        });
    }
    samples.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(Dataset {
        classes,
        samples,
        source: dir.to_path_buf(),
        warnings: Vec::new(),
    })
}

fn load_mcap(
    path: &Path,
    selection: &FrameSelection,
    limits: Limits,
) -> Result<Dataset, DataError> {
    let classes = LogFile::open(path)
        .and_then(|f| f.metadata("ghlog.pseudolabel"))
        .map_err(|e| data_err(path, e))?
        .and_then(|m| m.get("config").cloned())
        .and_then(|c| serde_json::from_str::<serde_json::Value>(&c).ok())
        .and_then(|v| {
            v.get("target_classes")?.as_array().map(|a| {
                a.iter()
                    .filter_map(|c| c.as_str().map(str::to_string))
                    .collect::<Vec<String>>()
            })
        })
        .unwrap_or_default();
    let set = LogSet::open(&[path.to_path_buf()]).map_err(|e| data_err(path, e))?;
    let start = set
        .start_time()
        .map_err(|e| data_err(path, e))?
        .unwrap_or(0);
    let resolved = selection
        .resolve(start, || set.end_time().map(|e| e.unwrap_or(start)))
        .map_err(|e| data_err(path, e))?;
    // Judged per camera on the labelled frames, in log order: what `extract` with the same
    // options takes from the label topic. The frames and their labels come from the frame
    // layer's one reader of the pair (`ghlog_frames::labelled`), video cameras included.
    let mut selector = Selector::new(resolved);
    let recording = recording_of(path);
    let mut samples = Vec::new();
    let mut camera = |base: &str, t: u64| selector.judge(base, t) == Verdict::Keep;
    let mut each = |f: LabelledFrame| -> Result<(), LabelledError> {
        // Frames whose camera message is not in the log, or that the selection leaves out.
        let Some(img) = f.camera else {
            return Ok(());
        };
        samples.push(Sample {
            name: format!("{}_{}", topic_slug(&f.topic), f.log_time_ns),
            log_time_ns: f.log_time_ns,
            recording: recording.clone(),
            image: RgbFrame {
                width: img.width(),
                height: img.height(),
                data: img.into_raw(),
            },
            label: LabelMap {
                width: f.width,
                height: f.height,
                ids: f.fused,
            },
            soft: f.soft,
        });
        Ok(())
    };
    let warnings = read_frames(
        path,
        "pseudolabel",
        limits,
        Cameras::Asked(&mut camera),
        &mut each,
    )
    .map_err(|e| match e {
        LabelledError::Frame {
            path,
            topic,
            log_time_ns,
            reason,
        } => DataError {
            path,
            at: Some(log_time_ns),
            reason: Box::new(DataFault::Frame { topic, reason }),
        },
        LabelledError::NoLabels { .. } => data_err(
            path,
            "no `<camera>/pseudolabel` topic: is this the output of `ghlog pseudolabel`?",
        ),
        LabelledError::Read(e) => data_err(path, e),
    })?;
    samples.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(Dataset {
        classes,
        samples,
        source: path.to_path_buf(),
        warnings,
    })
}

/// Training augmentation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Augment {
    /// Mirror left-right with probability 1/2.
    pub flip: bool,
    /// Zoom range: a crop of `1/z` of the frame's width and height (`z` uniform in
    /// `[1, zoom_max]`) at a uniform position, resized to the input size. `1` is no cropping.
    pub zoom_max: f32,
}

impl Default for Augment {
    fn default() -> Self {
        Self {
            flip: true,
            zoom_max: 1.5,
        }
    }
}

/// Where [`augmented`] writes a crop: the normalised image `[3, H, W]`, its label `[H, W]`
/// and, where given, the label pixel each crop pixel took `[H, W]`.
#[derive(Debug)]
pub struct Crop<'a> {
    /// The image.
    pub x: &'a mut [f32],
    /// The label.
    pub y: &'a mut [u8],
    /// The label pixels taken.
    pub taken: Option<&'a mut [u32]>,
}

/// One training input: a crop of `sample` (drawn from `rng`) normalised as `spec` into `x`
/// (`[3, H, W]`) and its label resampled into `y` (`[H, W]`). The label may have another
/// resolution than the frame (updated labels are kept at the input size); both are cropped at
/// the same relative window. With `taken`, also the label pixel each output pixel took (flip
/// included), so that what lies beside the label (soft targets) is resampled as it is.
#[allow(
    clippy::indexing_slicing,
    reason = "the crop window lies in the image (`x0 + cw <= width`, `y0 + ch <= height`), `lx`, `ly` are clamped into the label grid, and `oy < h`, `ox < w` index the `w * h` output"
)]
pub fn augmented(
    image: &RgbFrame,
    label: &LabelMap,
    spec: &InputSpec,
    aug: &Augment,
    rng: &mut Rng,
    out: Crop<'_>,
) {
    let Crop { x, y, mut taken } = out;
    let z = 1.0 + (aug.zoom_max.max(1.0) - 1.0) * rng.uniform();
    let f = 1.0 / z;
    let (fx, fy) = (rng.uniform() * (1.0 - f), rng.uniform() * (1.0 - f));
    let flip = aug.flip && rng.uniform() < 0.5;
    // The image window, in whole pixels.
    let (iw, ih) = (image.width as f32, image.height as f32);
    let cw = ((f * iw).round() as u32).clamp(1, image.width);
    let ch = ((f * ih).round() as u32).clamp(1, image.height);
    let x0 = ((fx * iw).round() as u32).min(image.width - cw);
    let y0 = ((fy * ih).round() as u32).min(image.height - ch);
    let mut crop = Vec::with_capacity((cw * ch * 3) as usize);
    for row in y0..y0 + ch {
        let start = ((row * image.width + x0) * 3) as usize;
        crop.extend_from_slice(&image.data[start..start + (cw * 3) as usize]);
    }
    preprocess(&crop, cw, ch, spec, x);
    // The label window at the same relative place, sampled at output pixel centres.
    let (w, h) = (spec.width as usize, spec.height as usize);
    let (lw, lh) = (label.width as f32, label.height as f32);
    let (lx0, ly0) = (x0 as f32 / iw * lw, y0 as f32 / ih * lh);
    let (lcw, lch) = (cw as f32 / iw * lw, ch as f32 / ih * lh);
    for oy in 0..h {
        let ly = (ly0 + (oy as f32 + 0.5) / h as f32 * lch) as usize;
        let ly = ly.min(label.height as usize - 1);
        for ox in 0..w {
            let lx = (lx0 + (ox as f32 + 0.5) / w as f32 * lcw) as usize;
            let lx = lx.min(label.width as usize - 1);
            let at = ly * label.width as usize + lx;
            y[oy * w + ox] = label.ids[at];
            if let Some(t) = taken.as_deref_mut() {
                t[oy * w + ox] = at as u32;
            }
        }
    }
    if flip {
        for plane in x.chunks_exact_mut(w * h) {
            for row in plane.chunks_exact_mut(w) {
                row.reverse();
            }
        }
        for row in y.chunks_exact_mut(w) {
            row.reverse();
        }
        if let Some(t) = taken {
            for row in t.chunks_exact_mut(w) {
                row.reverse();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ghlog_infer::config::{ColorOrder, ResizeMode};

    fn spec(w: u32, h: u32) -> InputSpec {
        InputSpec {
            width: w,
            height: h,
            color: ColorOrder::Rgb,
            scale: 255.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ResizeMode::Bilinear,
        }
    }

    #[test]
    fn without_zoom_or_flip_the_label_is_resampled_in_place() {
        // A 4x2 frame whose red channel is the column index, labels = column index.
        let image = RgbFrame {
            width: 4,
            height: 2,
            data: (0..8).flat_map(|i| [(i % 4) as u8, 0, 0]).collect(),
        };
        let label = LabelMap {
            width: 4,
            height: 2,
            ids: (0..8).map(|i| (i % 4) as u8).collect(),
        };
        let aug = Augment {
            flip: false,
            zoom_max: 1.0,
        };
        let mut x = vec![0.0; 3 * 8];
        let mut y = vec![0; 8];
        augmented(
            &image,
            &label,
            &spec(4, 2),
            &aug,
            &mut Rng::new(1),
            Crop {
                x: &mut x,
                y: &mut y,
                taken: None,
            },
        );
        assert_eq!(y, label.ids);
        assert!((x[3] - 3.0 / 255.0).abs() < 1e-6);
        // A label at half the resolution lands on the same relative places.
        let half = LabelMap {
            width: 2,
            height: 1,
            ids: vec![0, 1],
        };
        augmented(
            &image,
            &half,
            &spec(4, 2),
            &aug,
            &mut Rng::new(1),
            Crop {
                x: &mut x,
                y: &mut y,
                taken: None,
            },
        );
        assert_eq!(y, vec![0, 0, 1, 1, 0, 0, 1, 1]);
    }

    #[test]
    fn flips_mirror_image_and_label_together_and_crops_stay_inside() {
        let (w, h) = (16u32, 8u32);
        let image = RgbFrame {
            width: w,
            height: h,
            data: (0..w * h)
                .flat_map(|i| [(i % w) as u8 * 10, 0, 0])
                .collect(),
        };
        let label = LabelMap {
            width: w,
            height: h,
            ids: (0..w * h).map(|i| (i % w) as u8).collect(),
        };
        let aug = Augment {
            flip: true,
            zoom_max: 2.0,
        };
        let mut flipped = 0;
        for seed in 0..40 {
            let mut x = vec![0.0; (3 * w * h) as usize];
            let mut y = vec![0; (w * h) as usize];
            let mut taken = vec![0u32; (w * h) as usize];
            augmented(
                &image,
                &label,
                &spec(w, h),
                &aug,
                &mut Rng::new(seed),
                Crop {
                    x: &mut x,
                    y: &mut y,
                    taken: Some(&mut taken),
                },
            );
            // The pixels taken are those the labels came from, flips included (soft targets
            // are resampled by them).
            for (&at, &c) in taken.iter().zip(&y) {
                assert_eq!(label.ids[at as usize], c);
            }
            // Column labels are monotonic along a row, up or down, and the image follows.
            let row = &y[..w as usize];
            let up = row.windows(2).all(|p| p[0] <= p[1]);
            let down = row.windows(2).all(|p| p[0] >= p[1]);
            assert!(up || down, "{row:?}");
            if down && !up {
                flipped += 1;
                assert!(x[0] > x[w as usize - 1]);
            }
            assert!(row.iter().all(|&c| c < w as u8));
        }
        assert!((8..=32).contains(&flipped), "{flipped} of 40 flipped");
    }
}
