//! The frames of a labelled log (the output of `ghlog pseudolabel` or `segment`) read with
//! their labels, once for every command that needs the pair (`select`, `export-labels`,
//! training from a log, the studies): per camera frame its fused labels, the sources'
//! predictions (`T/source/*`, with `--keep-sources`), its confidence map (`--maps`), its soft
//! targets (`--fusion soft`) and, where asked, the camera image. A frame's label messages are written together, so a frame is
//! complete when the next frame's label messages of its camera begin (or at the end); camera
//! messages wait for their labels (at most the frames in flight) and those of frames without
//! labels are dropped: memory holds a few frames, not the log. A video camera's messages all
//! go through its decoder in log order ([`crate::stream::FrameStream`]), so its frames pair
//! with their labels as an image camera's do; only the frames whose image can be asked for
//! are decoded (and those they refer to): those with labels (found by a read of the label
//! topics at the first video message) that [`Cameras`] may want.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use ghlog_labels::topic::{is_label_topic, label_base};
use ghlog_mcap::image_msg::{decode_image, ImageKind, ImageSchema};
use ghlog_mcap::read::{image_messages, LogSet, ReadFilter};

use crate::stream::{FrameEvent, FrameStream};
use crate::{decode_payload, Limits};

/// One labelled camera frame.
#[derive(Debug, Clone)]
pub struct LabelledFrame {
    /// The camera topic (its label base when the camera's messages are not in the log).
    pub topic: String,
    /// Log time of the frame.
    pub log_time_ns: u64,
    /// Label width.
    pub width: u32,
    /// Label height.
    pub height: u32,
    /// Fused class ids (255 unlabelled).
    pub fused: Vec<u8>,
    /// The sources' converted predictions, by source name.
    pub sources: BTreeMap<String, Vec<u8>>,
    /// The confidence map (0-255), with `--maps`.
    pub confidence: Option<Vec<u8>>,
    /// The soft targets, with `--fusion soft`.
    pub soft: Option<ghlog_labels::SoftTargets>,
    /// The camera frame, where asked and present.
    pub camera: Option<image::RgbImage>,
}

/// Why a labelled log cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum LabelledError {
    /// The log cannot be read.
    #[error(transparent)]
    Read(#[from] ghlog_mcap::ReadError),
    /// A message of the log cannot be decoded.
    #[error("`{}`: topic `{topic}` at log time {log_time_ns}: {reason}", path.display())]
    Frame {
        /// The log.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's log time.
        log_time_ns: u64,
        /// Why.
        reason: FrameFault,
    },
    /// The log holds no labels of the kind asked for.
    #[error("`{}` has no `<camera>/{label}` topic: is it the output of `ghlog {label}`?", path.display())]
    NoLabels {
        /// The log.
        path: PathBuf,
        /// The label name (`pseudolabel`).
        label: String,
    },
}

/// Why one message of a labelled log gives no frame or label.
#[derive(Debug, thiserror::Error)]
pub enum FrameFault {
    /// The camera message, or a label message's image, does not decode.
    #[error(transparent)]
    Decode(#[from] ghlog_mcap::DecodeError),
    /// A label message is no label image.
    #[error(transparent)]
    Label(#[from] ghlog_mcap::label_msg::MessageLabelError),
    /// Labels whose camera frame is not in the log, where it was asked for.
    #[error("the camera frame of these labels is not in the log")]
    NoCamera,
    /// A frame's label messages disagree in size.
    #[error("{width}x{height} but the frame's labels are {label_width}x{label_height}")]
    SizeMismatch {
        /// This message's size.
        width: u32,
        /// This message's size.
        height: u32,
        /// The frame's first label's.
        label_width: u32,
        /// The frame's first label's.
        label_height: u32,
    },
}

/// A camera message waiting for its labels: still encoded, or a video frame already decoded
/// (or why its decoder gave none).
enum Camera {
    Message(ImageSchema, Vec<u8>),
    Decoded(Result<image::RgbImage, ghlog_mcap::DecodeError>),
}

#[derive(Default)]
struct Parts {
    label: Option<(u32, u32, Vec<u8>)>,
    sources: BTreeMap<String, Vec<u8>>,
    confidence: Option<Vec<u8>>,
    soft: Option<ghlog_labels::SoftTargets>,
}

/// Which frames of a labelled log need their camera image.
pub enum Cameras<'a> {
    /// None: no camera message is decoded.
    None,
    /// Those for which this says so (of the label base and log time), whenever it is asked: a
    /// video frame it does not want is not decoded unless a wanted one refers to it.
    Where(&'a dyn Fn(&str, u64) -> bool),
    /// Asked once a frame with labels, in order (a selection that counts what it took).
    Asked(&'a mut dyn FnMut(&str, u64) -> bool),
}

impl std::fmt::Debug for Cameras<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Cameras::None => "Cameras::None",
            Cameras::Where(_) => "Cameras::Where",
            Cameras::Asked(_) => "Cameras::Asked",
        })
    }
}

