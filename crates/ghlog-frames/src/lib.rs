//! ghlog's frame layer: the one place where a message of a log becomes pixels, for every
//! command. Raw encodings ([`encoding`]: one table of every ROS and Foxglove encoding, converted
//! in [`raw`] as `cv_bridge` does), compressed files ([`compressed`]), and what a camera topic
//! shows ([`content`]).
//!
//! ```
//! use ghlog_frames::{decode_payload, Limits};
//! use ghlog_mcap::image_msg::{ImagePayload, RawImage};
//! use std::borrow::Cow;
//!
//! // A 2x2 RGGB mosaic of one grey level demosaics to that grey.
//! let payload = ImagePayload::Raw(RawImage {
//!     width: 2, height: 2, encoding: Cow::Borrowed("bayer_rggb8"),
//!     is_bigendian: false, step: 2, data: Cow::Borrowed(&[9, 9, 9, 9]),
//! });
//! assert_eq!(decode_payload(&payload, Limits::default()).unwrap().to_rgb8().into_raw(), vec![9; 12]);
//! ```
#![deny(missing_docs)]

mod annexb;
#[cfg(feature = "video")]
mod av1;
#[cfg(feature = "video")]
mod bits;
pub mod compressed;
pub mod content;
pub mod encoding;
#[cfg(feature = "video")]
mod h264;
#[cfg(feature = "video")]
mod h265;
pub mod labelled;
mod obu;
pub mod raw;
pub mod seek;
pub mod stream;
pub mod video;

use image::DynamicImage;

use ghlog_mcap::image_msg::ImagePayload;
pub use ghlog_mcap::limits::Limits;
use ghlog_mcap::DecodeError;

/// Decodes an image message's payload, raw or compressed, to pixels. A video access unit
/// cannot be decoded on its own: it needs its topic's decoder ([`stream::FrameStream`]).
pub fn decode_payload(
    payload: &ImagePayload<'_>,
    limits: Limits,
) -> Result<DynamicImage, DecodeError> {
    if let Some(codec) = video_codec(payload) {
        return Err(DecodeError::Video(format!(
            "a {} access unit is decoded with the frames of its topic before it",
            codec.map_or("video", |c| c.as_str())
        )));
    }
    match payload {
        ImagePayload::Raw(raw) => raw::decode_raw(raw, limits),
        ImagePayload::Compressed { data, format } | ImagePayload::Video { format, data } => {
            compressed::decode_compressed(data, format, limits)
        }
    }
}

/// Whether a payload is a video access unit: `Some` for a `CompressedVideo` message (with its
/// codec, `None` inside when its `format` names none ghlog knows) and for a `CompressedImage`
/// whose `format` names a video codec (`h264`, `h265`).
pub fn video_codec(payload: &ImagePayload<'_>) -> Option<Option<video::VideoCodec>> {
    video_unit(payload).map(|(codec, _)| codec)
}

/// A video payload's codec (as [`video_codec`]) and its access unit.
pub fn video_unit<'p>(
    payload: &'p ImagePayload<'_>,
) -> Option<(Option<video::VideoCodec>, &'p [u8])> {
    match payload {
        ImagePayload::Video { format, data } => {
            Some((video::VideoCodec::from_format(format), data))
        }
        ImagePayload::Compressed { format, data } => {
            video::VideoCodec::from_format(format).map(|c| (Some(c), data.as_ref()))
        }
        ImagePayload::Raw(_) => None,
    }
}

/// A message of an image channel decoded when it is a video access unit (its topic then goes
/// through its decoder, every message in log order); `None` for an image message or one that
/// does not decode (its own error is reported where it is decoded as an image).
pub fn video_message(
    schema: ghlog_mcap::image_msg::ImageSchema,
    data: &[u8],
) -> Option<ghlog_mcap::image_msg::ImageMessage<'_>> {
    if schema.kind == ghlog_mcap::image_msg::ImageKind::Raw {
        return None;
    }
    ghlog_mcap::image_msg::decode_image(schema, data)
        .ok()
        .filter(|m| video_codec(&m.payload).is_some())
}
