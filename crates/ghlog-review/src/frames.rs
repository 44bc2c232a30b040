//! A pseudo-label MCAP read frame by frame: per camera frame its fused labels, the sources'
//! predictions (`T/source/*`, with `--keep-sources`), its confidence map (`--maps`) and,
//! where asked, the camera image. A frame's label messages are written together, so a frame is
//! complete when the next frame's label messages of its camera begin (or at the end); camera
//! messages wait for their labels (at most the frames in flight) and those of frames without
//! labels are dropped: memory holds a few frames, not the log.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use ghlog_frames::decode_payload;
use ghlog_labels::topic::{is_label_topic, label_base};
use ghlog_mcap::image_msg::{decode_image, ImageKind, ImageSchema};
use ghlog_mcap::read::{image_messages, LogFile, LogSet, ReadFilter};

use crate::error::ReviewError;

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
    /// The camera frame, where asked and present.
    pub camera: Option<image::RgbImage>,
}

/// What a log's metadata record says about its labels.
#[derive(Debug, Clone, Default)]
pub struct LogLabels {
    /// The target classes (ids 0..).
    pub classes: Vec<String>,
    /// Labelled pixels per target class over the whole log.
    pub pixel_counts: Option<Vec<u64>>,
}

/// The classes and pixel counts of `ghlog.<label>` in a log's metadata.
pub fn log_labels(path: &Path, label: &str) -> Result<LogLabels, ReviewError> {
    let meta = LogFile::open(path)?.metadata(&format!("ghlog.{label}"))?;
    let Some(meta) = meta else {
        return Ok(LogLabels::default());
    };
    let classes: Vec<String> = meta
        .get("config")
        .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
        .and_then(|v| {
            v.get("target_classes")?.as_array().map(|a| {
                a.iter()
                    .filter_map(|c| c.as_str().map(str::to_string))
                    .collect()
            })
        })
        .unwrap_or_default();
    let pixel_counts = meta
        .get("pixel_counts")
        .and_then(|c| serde_json::from_str::<serde_json::Value>(c).ok())
        .and_then(|v| {
            classes
                .iter()
                .map(|c| v.get(c.as_str())?.as_u64())
                .collect::<Option<Vec<u64>>>()
        });
    Ok(LogLabels {
        classes,
        pixel_counts,
    })
}

#[derive(Default)]
struct Parts {
    label: Option<(u32, u32, Vec<u8>)>,
    sources: BTreeMap<String, Vec<u8>>,
    confidence: Option<Vec<u8>>,
}

/// Reads the labelled frames of `path` in order, calling `each` on every one; `camera(base,
/// log time)` says which frames need their camera image decoded. Returns the warnings (a cut
/// or damaged file).
pub fn read_frames(
    path: &Path,
    label: &str,
    camera: &dyn Fn(&str, u64) -> bool,
    each: &mut dyn FnMut(LabelledFrame) -> Result<(), ReviewError>,
) -> Result<Vec<String>, ReviewError> {
    let set = LogSet::open(&[path.to_path_buf()])?;
    let filter = ReadFilter::images();
    let label_sfx = format!("/{label}");
    let conf_sfx = format!("/{label}/confidence");
    let mut warnings = Vec::new();
    let mut groups: BTreeMap<(String, u64), Parts> = BTreeMap::new();
    // The time of each base's frame whose label messages are being read.
    let mut open: HashMap<String, u64> = HashMap::new();
    let mut cameras: BTreeMap<(String, u64), (String, ImageSchema, Vec<u8>)> = BTreeMap::new();
    let mut camera_topic: HashMap<String, String> = HashMap::new();
    let mut any = false;
    let bad = |topic: &str, t: u64, reason: String| ReviewError::Frame {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        log_time_ns: t,
        reason,
    };
    let finish = |key: (String, u64),
                  parts: Parts,
                  cameras: &mut BTreeMap<(String, u64), (String, ImageSchema, Vec<u8>)>,
                  camera_topic: &HashMap<String, String>,
                  each: &mut dyn FnMut(LabelledFrame) -> Result<(), ReviewError>|
     -> Result<(), ReviewError> {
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
        let cam_topic = cam.as_ref().map(|(topic, _, _)| topic.clone());
        let image = match cam {
            Some((topic, schema, bytes)) if camera(&base, t) => {
                let msg =
                    decode_image(schema, &bytes).map_err(|e| bad(&topic, t, e.to_string()))?;
                let img =
                    decode_payload(&msg.payload).map_err(|e| bad(&topic, t, e.to_string()))?;
                Some(img.to_rgb8())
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
            camera: image,
        })
    };
    for item in image_messages(set.read(&filter)?, &mut warnings) {
        let (m, schema) = item?;
        let topic = m.channel.topic.as_str();
        enum Part {
            Label,
            Confidence,
            Source(String),
        }
        let (base, part) = if let Some(b) = topic.strip_suffix(&label_sfx) {
            (b, Part::Label)
        } else if let Some(b) = topic.strip_suffix(&conf_sfx) {
            (b, Part::Confidence)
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
            // A raw and a compressed twin at one log time: the raw one, as pseudolabel labels.
            let key = (base, m.log_time);
            if cameras
                .get(&key)
                .is_none_or(|_| schema.kind == ImageKind::Raw)
            {
                cameras.insert(key, (topic.to_string(), schema, m.data));
            }
            continue;
        };
        let msg =
            decode_image(schema, &m.data).map_err(|e| bad(topic, m.log_time, e.to_string()))?;
        let map = ghlog_mcap::label_msg::decode_label_message(&msg)
            .map_err(|e| bad(topic, m.log_time, e.to_string()))?;
        let t = m.log_time;
        if let Some(prev) = open.insert(base.to_string(), t).filter(|&p| p != t) {
            let key = (base.to_string(), prev);
            if let Some(parts) = groups.remove(&key) {
                finish(key, parts, &mut cameras, &camera_topic, each)?;
            }
        }
        let parts = groups.entry((base.to_string(), t)).or_default();
        let size = (map.width, map.height);
        if let Some((w, h, _)) = &parts.label {
            if (*w, *h) != size {
                return Err(bad(
                    topic,
                    t,
                    format!("{}x{} but the frame's labels are {w}x{h}", size.0, size.1),
                ));
            }
        }
        match part {
            Part::Label => {
                any = true;
                parts.label = Some((map.width, map.height, map.ids));
            }
            Part::Confidence => parts.confidence = Some(map.ids),
            Part::Source(name) => {
                parts.sources.insert(name, map.ids);
            }
        }
    }
    for (key, parts) in std::mem::take(&mut groups) {
        finish(key, parts, &mut cameras, &camera_topic, each)?;
    }
    if !any {
        return Err(ReviewError::NoLabels {
            path: PathBuf::from(path),
            label: label.to_string(),
        });
    }
    Ok(warnings)
}
