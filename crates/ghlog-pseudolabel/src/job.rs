//! The pseudo-labelling pipeline.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::time::{Duration, Instant};

use ghlog_fuse::{fuse_majority, fuse_soft, fuse_unanimous, Fusion, SoftSource, IGNORE};
use ghlog_infer::config::{ModelsConfig, Source};
use ghlog_infer::process::{argmax, preprocess, resize_nearest, softmax, to_target};
use ghlog_infer::runtime::{init_runtime, InferError, SourceModel};
use ghlog_mcap::digest::sha256_file;
use ghlog_mcap::frame::{decode_compressed, decode_raw};
use ghlog_mcap::image_msg::{
    classify, decode_image, encode_image, Family, ImageKind, ImageMessage, ImagePayload,
    ImageSchema, RawImage, Stamp,
};
use ghlog_mcap::write::{LogWriter, RecordEvent, RecordReader, WriteError};
use ghlog_mcap::ReadError;
use mcap::records::{MessageHeader, Record};
use serde::Serialize;
use sha2::Digest as _;

/// Validated settings of a run.
#[derive(Debug, Clone)]
pub struct PseudolabelSettings {
    /// The input log (never modified).
    pub input: PathBuf,
    /// The output log.
    pub output: PathBuf,
    /// The models config file.
    pub models: PathBuf,
    /// Camera topic globs; empty: every image topic.
    pub topics: Vec<String>,
    /// Fusion strategy.
    pub fusion: Fusion,
    /// A source's vote counts only where its max softmax probability is at least this.
    pub min_confidence: Option<f32>,
    /// Also write each source's converted prediction.
    pub keep_sources: bool,
    /// Also write the training dataset here.
    pub export: Option<PathBuf>,
    /// Family of the label channels (default: the camera's).
    pub encoding: Option<Family>,
    /// Frames per inference batch.
    pub batch: usize,
    /// ONNX Runtime intra-op threads (0: one per core).
    pub threads: usize,
    /// The runtime library (`--ort-lib`).
    pub ort_lib: Option<PathBuf>,
    /// Execution provider.
    pub device: ghlog_infer::runtime::Device,
    /// Replace an existing output.
    pub overwrite: bool,
    /// The models config itself instead of the file `models` (whose directory still resolves
    /// relative model paths): `ghlog segment` builds it from a trained model's metadata.
    pub config: Option<ModelsConfig>,
    /// Name of the label channels under each camera topic: `pseudolabel`, or `segmentation`
    /// for `ghlog segment`; also names the metadata record (`ghlog.<name>`).
    pub label_name: String,
    /// Pick up what a killed run of the same job wrote (its temporary output): frames whose
    /// labels it holds are not run through the models again, and the output is the same bytes
    /// an uninterrupted run writes. Not with `export` (the frames would have to be decoded
    /// anyway).
    pub resume: bool,
}

