//! `ghlog extract`: camera frames out of logs, exactly, in bounded memory.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use ghlog_frames::compressed::{decode_compressed, sniff_compressed, CompressedFormat};
use ghlog_frames::raw::decode_raw;
use ghlog_frames::stream::{FrameEvent, FrameStream};
use ghlog_mcap::image_msg::{channel_schema, decode_image, ImageKind, ImagePayload, ImageSchema};
use ghlog_mcap::limits::Limits;
use ghlog_mcap::read::{LogMessage, LogSet, ReadEvent, ReadFilter};
use ghlog_mcap::{DecodeError, ReadError};
use image::DynamicImage;
use rayon::prelude::*;
use serde::Serialize;

use crate::{topic_slug, Warning};

/// Output file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputFormat {
    /// Compressed payloads byte for byte (extension from their magic bytes); raw frames as PNG.
    Keep,
    /// Everything as PNG, lossless (a JPEG source is decoded, then stored losslessly).
    Png,
    /// JPEG: JPEG payloads byte for byte, everything else encoded at `jpeg_quality` (lossy).
    Jpeg,
    /// Uncompressed Netpbm, lossless and the quickest to write: PGM (`.pgm`) for grey frames,
    /// PPM (`.ppm`) for colour (alpha dropped), 16-bit frames with 16-bit samples.
    Pnm,
}

use ghlog_mcap::select::{FrameSelection, Selector, Verdict};
use ghlog_mcap::time::rfc3339;
pub use ghlog_mcap::time::TimeBound;

/// Validated settings of one extraction.
#[derive(Debug, Clone)]
pub struct ExtractSettings {
    /// Logs or directories of logs, read as one timeline.
    pub inputs: Vec<PathBuf>,
    /// Output directory.
    pub out: PathBuf,
    /// Topic globs; empty means every image topic.
    pub topics: Vec<String>,
    /// First log time to extract.
    pub start: Option<TimeBound>,
    /// Last log time to extract (inclusive).
    pub end: Option<TimeBound>,
    /// Keep every N-th frame of each topic (after `hz`).
    pub every: u32,
    /// Keep at most this many frames per second of each topic.
    pub hz: Option<f64>,
    /// Output format.
    pub format: OutputFormat,
    /// JPEG quality when encoding.
    pub jpeg_quality: u8,
    /// Write into a non-empty output directory.
    pub overwrite: bool,
    /// Threads of each video decoder (0: FFmpeg chooses).
    pub video_threads: usize,
    /// The largest frame decoded (`--max-pixels`).
    pub limits: Limits,
}

/// Why extraction stopped.
#[derive(Debug, thiserror::Error)]
pub enum ExtractError {
    /// Reading the logs failed.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output directory has files in it.
    #[error("output directory `{0}` is not empty")]
    NotEmpty(PathBuf),
    /// Cannot write output.
    #[error("cannot write `{path}`")]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// No image topic in the logs.
    #[error("no image topic found; the logs hold: {}", if .topics.is_empty() { "no topics at all".to_string() } else { .topics.join(", ") })]
    NoImageTopic {
        /// `topic (schema)` of every channel.
        topics: Vec<String>,
    },
    /// The time range selects no message.
    #[error("no frames between {} and {} (the logs span {} .. {}); `ghlog info` shows their time range", rfc3339(*.from), if *.to == u64::MAX { "the end".to_string() } else { rfc3339(*.to) }, rfc3339(*.start), rfc3339(*.end))]
    EmptyRange {
        /// First log time asked for.
        from: u64,
        /// Last log time asked for.
        to: u64,
        /// The logs' first log time.
        start: u64,
        /// The logs' last log time.
        end: u64,
    },
    /// Topic globs that match no image topic.
    #[error("`--topic {pattern}` matches no image topic; image topics: {}", if .image_topics.is_empty() { "none".to_string() } else { .image_topics.join(", ") })]
    NoMatch {
        /// The glob.
        pattern: String,
        /// Image topics present.
        image_topics: Vec<String>,
    },
    /// A bad glob.
    #[error("`--topic {pattern}` is not a valid glob")]
    BadGlob {
        /// The glob.
        pattern: String,
        /// Why.
        #[source]
        source: globset::Error,
    },
}

/// One line of `manifest.jsonl`.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, Eq)]
pub struct FrameLine {
    /// Topic.
    pub topic: String,
    /// Log time, ns.
    pub log_time_ns: u64,
    /// Publish time, ns.
    pub publish_time_ns: u64,
    /// Header stamp, ns.
    pub header_stamp_ns: i64,
    /// Header frame id.
    pub frame_id: String,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Source encoding: the raw encoding, or the compressed message's format string.
    pub encoding: String,
    /// The written file, relative to the output directory.
    pub file: String,
    /// The log it came from.
    pub source: String,
}

