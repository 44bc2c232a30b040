//! Which camera topics a run labels, decided before any model is loaded, from the log's
//! channels and the first frame of each image topic:
//!
//! - without `--topic`, the colour cameras ([`ghlog_frames::content::Content`]); depth, infrared
//!   and other single-channel topics are skipped, each with its reason;
//! - with `--topic`, every image topic a pattern matches (the models take greyscale as three
//!   equal channels);
//! - one camera published raw and compressed (`/cam/image_raw` and `/cam/image_raw/compressed`,
//!   as image_transport does): the raw topic is labelled (lossless), the other is skipped;
//! - two other topics that would write one label topic are an error.

use std::collections::{BTreeMap, BTreeSet};

use ghlog_frames::content::{content, Content};
use ghlog_labels::topic::{is_label_topic, label_base};
use ghlog_mcap::image_msg::{channel_schema, decode_image, ImageKind};
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};
use serde::Serialize;

use crate::error::PseudolabelError;

/// An image topic the run does not label, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SkippedTopic {
    /// The topic.
    pub topic: String,
    /// Why (`a depth image (16UC1)`, `the same camera as ...`).
    pub reason: String,
}

/// The cameras of a run.
#[derive(Debug, Clone, Default)]
pub struct CameraChoice {
    /// Topics to label.
    pub labelled: BTreeSet<String>,
    /// Image topics left unlabelled.
    pub skipped: Vec<SkippedTopic>,
}

struct Candidate {
    kind: ImageKind,
    content: Content,
    what: String,
    /// Why its frames cannot be turned into pixels at all (an encoding or codec ghlog does not
    /// decode): decided here, for the topic, not frame by frame.
    undecodable: Option<String>,
}

/// Why no frame of a topic whose first message is `payload` can be decoded, if none can.
fn undecodable(payload: &ghlog_mcap::image_msg::ImagePayload<'_>) -> Option<String> {
    use ghlog_mcap::image_msg::ImagePayload;
    match (payload, ghlog_frames::video_codec(payload)) {
        (_, Some(None)) => Some(format!(
            "video format `{}` is none of h264, h265, av1, vp9",
            match payload {
                ImagePayload::Video { format, .. } | ImagePayload::Compressed { format, .. } => {
                    format.as_ref()
                }
                ImagePayload::Raw(raw) => raw.encoding.as_ref(),
            }
        )),
        (_, Some(Some(codec))) => {
            ghlog_frames::video::VideoDecoder::new(codec, 1, ghlog_frames::Limits::new(1))
                .err()
                .map(|e| e.to_string())
        }
        (ImagePayload::Raw(raw), None) => {
            let known = ghlog_frames::encoding::Encoding::parse(&raw.encoding);
            (!known.is_some_and(|e| e.decodable())).then(|| {
                format!(
                    "raw encoding `{}` is not one ghlog converts to pixels (it converts {})",
                    raw.encoding,
                    ghlog_frames::encoding::DECODABLE
                )
            })
        }
        (_, None) => None,
    }
}

/// Chooses the cameras of the log `set` (see the module's rules). A log without image topics
/// (or none selected) gives an empty choice; the caller says so.
pub fn choose(
    set: &LogSet,
    globs: &[globset::GlobMatcher],
) -> Result<CameraChoice, PseudolabelError> {
    let selected = |topic: &str| {
        if globs.is_empty() {
            !is_label_topic(topic)
        } else {
            globs.iter().any(|g| g.is_match(topic))
        }
    };
    // With a summary, the topics to look at are known, and the read stops once each has
    // shown a frame; without one, the log is read through.
    let mut waiting: Option<BTreeSet<String>> = set.all_summarized().then(|| {
        set.summary_channels()
            .into_iter()
            .filter(|(i, c)| {
                let has_messages = set
                    .files()
                    .get(*i)
                    .and_then(|f| f.summary()?.stats.as_ref())
                    .is_none_or(|s| s.channel_message_counts.get(&c.id).is_some_and(|&n| n > 0));
                channel_schema(c).is_some() && selected(&c.topic) && has_messages
            })
            .map(|(_, c)| c.topic.clone())
            .collect()
    });
    let mut found: BTreeMap<String, Candidate> = BTreeMap::new();
    if waiting.as_ref().is_none_or(|w| !w.is_empty()) {
        for ev in set.read(&ReadFilter::images())? {
            // A read error or a cut log is reported by the run itself, which reads it again.
            let Ok(ReadEvent::Message(m)) = ev else {
                if ev.is_err() {
                    break;
                }
                continue;
            };
            let topic = &m.channel.topic;
            if found.contains_key(topic) || !selected(topic) {
                continue;
            }
            let Some(schema) = channel_schema(&m.channel) else {
                continue;
            };
            let (c, what, undecodable) = match decode_image(schema, &m.data) {
                Ok(msg) => (
                    content(&msg),
                    msg.source_encoding().to_string(),
                    undecodable(&msg.payload),
                ),
                // A broken frame: the run reports it where it decodes it.
                Err(_) => (Content::Colour, String::new(), None),
            };
            found.insert(
                topic.clone(),
                Candidate {
                    kind: schema.kind,
                    content: c,
                    what,
                    undecodable,
                },
            );
            if let Some(w) = waiting.as_mut() {
                w.remove(topic);
                if w.is_empty() {
                    break;
                }
            }
        }
    }
    let mut choice = CameraChoice::default();
    let mut by_base: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (topic, c) in &found {
        // Named with `--topic` (or a colour camera) but not decodable at all: said once,
        // here, not frame by frame.
        let by_default = globs.is_empty() && !c.content.labelled_by_default();
        if let Some(reason) = c.undecodable.as_ref().filter(|_| !by_default) {
            choice.skipped.push(SkippedTopic {
                topic: topic.clone(),
                reason: reason.clone(),
            });
            continue;
        }
        if by_default {
            let what = if c.what.is_empty() {
                String::new()
            } else {
                format!(" ({})", c.what)
            };
            choice.skipped.push(SkippedTopic {
                topic: topic.clone(),
                reason: format!(
                    "{}{what}: the models label colour cameras; name it with `--topic` to label it anyway",
                    c.content.describe()
                ),
            });
            continue;
        }
        by_base
            .entry(label_base(topic).to_string())
            .or_default()
            .push(topic.clone());
    }
    for (base, topics) in by_base {
        let [first, rest @ ..] = topics.as_slice() else {
            continue;
        };
        if rest.is_empty() {
            choice.labelled.insert(first.clone());
            continue;
        }
        let raw: Vec<&String> = topics
            .iter()
            .filter(|t| found.get(*t).is_some_and(|c| c.kind == ImageKind::Raw))
            .collect();
        let [keep] = raw.as_slice() else {
            let second = rest.first().cloned().unwrap_or_default();
            return Err(PseudolabelError::LabelTopicClash {
                first: first.clone(),
                second,
                base,
            });
        };
        for t in &topics {
            if t != *keep {
                choice.skipped.push(SkippedTopic {
                    topic: t.clone(),
                    reason: format!(
                        "the same camera as `{keep}`, which is labelled (raw: no compression loss)"
                    ),
                });
            }
        }
        choice.labelled.insert((*keep).clone());
    }
    Ok(choice)
}