/// Reads the labelled frames of `path` in order, calling `each` on every one, with the camera
/// images that `camera` asks for.
/// Frames larger than `limits` allow are refused. Returns the warnings (a cut or damaged
/// file).
pub fn read_frames<E: From<LabelledError>>(
    path: &Path,
    label: &str,
    limits: Limits,
    mut camera: Cameras<'_>,
    each: &mut dyn FnMut(LabelledFrame) -> Result<(), E>,
) -> Result<Vec<String>, E> {
    let wants_cameras = !matches!(camera, Cameras::None);
    let only = match &camera {
        Cameras::Where(f) => Some(*f),
        _ => None,
    };
    let set = LogSet::open(&[path.to_path_buf()]).map_err(LabelledError::from)?;
    let filter = ReadFilter::images();
    let mut video: FrameStream<(String, String, u64)> = FrameStream::new(1, limits);
    let label_sfx = format!("/{label}");
    let conf_sfx = format!("/{label}/confidence");
    let soft_sfx = format!("/{label}/{}", ghlog_labels::topic::DISTRIBUTION);
    let mut warnings = Vec::new();
    let mut groups: BTreeMap<(String, u64), Parts> = BTreeMap::new();
    // The time of each base's frame whose label messages are being read.
    let mut open: HashMap<String, u64> = HashMap::new();
    let mut cameras: BTreeMap<(String, u64), (String, Camera)> = BTreeMap::new();
    let mut camera_topic: HashMap<String, String> = HashMap::new();
    let mut any = false;
    // The log times of each label base's labelled frames, read at the first video message.
    let mut labelled: Option<HashMap<String, HashSet<u64>>> = None;
    let bad = |topic: &str, t: u64, reason: FrameFault| LabelledError::Frame {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        log_time_ns: t,
        reason,
    };
    let mut finish = |key: (String, u64),
                      parts: Parts,
                      cameras: &mut BTreeMap<(String, u64), (String, Camera)>,
                      camera_topic: &HashMap<String, String>,
                      each: &mut dyn FnMut(LabelledFrame) -> Result<(), E>|
     -> Result<(), E> {
        let Some((width, height, fused)) = parts.label else {
            return Ok(());
        };
        let (base, t) = key;
        // Camera frames of this base before this one got no labels.
        let older: Vec<_> = cameras
            .range((base.clone(), 0)..(base.clone(), t))
            .map(|(k, _)| k.clone())
            .collect();
        for k in older {
            cameras.remove(&k);
        }
        let cam = cameras.remove(&(base.clone(), t));
        let cam_topic = cam.as_ref().map(|(topic, _)| topic.clone());
        let image = match cam {
            Some((topic, cam))
                if match &mut camera {
                    Cameras::None => false,
                    Cameras::Where(f) => f(&base, t),
                    Cameras::Asked(f) => f(&base, t),
                } =>
            {
                Some(match cam {
                    Camera::Message(schema, bytes) => {
                        let msg =
                            decode_image(schema, &bytes).map_err(|e| bad(&topic, t, e.into()))?;
                        decode_payload(&msg.payload, limits)
                            .map_err(|e| bad(&topic, t, e.into()))?
                            .to_rgb8()
                    }
                    Camera::Decoded(frame) => {
                        frame.map_err(|reason| bad(&topic, t, reason.into()))?
                    }
                })
            }
            _ => None,
        };
        // The camera labelled (of a raw and a compressed twin, the one at this log time).
        let topic = cam_topic
            .or_else(|| camera_topic.get(&base).cloned())
            .unwrap_or(base);
        each(LabelledFrame {
            topic,
            log_time_ns: t,
            width,
            height,
            fused,
            sources: parts.sources,
            confidence: parts.confidence,
            soft: parts.soft,
            camera: image,
        })
    };
    let events = set.read(&filter).map_err(LabelledError::from)?;
    for item in image_messages(events, &mut warnings) {
        let (m, schema) = item.map_err(LabelledError::from)?;
        let topic = m.channel.topic.as_str();
        enum Part {
            Label,
            Confidence,
            Soft,
            Source(String),
        }
        let (base, part) = if let Some(b) = topic.strip_suffix(&label_sfx) {
            (b, Part::Label)
        } else if let Some(b) = topic.strip_suffix(&conf_sfx) {
            (b, Part::Confidence)
        } else if let Some(b) = topic.strip_suffix(&soft_sfx) {
            (b, Part::Soft)
        } else if let Some((b, name)) = topic
            .rsplit_once("/source/")
            .filter(|(_, n)| !n.contains('/'))
        {
            (b, Part::Source(name.to_string()))
        } else if is_label_topic(topic) {
            continue;
        } else {
            let base = label_base(topic).to_string();
            camera_topic
                .entry(base.clone())
                .or_insert_with(|| topic.to_string());
            // A video camera: every message to its decoder, in log order; decoded only where
            // the frame has labels, or a frame with labels refers to it.
            if let Some(msg) = crate::video_message(schema, &m.data) {
                let wanted = wants_cameras && {
                    let times = match &labelled {
                        Some(times) => times,
                        None => labelled
                            .insert(labelled_times(&set, &label_sfx).map_err(LabelledError::from)?),
                    };
                    times.get(&base).is_some_and(|ts| ts.contains(&m.log_time))
                        && only.is_none_or(|f| f(&base, m.log_time))
                };
                let events = if wanted {
                    video.push(topic, (topic.to_string(), base, m.log_time), &msg.payload)
                } else {
                    video.skip(topic, &msg.payload)
                };
                video_frames(events, &mut cameras);
                continue;
            }
            if !wants_cameras {
                continue;
            }
            // A raw and a compressed twin at one log time: the raw one, as pseudolabel labels.
            let key = (base, m.log_time);
            if cameras
                .get(&key)
                .is_none_or(|_| schema.kind == ImageKind::Raw)
            {
                cameras.insert(key, (topic.to_string(), Camera::Message(schema, m.data)));
            }
            continue;
        };
        let msg = decode_image(schema, &m.data).map_err(|e| bad(topic, m.log_time, e.into()))?;
        let t = m.log_time;
        // A frame's label messages, its soft targets among them, share one size.
        let (size, ids, soft) = if matches!(part, Part::Soft) {
            let soft = ghlog_mcap::label_msg::decode_soft_targets(&msg, limits)
                .map_err(|e| bad(topic, t, e.into()))?;
            ((soft.width, soft.height), Vec::new(), Some(soft))
        } else {
            let map = ghlog_mcap::label_msg::decode_label_message(&msg, limits)
                .map_err(|e| bad(topic, t, e.into()))?;
            ((map.width, map.height), map.ids, None)
        };
        if let Some(prev) = open.insert(base.to_string(), t).filter(|&p| p != t) {
            let key = (base.to_string(), prev);
            if let Some(parts) = groups.remove(&key) {
                finish(key, parts, &mut cameras, &camera_topic, each)?;
            }
        }
        let parts = groups.entry((base.to_string(), t)).or_default();
        if let Some((w, h, _)) = &parts.label {
            if (*w, *h) != size {
                let fault = FrameFault::SizeMismatch {
                    width: size.0,
                    height: size.1,
                    label_width: *w,
                    label_height: *h,
                };
                return Err(bad(topic, t, fault).into());
            }
        }
        match part {
            Part::Label => {
                any = true;
                parts.label = Some((size.0, size.1, ids));
            }
            Part::Confidence => parts.confidence = Some(ids),
            Part::Soft => parts.soft = soft,
            Part::Source(name) => {
                parts.sources.insert(name, ids);
            }
        }
    }
    video_frames(video.finish(), &mut cameras);
    for (key, parts) in std::mem::take(&mut groups) {
        finish(key, parts, &mut cameras, &camera_topic, each)?;
    }
    if !any {
        return Err(LabelledError::NoLabels {
            path: PathBuf::from(path),
            label: label.to_string(),
        }
        .into());
    }
    Ok(warnings)
}