/// Why the job stopped.
#[derive(Debug, thiserror::Error)]
pub enum PseudolabelError {
    /// The models config is wrong.
    #[error(transparent)]
    Config(#[from] ghlog_infer::config::ConfigError),
    /// ONNX Runtime or a model failed.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// The input cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output cannot be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The output exists.
    #[error("output `{0}` exists")]
    OutputExists(PathBuf),
    /// A model produced NaN or infinite logits.
    #[error("source `{source_name}` produced NaN or infinite logits for the frame of `{topic}` at log time {log_time_ns}: the model (or its export) is broken")]
    NonFinite {
        /// The source.
        source_name: String,
        /// Camera topic.
        topic: String,
        /// Log time of the frame.
        log_time_ns: u64,
    },
    /// Two camera topics would write one label topic.
    #[error("camera topics `{first}` and `{second}` would both be labelled on `{base}/...`; pick one with `--topic`")]
    LabelTopicClash {
        /// The first camera.
        first: String,
        /// The second.
        second: String,
        /// Their label base.
        base: String,
    },
    /// `resume` and `export` together (the export needs every frame decoded again).
    #[error("`--resume` cannot be combined with `--export`: the export needs every frame decoded, so nothing could be resumed")]
    ResumeWithExport,
    /// The export directory holds files and `overwrite` was not given.
    #[error("export directory `{0}` is not empty")]
    ExportNotEmpty(PathBuf),
    /// The output would replace the input.
    #[error("output `{0}` is the input; ghlog never modifies an input log")]
    OutputIsInput(PathBuf),
    /// No camera topic.
    #[error("no image topic to label in `{path}`{}", if .selected.is_empty() { String::new() } else { format!(" matching {}", .selected.join(", ")) })]
    NoImageTopic {
        /// The log.
        path: PathBuf,
        /// The globs.
        selected: Vec<String>,
    },
    /// A bad glob.
    #[error("`--topic {0}` is not a valid glob")]
    BadGlob(String),
    /// The export directory cannot be written.
    #[error("cannot write `{path}`")]
    Export {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A pipeline thread stopped unexpectedly.
    #[error("internal error: {0}")]
    Internal(String),
}

impl PseudolabelError {
    /// How this failure should be treated (`docs/fleet.md`).
    pub fn failure(&self) -> ghlog_mcap::Failure {
        use ghlog_mcap::Failure;
        match self {
            PseudolabelError::Read(r) => r.failure(),
            PseudolabelError::Write(w) => w.failure(),
            PseudolabelError::Export { .. } => Failure::Retry,
            PseudolabelError::NoImageTopic { .. } | PseudolabelError::LabelTopicClash { .. } => {
                Failure::BadInput
            }
            PseudolabelError::Infer(InferError::Run { .. }) => Failure::Retry,
            _ => Failure::Error,
        }
    }
}

/// A frame skipped, with where it was.
#[derive(Debug, Clone, Serialize)]
pub struct SkippedFrame {
    /// Camera topic.
    pub topic: String,
    /// Log time.
    pub log_time_ns: u64,
    /// Why.
    pub reason: String,
}

/// What a run did.
#[derive(Debug, Default, Serialize)]
pub struct PseudolabelReport {
    /// Frames labelled per camera topic.
    pub frames: BTreeMap<String, u64>,
    /// Frames that could not be decoded (camera message still copied, no label).
    pub skipped: Vec<SkippedFrame>,
    /// Fused label pixels per target class, then unlabelled (last).
    pub pixel_counts: Vec<u64>,
    /// Labelled share of all pixels.
    pub coverage: f64,
    /// The input was cut short after this many bytes.
    pub truncated_at: Option<u64>,
    /// The input's summary or chunk index is damaged (what is wrong): it was read by a linear
    /// scan, which it always is here, so nothing was lost, but the file needs repair.
    pub damaged: Option<String>,
    /// The output file.
    pub output: PathBuf,
    /// Seconds spent in model runs (all sources).
    pub inference_s: f64,
    /// Wall time.
    pub elapsed_s: f64,
    /// Frames whose labels were taken from a killed run's partial output (`resume`): not run
    /// through the models again.
    pub resumed_frames: u64,
    /// Frames run through the models in this run (`frames` = this + `resumed_frames`, less the
    /// skipped ones).
    pub inferred_frames: u64,
    /// Samples written to the export directory by this run (`<topic slug>_<log time>`, log
    /// time): its manifest lists these, never files an earlier run left there.
    #[serde(skip)]
    pub exported: Vec<(String, u64)>,
}

pub use ghlog_mcap::write::label_base;

struct Frame {
    seq: u64,
    topic: String,
    family: Family,
    log_time: u64,
    publish_time: u64,
    stamp: Stamp,
    frame_id: String,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

struct Prepared {
    frame: Frame,
    inputs: Vec<Vec<f32>>,
}

struct Inferred {
    frame: Frame,
    /// Per source, at the model's output size.
    outputs: Vec<SourceOutput>,
}

/// What post-processing needs of one source's logits, reduced on the inference thread straight
/// from ONNX Runtime's output buffer (the logits themselves are never copied).
struct SourceOutput {
    /// Output height and width.
    h: usize,
    w: usize,
    /// Argmax class per pixel.
    labels: Vec<u8>,
    /// Max softmax probability per pixel (with `--min-confidence`).
    confidence: Option<Vec<f32>>,
    /// Softmax `[C, h, w]` (soft fusion only).
    probs: Option<Vec<f32>>,
}

/// Which reductions of the logits the fusion needs.
#[derive(Clone, Copy)]
struct Needs {
    confidence: bool,
    probs: bool,
}

/// What is wrong with a model's output.
#[derive(Debug, Clone, Copy)]
enum BadOutput {
    /// A logit is NaN or infinite: no threshold or fusion could tell (NaN compares false, so
    /// every pixel would get class 0 at full confidence).
    NonFinite,
    /// The output has no pixels (or no classes).
    Empty,
}

fn reduce(
    logits: &[f32],
    [_, c, h, w]: [usize; 4],
    needs: Needs,
) -> Result<SourceOutput, BadOutput> {
    if h == 0 || w == 0 || c == 0 {
        return Err(BadOutput::Empty);
    }
    if !logits.iter().all(|v| v.is_finite()) {
        return Err(BadOutput::NonFinite);
    }
    let plane = h * w;
    let mut labels = vec![0u8; plane];
    let mut confidence = needs.confidence.then(|| vec![0f32; plane]);
    argmax(logits, c, plane, &mut labels, confidence.as_deref_mut());
    let probs = needs.probs.then(|| {
        let mut p = vec![0f32; c * plane];
        softmax(logits, c, plane, &mut p);
        p
    });
    Ok(SourceOutput {
        h,
        w,
        labels,
        confidence,
        probs,
    })
}

/// Labels for one frame, or why there are none.
struct Labels {
    seq: u64,
    result: Result<FrameLabels, String>,
}

struct FrameLabels {
    frame: Frame,
    fused: Vec<u8>,
    sources: Vec<Vec<u8>>,
}

enum ToDecode {
    Message {
        seq: u64,
        topic: String,
        family: Family,
        schema: ImageSchema,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
}

fn rgb8(img: image::DynamicImage) -> Vec<u8> {
    match img {
        image::DynamicImage::ImageRgb8(b) => b.into_raw(),
        other => other.to_rgb8().into_raw(),
    }
}

fn decode_frame(msg: &ToDecode) -> Result<Frame, String> {
    let ToDecode::Message {
        seq,
        topic,
        family,
        schema,
        log_time,
        publish_time,
        data,
    } = msg;
    let m = decode_image(*schema, data).map_err(|e| e.to_string())?;
    let img = match &m.payload {
        ImagePayload::Raw(raw) => decode_raw(raw),
        ImagePayload::Compressed { data, format } => decode_compressed(data, format),
    }
    .map_err(|e| e.to_string())?;
    let (width, height) = (img.width(), img.height());
    if width == 0 || height == 0 {
        return Err("the image is empty".into());
    }
    Ok(Frame {
        seq: *seq,
        topic: topic.clone(),
        family: *family,
        log_time: *log_time,
        publish_time: *publish_time,
        stamp: m.stamp,
        frame_id: m.frame_id.into_owned(),
        width,
        height,
        rgb: rgb8(img),
    })
}

fn label_message(
    frame: &Frame,
    encoding: &'static str,
    data: &[u8],
    step: u32,
) -> ImageMessage<'static> {
    ImageMessage {
        stamp: frame.stamp,
        frame_id: Cow::Owned(frame.frame_id.clone()),
        payload: ImagePayload::Raw(RawImage {
            width: frame.width,
            height: frame.height,
            encoding: Cow::Borrowed(encoding),
            is_bigendian: false,
            step,
            data: Cow::Owned(data.to_vec()),
        }),
    }
}

/// Post-processing of one frame: per source nearest resize of the reduced outputs to the frame,
/// conversion to target ids; fusion.
fn postprocess(
    inf: Inferred,
    sources: &[Source],
    fusion: Fusion,
    min_confidence: Option<f32>,
    n_targets: usize,
) -> FrameLabels {
    let (fw, fh) = (inf.frame.width as usize, inf.frame.height as usize);
    let pixels = fw * fh;
    let mut converted = Vec::with_capacity(sources.len());
    let mut confidences: Vec<Option<Vec<f32>>> = Vec::with_capacity(sources.len());
    let mut probs_full: Vec<Vec<f32>> = Vec::new();
    for (src, out) in sources.iter().zip(inf.outputs) {
        let (h, w) = (out.h, out.w);
        let plane = h * w;
        let classes = src.classes.len();
        let mut up = resize_nearest(&out.labels, w, h, fw, fh);
        to_target(&mut up, &src.to_target);
        converted.push(up);
        confidences.push(out.confidence.map(|c| resize_nearest(&c, w, h, fw, fh)));
        if let Some(p) = out.probs {
            let mut full = Vec::with_capacity(classes * pixels);
            for c in 0..classes {
                full.extend(resize_nearest(&p[c * plane..(c + 1) * plane], w, h, fw, fh));
            }
            probs_full.push(full);
        }
    }
    let mut fused = vec![IGNORE; pixels];
    let preds: Vec<&[u8]> = converted.iter().map(Vec::as_slice).collect();
    let confs: Vec<Option<&[f32]>> = confidences.iter().map(|c| c.as_deref()).collect();
    let threshold = min_confidence.unwrap_or(0.0);
    match fusion {
        Fusion::Unanimity => fuse_unanimous(&preds, &confs, threshold, &mut fused),
        Fusion::Majority => fuse_majority(&preds, &confs, threshold, &mut fused),
        Fusion::Soft => {
            let soft: Vec<SoftSource<'_>> = probs_full
                .iter()
                .zip(sources)
                .map(|(p, s)| SoftSource {
                    probs: p,
                    to_target: &s.to_target,
                })
                .collect();
            fuse_soft(&soft, n_targets, pixels, threshold, &mut fused);
        }
    }
    FrameLabels {
        frame: inf.frame,
        fused,
        sources: converted,
    }
}

/// Frames whose labels the writer waits for: more would buffer more decoded frames.
const IN_FLIGHT: usize = 16;

/// Camera frames written but not yet labelled: sequence number, topic, log time.
type Waiting = std::collections::VecDeque<(u64, String, u64, Option<CachedFrame>)>;

/// A frame's label messages as a killed run wrote them.
#[derive(Debug, Clone, Default)]
struct CachedFrame {
    family: Option<Family>,
    publish_time: u64,
    label: Option<Vec<u8>>,
    color: Option<Vec<u8>>,
    sources: Vec<Option<Vec<u8>>>,
}

impl CachedFrame {
    fn complete(&self, keep_sources: bool) -> bool {
        self.label.is_some()
            && self.color.is_some()
            && (!keep_sources || self.sources.iter().all(Option::is_some))
    }
}

/// A frame of a killed run's output: (label base, log time, frame sequence).
type Key = (String, u64, u32);

/// The partial output of a killed run of the same job, read twice: once to learn which
/// frames it holds complete (keys only), then, while the new output is written, forward in
/// step with it, so no more than a frame's messages are held at a time.
struct Partial {
    keys: std::collections::HashSet<Key>,
    path: Option<PathBuf>,
    reader: Option<RecordReader>,
    topics: HashMap<u16, String>,
    pending: HashMap<Key, CachedFrame>,
    label_sfx: String,
    color_sfx: String,
    sources: Vec<String>,
    keep_sources: bool,
}

impl Partial {
    fn none() -> Self {
        Self {
            keys: Default::default(),
            path: None,
            reader: None,
            topics: HashMap::new(),
            pending: HashMap::new(),
            label_sfx: String::new(),
            color_sfx: String::new(),
            sources: Vec::new(),
            keep_sources: false,
        }
    }

    /// Reads the next record into `pending` (label messages of known frames only); `false`
    /// at the end.
    fn pull(&mut self, keep_data: bool) -> bool {
        let Some(reader) = self.reader.as_mut() else {
            return false;
        };
        let Ok(Some(RecordEvent::Record(r))) = reader.next_record() else {
            self.reader = None;
            return false;
        };
        match r {
            Record::Channel(c) => {
                self.topics.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = self.topics.get(&header.channel_id) else {
                    return true;
                };
                let (base, slot) = if let Some(b) = topic.strip_suffix(&self.color_sfx) {
                    (b, None)
                } else if let Some(b) = topic.strip_suffix(&self.label_sfx) {
                    (b, Some(usize::MAX))
                } else if let Some((b, src)) = topic.rsplit_once("/source/") {
                    match self.sources.iter().position(|s| s == src) {
                        Some(i) => (b, Some(i)),
                        None => return true,
                    }
                } else {
                    return true;
                };
                let key = (base.to_string(), header.log_time, header.sequence);
                if keep_data && !self.keys.contains(&key) {
                    return true;
                }
                let n = self.sources.len();
                let e = self.pending.entry(key).or_insert_with(|| CachedFrame {
                    sources: vec![None; n],
                    ..CachedFrame::default()
                });
                e.publish_time = header.publish_time;
                // The first pass only needs to know a message is there.
                let data = Some(if keep_data {
                    data.into_owned()
                } else {
                    Vec::new()
                });
                match slot {
                    None => e.color = data,
                    Some(usize::MAX) => e.label = data,
                    Some(i) => e.sources[i] = data,
                }
            }
            _ => {}
        }
        true
    }

    /// The messages of a frame in `keys`, reading forward as far as needed.
    fn take(&mut self, key: &Key) -> Option<CachedFrame> {
        loop {
            if self
                .pending
                .get(key)
                .is_some_and(|c| c.complete(self.keep_sources))
            {
                return self.pending.remove(key);
            }
            if !self.pull(true) {
                return None;
            }
        }
    }
}

/// A digest of everything but the input that decides a run's output (the models config, the
/// model files' contents, fusion and its options, label family, topics, batch, device, version):
/// a sharded run's result record carries it, and a record of another job does not count as done.
pub fn job_digest(settings: &PseudolabelSettings) -> Result<String, PseudolabelError> {
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let mut hashes = BTreeMap::new();
    for s in config.validate(base)? {
        let h = sha256_file(&s.model).map_err(|source| ReadError::Io {
            path: s.model.clone(),
            source,
        })?;
        hashes.insert(s.name.clone(), h);
    }
    let key = job_key(settings, &config, &hashes);
    Ok(format!(
        "{:x}",
        sha2::Sha256::digest(key.to_string().as_bytes())
    ))
}

/// What decides the output besides the input.
fn job_key(
    settings: &PseudolabelSettings,
    config: &ModelsConfig,
    hashes: &BTreeMap<String, String>,
) -> serde_json::Value {
    serde_json::json!({
        "config": config,
        "models": hashes,
        "fusion": settings.fusion,
        "min_confidence": settings.min_confidence,
        "keep_sources": settings.keep_sources,
        "encoding": settings.encoding.map(|f| f.as_str()),
        "topics": settings.topics,
        "batch": settings.batch,
        "device": format!("{:?}", settings.device),
        "label_name": settings.label_name,
        "version": env!("CARGO_PKG_VERSION"),
    })
}

/// A name for everything that decides the output's bytes (the input, the models and their
/// files, the options), so a resumed run only picks up a partial output of the same job.
fn job_tag(
    settings: &PseudolabelSettings,
    config: &ModelsConfig,
    hashes: &BTreeMap<String, String>,
) -> Result<String, PseudolabelError> {
    // The input by its content: a log replaced by another of the same path and size is
    // another job.
    let input = sha256_file(&settings.input).map_err(|source| ReadError::Io {
        path: settings.input.clone(),
        source,
    })?;
    let key = serde_json::json!({
        "input_sha256": input,
        "job": job_key(settings, config, hashes),
    });
    let digest = sha2::Sha256::digest(key.to_string().as_bytes());
    Ok(digest.iter().take(8).map(|b| format!("{b:02x}")).collect())
}

/// The largest readable partial output of this job that holds complete frames, and every
/// partial of the job (removed once the new output is complete).
fn load_partial(
    settings: &PseudolabelSettings,
    tag: &str,
    sources: &[Source],
) -> (Partial, Vec<PathBuf>) {
    let partials = ghlog_mcap::write::partials_of(&settings.output, tag);
    let name = &settings.label_name;
    let open = |p: &Path| -> Option<Partial> {
        Some(Partial {
            reader: Some(RecordReader::open(p).ok()?),
            path: Some(p.to_path_buf()),
            label_sfx: format!("/{name}"),
            color_sfx: format!("/{name}/color"),
            sources: sources.iter().map(|s| s.name.clone()).collect(),
            keep_sources: settings.keep_sources,
            ..Partial::none()
        })
    };
    for p in &partials {
        let Some(mut scan) = open(p) else {
            continue;
        };
        while scan.pull(false) {}
        let keys: std::collections::HashSet<Key> = scan
            .pending
            .into_iter()
            .filter(|(_, c)| c.complete(settings.keep_sources))
            .map(|(k, _)| k)
            .collect();
        if keys.is_empty() {
            continue;
        }
        if let Some(mut stream) = open(p) {
            stream.keys = keys;
            return (stream, partials);
        }
    }
    (Partial::none(), partials)
}

/// Checks the models config and every model (files, shapes, the runtime) without reading a
/// log: what a sharded run checks once before its first log, so a bad config fails the shard
/// (exit 1) instead of failing every log.
pub fn check_models(settings: &PseudolabelSettings) -> Result<(), PseudolabelError> {
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let sources = config.validate(base)?;
    init_runtime(settings.ort_lib.as_deref(), settings.threads)?;
    for s in sources {
        SourceModel::load_on(s, settings.device)?;
    }
    Ok(())
}

/// Runs the job.
pub fn run(settings: &PseudolabelSettings) -> Result<PseudolabelReport, PseudolabelError> {
    let started = Instant::now();
    // Everything that can be checked before a frame is read, is.
    let config = match &settings.config {
        Some(c) => c.clone(),
        None => ModelsConfig::read(&settings.models)?,
    };
    let base = settings.models.parent().unwrap_or(Path::new("."));
    let sources = config.validate(base)?;
    let in_abs = std::fs::canonicalize(&settings.input).map_err(|source| ReadError::Open {
        path: settings.input.clone(),
        source,
    })?;
    if std::fs::canonicalize(&settings.output).is_ok_and(|o| o == in_abs) {
        return Err(PseudolabelError::OutputIsInput(settings.output.clone()));
    }
    if ghlog_mcap::output::same_file(&settings.output, &settings.input) {
        return Err(PseudolabelError::OutputIsInput(settings.output.clone()));
    }
    if settings.output.exists() && !settings.overwrite {
        return Err(PseudolabelError::OutputExists(settings.output.clone()));
    }
    if settings.resume && settings.export.is_some() {
        return Err(PseudolabelError::ResumeWithExport);
    }
    if let Some(dir) = &settings.export {
        let holds_files = std::fs::read_dir(dir).is_ok_and(|mut rd| rd.next().is_some());
        if holds_files && !settings.overwrite {
            return Err(PseudolabelError::ExportNotEmpty(dir.clone()));
        }
        if ghlog_mcap::output::same_file(dir, &settings.input) {
            return Err(PseudolabelError::OutputIsInput(dir.clone()));
        }
    }
    let globs: Vec<globset::GlobMatcher> = settings
        .topics
        .iter()
        .map(|p| {
            globset::Glob::new(p)
                .map(|g| g.compile_matcher())
                .map_err(|_| PseudolabelError::BadGlob(p.clone()))
        })
        .collect::<Result<_, _>>()?;
    // The selection must hold an image topic; with a summary this is known before reading.
    {
        let set = ghlog_mcap::read::LogSet::open(std::slice::from_ref(&settings.input))?;
        if set.all_summarized() {
            let any = set.summary_channels().iter().any(|(_, c)| {
                let image = c
                    .schema
                    .as_ref()
                    .and_then(|s| classify(&c.message_encoding, &s.name, &s.encoding))
                    .is_some();
                image && (globs.is_empty() || globs.iter().any(|g| g.is_match(&c.topic)))
            });
            if !any {
                return Err(PseudolabelError::NoImageTopic {
                    path: settings.input.clone(),
                    selected: settings.topics.clone(),
                });
            }
        }
    }
    init_runtime(settings.ort_lib.as_deref(), settings.threads)?;
    let mut models = Vec::with_capacity(sources.len());
    for s in &sources {
        models.push(SourceModel::load_on(s.clone(), settings.device)?);
    }
    let mut hashes = BTreeMap::new();
    for s in &sources {
        let h = sha256_file(&s.model).map_err(|source| ReadError::Io {
            path: s.model.clone(),
            source,
        })?;
        hashes.insert(s.name.clone(), h);
    }
    if let Some(dir) = &settings.export {
        for sub in ["images", "labels"] {
            let d = dir.join(sub);
            fs_err::create_dir_all(&d).map_err(|source| PseudolabelError::Export {
                path: d.clone(),
                source,
            })?;
        }
    }

    let n_targets = config.target_classes.len();
    let tag = job_tag(settings, &config, &hashes)?;
    let (mut cache, partials) = if settings.resume {
        load_partial(settings, &tag, &sources)
    } else {
        // Not resuming: what killed runs left is of no use.
        ghlog_mcap::output::remove_stale(&settings.output);
        (Partial::none(), Vec::new())
    };
    let mut writer = LogWriter::create_tagged(&settings.output, &tag, settings.overwrite)?;
    let mut report = PseudolabelReport {
        pixel_counts: vec![0; n_targets + 1],
        ..PseudolabelReport::default()
    };
    let mut reader = RecordReader::open(&settings.input)?;

    // Short queues between the stages (frames, tensors and logits are megabytes each); the
    // labels' queue holds every frame that can be in flight, so the post stage never waits on
    // the writer while the writer waits on the pipeline.
    let batch = settings.batch.max(1);
    let (dec_tx, dec_rx) = sync_channel::<ToDecode>(2);
    let (inf_tx, inf_rx) = sync_channel::<Result<Prepared, (u64, String)>>(batch + 1);
    let (post_tx, post_rx) = sync_channel::<Result<Inferred, (u64, String)>>(batch);
    let (lab_tx, lab_rx) = sync_channel::<Labels>(IN_FLIGHT);

    let result = std::thread::scope(|scope| -> Result<(Duration, u64), PseudolabelError> {
        let sources_ref = &sources;
        // Decoder: camera message -> RGB frame -> one input tensor per source.
        scope.spawn(move || decode_stage(dec_rx, inf_tx, sources_ref));
        // Inference: batches through every model.
        let needs = Needs {
            confidence: settings.min_confidence.is_some(),
            probs: settings.fusion == Fusion::Soft,
        };
        let infer = scope.spawn(move || infer_stage(inf_rx, post_tx, models, batch, needs));
        // Post-processing: conversion, fusion.
        let (fusion, min_conf) = (settings.fusion, settings.min_confidence);
        scope.spawn(move || {
            yield_to_models();
            for item in post_rx {
                let labels = match item {
                    Ok(inf) => {
                        let seq = inf.frame.seq;
                        Labels {
                            seq,
                            result: Ok(postprocess(inf, sources_ref, fusion, min_conf, n_targets)),
                        }
                    }
                    Err((seq, reason)) => Labels {
                        seq,
                        result: Err(reason),
                    },
                };
                if lab_tx.send(labels).is_err() {
                    return;
                }
            }
        });
        // Reading and writing on a thread of their own, so that it can yield to the models too.
        // The labels' receiver ends with the thread, so the stages end.
        let (reader, writer, report, globs) = (&mut reader, &mut writer, &mut report, &globs);
        let cache = &mut cache;
        let out = scope
            .spawn(move || {
                yield_to_models();
                write_stage(
                    reader,
                    writer,
                    dec_tx,
                    &lab_rx,
                    settings,
                    globs,
                    sources_ref,
                    report,
                    cache,
                )
            })
            .join()
            .map_err(|_| PseudolabelError::Internal("writer thread panicked".into()))
            .and_then(|r| r);
        // An inference error first: it explains the rest.
        let infer_result = infer
            .join()
            .map_err(|_| PseudolabelError::Internal("inference thread panicked".into()))?;
        let inference = infer_result?;
        out.map(|()| inference)
    });
    let (inference, inferred) = result?;
    report.inferred_frames = inferred;

    let labelled: u64 = report.pixel_counts[..n_targets].iter().sum();
    let total: u64 = report.pixel_counts.iter().sum();
    report.coverage = if total == 0 {
        0.0
    } else {
        labelled as f64 / total as f64
    };
    // A log cut before its first frame is a cut log (a warning, like `extract`'s), not one
    // without cameras.
    if report.frames.is_empty() && report.skipped.is_empty() && report.truncated_at.is_none() {
        return Err(PseudolabelError::NoImageTopic {
            path: settings.input.clone(),
            selected: settings.topics.clone(),
        });
    }
    // Provenance in the log itself; nothing time-dependent, so reruns give the same bytes.
    let mut meta = BTreeMap::new();
    meta.insert("ghlog_version".into(), env!("CARGO_PKG_VERSION").into());
    meta.insert(
        "config".into(),
        serde_json::to_string(&config).unwrap_or_default(),
    );
    meta.insert(
        "model_sha256".into(),
        serde_json::to_string(&hashes).unwrap_or_default(),
    );
    meta.insert(
        "fusion".into(),
        serde_json::to_string(&settings.fusion).unwrap_or_default(),
    );
    meta.insert(
        "min_confidence".into(),
        settings
            .min_confidence
            .map_or_else(|| "none".to_string(), |c| c.to_string()),
    );
    let mut counts = serde_json::Map::new();
    for (i, c) in config.target_classes.iter().enumerate() {
        counts.insert(c.clone(), report.pixel_counts[i].into());
    }
    counts.insert("unlabelled".into(), report.pixel_counts[n_targets].into());
    meta.insert(
        "pixel_counts".into(),
        serde_json::Value::Object(counts).to_string(),
    );
    meta.insert("coverage".into(), format!("{:.6}", report.coverage));
    meta.insert(
        "frames".into(),
        serde_json::to_string(&report.frames).unwrap_or_default(),
    );
    meta.insert("skipped_frames".into(), report.skipped.len().to_string());
    writer.metadata(&format!("ghlog.{}", settings.label_name), meta)?;
    report.output = writer.finish()?;
    // What a killed run left is now part of a complete output.
    for p in partials {
        let _ = std::fs::remove_file(p);
    }
    ghlog_mcap::output::remove_stale(&settings.output);
    if let Some(dir) = &settings.export {
        write_export_manifest(dir, &report, settings, &config.target_classes)?;
    }
    report.inference_s = inference.as_secs_f64();
    report.elapsed_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Lets ONNX Runtime's threads have the cores first: the calling helper thread (reading and
/// writing, decoding, post-processing) runs when they wait. A preempted ONNX Runtime thread stalls every other one
/// at the next barrier of a parallel operator, so helpers at equal priority cost more than their
/// own CPU time. Helpers cannot starve: when they fall behind, the models run out of input and
/// wait. Best effort: where the policy cannot be set, nothing changes.
fn yield_to_models() {
    #[cfg(target_os = "linux")]
    {
        use thread_priority::{
            set_thread_priority_and_policy, thread_native_id, NormalThreadSchedulePolicy,
            ThreadPriority, ThreadSchedulePolicy,
        };
        let _ = set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Min,
            ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle),
        );
    }
}

fn decode_stage(
    rx: Receiver<ToDecode>,
    tx: SyncSender<Result<Prepared, (u64, String)>>,
    sources: &[Source],
) {
    yield_to_models();
    for msg in rx {
        let ToDecode::Message { seq, .. } = &msg;
        let seq = *seq;
        let item = decode_frame(&msg).map(|frame| {
            let inputs = sources
                .iter()
                .map(|s| {
                    let mut buf = vec![0f32; 3 * s.input.width as usize * s.input.height as usize];
                    preprocess(&frame.rgb, frame.width, frame.height, &s.input, &mut buf);
                    buf
                })
                .collect();
            Prepared { frame, inputs }
        });
        if tx.send(item.map_err(|e| (seq, e))).is_err() {
            return;
        }
    }
}

fn infer_stage(
    rx: Receiver<Result<Prepared, (u64, String)>>,
    tx: SyncSender<Result<Inferred, (u64, String)>>,
    mut models: Vec<SourceModel>,
    batch: usize,
    needs: Needs,
) -> Result<(Duration, u64), PseudolabelError> {
    let mut pending: Vec<Prepared> = Vec::with_capacity(batch);
    let mut inference = Duration::ZERO;
    let mut inferred = 0u64;
    let mut ended = false;
    while !ended {
        // Block for one frame, then take what is ready up to the batch size.
        match rx.recv() {
            Ok(Ok(p)) => pending.push(p),
            Ok(Err(e)) => {
                if tx.send(Err(e)).is_err() {
                    return Ok((inference, inferred));
                }
            }
            Err(_) => ended = true,
        }
        while pending.len() < batch && !ended {
            match rx.try_recv() {
                Ok(Ok(p)) => pending.push(p),
                // A failed frame keeps its place in order: flush the batch first.
                Ok(Err(e)) => {
                    run_batch(
                        &mut models,
                        &mut pending,
                        &tx,
                        needs,
                        (&mut inference, &mut inferred),
                    )?;
                    if tx.send(Err(e)).is_err() {
                        return Ok((inference, inferred));
                    }
                }
                Err(std::sync::mpsc::TryRecvError::Empty) => break,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => ended = true,
            }
        }
        run_batch(
            &mut models,
            &mut pending,
            &tx,
            needs,
            (&mut inference, &mut inferred),
        )?;
    }
    Ok((inference, inferred))
}

fn run_batch(
    models: &mut [SourceModel],
    pending: &mut Vec<Prepared>,
    tx: &SyncSender<Result<Inferred, (u64, String)>>,
    needs: Needs,
    (inference, inferred): (&mut Duration, &mut u64),
) -> Result<(), PseudolabelError> {
    if pending.is_empty() {
        return Ok(());
    }
    let n = pending.len();
    let mut per_frame: Vec<Vec<SourceOutput>> =
        (0..n).map(|_| Vec::with_capacity(models.len())).collect();
    for (m, model) in models.iter_mut().enumerate() {
        // One frame: its tensor is the batch (borrowed); more: concatenated.
        let input: std::borrow::Cow<'_, [f32]> = if n == 1 {
            std::borrow::Cow::Borrowed(&pending[0].inputs[m])
        } else {
            std::borrow::Cow::Owned(
                pending
                    .iter()
                    .flat_map(|p| p.inputs[m].iter().copied())
                    .collect(),
            )
        };
        let (outputs, took) =
            model.run_map(&input, n, |logits, shape| reduce(logits, shape, needs))?;
        *inference += took;
        for ((frame, out), p) in per_frame.iter_mut().zip(outputs).zip(pending.iter()) {
            let out = out.map_err(|bad| match bad {
                BadOutput::NonFinite => PseudolabelError::NonFinite {
                    source_name: model.source.name.clone(),
                    topic: p.frame.topic.clone(),
                    log_time_ns: p.frame.log_time,
                },
                BadOutput::Empty => PseudolabelError::Infer(InferError::Run {
                    source_name: model.source.name.clone(),
                    reason: "the model's output has no pixels (0x0) or no classes".into(),
                }),
            })?;
            frame.push(out);
        }
    }
    *inferred += n as u64;
    for (p, outputs) in pending.drain(..).zip(per_frame) {
        if tx
            .send(Ok(Inferred {
                frame: p.frame,
                outputs,
            }))
            .is_err()
        {
            return Ok(());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_stage(
    reader: &mut RecordReader,
    writer: &mut LogWriter,
    dec_tx: SyncSender<ToDecode>,
    lab_rx: &Receiver<Labels>,
    settings: &PseudolabelSettings,
    globs: &[globset::GlobMatcher],
    sources: &[Source],
    report: &mut PseudolabelReport,
    cache: &mut Partial,
) -> Result<(), PseudolabelError> {
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut cameras: HashMap<u16, (String, ImageSchema)> = HashMap::new();
    // Camera messages waiting for their labels, in order.
    let mut waiting: Waiting = std::collections::VecDeque::new();
    let mut label_channels: HashMap<String, (u16, u16, Vec<u16>)> = HashMap::new();
    let mut seq = 0u64;
    let mut dec_tx = Some(dec_tx);
    loop {
        // Keep the pipeline full, but write labels as soon as the oldest frame's are ready.
        while waiting.len() >= IN_FLIGHT {
            write_labels(
                lab_rx,
                &mut waiting,
                writer,
                &mut label_channels,
                settings,
                sources,
                report,
                cache,
            )?;
        }
        let Some(event) = reader.next_record()? else {
            break;
        };
        let record = match event {
            RecordEvent::Record(r) => r,
            RecordEvent::Truncated(at) => {
                report.truncated_at = Some(at);
                break;
            }
            RecordEvent::Damaged(reason) => {
                report.damaged = Some(reason);
                continue;
            }
        };
        match &record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name.clone(), header.encoding.clone()));
            }
            Record::Channel(c) => {
                let schema = schemas
                    .get(&c.schema_id)
                    .and_then(|(n, e)| classify(&c.message_encoding, n, e));
                if let Some(s) = schema {
                    if globs.is_empty() || globs.iter().any(|g| g.is_match(&c.topic)) {
                        // Two cameras whose labels would go to one topic
                        // (`/cam/image_raw` and `/cam/image_raw/compressed`) are refused: their
                        // labels could not be told apart by score or train.
                        if let Some((other, _)) = cameras
                            .values()
                            .find(|(t, _)| *t != c.topic && label_base(t) == label_base(&c.topic))
                        {
                            return Err(PseudolabelError::LabelTopicClash {
                                first: other.clone(),
                                second: c.topic.clone(),
                                base: label_base(&c.topic).to_string(),
                            });
                        }
                        cameras.insert(c.id, (c.topic.clone(), s));
                    }
                }
            }
            _ => {}
        }
        writer.copy(&record)?;
        if let Record::Message { header, data } = record {
            if let Some((topic, schema)) = cameras.get(&header.channel_id) {
                let family = settings.encoding.unwrap_or(schema.family);
                let key = (label_base(topic).to_string(), header.log_time, seq as u32);
                if cache.keys.contains(&key) {
                    // Done by the killed run: its labels are written at the same place.
                    let c = CachedFrame {
                        family: Some(family),
                        ..CachedFrame::default()
                    };
                    waiting.push_back((seq, topic.clone(), header.log_time, Some(c)));
                    seq += 1;
                    continue;
                }
                let msg = ToDecode::Message {
                    seq,
                    topic: topic.clone(),
                    family,
                    schema: *schema,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                };
                if let Some(tx) = &dec_tx {
                    if tx.send(msg).is_err() {
                        break;
                    }
                }
                // Its labels are written once IN_FLIGHT later frames are queued (or at the
                // end): a fixed place whatever the threads' timing.
                waiting.push_back((seq, topic.clone(), header.log_time, None));
                seq += 1;
            }
        }
    }
    dec_tx.take();
    while !waiting.is_empty() {
        write_labels(
            lab_rx,
            &mut waiting,
            writer,
            &mut label_channels,
            settings,
            sources,
            report,
            cache,
        )?;
    }
    Ok(())
}

