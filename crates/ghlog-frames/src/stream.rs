//! The frames of the messages of a log, in log order: what every command that reads frames in
//! order asks. An image message gives its frame at once; a video message goes to its topic's
//! decoder, and its frame (or the reason it has none) comes back when the decoder gives it,
//! with the caller's tag of that message, so a frame is never paired with another message.
//!
//! A video message the caller wants no frame of (its selection leaves it out) is
//! [`FrameStream::skip`]ped: it is held, not decoded, until a wanted message needs it as a
//! reference, and dropped at its topic's next keyframe. So a start late in a log decodes from
//! the keyframe before it, and damage in frames nobody wants is never decoded, nor warned about.
//! An open keyframe (an H.265 CRA) drops nothing until its leading pictures have passed, since
//! they refer to the pictures before it; the decoder then starts anew at it.

use std::collections::HashMap;

use image::DynamicImage;

use ghlog_mcap::image_msg::ImagePayload;
use ghlog_mcap::DecodeError;

use crate::Limits;

use crate::video::{VideoCodec, VideoDecoder, VideoEvent};

/// A frame, or why a message gave none, with the caller's tag of the message.
#[derive(Debug)]
pub enum FrameEvent<T> {
    /// The message's pixels.
    Frame {
        /// The caller's tag of the message.
        tag: T,
        /// Pixels.
        image: DynamicImage,
    },
    /// A video message before its topic's first keyframe (one note a topic is enough).
    BeforeKeyframe {
        /// The caller's tag of the message.
        tag: T,
    },
    /// A message that gave no frame.
    Skipped {
        /// The caller's tag of the message.
        tag: T,
        /// Why.
        reason: DecodeError,
    },
}

/// The most bytes of skipped messages held for a topic since its last keyframe: beyond it they
/// are decoded (without converting their frames), so memory stays bounded whatever the
/// keyframe interval.
const HELD_BYTES: usize = 64 << 20;

/// The skipped messages of a topic since its last keyframe, not yet decoded.
#[derive(Default)]
struct Held {
    units: Vec<(VideoCodec, Vec<u8>)>,
    bytes: usize,
    /// Where in `units` an open keyframe (an H.265 CRA) is whose leading pictures may still
    /// come: they refer to the units before it, which are kept until a unit ends them.
    open_at: Option<usize>,
    /// Messages before the first held one were dropped: the decoder starts anew at it.
    restart: bool,
}

/// The decoders of the video topics of one read, and the tags of the messages in them.
pub struct FrameStream<T> {
    decoders: HashMap<String, Result<VideoDecoder, String>>,
    held: HashMap<String, Held>,
    tags: HashMap<i64, T>,
    next_id: i64,
    threads: usize,
    limits: Limits,
}

impl<T> std::fmt::Debug for FrameStream<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameStream")
            .field("topics", &self.decoders.len())
            .finish_non_exhaustive()
    }
}

impl<T> FrameStream<T> {
    /// A stream whose video decoders use up to `threads` threads each (0: FFmpeg chooses) and
    /// refuse frames larger than `limits` allow, as the image decoders do.
    pub fn new(threads: usize, limits: Limits) -> Self {
        FrameStream {
            decoders: HashMap::new(),
            held: HashMap::new(),
            tags: HashMap::new(),
            next_id: 0,
            threads,
            limits,
        }
    }

    /// The next message of `topic` (every message of a video topic, in log order).
    pub fn push(&mut self, topic: &str, tag: T, payload: &ImagePayload<'_>) -> Vec<FrameEvent<T>> {
        let Some((codec, data)) = crate::video_unit(payload) else {
            return vec![match crate::decode_payload(payload, self.limits) {
                Ok(image) => FrameEvent::Frame { tag, image },
                Err(reason) => FrameEvent::Skipped { tag, reason },
            }];
        };
        let Some(codec) = codec else {
            let format = payload_format(payload);
            return vec![FrameEvent::Skipped {
                tag,
                reason: DecodeError::Video(format!(
                    "video format `{format}` is none of h264, h265, av1, vp9"
                )),
            }];
        };
        // The skipped messages this one may refer to, decoded first (their frames unconverted).
        let mut events = self.decode_held(topic);
        let id = self.next_id;
        self.next_id += 1;
        match self.decoder(topic, codec) {
            Ok(decoder) => {
                events.extend(decoder.push(id, data, true));
                self.tags.insert(id, tag);
            }
            Err(reason) => {
                let mut out = self.resolve(events);
                out.push(FrameEvent::Skipped {
                    tag,
                    reason: DecodeError::Video(reason),
                });
                return out;
            }
        }
        self.resolve(events)
    }