/// What an extraction did.
#[derive(Debug, Default, Serialize)]
pub struct ExtractReport {
    /// Frames written per topic.
    pub written: BTreeMap<String, u64>,
    /// Frames left out by `--every` / `--hz`.
    pub subsampled: u64,
    /// Frames that could not be decoded, per topic.
    pub skipped: BTreeMap<String, u64>,
    /// Bytes of frame files written.
    pub bytes_written: u64,
    /// Bytes of message payloads read.
    pub bytes_read: u64,
    /// Selected topics that ghlog cannot read as images, with their schema.
    pub unreadable_topics: Vec<String>,
    /// Everything skipped or cut short, in log order.
    pub warnings: Vec<Warning>,
    /// What is worth knowing and not a fault (a video recording that starts between keyframes).
    pub notes: Vec<Warning>,
    /// Wall time.
    #[serde(skip)]
    pub elapsed: Duration,
}

impl ExtractReport {
    /// Frames written in all.
    pub fn frames(&self) -> u64 {
        self.written.values().sum()
    }
}

pub use ghlog_mcap::progress::Progress;

struct Job {
    message: LogMessage,
    schema: ImageSchema,
    /// The frame of a video message, decoded in log order by its topic's decoder.
    pixels: Option<VideoFrame>,
    file_name: String,
    slug: String,
}

/// What the manifest needs of a video message, read once on the reader thread: its access
/// unit goes to the decoder, not on with the message.
struct VideoTag {
    /// The message, without its data.
    message: LogMessage,
    stamp_ns: i64,
    frame_id: String,
    encoding: String,
}

/// A decoded video frame and its message's fields.
struct VideoFrame {
    image: DynamicImage,
    stamp_ns: i64,
    frame_id: String,
    encoding: String,
}

/// Per-topic state: the file names taken.
#[derive(Default)]
struct TopicState {
    names: HashSet<String>,
}

impl ExtractError {
    /// How this failure should be treated (`docs/fleet.md`).
    pub fn failure(&self) -> ghlog_mcap::Failure {
        use ghlog_mcap::Failure;
        match self {
            ExtractError::Read(r) => r.failure(),
            ExtractError::Write { .. } => Failure::Retry,
            ExtractError::NoImageTopic { .. }
            | ExtractError::NoMatch { .. }
            | ExtractError::EmptyRange { .. } => Failure::BadInput,
            _ => Failure::Error,
        }
    }
}

fn write_atomic(path: &Path, parts: &[&[u8]], overwrite: bool) -> Result<(), ExtractError> {
    ghlog_output::write_file_parts(path, parts, overwrite).map_err(|e| ExtractError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })
}

fn png_bytes(img: &DynamicImage) -> Result<Vec<u8>, DecodeError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder as _;
    let mut out = Vec::new();
    // Fast deflate: lossless like the default level, several times quicker, files ~20% larger.
    let enc = PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive);
    enc.write_image(
        img.as_bytes(),
        img.width(),
        img.height(),
        img.color().into(),
    )
    .map_err(|e| DecodeError::Codec(format!("PNG encoding failed: {e}")))?;
    Ok(out)
}

/// A frame's file: `head` then `body` (a Netpbm header and the frame's own samples, which are
/// not copied; for other formats `head` is empty).
struct Encoded<'a> {
    head: Vec<u8>,
    body: Cow<'a, [u8]>,
    ext: &'static str,
}

/// A decoded frame as Netpbm: `P5` (grey) or `P6` (colour), maxval 255 or, for 16-bit frames,
/// 65535 with big-endian samples (as Netpbm defines them). 8-bit grey and RGB frames are their
/// own samples.
fn pnm(img: Cow<'_, DynamicImage>) -> Encoded<'_> {
    let (w, h) = (img.width(), img.height());
    let be = |v: &[u16]| -> Vec<u8> { v.iter().flat_map(|s| s.to_be_bytes()).collect() };
    let (magic, ext, max, body): (&str, _, u32, Cow<'_, [u8]>) = match &*img {
        DynamicImage::ImageLuma8(_) | DynamicImage::ImageRgb8(_) => {
            let (magic, ext) = if matches!(&*img, DynamicImage::ImageLuma8(_)) {
                ("P5", "pgm")
            } else {
                ("P6", "ppm")
            };
            let body = match img {
                Cow::Borrowed(i) => Cow::Borrowed(i.as_bytes()),
                Cow::Owned(i) => Cow::Owned(i.into_bytes()),
            };
            (magic, ext, 255, body)
        }
        DynamicImage::ImageLuma16(g) => ("P5", "pgm", 65535, be(g.as_raw()).into()),
        DynamicImage::ImageRgb16(_) | DynamicImage::ImageRgba16(_) => {
            ("P6", "ppm", 65535, be(img.to_rgb16().as_raw()).into())
        }
        DynamicImage::ImageLumaA8(_) => ("P5", "pgm", 255, img.to_luma8().into_raw().into()),
        _ => ("P6", "ppm", 255, img.to_rgb8().into_raw().into()),
    };
    Encoded {
        head: format!("{magic}\n{w} {h}\n{max}\n").into_bytes(),
        body,
        ext,
    }
}

/// A decoded frame written in `format` (`keep` and `png`: PNG).
fn encoded(
    img: Cow<'_, DynamicImage>,
    format: OutputFormat,
    quality: u8,
) -> Result<Encoded<'_>, DecodeError> {
    let whole = |bytes: Vec<u8>, ext| Encoded {
        head: Vec::new(),
        body: bytes.into(),
        ext,
    };
    Ok(match format {
        OutputFormat::Jpeg => whole(jpeg_bytes(&img, quality)?, "jpg"),
        OutputFormat::Pnm => pnm(img),
        OutputFormat::Keep | OutputFormat::Png => whole(png_bytes(&img)?, "png"),
    })
}