/// Waits for the labels of the oldest waiting frame and writes them.
#[allow(clippy::too_many_arguments)]
fn write_labels(
    lab_rx: &Receiver<Labels>,
    waiting: &mut Waiting,
    writer: &mut LogWriter,
    channels: &mut HashMap<String, (u16, u16, Vec<u16>)>,
    settings: &PseudolabelSettings,
    sources: &[Source],
    report: &mut PseudolabelReport,
    cache: &mut Partial,
) -> Result<(), PseudolabelError> {
    let Some((expected, topic, log_time, cached)) = waiting.pop_front() else {
        return Ok(());
    };
    if let Some(marker) = cached {
        let key = (label_base(&topic).to_string(), log_time, expected as u32);
        let mut c = cache.take(&key).ok_or_else(|| {
            PseudolabelError::Internal(format!(
                "the partial output `{}` lost the labels of frame {expected}",
                cache.path.as_deref().unwrap_or(Path::new("?")).display()
            ))
        })?;
        c.family = marker.family;
        return write_cached(
            expected, &topic, log_time, c, writer, channels, settings, sources, report,
        );
    }
    let labels = lab_rx
        .recv()
        .map_err(|_| PseudolabelError::Internal("the pipeline stopped early".into()))?;
    if labels.seq != expected {
        return Err(PseudolabelError::Internal(format!(
            "labels of frame {} arrived for frame {expected}",
            labels.seq
        )));
    }
    let fl = match labels.result {
        Ok(fl) => fl,
        Err(reason) => {
            report.skipped.push(SkippedFrame {
                topic,
                log_time_ns: log_time,
                reason,
            });
            return Ok(());
        }
    };
    let f = &fl.frame;
    let (label_ch, color_ch, source_chs) =
        channels_for(&f.topic, f.family, writer, channels, settings, sources)?;
    let header = |channel_id: u16| MessageHeader {
        channel_id,
        sequence: f.seq as u32,
        log_time: f.log_time,
        publish_time: f.publish_time,
    };
    writer.write(
        &header(label_ch),
        &encode_image(f.family, &label_message(f, "mono8", &fl.fused, f.width)),
    )?;
    let overlay = crate::palette::overlay(&f.rgb, &fl.fused);
    writer.write(
        &header(color_ch),
        &encode_image(f.family, &label_message(f, "rgb8", &overlay, f.width * 3)),
    )?;
    for (ch, pred) in source_chs.iter().zip(&fl.sources) {
        writer.write(
            &header(*ch),
            &encode_image(f.family, &label_message(f, "mono8", pred, f.width)),
        )?;
    }
    count_labels(report, &f.topic, &fl.fused);
    if let Some(dir) = &settings.export {
        export_frame(dir, f, &fl.fused)?;
        report.exported.push((export_name(f), f.log_time));
    }
    Ok(())
}