    /// The next message of `topic` when the caller wants no frame of it: held until a later
    /// [`FrameStream::push`] of the topic needs it (dropped at the topic's next keyframe, decoded
    /// without a frame once the held messages pass `HELD_BYTES`, 64 MiB). An image message needs
    /// nothing. Returns the frames of earlier messages that decoding it gave.
    pub fn skip(&mut self, topic: &str, payload: &ImagePayload<'_>) -> Vec<FrameEvent<T>> {
        let Some((Some(codec), data)) = crate::video_unit(payload) else {
            return Vec::new();
        };
        let held = self.held.entry(topic.to_string()).or_default();
        // An open keyframe's leading pictures have passed: what came before it is needed no
        // more, and the decoder starts at it.
        if let Some(at) = held.open_at.filter(|_| codec.ends_leading(data)) {
            held.units.drain(..at);
            held.bytes = held.units.iter().map(|(_, u)| u.len()).sum();
            held.restart |= at > 0;
            held.open_at = None;
        }
        if codec.is_open_keyframe(data) {
            held.open_at = Some(held.units.len());
        } else if codec.is_keyframe(data) {
            *held = Held::default();
        }
        held.bytes += data.len();
        held.units.push((codec, data.to_vec()));
        if held.bytes <= HELD_BYTES {
            return Vec::new();
        }
        let events = self.decode_held(topic);
        self.resolve(events)
    }

    /// Decodes the messages held for `topic`, converting none of their frames.
    fn decode_held(&mut self, topic: &str) -> Vec<VideoEvent> {
        let mut events = Vec::new();
        let held = self.held.remove(topic).unwrap_or_default();
        if held.restart {
            if let Some(Ok(decoder)) = self.decoders.get_mut(topic) {
                events.extend(decoder.restart());
            }
        }
        for (codec, unit) in held.units {
            let id = self.next_id;
            self.next_id += 1;
            if let Ok(decoder) = self.decoder(topic, codec) {
                events.extend(decoder.push(id, &unit, false));
            }
        }
        events
    }

    /// The decoder of `topic`, made for `codec` at its first message; why there is none, or
    /// why `codec` is not its codec.
    fn decoder(&mut self, topic: &str, codec: VideoCodec) -> Result<&mut VideoDecoder, String> {
        let (threads, limits) = (self.threads, self.limits);
        let decoder = self.decoders.entry(topic.to_string()).or_insert_with(|| {
            VideoDecoder::new(codec, threads, limits).map_err(|e| e.to_string())
        });
        if let Ok(d) = decoder {
            if d.codec() != codec {
                return Err(format!(
                    "the topic changed codec from {} to {} mid-stream",
                    d.codec().as_str(),
                    codec.as_str()
                ));
            }
        }
        decoder.as_mut().map_err(|e| e.clone())
    }

    /// Messages given to [`FrameStream::push`] whose frames (or why they have none) have not
    /// come back yet.
    pub fn pending(&self) -> usize {
        self.tags.len()
    }

    /// The frames the decoders still hold, at the end of the read.
    pub fn finish(&mut self) -> Vec<FrameEvent<T>> {
        // Skipped messages no wanted one came after: never decoded.
        self.held.clear();
        let mut events = Vec::new();
        let mut topics: Vec<String> = self.decoders.keys().cloned().collect();
        topics.sort();
        for topic in topics {
            if let Some(Ok(d)) = self.decoders.get_mut(&topic) {
                events.extend(d.finish());
            }
        }
        self.resolve(events)
    }

    /// The events with their tags; a skipped message's id has none, and its events are dropped.
    fn resolve(&mut self, events: Vec<VideoEvent>) -> Vec<FrameEvent<T>> {
        events
            .into_iter()
            .filter_map(|e| {
                Some(match e {
                    VideoEvent::Frame { id, image } => FrameEvent::Frame {
                        tag: self.tags.remove(&id)?,
                        image: DynamicImage::ImageRgb8(image),
                    },
                    VideoEvent::BeforeKeyframe { id } => FrameEvent::BeforeKeyframe {
                        tag: self.tags.remove(&id)?,
                    },
                    VideoEvent::Damaged { id, reason } => FrameEvent::Skipped {
                        tag: self.tags.remove(&id)?,
                        reason: DecodeError::Video(reason),
                    },
                })
            })
            .collect()
    }
}

fn payload_format<'p>(payload: &'p ImagePayload<'_>) -> &'p str {
    match payload {
        ImagePayload::Video { format, .. } | ImagePayload::Compressed { format, .. } => format,
        ImagePayload::Raw(raw) => &raw.encoding,
    }
}