fn jpeg_bytes(img: &DynamicImage, quality: u8) -> Result<Vec<u8>, DecodeError> {
    let mut out = Vec::new();
    let img = match img {
        DynamicImage::ImageLuma8(_) => img.clone(),
        DynamicImage::ImageLuma16(_) => DynamicImage::ImageLuma8(img.to_luma8()),
        _ => DynamicImage::ImageRgb8(img.to_rgb8()),
    };
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .encode_image(&img)
        .map_err(|e| DecodeError::Codec(format!("JPEG encoding failed: {e}")))?;
    Ok(out)
}

/// The converted frame: the file (its bytes borrowed from the message when kept as they are),
/// and manifest fields.
struct Converted<'a> {
    file: Encoded<'a>,
    width: u32,
    height: u32,
    stamp_ns: i64,
    frame_id: String,
    encoding: String,
}

fn convert(
    job: &Job,
    format: OutputFormat,
    quality: u8,
    limits: Limits,
) -> Result<Converted<'_>, DecodeError> {
    // A video frame is no image file of its own: `keep` writes it as PNG, losslessly.
    if let Some(v) = &job.pixels {
        return Ok(Converted {
            file: encoded(Cow::Borrowed(&v.image), format, quality)?,
            width: v.image.width(),
            height: v.image.height(),
            stamp_ns: v.stamp_ns,
            frame_id: v.frame_id.clone(),
            encoding: v.encoding.clone(),
        });
    }
    let msg = decode_image(job.schema, &job.message.data)?;
    let (file, width, height) = match &msg.payload {
        ImagePayload::Video { format, .. } => {
            return Err(DecodeError::Video(format!(
                "a `{format}` access unit reached the converter without its decoder"
            )))
        }
        ImagePayload::Raw(raw) => {
            let img = decode_raw(raw, limits)?;
            (
                encoded(Cow::Owned(img), format, quality)?,
                raw.width,
                raw.height,
            )
        }
        ImagePayload::Compressed { format: fmt, data } => {
            let kind = sniff_compressed(data);
            match (format, kind) {
                (OutputFormat::Keep, Some(k))
                | (OutputFormat::Jpeg, Some(k @ CompressedFormat::Jpeg)) => {
                    let (w, h) = ghlog_frames::compressed::compressed_dimensions(data, fmt)?;
                    let file = Encoded {
                        head: Vec::new(),
                        body: data.clone(),
                        ext: k.extension(),
                    };
                    (file, w, h)
                }
                _ => {
                    let img = decode_compressed(data, fmt, limits)?;
                    let (w, h) = (img.width(), img.height());
                    (encoded(Cow::Owned(img), format, quality)?, w, h)
                }
            }
        }
    };
    Ok(Converted {
        file,
        width,
        height,
        stamp_ns: msg.stamp.as_nanos(),
        encoding: msg.source_encoding().to_string(),
        frame_id: msg.frame_id.into_owned(),
    })
}

fn describe(c: &mcap::Channel<'_>) -> String {
    match &c.schema {
        Some(s) => format!(
            "{} ({}, {}/{})",
            c.topic, s.name, c.message_encoding, s.encoding
        ),
        None => format!("{} (no schema, {})", c.topic, c.message_encoding),
    }
}

/// Frames converted in parallel at a time, at most.
const BATCH: usize = 32;
/// Bytes of message data in one batch, at most: memory stays bounded whatever the frame size.
const BATCH_BYTES: usize = 24 << 20;
/// Messages queued between the reader thread and the converters.
const QUEUE: usize = 8;

