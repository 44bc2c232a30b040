//! ghlog's frame layer: the one place where a message of a log becomes pixels, for every
//! command. Raw encodings ([`encoding`]: one table of every ROS and Foxglove encoding, converted
//! in [`raw`] as `cv_bridge` does), compressed files ([`compressed`]), and what a camera topic
//! shows ([`content`]).
//!
//! ```
//! use ghlog_frames::decode_payload;
//! use ghlog_mcap::image_msg::{ImagePayload, RawImage};
//! use std::borrow::Cow;
//!
//! // A 2x2 RGGB mosaic of one grey level demosaics to that grey.
//! let payload = ImagePayload::Raw(RawImage {
//!     width: 2, height: 2, encoding: Cow::Borrowed("bayer_rggb8"),
//!     is_bigendian: false, step: 2, data: Cow::Borrowed(&[9, 9, 9, 9]),
//! });
//! assert_eq!(decode_payload(&payload).unwrap().to_rgb8().into_raw(), vec![9; 12]);
//! ```
#![deny(missing_docs)]

pub mod compressed;
pub mod content;
pub mod encoding;
#[cfg(feature = "video")]
mod h264;
pub mod labelled;
pub mod raw;
pub mod seek;
pub mod stream;
pub mod video;

use image::DynamicImage;

use ghlog_mcap::image_msg::ImagePayload;
use ghlog_mcap::DecodeError;

/// Decodes an image message's payload, raw or compressed, to pixels. A video access unit
/// cannot be decoded on its own: it needs its topic's decoder ([`stream::FrameStream`]).
pub fn decode_payload(payload: &ImagePayload<'_>) -> Result<DynamicImage, DecodeError> {
    if let Some(codec) = video_codec(payload) {
        return Err(DecodeError::Video(format!(
            "a {} access unit is decoded with the frames of its topic before it",
            codec.map_or("video", |c| c.as_str())
        )));
    }
    match payload {
        ImagePayload::Raw(raw) => raw::decode_raw(raw),
        ImagePayload::Compressed { data, format } | ImagePayload::Video { format, data } => {
            compressed::decode_compressed(data, format)
        }
    }
}

/// Whether a payload is a video access unit: `Some` for a `CompressedVideo` message (with its
/// codec, `None` inside when its `format` names none ghlog knows) and for a `CompressedImage`
/// whose `format` names a video codec (`h264`, `h265`).
pub fn video_codec(payload: &ImagePayload<'_>) -> Option<Option<video::VideoCodec>> {
    match payload {
        ImagePayload::Video { format, .. } => Some(video::VideoCodec::from_format(format)),
        ImagePayload::Compressed { format, .. } => video::VideoCodec::from_format(format).map(Some),
        ImagePayload::Raw(_) => None,
    }
}
