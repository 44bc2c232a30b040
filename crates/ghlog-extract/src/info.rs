//! `ghlog info`: channels, schemas, encodings, counts, time range, and which topics are images.

use ghlog_mcap::limits::Limits;
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::Arc;

use ghlog_frames::compressed::compressed_dimensions;
use ghlog_frames::video::{VideoCodec, VideoDecoder, VideoEvent};
use ghlog_mcap::image_msg::{channel_schema, decode_image, Family, ImageKind, ImagePayload};
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};
use ghlog_mcap::time::rfc3339;
use ghlog_mcap::ReadError;
use serde::Serialize;

use crate::Warning;

/// What `info` reports.
#[derive(Debug, Serialize)]
pub struct LogInfo {
    /// The files read, in timeline order of their arguments.
    pub files: Vec<FileInfo>,
    /// Messages in all files.
    pub message_count: u64,
    /// First message log time, ns.
    pub start_ns: Option<u64>,
    /// Last message log time, ns.
    pub end_ns: Option<u64>,
    /// `start_ns` in RFC 3339 (UTC).
    pub start: Option<String>,
    /// `end_ns` in RFC 3339 (UTC).
    pub end: Option<String>,
    /// Channels, merged across files by topic, schema and encoding; sorted by topic.
    pub channels: Vec<ChannelInfo>,
    /// Problems met (truncated files, unreadable first frames).
    pub warnings: Vec<Warning>,
}

/// One input file.
#[derive(Debug, Serialize)]
pub struct FileInfo {
    /// Path.
    pub path: PathBuf,
    /// Size in bytes.
    pub size: u64,
    /// Its storage format: `mcap`, `ros2-sqlite3` (a ROS 2 bag's `.db3`) or `ros1-bag`.
    pub format: String,
    /// Whether it has a summary with a chunk index (otherwise it was scanned).
    pub indexed: bool,
    /// The header's profile (`ros2`, `ros1`; empty when none).
    pub profile: String,
    /// The header's library (what wrote the file).
    pub library: String,
    /// Chunks (from the summary; `None` when the file has none).
    pub chunks: Option<usize>,
    /// The chunks' compressions (`zstd`, `lz4`, `` for none), from the summary.
    pub compression: Vec<String>,
    /// Metadata records.
    pub metadata: usize,
    /// Attachments.
    pub attachments: usize,
    /// The attachments' names, in file order.
    pub attachment_names: Vec<String>,
}

/// One topic.
#[derive(Debug, Serialize)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Message encoding (`cdr`, `ros1`, `protobuf`, `json`).
    pub message_encoding: String,
    /// Schema name.
    pub schema_name: String,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Messages on the topic.
    pub message_count: u64,
    /// Mean rate over the log's time range (messages - 1 over its span), when the topic has
    /// two messages or more and the log a span.
    pub rate_hz: Option<f64>,
    /// Set when ghlog reads the topic as images.
    pub image: Option<ImageTopicInfo>,
}

/// An image topic, described from its first message.
#[derive(Debug, Serialize)]
pub struct ImageTopicInfo {
    /// Message family.
    pub family: Family,
    /// Raw or compressed.
    pub kind: ImageKind,
    /// Width of the first frame.
    pub width: Option<u32>,
    /// Height of the first frame.
    pub height: Option<u32>,
    /// Raw encoding or compressed format of the first frame.
    pub encoding: Option<String>,
    /// Why the first frame could not be read, if it could not.
    pub error: Option<String>,
    /// What the first frame holds (colour, mono, depth): whether `pseudolabel` labels the
    /// topic by default.
    pub content: Option<ghlog_frames::content::Content>,
    /// For a video topic: its codec, profile and keyframe interval.
    pub video: Option<VideoInfo>,
}