/// Runs an extraction.
#[allow(
    clippy::indexing_slicing,
    reason = "a message's `file` is its position in `set.files()`, given by the set's own reader"
)]
pub fn extract(
    settings: &ExtractSettings,
    progress: &Progress,
) -> Result<ExtractReport, ExtractError> {
    let started = Instant::now();
    let set = LogSet::open(&settings.inputs)?;

    let mut globs = Vec::new();
    for pattern in &settings.topics {
        let glob = globset::GlobBuilder::new(pattern)
            .literal_separator(false)
            .build()
            .map_err(|source| ExtractError::BadGlob {
                pattern: pattern.clone(),
                source,
            })?;
        globs.push((pattern.clone(), glob.compile_matcher()));
    }
    let globs = Arc::new(globs);

    // With summaries, the topics are known up front: check the selection before reading.
    let mut report = ExtractReport::default();
    let known = set.summary_channels();
    let mut expected = 0u64;
    if set.all_summarized() {
        let image_topics: Vec<String> = {
            let mut t: Vec<String> = known
                .iter()
                .filter(|(_, c)| channel_schema(c).is_some())
                .map(|(_, c)| c.topic.clone())
                .collect();
            t.sort();
            t.dedup();
            t
        };
        if image_topics.is_empty() {
            let mut all: Vec<String> = known.iter().map(|(_, c)| describe(c)).collect();
            all.sort();
            all.dedup();
            return Err(ExtractError::NoImageTopic { topics: all });
        }
        // Every glob must match some topic, and together they must select an image topic; a
        // glob that selects only non-image topics gets a notice in the report.
        for (pattern, m) in globs.iter() {
            if !known.iter().any(|(_, c)| m.is_match(&c.topic)) {
                return Err(ExtractError::NoMatch {
                    pattern: pattern.clone(),
                    image_topics,
                });
            }
        }
        if !globs.is_empty()
            && !image_topics
                .iter()
                .any(|t| globs.iter().any(|(_, m)| m.is_match(t)))
        {
            return Err(ExtractError::NoMatch {
                pattern: settings.topics.join(" --topic "),
                image_topics,
            });
        }
        for (file, c) in &known {
            let selected = globs.is_empty() || globs.iter().any(|(_, m)| m.is_match(&c.topic));
            if !selected {
                continue;
            }
            if channel_schema(c).is_none() {
                if !globs.is_empty() {
                    report.unreadable_topics.push(describe(c));
                }
                continue;
            }
            let f = &set.files()[*file];
            if let Some(stats) = f.summary().and_then(|s| s.stats.as_ref()) {
                expected += stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0);
            }
        }
        report.unreadable_topics.sort();
        report.unreadable_topics.dedup();
    }
    progress.expect(expected);
    prepare_out_dir(&settings.out, settings.overwrite)?;

    let start_ns = set.start_time()?.unwrap_or(0);
    // The logs' end, read only when a bound counts back from it.
    let end_of_logs = std::cell::OnceCell::new();
    let end_ns = || -> Result<u64, ReadError> {
        if let Some(e) = end_of_logs.get() {
            return Ok(*e);
        }
        let e = set.end_time()?.unwrap_or(start_ns);
        Ok(*end_of_logs.get_or_init(|| e))
    };
    let selection = FrameSelection {
        start: settings.start,
        end: settings.end,
        every: settings.every,
        hz: settings.hz,
    }
    .resolve(start_ns, end_ns)?;
    let mut selector = Selector::new(selection);
    let reads_video = selection.start_ns.is_some()
        && (!set.all_summarized()
            || known.iter().any(|(_, c)| {
                channel_schema(c).is_some_and(|s| s.kind == ImageKind::Video)
                    && (globs.is_empty() || globs.iter().any(|(_, m)| m.is_match(&c.topic)))
            }));
    let channels: ghlog_mcap::read::ChannelPredicate = {
        let globs = globs.clone();
        Arc::new(move |c: &mcap::Channel<'_>| {
            globs.is_empty() || globs.iter().any(|(_, m)| m.is_match(&c.topic))
        })
    };
    // A video topic is decoded from the keyframe before the range (found through the index):
    // the read starts there, and the selector leaves out what is before the range.
    let read_from = match selection.start_ns {
        Some(start) if reads_video => {
            Some(ghlog_frames::seek::decode_from(&set, &channels, start)?)
        }
        other => other,
    };
    let filter = ReadFilter {
        channels: Some(channels),
        start_ns: read_from,
        end_ns: selection.end_ns,
    };

    let manifest_path = settings.out.join("manifest.jsonl");
    let mut manifest_guard =
        ghlog_output::TempFile::create(&manifest_path, "").map_err(|e| ExtractError::Write {
            path: manifest_path.clone(),
            source: std::io::Error::other(e),
        })?;
    let manifest_tmp = manifest_guard.path().to_path_buf();
    let manifest_file =
        manifest_guard
            .file()
            .try_clone()
            .map_err(|source| ExtractError::Write {
                path: manifest_tmp.clone(),
                source,
            })?;
    let mut manifest = std::io::BufWriter::new(manifest_file);
    let mut topic_dirs: HashMap<String, String> = HashMap::new();
    let mut unreadable_seen: HashSet<String> = report.unreadable_topics.iter().cloned().collect();
    let mut read_error = None;
    let mut any_image_channel = false;
    let mut seen_channels: BTreeMap<String, String> = BTreeMap::new();

    std::thread::scope(|scope| -> Result<(), ExtractError> {
        let (tx, rx) = mpsc::sync_channel::<Fed>(QUEUE);
        let set_ref = &set;
        let filter_ref = &filter;
        // The reader thread also decodes the video topics (every message, in log order), so
        // decoding runs beside the conversion of the frames before.
        let (video_threads, limits) = (settings.video_threads, settings.limits);
        scope.spawn(move || {
            let mut frames: FrameStream<VideoTag> = FrameStream::new(video_threads, limits);
            // A video message is judged as it is read, in log order (the order the selection
            // counts in; a decoder gives B-frames in another): a frame the selection leaves
            // out is decoded only as the reference of one it takes.
            let mut video_selector = Selector::new(selection);
            let stream = match set_ref.read(filter_ref) {
                Ok(s) => s,
                Err(e) => {
                    let _ = tx.send(Fed::Read(Err(e)));
                    return;
                }
            };
            for ev in stream {
                let stop = ev.is_err();
                let fed = match ev {
                    Ok(ReadEvent::Message(mut m)) => match channel_schema(&m.channel) {
                        Some(schema) if schema.kind != ImageKind::Raw => {
                            // Decoded once: a video message's access unit goes to its
                            // topic's decoder, its fields on with the message.
                            let data = std::mem::take(&mut m.data);
                            let msg = ghlog_frames::video_message(schema, &data);
                            let verdict = msg
                                .as_ref()
                                .map(|_| video_selector.judge(&m.channel.topic, m.log_time));
                            match msg {
                                Some(msg) if verdict != Some(Verdict::Keep) => Fed::Video {
                                    events: frames.skip(&m.channel.topic, &msg.payload),
                                    channel: m.channel.clone(),
                                    bytes: data.len() as u64,
                                    subsampled: verdict == Some(Verdict::Subsampled),
                                },
                                Some(msg) => {
                                    let channel = m.channel.clone();
                                    let tag = VideoTag {
                                        stamp_ns: msg.stamp.as_nanos(),
                                        frame_id: msg.frame_id.to_string(),
                                        encoding: msg.source_encoding().to_string(),
                                        message: m,
                                    };
                                    Fed::Video {
                                        events: frames.push(&channel.topic, tag, &msg.payload),
                                        channel,
                                        bytes: data.len() as u64,
                                        subsampled: false,
                                    }
                                }
                                None => {
                                    m.data = data;
                                    Fed::Read(Ok(ReadEvent::Message(m)))
                                }
                            }
                        }
                        _ => Fed::Read(Ok(ReadEvent::Message(m))),
                    },
                    other => Fed::Read(other),
                };
                if tx.send(fed).is_err() || stop {
                    return;
                }
            }
            let _ = tx.send(Fed::End(frames.finish()));
        });

        let mut states: HashMap<String, TopicState> = HashMap::new();
        let mut batch: Vec<Job> = Vec::with_capacity(BATCH);
        let mut done = false;
        // Frames ready for the selector: an image message's own, or what a video decoder gave.
        let mut ready: std::collections::VecDeque<(LogMessage, ImageSchema, Option<VideoFrame>)> =
            Default::default();
        let mut before_keyframe: BTreeMap<String, (PathBuf, u64, u64)> = BTreeMap::new();
        while !done || !ready.is_empty() {
            // Fill a batch from the reader.
            let mut batch_bytes = 0usize;
            while batch.len() < BATCH && batch_bytes < BATCH_BYTES {
                if let Some((message, schema, pixels)) = ready.pop_front() {
                    let topic = message.channel.topic.clone();
                    let state = states.entry(topic.clone()).or_default();
                    // A video frame was judged as its message was read.
                    let verdict = match pixels {
                        Some(_) => Verdict::Keep,
                        None => selector.judge(&topic, message.log_time),
                    };
                    match verdict {
                        Verdict::Keep => {}
                        Verdict::Subsampled => {
                            report.subsampled += 1;
                            continue;
                        }
                        Verdict::OutOfRange => continue,
                    }
                    let slug = match topic_dirs.get(&topic) {
                        Some(s) => s.clone(),
                        None => {
                            let mut slug = topic_slug(&topic);
                            let taken: HashSet<&String> = topic_dirs.values().collect();
                            let base = slug.clone();
                            let mut n = 2;
                            while taken.contains(&slug) {
                                slug = format!("{base}-{n}");
                                n += 1;
                            }
                            let dir = settings.out.join(&slug);
                            fs_err::create_dir_all(&dir).map_err(|source| ExtractError::Write {
                                path: dir.clone(),
                                source,
                            })?;
                            topic_dirs.insert(topic.clone(), slug.clone());
                            slug
                        }
                    };
                    // Two frames of a topic at the same log time (split bags overlap) get a suffix.
                    let mut file_name = message.log_time.to_string();
                    let mut n = 1;
                    while !state.names.insert(file_name.clone()) {
                        file_name = format!("{}-{n}", message.log_time);
                        n += 1;
                    }
                    // Decoded video frames count at their pixels' size.
                    batch_bytes += message.data.len()
                        + pixels.as_ref().map_or(0, |v| v.image.as_bytes().len());
                    batch.push(Job {
                        message,
                        schema,
                        pixels,
                        file_name,
                        slug,
                    });
                    continue;
                }
                if done {
                    break;
                }
                let ev = match rx.recv() {
                    Ok(Fed::Read(ev)) => ev,
                    Ok(Fed::Video {
                        channel,
                        bytes,
                        events,
                        subsampled,
                    }) => {
                        report.subsampled += u64::from(subsampled);
                        seen_channels
                            .entry(channel.topic.clone())
                            .or_insert_with(|| describe(&channel));
                        any_image_channel = true;
                        report.bytes_read += bytes;
                        video_events(events, &set, &mut ready, &mut report, &mut before_keyframe);
                        continue;
                    }
                    Ok(Fed::End(events)) => {
                        video_events(events, &set, &mut ready, &mut report, &mut before_keyframe);
                        done = true;
                        continue;
                    }
                    Err(_) => {
                        done = true;
                        continue;
                    }
                };
                let message = match ev {
                    Ok(ReadEvent::Message(m)) => m,
                    Ok(ReadEvent::Truncated {
                        path,
                        offset,
                        messages,
                        reason,
                    }) => {
                        report.warnings.push(Warning {
                            file: path,
                            topic: None,
                            log_time_ns: None,
                            message: format!(
                                "log is truncated after byte {offset}; the {messages} complete messages before the cut were read: {reason}"
                            ),
                        });
                        continue;
                    }
                    Ok(ReadEvent::Damaged { path, reason }) => {
                        report.warnings.push(Warning {
                            file: path,
                            topic: None,
                            log_time_ns: None,
                            message: format!("{reason}; read by a linear scan instead"),
                        });
                        continue;
                    }
                    Err(e) => {
                        read_error = Some(e);
                        done = true;
                        break;
                    }
                };
                seen_channels
                    .entry(message.channel.topic.clone())
                    .or_insert_with(|| describe(&message.channel));
                let Some(schema) = channel_schema(&message.channel) else {
                    if !globs.is_empty() && unreadable_seen.insert(describe(&message.channel)) {
                        report.unreadable_topics.push(describe(&message.channel));
                    }
                    continue;
                };
                any_image_channel = true;
                report.bytes_read += message.data.len() as u64;
                ready.push_back((message, schema, None));
            }
            if batch.is_empty() {
                continue;
            }
            let results: Vec<Outcome> = batch
                .par_iter()
                .map(|job| {
                    match convert(job, settings.format, settings.jpeg_quality, settings.limits) {
                        Ok(c) => {
                            let path = settings
                                .out
                                .join(&job.slug)
                                .join(format!("{}.{}", job.file_name, c.file.ext));
                            let parts = [c.file.head.as_slice(), &c.file.body];
                            match write_atomic(&path, &parts, settings.overwrite) {
                                Ok(()) => Outcome::Written(c),
                                Err(e) => Outcome::Failed(e),
                            }
                        }
                        Err(e) => Outcome::Skipped(e),
                    }
                })
                .collect();
            for (job, result) in batch.iter().zip(results) {
                let topic = job.message.channel.topic.clone();
                match result {
                    Outcome::Written(c) => {
                        let n = (c.file.head.len() + c.file.body.len()) as u64;
                        let line = FrameLine {
                            topic: topic.clone(),
                            log_time_ns: job.message.log_time,
                            publish_time_ns: job.message.publish_time,
                            header_stamp_ns: c.stamp_ns,
                            frame_id: c.frame_id,
                            width: c.width,
                            height: c.height,
                            encoding: c.encoding,
                            file: format!("{}/{}.{}", job.slug, job.file_name, c.file.ext),
                            source: set.files()[job.message.file].path().display().to_string(),
                        };
                        let text =
                            serde_json::to_string(&line).map_err(|e| ExtractError::Write {
                                path: manifest_tmp.clone(),
                                source: std::io::Error::other(e),
                            })?;
                        writeln!(manifest, "{text}").map_err(|source| ExtractError::Write {
                            path: manifest_tmp.clone(),
                            source,
                        })?;
                        *report.written.entry(topic).or_default() += 1;
                        report.bytes_written += n;
                        progress.tick();
                    }
                    Outcome::Skipped(reason) => {
                        *report.skipped.entry(topic.clone()).or_default() += 1;
                        report.warnings.push(Warning {
                            file: set.files()[job.message.file].path().to_path_buf(),
                            topic: Some(topic),
                            log_time_ns: Some(job.message.log_time),
                            message: format!("frame skipped: {reason}"),
                        });
                    }
                    Outcome::Failed(e) => return Err(e),
                }
            }
            batch.clear();
        }
        for (topic, (file, count, first)) in before_keyframe {
            report.notes.push(Warning {
                file,
                topic: Some(topic),
                log_time_ns: Some(first),
                message: format!(
                    "the recording starts inside a group of pictures: its first {count} video frames refer to pictures it does not hold (before its first keyframe, or leading pictures of an open one) and are skipped"
                ),
            });
        }
        Ok(())
    })?;

    // Nothing read and nothing wrong: the selection is empty. Said before the manifest is
    // published, so an empty selection leaves no `manifest.jsonl` behind.
    let nothing = read_error.is_none()
        && !any_image_channel
        && report.frames() == 0
        && report.skipped.is_empty()
        && report.warnings.is_empty();
    if nothing {
        if settings.start.is_some() || settings.end.is_some() {
            return Err(ExtractError::EmptyRange {
                from: filter.start_ns.unwrap_or(start_ns),
                to: filter.end_ns.unwrap_or(u64::MAX),
                start: start_ns,
                end: end_ns()?,
            });
        }
        if globs.is_empty() {
            return Err(ExtractError::NoImageTopic {
                topics: seen_channels.into_values().collect(),
            });
        }
        if !set.all_summarized() {
            return Err(ExtractError::NoMatch {
                pattern: settings.topics.join(", "),
                image_topics: Vec::new(),
            });
        }
    }
    manifest.into_inner().map_err(|e| ExtractError::Write {
        path: manifest_tmp.clone(),
        source: e.into_error(),
    })?;
    manifest_guard
        .publish(settings.overwrite)
        .map_err(|e| ExtractError::Write {
            path: manifest_path.clone(),
            source: std::io::Error::other(e),
        })?;
    report.elapsed = started.elapsed();
    if let Some(e) = read_error {
        return Err(e.into());
    }
    Ok(report)
}