/// The label channels of a camera topic, created at its first labelled frame.
fn channels_for(
    topic: &str,
    family: Family,
    writer: &mut LogWriter,
    channels: &mut HashMap<String, (u16, u16, Vec<u16>)>,
    settings: &PseudolabelSettings,
    sources: &[Source],
) -> Result<(u16, u16, Vec<u16>), PseudolabelError> {
    if !channels.contains_key(topic) {
        let base = label_base(topic).to_string();
        let name = &settings.label_name;
        let label = writer.add_image_channel(&format!("{base}/{name}"), family, ImageKind::Raw)?;
        let color =
            writer.add_image_channel(&format!("{base}/{name}/color"), family, ImageKind::Raw)?;
        let mut per_source = Vec::new();
        if settings.keep_sources {
            for s in sources {
                per_source.push(writer.add_image_channel(
                    &format!("{base}/source/{}", s.name),
                    family,
                    ImageKind::Raw,
                )?);
            }
        }
        channels.insert(topic.to_string(), (label, color, per_source));
    }
    Ok(channels[topic].clone())
}

/// Counts a frame's fused labels per target class (then unlabelled) and the frame.
fn count_labels(report: &mut PseudolabelReport, topic: &str, fused: &[u8]) {
    let n = report.pixel_counts.len() - 1;
    for &l in fused {
        report.pixel_counts[usize::from(l).min(n)] += 1;
    }
    *report.frames.entry(topic.to_string()).or_default() += 1;
}

