//! Compressed image payloads (JPEG, PNG, WebP, and `compressedDepth`'s PNG) recognised by
//! their magic bytes and decoded, within the frame size limit.

use image::DynamicImage;

use ghlog_mcap::limits::Limits;
use ghlog_mcap::DecodeError;

/// A compressed payload's file type, from its magic bytes (the `format` string of messages is
/// free text and often wrong, e.g. `rgb8; jpeg compressed bgr8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CompressedFormat {
    /// JPEG (FF D8 FF).
    Jpeg,
    /// PNG (89 'PNG').
    Png,
    /// WebP (RIFF....WEBP).
    Webp,
}

impl CompressedFormat {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            CompressedFormat::Jpeg => "jpg",
            CompressedFormat::Png => "png",
            CompressedFormat::Webp => "webp",
        }
    }

    fn image_format(self) -> image::ImageFormat {
        match self {
            CompressedFormat::Jpeg => image::ImageFormat::Jpeg,
            CompressedFormat::Png => image::ImageFormat::Png,
            CompressedFormat::Webp => image::ImageFormat::WebP,
        }
    }
}

/// Recognises JPEG, PNG and WebP payloads.
pub fn sniff_compressed(data: &[u8]) -> Option<CompressedFormat> {
    if data.starts_with(&[0xff, 0xd8, 0xff]) {
        Some(CompressedFormat::Jpeg)
    } else if data.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some(CompressedFormat::Png)
    } else if data.starts_with(b"RIFF") && data.get(8..12) == Some(b"WEBP".as_slice()) {
        Some(CompressedFormat::Webp)
    } else {
        None
    }
}

fn codec_error(e: image::ImageError) -> DecodeError {
    DecodeError::Codec(
        e.to_string()
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" "),
    )
}

fn unknown_compressed(data: &[u8], format: &str) -> DecodeError {
    let head: Vec<String> = data.iter().take(8).map(|b| format!("{b:02x}")).collect();
    DecodeError::UnsupportedCompressed {
        format: format.to_string(),
        magic: head.join(" "),
    }
}

/// The image file of a compressed payload: the payload, or for `compressedDepth`
/// (`16UC1; compressedDepth png`) the PNG after its 12-byte configuration header.
fn image_file<'d>(data: &'d [u8], format: &str) -> &'d [u8] {
    const DEPTH_HEADER: usize = 12;
    if sniff_compressed(data).is_some() {
        return data;
    }
    match data.get(DEPTH_HEADER..) {
        Some(png)
            if sniff_compressed(png) == Some(CompressedFormat::Png)
                && format.to_ascii_lowercase().contains("compresseddepth") =>
        {
            png
        }
        _ => data,
    }
}

/// Width and height of a compressed payload, read from its header only.
pub fn compressed_dimensions(data: &[u8], format: &str) -> Result<(u32, u32), DecodeError> {
    let data = image_file(data, format);
    let kind = sniff_compressed(data).ok_or_else(|| unknown_compressed(data, format))?;
    image::ImageReader::with_format(std::io::Cursor::new(data), kind.image_format())
        .into_dimensions()
        .map_err(codec_error)
}

/// Decodes a compressed payload to pixels.
pub fn decode_compressed(
    data: &[u8],
    format: &str,
    limits: Limits,
) -> Result<DynamicImage, DecodeError> {
    let data = image_file(data, format);
    let kind = sniff_compressed(data).ok_or_else(|| unknown_compressed(data, format))?;
    let (width, height) = compressed_dimensions(data, format)?;
    limits.check_size(width, height)?;
    let mut reader =
        image::ImageReader::with_format(std::io::Cursor::new(data), kind.image_format());
    // Frames from outside: the decoder's allocation capped too (16-bit RGBA at the limit).
    let mut alloc = image::Limits::default();
    alloc.max_alloc = Some(limits.max_pixels.saturating_mul(8));
    reader.limits(alloc);
    reader.decode().map_err(codec_error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{ImageBuffer, Rgb};

    #[test]
    fn sniffing_ignores_the_format_string() {
        assert_eq!(
            sniff_compressed(&[0xff, 0xd8, 0xff, 0xe0]),
            Some(CompressedFormat::Jpeg)
        );
        assert_eq!(
            sniff_compressed(b"RIFF\0\0\0\0WEBPVP8 "),
            Some(CompressedFormat::Webp)
        );
        assert_eq!(sniff_compressed(b"GIF89a"), None);
        let err = decode_compressed(b"GIF89a", "gif", Limits::default()).unwrap_err();
        assert!(err.to_string().contains("47 49 46"), "{err}");
    }

    #[test]
    fn png_payload_decodes_to_its_pixels() {
        let img = DynamicImage::ImageRgb8(ImageBuffer::from_fn(3, 2, |x, y| {
            Rgb([x as u8, y as u8, 7])
        }));
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        assert_eq!(compressed_dimensions(&png, "png").unwrap(), (3, 2));
        assert_eq!(
            decode_compressed(&png, "png", Limits::default()).unwrap(),
            img
        );
    }
}