/// Puts what a video decoder gave into `ready` (frames) or the report (frames it could not
/// give: before the first keyframe, counted for one note a topic; damaged, a warning each).
#[allow(
    clippy::indexing_slicing,
    reason = "a message's `file` is its position in `set.files()`, given by the set's own reader"
)]
fn video_events(
    events: Vec<FrameEvent<VideoTag>>,
    set: &LogSet,
    ready: &mut std::collections::VecDeque<(LogMessage, ImageSchema, Option<VideoFrame>)>,
    report: &mut ExtractReport,
    before_keyframe: &mut BTreeMap<String, (PathBuf, u64, u64)>,
) {
    for event in events {
        match event {
            FrameEvent::Frame { tag, image } => {
                if let Some(schema) = channel_schema(&tag.message.channel) {
                    let frame = VideoFrame {
                        image,
                        stamp_ns: tag.stamp_ns,
                        frame_id: tag.frame_id,
                        encoding: tag.encoding,
                    };
                    ready.push_back((tag.message, schema, Some(frame)));
                }
            }
            FrameEvent::BeforeKeyframe { tag } => {
                let tag = tag.message;
                let entry = before_keyframe
                    .entry(tag.channel.topic.clone())
                    .or_insert_with(|| {
                        (set.files()[tag.file].path().to_path_buf(), 0, tag.log_time)
                    });
                entry.1 += 1;
            }
            FrameEvent::Skipped { tag, reason } => {
                let tag = tag.message;
                let topic = tag.channel.topic.clone();
                *report.skipped.entry(topic.clone()).or_default() += 1;
                report.warnings.push(Warning {
                    file: set.files()[tag.file].path().to_path_buf(),
                    topic: Some(topic),
                    log_time_ns: Some(tag.log_time),
                    message: format!("frame skipped: {reason}"),
                });
            }
        }
    }
}