/// Writes a frame's label messages as a killed run wrote them, and counts them.
#[allow(clippy::too_many_arguments)]
fn write_cached(
    seq: u64,
    topic: &str,
    log_time: u64,
    c: CachedFrame,
    writer: &mut LogWriter,
    channels: &mut HashMap<String, (u16, u16, Vec<u16>)>,
    settings: &PseudolabelSettings,
    sources: &[Source],
    report: &mut PseudolabelReport,
) -> Result<(), PseudolabelError> {
    let family = c
        .family
        .ok_or_else(|| PseudolabelError::Internal("cached frame without family".into()))?;
    let (label_ch, color_ch, source_chs) =
        channels_for(topic, family, writer, channels, settings, sources)?;
    let header = |channel_id: u16| MessageHeader {
        channel_id,
        sequence: seq as u32,
        log_time,
        publish_time: c.publish_time,
    };
    let label = c.label.unwrap_or_default();
    writer.write(&header(label_ch), &label)?;
    writer.write(&header(color_ch), &c.color.unwrap_or_default())?;
    for (ch, data) in source_chs.iter().zip(c.sources) {
        writer.write(&header(*ch), &data.unwrap_or_default())?;
    }
    let schema = ImageSchema {
        family,
        kind: ImageKind::Raw,
    };
    let msg = decode_image(schema, &label)
        .map_err(|e| PseudolabelError::Internal(format!("resumed label message: {e}")))?;
    let ImagePayload::Raw(raw) = &msg.payload else {
        return Err(PseudolabelError::Internal(
            "resumed label message is not a raw image".into(),
        ));
    };
    let (w, step) = (raw.width as usize, raw.step as usize);
    let ids: Vec<u8> = raw
        .data
        .chunks(step.max(1))
        .take(raw.height as usize)
        .flat_map(|row| row[..w.min(row.len())].iter().copied())
        .collect();
    count_labels(report, topic, &ids);
    report.resumed_frames += 1;
    Ok(())
}