/// A video topic, from its messages up to its second keyframe.
#[derive(Debug, Serialize)]
pub struct VideoInfo {
    /// The codec.
    pub codec: VideoCodec,
    /// The profile (`High`, `ConstrainedBaseline`, `Main`), once a keyframe was decoded.
    pub profile: Option<String>,
    /// Messages from one keyframe to the next, when two were found in the first
    /// [`VIDEO_PROBE`] messages.
    pub keyframe_interval: Option<u64>,
    /// Messages before the first keyframe (a recording that starts between keyframes).
    pub before_first_keyframe: u64,
}

/// Messages of a video topic that `info` reads at most to find its keyframe interval.
pub const VIDEO_PROBE: u64 = 1000;

/// What `info` learns of a video topic, message by message.
struct VideoProbe {
    decoder: Option<VideoDecoder>,
    seen: u64,
    keyframes: Vec<u64>,
    done: bool,
}

impl VideoProbe {
    fn new(codec: VideoCodec, limits: Limits) -> Self {
        VideoProbe {
            decoder: VideoDecoder::new(codec, 1, limits).ok(),
            seen: 0,
            keyframes: Vec::new(),
            done: false,
        }
    }

    /// Feeds the next message; decodes the first keyframe for the size and profile.
    fn push(&mut self, codec: VideoCodec, unit: &[u8], info: &mut ImageTopicInfo) {
        if codec.is_keyframe(unit) {
            self.keyframes.push(self.seen);
        }
        if info.width.is_none() {
            if let Some(d) = self.decoder.as_mut() {
                let mut events = d.push(self.seen as i64, unit, true);
                if !events.iter().any(|e| matches!(e, VideoEvent::Frame { .. }))
                    && !self.keyframes.is_empty()
                {
                    events.extend(d.finish());
                }
                for e in events {
                    match e {
                        VideoEvent::Frame { image, .. } => {
                            info.width = Some(image.width());
                            info.height = Some(image.height());
                        }
                        VideoEvent::Damaged { reason, .. } if info.error.is_none() => {
                            info.error = Some(reason);
                        }
                        _ => {}
                    }
                }
            }
        }
        self.seen += 1;
        self.done = self.keyframes.len() >= 2 || self.seen >= VIDEO_PROBE;
        let video = VideoInfo {
            codec,
            profile: self.decoder.as_ref().and_then(|d| d.profile()),
            keyframe_interval: match self.keyframes[..] {
                [a, b, ..] => Some(b - a),
                _ => None,
            },
            before_first_keyframe: self.keyframes.first().copied().unwrap_or(self.seen),
        };
        info.video = Some(video);
    }
}

type Key = (String, String, String, String);

fn key_of(c: &mcap::Channel<'_>) -> Key {
    let (name, enc) = c
        .schema
        .as_ref()
        .map(|s| (s.name.clone(), s.encoding.clone()))
        .unwrap_or_default();
    (c.topic.clone(), c.message_encoding.clone(), name, enc)
}