/// What the reader thread hands on: a read event, or what a video decoder made of a message
/// (and, at the end, of what it still held).
enum Fed {
    Read(Result<ReadEvent, ReadError>),
    Video {
        channel: Arc<mcap::Channel<'static>>,
        bytes: u64,
        events: Vec<FrameEvent<VideoTag>>,
        /// The selection's rate or stride left this message out (judged as it was read).
        subsampled: bool,
    },
    End(Vec<FrameEvent<VideoTag>>),
}

/// What a converter did with one frame.
enum Outcome<'a> {
    Written(Converted<'a>),
    /// The frame's bytes are bad: reported and skipped.
    Skipped(DecodeError),
    /// The output could not be written: the job stops.
    Failed(ExtractError),
}

/// Whether a directory tree holds any file (empty directories do not count).
fn holds_files(dir: &Path) -> std::io::Result<bool> {
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        if !e.file_type()?.is_dir() || holds_files(&e.path())? {
            return Ok(true);
        }
    }
    Ok(false)
}

fn prepare_out_dir(out: &Path, overwrite: bool) -> Result<(), ExtractError> {
    if out.exists() {
        // What killed runs left half-written is not output: removed first.
        ghlog_output::remove_stale_in(out);
        let holds_files = holds_files(out).map_err(|source| ExtractError::Write {
            path: out.to_path_buf(),
            source,
        })?;
        if holds_files && !overwrite {
            return Err(ExtractError::NotEmpty(out.to_path_buf()));
        }
    }
    fs_err::create_dir_all(out).map_err(|source| ExtractError::Write {
        path: out.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod schema_tests {
    use super::FrameLine;

    /// `schemas/manifest-line.schema.json` must describe exactly the fields that are written.
    #[test]
    fn checked_in_schema_lists_exactly_the_manifest_fields() {
        let schema: serde_json::Value =
            serde_json::from_str(include_str!("../../../schemas/manifest-line.schema.json"))
                .unwrap();
        let line = FrameLine {
            topic: "/c".into(),
            log_time_ns: 1,
            publish_time_ns: 2,
            header_stamp_ns: 3,
            frame_id: "f".into(),
            width: 4,
            height: 5,
            encoding: "rgb8".into(),
            file: "c/1.png".into(),
            source: "a.mcap".into(),
        };
        let value = serde_json::to_value(&line).unwrap();
        let mut written: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        let mut required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut properties: Vec<&str> = schema["properties"]
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        written.sort();
        required.sort();
        properties.sort();
        assert_eq!(written, required);
        assert_eq!(written, properties);
        for (key, v) in value.as_object().unwrap() {
            let ty = schema["properties"][key]["type"].as_str().unwrap();
            let ok = match ty {
                "string" => v.is_string(),
                "integer" => v.is_i64() || v.is_u64(),
                _ => false,
            };
            assert!(ok, "{key}: {v} is not {ty}");
        }
    }
}

#[cfg(test)]
mod pnm_tests {
    use super::pnm;
    use image::{DynamicImage, ImageBuffer, Luma, Rgb, Rgba};
    use std::borrow::Cow;

    fn file(img: &DynamicImage) -> (Vec<u8>, &'static str, bool) {
        let e = pnm(Cow::Borrowed(img));
        let borrowed = matches!(e.body, Cow::Borrowed(_));
        ([e.head, e.body.into_owned()].concat(), e.ext, borrowed)
    }

    #[test]
    fn netpbm_files_are_a_header_then_the_samples_big_endian_when_16_bit() {
        // 8-bit colour: the frame's own samples, not a copy.
        let rgb = DynamicImage::ImageRgb8(
            ImageBuffer::<Rgb<u8>, _>::from_raw(2, 1, vec![1, 2, 3, 4, 5, 6]).unwrap(),
        );
        let want = [b"P6\n2 1\n255\n".as_slice(), &[1, 2, 3, 4, 5, 6]].concat();
        assert_eq!(file(&rgb), (want, "ppm", true));
        let grey16 = DynamicImage::ImageLuma16(
            ImageBuffer::<Luma<u16>, _>::from_raw(1, 2, vec![0x0102, 0xfffe]).unwrap(),
        );
        let want = [b"P5\n1 2\n65535\n".as_slice(), &[1, 2, 0xff, 0xfe]].concat();
        assert_eq!(file(&grey16), (want, "pgm", false));
        // Alpha is dropped.
        let rgba = DynamicImage::ImageRgba8(
            ImageBuffer::<Rgba<u8>, _>::from_raw(1, 1, vec![7, 8, 9, 10]).unwrap(),
        );
        let want = [b"P6\n1 1\n255\n".as_slice(), &[7, 8, 9]].concat();
        assert_eq!(file(&rgba), (want, "ppm", false));
    }
}