fn export_name(f: &Frame) -> String {
    format!(
        "{}_{}",
        ghlog_mcap::write::sample_slug(&f.topic),
        f.log_time
    )
}

fn save_atomic(path: &Path, img: image::DynamicImage) -> Result<(), PseudolabelError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })?;
    write_export_file(path, &bytes)
}

/// One file of the export, atomically (the directory was checked empty, or `--overwrite`).
fn write_export_file(path: &Path, bytes: &[u8]) -> Result<(), PseudolabelError> {
    ghlog_mcap::output::write_file(path, bytes, true).map_err(|e| PseudolabelError::Export {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })
}

fn export_frame(dir: &Path, f: &Frame, fused: &[u8]) -> Result<(), PseudolabelError> {
    let name = export_name(f);
    let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone())
        .ok_or_else(|| PseudolabelError::Internal("frame size".into()))?;
    save_atomic(
        &dir.join("images").join(format!("{name}.png")),
        image::DynamicImage::ImageRgb8(rgb),
    )?;
    let label = image::GrayImage::from_raw(f.width, f.height, fused.to_vec())
        .ok_or_else(|| PseudolabelError::Internal("label size".into()))?;
    save_atomic(
        &dir.join("labels").join(format!("{name}.png")),
        image::DynamicImage::ImageLuma8(label),
    )?;
    Ok(())
}