/// Describes the logs. Counts and time range come from the summaries when every file has one;
/// otherwise the files are scanned. Image topics are described by their first message.
pub fn inspect(inputs: &[PathBuf], limits: Limits) -> Result<LogInfo, ReadError> {
    let set = LogSet::open(inputs)?;
    let mut warnings = Vec::new();
    let mut counts: BTreeMap<Key, u64> = BTreeMap::new();
    let mut examples: HashMap<Key, Arc<mcap::Channel<'static>>> = HashMap::new();
    let (mut start, mut end, mut total) = (None::<u64>, None::<u64>, 0u64);
    let mut note_time = |t: u64| {
        start = Some(start.map_or(t, |s: u64| s.min(t)));
        end = Some(end.map_or(t, |e: u64| e.max(t)));
    };
    if set.all_summarized() {
        for f in set.files() {
            let Some(s) = f.summary() else { continue };
            let Some(stats) = &s.stats else { continue };
            if stats.message_count > 0 {
                note_time(stats.message_start_time);
                note_time(stats.message_end_time);
            }
            total += stats.message_count;
            for c in s.channels.values() {
                let k = key_of(c);
                *counts.entry(k.clone()).or_default() += stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0);
                examples.entry(k).or_insert_with(|| c.clone());
            }
        }
    } else {
        let mut stream = set.read(&ReadFilter::default())?;
        for ev in stream.by_ref() {
            match ev? {
                ReadEvent::Message(m) => {
                    total += 1;
                    note_time(m.log_time);
                    let k = key_of(&m.channel);
                    *counts.entry(k.clone()).or_default() += 1;
                    examples.entry(k).or_insert_with(|| m.channel.clone());
                }
                ReadEvent::Truncated {
                    path,
                    offset,
                    messages,
                    reason,
                } => warnings.push(Warning {
                    file: path,
                    topic: None,
                    log_time_ns: None,
                    message: format!(
                        "truncated after byte {offset} ({messages} messages read): {reason}"
                    ),
                }),
                ReadEvent::Damaged { path, reason } => warnings.push(Warning {
                    file: path,
                    topic: None,
                    log_time_ns: None,
                    message: format!("{reason}; read by a linear scan instead"),
                }),
            }
        }
    }

    // First frame of each image topic.
    let image_topics: Vec<String> = examples
        .iter()
        .filter(|(_, c)| channel_schema(c).is_some())
        .map(|(k, _)| k.0.clone())
        .collect();
    let mut firsts: HashMap<Key, ImageTopicInfo> = HashMap::new();
    let mut probes: HashMap<Key, VideoProbe> = HashMap::new();
    if !image_topics.is_empty() {
        let wanted = image_topics.clone();
        let filter = ReadFilter {
            channels: Some(Arc::new(move |c: &mcap::Channel<'_>| {
                wanted.contains(&c.topic) && channel_schema(c).is_some()
            })),
            ..ReadFilter::default()
        };
        let image_keys = examples
            .keys()
            .filter(|k| image_topics.contains(&k.0))
            .count();
        let mut stream = set.read(&filter)?;
        for ev in stream.by_ref() {
            let ReadEvent::Message(m) = ev? else { continue };
            let k = key_of(&m.channel);
            if let Some(probe) = probes.get_mut(&k) {
                if !probe.done {
                    let info = firsts.get_mut(&k);
                    let schema = channel_schema(&m.channel);
                    if let (Some(info), Some(schema)) = (info, schema) {
                        if let Ok(msg) = decode_image(schema, &m.data) {
                            if let Some((Some(codec), unit)) =
                                ghlog_frames::video_unit(&msg.payload)
                            {
                                probe.push(codec, unit, info);
                            }
                        }
                    }
                }
                if firsts.len() == image_keys && probes.values().all(|p| p.done) {
                    break;
                }
                continue;
            }
            if firsts.contains_key(&k) {
                continue;
            }
            let Some(schema) = channel_schema(&m.channel) else {
                continue;
            };
            let mut info = ImageTopicInfo {
                family: schema.family,
                kind: schema.kind,
                width: None,
                height: None,
                encoding: None,
                error: None,
                content: None,
                video: None,
            };
            match decode_image(schema, &m.data) {
                Ok(msg) => {
                    info.encoding = Some(msg.source_encoding().to_string());
                    info.content = Some(ghlog_frames::content::content(&msg));
                    match (&msg.payload, ghlog_frames::video_unit(&msg.payload)) {
                        (_, Some((None, _))) => {
                            info.error = Some(format!(
                                "video format `{}` is none of h264, h265, av1, vp9",
                                msg.source_encoding()
                            ))
                        }
                        (_, Some((Some(codec), unit))) => {
                            let mut probe = VideoProbe::new(codec, limits);
                            probe.push(codec, unit, &mut info);
                            probes.insert(k.clone(), probe);
                        }
                        // `video_unit` is `Some` for every video payload.
                        (ImagePayload::Video { .. }, None) => {}
                        (ImagePayload::Raw(raw), _) => {
                            info.width = Some(raw.width);
                            info.height = Some(raw.height);
                        }
                        (ImagePayload::Compressed { data, format }, None) => {
                            match compressed_dimensions(data, format) {
                                Ok((w, h)) => {
                                    info.width = Some(w);
                                    info.height = Some(h);
                                }
                                Err(e) => info.error = Some(e.to_string()),
                            }
                        }
                    }
                }
                Err(e) => info.error = Some(e.to_string()),
            }
            if let Some(err) = &info.error {
                warnings.push(Warning {
                    file: set
                        .files()
                        .get(m.file)
                        .map(|f| f.path().to_path_buf())
                        .unwrap_or_default(),
                    topic: Some(m.channel.topic.clone()),
                    log_time_ns: Some(m.log_time),
                    message: format!("first frame unreadable: {err}"),
                });
            }
            firsts.insert(k, info);
            if firsts.len() == image_keys && probes.values().all(|p| p.done) {
                break;
            }
        }
    }

    let channels = counts
        .into_iter()
        .map(|(k, message_count)| {
            let image = firsts.remove(&k).or_else(|| {
                examples
                    .get(&k)
                    .and_then(|c| channel_schema(c))
                    .map(|s| ImageTopicInfo {
                        family: s.family,
                        kind: s.kind,
                        width: None,
                        height: None,
                        encoding: None,
                        error: None,
                        content: None,
                        video: None,
                    })
            });
            let span = match (start, end) {
                (Some(s), Some(e)) if e > s => Some((e - s) as f64 / 1e9),
                _ => None,
            };
            ChannelInfo {
                topic: k.0,
                message_encoding: k.1,
                schema_name: k.2,
                schema_encoding: k.3,
                message_count,
                rate_hz: span
                    .filter(|_| message_count > 1)
                    .map(|s| (message_count - 1) as f64 / s),
                image,
            }
        })
        .collect();
    let mut files = Vec::with_capacity(set.files().len());
    for f in set.files() {
        let s = f.summary();
        let mut compression: Vec<String> = s
            .map(|s| {
                s.chunk_indexes
                    .iter()
                    .map(|c| c.compression.clone())
                    .collect()
            })
            .unwrap_or_default();
        compression.sort();
        compression.dedup();
        let ghlog_mcap::read::MetadataAndAttachments {
            metadata,
            attachments,
        } = f.metadata_and_attachments()?;
        files.push(FileInfo {
            path: f.path().to_path_buf(),
            size: f.size(),
            format: f
                .foreign()
                .map_or("mcap", ghlog_mcap::foreign::Kind::format)
                .to_string(),
            indexed: f.is_indexed(),
            profile: f.profile().to_string(),
            library: f.library().to_string(),
            chunks: s.map(|s| s.chunk_indexes.len()),
            compression,
            metadata: metadata.len(),
            attachments: attachments.len(),
            attachment_names: attachments.into_iter().map(|a| a.name).collect(),
        });
    }
    Ok(LogInfo {
        files,
        message_count: total,
        start_ns: start,
        end_ns: end,
        start: start.map(rfc3339),
        end: end.map(rfc3339),
        channels,
        warnings,
    })
}

/// One metadata record of a log.
#[derive(Debug, Serialize)]
pub struct MetadataRecord {
    /// The file it is in.
    pub file: PathBuf,
    /// Its name (`ghlog.pseudolabel`, `rosbag2`, ...).
    pub name: String,
    /// Its key-value pairs.
    pub values: BTreeMap<String, String>,
}

/// The metadata records of the logs (those named `name`, when given), in file order.
pub fn metadata(inputs: &[PathBuf], name: Option<&str>) -> Result<Vec<MetadataRecord>, ReadError> {
    let set = LogSet::open(inputs)?;
    let mut out = Vec::new();
    for f in set.files() {
        for (n, values) in f.metadata_records()? {
            if name.is_none_or(|want| want == n) {
                out.push(MetadataRecord {
                    file: f.path().to_path_buf(),
                    name: n,
                    values,
                });
            }
        }
    }
    Ok(out)
}
