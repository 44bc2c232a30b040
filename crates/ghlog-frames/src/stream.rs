//! The frames of the messages of a log, in log order: what every command that reads frames in
//! order asks. An image message gives its frame at once; a video message goes to its topic's
//! decoder, and its frame (or the reason it has none) comes back when the decoder gives it,
//! with the caller's tag of that message, so a frame is never paired with another message.

use std::collections::HashMap;

use image::DynamicImage;

use ghlog_mcap::image_msg::ImagePayload;
use ghlog_mcap::DecodeError;

use crate::Limits;

use crate::video::{VideoDecoder, VideoEvent};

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

/// The decoders of the video topics of one read, and the tags of the messages in them.
pub struct FrameStream<T> {
    decoders: HashMap<String, Result<VideoDecoder, String>>,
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
        let (threads, limits) = (self.threads, self.limits);
        let decoder = self.decoders.entry(topic.to_string()).or_insert_with(|| {
            VideoDecoder::new(codec, threads, limits).map_err(|e| e.to_string())
        });
        let decoder = match decoder {
            Ok(d) if d.codec() == codec => d,
            Ok(d) => {
                let reason = format!(
                    "the topic changed codec from {} to {} mid-stream",
                    d.codec().as_str(),
                    codec.as_str()
                );
                return vec![FrameEvent::Skipped {
                    tag,
                    reason: DecodeError::Video(reason),
                }];
            }
            Err(e) => {
                return vec![FrameEvent::Skipped {
                    tag,
                    reason: DecodeError::Video(e.clone()),
                }]
            }
        };
        let id = self.next_id;
        self.next_id += 1;
        self.tags.insert(id, tag);
        let events = decoder.push(id, data);
        self.resolve(events)
    }

    /// The frames the decoders still hold, at the end of the read.
    pub fn finish(&mut self) -> Vec<FrameEvent<T>> {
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
