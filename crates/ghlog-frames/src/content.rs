//! What an image topic shows, from its first frame: a colour camera (what the source models
//! were trained on, labelled by default), or a single-channel one (infrared, greyscale), or a
//! depth camera, which no colour model can label.
//!
//! Decided from the raw encoding (`rgb8`, `16UC1`, ...), or for a compressed frame from the
//! `format` of image_transport (`rgb8; jpeg compressed bgr8`, `16UC1; compressedDepth png`),
//! else from the compressed file's own colour type. A frame that cannot be read counts as
//! colour: its topic is labelled and the frame's own error is reported where it is decoded.

use ghlog_mcap::image_msg::{ImageMessage, ImagePayload};

use crate::compressed::{sniff_compressed, CompressedFormat};
use crate::encoding::Encoding;

pub use crate::encoding::Content;

/// What a raw encoding holds ([`Encoding`]'s table; an encoding it does not know is
/// [`Content::Other`]).
pub fn encoding_content(encoding: &str) -> Content {
    Encoding::parse(encoding).map_or(Content::Other, |e| e.content)
}

/// What an image message holds (see the module's rules).
pub fn content(msg: &ImageMessage<'_>) -> Content {
    if crate::video_codec(&msg.payload).is_some() {
        return Content::Colour;
    }
    match &msg.payload {
        ImagePayload::Raw(raw) => encoding_content(&raw.encoding),
        ImagePayload::Video { .. } => Content::Colour,
        ImagePayload::Compressed { format, data } => {
            if format.to_ascii_lowercase().contains("compresseddepth") {
                return Content::Depth;
            }
            // image_transport: `<encoding of the original>; <codec> compressed <encoding>`.
            if let Some((original, _)) = format.split_once(';') {
                let c = encoding_content(original);
                if c != Content::Other {
                    return c;
                }
            }
            compressed_content(data)
        }
    }
}

/// A compressed file's content from its header (colour when the header cannot be read).
fn compressed_content(data: &[u8]) -> Content {
    use image::ImageDecoder as _;
    let format = match sniff_compressed(data) {
        Some(CompressedFormat::Jpeg) => image::ImageFormat::Jpeg,
        Some(CompressedFormat::Png) => image::ImageFormat::Png,
        Some(CompressedFormat::Webp) => image::ImageFormat::WebP,
        None => return Content::Colour,
    };
    let reader = image::ImageReader::with_format(std::io::Cursor::new(data), format);
    match reader.into_decoder().map(|d| d.color_type()) {
        Ok(image::ColorType::L8 | image::ColorType::L16 | image::ColorType::La8) => Content::Mono,
        Ok(image::ColorType::La16) => Content::Mono,
        _ => Content::Colour,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ghlog_mcap::image_msg::{RawImage, Stamp};
    use std::borrow::Cow;

    fn compressed(format: &str, data: Vec<u8>) -> ImageMessage<'static> {
        ImageMessage {
            stamp: Stamp { sec: 0, nsec: 0 },
            frame_id: Cow::Borrowed(""),
            payload: ImagePayload::Compressed {
                format: Cow::Owned(format.into()),
                data: Cow::Owned(data),
            },
        }
    }

    fn png(color: image::ExtendedColorType) -> Vec<u8> {
        let channels = match color {
            image::ExtendedColorType::L8 => 1,
            _ => 3,
        };
        let mut out = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut out),
            &vec![7u8; 4 * channels],
            2,
            2,
            color,
        )
        .unwrap();
        out
    }

    #[test]
    fn raw_encodings_are_colour_mono_or_depth() {
        for e in ["rgb8", "bgr8", "BGRA8", "8UC3", "bayer_rggb8", "yuv422"] {
            assert_eq!(encoding_content(e), Content::Colour, "{e}");
        }
        for e in ["mono8", "mono16", "8UC1"] {
            assert_eq!(encoding_content(e), Content::Mono, "{e}");
        }
        for e in ["16UC1", "32FC1"] {
            assert_eq!(encoding_content(e), Content::Depth, "{e}");
        }
        assert_eq!(encoding_content("32FC3"), Content::Other);
        let raw = ImageMessage {
            stamp: Stamp { sec: 0, nsec: 0 },
            frame_id: Cow::Borrowed(""),
            payload: ImagePayload::Raw(RawImage {
                width: 1,
                height: 1,
                encoding: Cow::Borrowed("16UC1"),
                is_bigendian: false,
                step: 2,
                data: Cow::Borrowed(&[0, 0]),
            }),
        };
        assert_eq!(content(&raw), Content::Depth);
    }

    #[test]
    fn compressed_frames_by_their_format_or_their_header() {
        let grey = png(image::ExtendedColorType::L8);
        let colour = png(image::ExtendedColorType::Rgb8);
        assert_eq!(content(&compressed("png", grey.clone())), Content::Mono);
        assert_eq!(content(&compressed("png", colour.clone())), Content::Colour);
        // image_transport's format names the original encoding.
        assert_eq!(
            content(&compressed("rgb8; png compressed rgb8", grey.clone())),
            Content::Colour
        );
        assert_eq!(
            content(&compressed("mono8; jpeg compressed mono8", colour.clone())),
            Content::Mono
        );
        assert_eq!(
            content(&compressed("16UC1; compressedDepth png", grey)),
            Content::Depth
        );
        // Unreadable: colour, so the frame's own error is reported where it is decoded.
        assert_eq!(content(&compressed("jpeg", vec![1, 2, 3])), Content::Colour);
        assert_eq!(content(&compressed("", colour)), Content::Colour);
    }
}