/// The log times of the frames of `set` with labels (`<base>{label_sfx}`), by label base.
fn labelled_times(
    set: &LogSet,
    label_sfx: &str,
) -> Result<HashMap<String, HashSet<u64>>, ghlog_mcap::ReadError> {
    let sfx = label_sfx.to_string();
    let filter = ReadFilter {
        channels: Some(std::sync::Arc::new(move |c: &mcap::Channel<'_>| {
            c.topic.ends_with(&sfx)
        })),
        ..ReadFilter::default()
    };
    let mut times: HashMap<String, HashSet<u64>> = HashMap::new();
    for ev in set.read(&filter)? {
        if let ghlog_mcap::read::ReadEvent::Message(m) = ev? {
            if let Some(base) = m.channel.topic.strip_suffix(label_sfx) {
                times
                    .entry(base.to_string())
                    .or_default()
                    .insert(m.log_time);
            }
        }
    }
    Ok(times)
}

/// Keeps what a video decoder gave for the frames' labels to find.
fn video_frames(
    events: Vec<FrameEvent<(String, String, u64)>>,
    cameras: &mut BTreeMap<(String, u64), (String, Camera)>,
) {
    for event in events {
        let ((topic, base, t), frame) = match event {
            FrameEvent::Frame { tag, image } => (tag, Ok(image.to_rgb8())),
            FrameEvent::Skipped { tag, reason } => (tag, Err(reason)),
            // No picture: its labels, if any, pair with no camera image.
            FrameEvent::BeforeKeyframe { .. } => continue,
        };
        cameras.insert((base, t), (topic, Camera::Decoded(frame)));
    }
}