/// `DIR/manifest.jsonl`: one line per exported frame (`image`, `label` relative to DIR, topic,
/// log time, size), and `DIR/dataset.json` with the classes and the run's provenance.
fn write_export_manifest(
    dir: &Path,
    report: &PseudolabelReport,
    settings: &PseudolabelSettings,
    classes: &[String],
) -> Result<(), PseudolabelError> {
    let mut lines = Vec::new();
    let mut exported = report.exported.clone();
    exported.sort();
    for (stem, t) in exported {
        let topic_slug = stem.rsplit_once('_').map_or(stem.as_str(), |(s, _)| s);
        lines.push(
            serde_json::json!({
                "log_time_ns": t,
                "topic_slug": topic_slug,
                "image": format!("images/{stem}.png"),
                "label": format!("labels/{stem}.png"),
                "file": format!("labels/{stem}.png"),
            })
            .to_string(),
        );
    }
    write_export_file(
        &dir.join("manifest.jsonl"),
        (lines.join("\n") + if lines.is_empty() { "" } else { "\n" }).as_bytes(),
    )?;
    let info = serde_json::json!({
        "source_log": settings.input.display().to_string(),
        "pseudolabel_log": report.output.display().to_string(),
        "classes": classes,
        "ignore_id": IGNORE,
        "frames": report.frames,
        "pixel_counts": report.pixel_counts,
    });
    write_export_file(
        &dir.join("dataset.json"),
        (serde_json::to_string_pretty(&info).unwrap_or_default() + "\n").as_bytes(),
    )
}
