//! Pixels out of image messages: raw encodings converted without loss (BGR reordered to RGB,
//! 16-bit kept 16-bit), compressed payloads recognised by their magic bytes.

use image::{DynamicImage, ImageBuffer, Luma, Rgb, Rgba};

use crate::image_msg::{bytes_per_pixel, ImagePayload, RawImage};
use crate::DecodeError;

/// The raw encodings ghlog converts, for error messages and `info`.
pub const SUPPORTED_RAW_ENCODINGS: &[&str] = &[
    "rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC1", "8UC3", "8UC4", "mono16", "16UC1",
];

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

/// The default frame size limit: 64 million pixels (a 9248x6936 photo; the largest machine
/// vision cameras are below it).
pub const DEFAULT_MAX_PIXELS: u64 = 64_000_000;

static MAX_PIXELS: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(DEFAULT_MAX_PIXELS);

/// Sets the largest frame (in pixels) any decoder of this process accepts (`--max-pixels`).
pub fn set_max_pixels(limit: u64) {
    MAX_PIXELS.store(limit.max(1), std::sync::atomic::Ordering::Relaxed);
}

/// The largest frame any decoder accepts, in pixels.
pub fn max_pixels() -> u64 {
    MAX_PIXELS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Refuses an image of no pixels, or of more than [`max_pixels`]: checked from a header before
/// anything is allocated, so a small file that claims a huge image (a decompression bomb)
/// costs nothing.
pub fn check_size(width: u32, height: u32) -> Result<(), DecodeError> {
    if width == 0 || height == 0 {
        return Err(DecodeError::Empty { width, height });
    }
    let limit = max_pixels();
    if u64::from(width) * u64::from(height) > limit {
        return Err(DecodeError::TooLarge {
            width,
            height,
            limit,
        });
    }
    Ok(())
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

/// Decodes an image message's payload, raw or compressed, to pixels.
pub fn decode_payload(payload: &ImagePayload<'_>) -> Result<DynamicImage, DecodeError> {
    match payload {
        ImagePayload::Raw(raw) => decode_raw(raw),
        ImagePayload::Compressed { data, format } => decode_compressed(data, format),
    }
}

/// Decodes a compressed payload to pixels.
pub fn decode_compressed(data: &[u8], format: &str) -> Result<DynamicImage, DecodeError> {
    let data = image_file(data, format);
    let kind = sniff_compressed(data).ok_or_else(|| unknown_compressed(data, format))?;
    let (width, height) = compressed_dimensions(data, format)?;
    check_size(width, height)?;
    let mut reader =
        image::ImageReader::with_format(std::io::Cursor::new(data), kind.image_format());
    // Frames from outside: the decoder's allocation capped too (16-bit RGBA at the limit).
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(max_pixels().saturating_mul(8));
    reader.limits(limits);
    reader.decode().map_err(codec_error)
}

/// Converts raw pixels to an image without loss. BGR(A) is reordered to RGB(A); `8UC3` and
/// `8UC4` carry no colour order and are kept as they are; 16-bit stays 16-bit, honouring
/// `is_bigendian`. Row padding beyond `width` pixels is dropped.
pub fn decode_raw(raw: &RawImage<'_>) -> Result<DynamicImage, DecodeError> {
    check_size(raw.width, raw.height)?;
    raw.check_layout()?;
    let bpp = bytes_per_pixel(&raw.encoding).ok_or_else(|| DecodeError::UnsupportedEncoding {
        encoding: raw.encoding.to_string(),
    })?;
    let (w, h) = (raw.width as usize, raw.height as usize);
    let row = w * bpp;
    let step = raw.step as usize;
    let mut packed = Vec::with_capacity(row * h);
    for y in 0..h {
        // `decode_image` checked that `step * height` bytes are there and `step >= row`.
        let line = raw
            .data
            .get(y * step..y * step + row)
            .ok_or_else(|| DecodeError::Codec(format!("row {y} is past the image data")))?;
        packed.extend_from_slice(line);
    }
    let too_big = || DecodeError::Codec("image dimensions overflow".into());
    let image = match &*raw.encoding {
        "rgb8" | "8UC3" => DynamicImage::ImageRgb8(
            ImageBuffer::<Rgb<u8>, _>::from_raw(raw.width, raw.height, packed)
                .ok_or_else(too_big)?,
        ),
        "bgr8" => {
            for px in packed.chunks_exact_mut(3) {
                px.swap(0, 2);
            }
            DynamicImage::ImageRgb8(
                ImageBuffer::<Rgb<u8>, _>::from_raw(raw.width, raw.height, packed)
                    .ok_or_else(too_big)?,
            )
        }
        "rgba8" | "8UC4" => DynamicImage::ImageRgba8(
            ImageBuffer::<Rgba<u8>, _>::from_raw(raw.width, raw.height, packed)
                .ok_or_else(too_big)?,
        ),
        "bgra8" => {
            for px in packed.chunks_exact_mut(4) {
                px.swap(0, 2);
            }
            DynamicImage::ImageRgba8(
                ImageBuffer::<Rgba<u8>, _>::from_raw(raw.width, raw.height, packed)
                    .ok_or_else(too_big)?,
            )
        }
        "mono8" | "8UC1" => DynamicImage::ImageLuma8(
            ImageBuffer::<Luma<u8>, _>::from_raw(raw.width, raw.height, packed)
                .ok_or_else(too_big)?,
        ),
        _ => {
            // mono16 / 16UC1
            let values: Vec<u16> = packed
                .chunks_exact(2)
                .map(|b| {
                    // `chunks_exact(2)`: always two bytes.
                    let pair: [u8; 2] = b.try_into().unwrap_or_default();
                    if raw.is_bigendian {
                        u16::from_be_bytes(pair)
                    } else {
                        u16::from_le_bytes(pair)
                    }
                })
                .collect();
            DynamicImage::ImageLuma16(
                ImageBuffer::<Luma<u16>, _>::from_raw(raw.width, raw.height, values)
                    .ok_or_else(too_big)?,
            )
        }
    };
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;

    fn raw<'a>(
        encoding: &'a str,
        w: u32,
        h: u32,
        step: u32,
        data: &'a [u8],
        be: bool,
    ) -> RawImage<'a> {
        RawImage {
            width: w,
            height: h,
            encoding: Cow::Borrowed(encoding),
            is_bigendian: be,
            step,
            data: Cow::Borrowed(data),
        }
    }

    #[test]
    fn bgr8_with_row_padding_becomes_rgb() {
        // 2x2, step 8 (2 bytes padding per row)
        let data = [
            1, 2, 3, 4, 5, 6, 0xee, 0xee, 7, 8, 9, 10, 11, 12, 0xee, 0xee,
        ];
        let img = decode_raw(&raw("bgr8", 2, 2, 8, &data, false)).unwrap();
        assert_eq!(
            img.to_rgb8().into_raw(),
            vec![3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]
        );
    }

    #[test]
    fn bgra8_swaps_red_and_blue_only() {
        let data = [10, 20, 30, 40];
        let img = decode_raw(&raw("bgra8", 1, 1, 4, &data, false)).unwrap();
        assert_eq!(img.as_rgba8().unwrap().as_raw(), &vec![30, 20, 10, 40]);
    }

    #[test]
    fn mono16_honours_endianness() {
        let data = [0x01, 0x02, 0x03, 0x04];
        let le = decode_raw(&raw("mono16", 2, 1, 4, &data, false)).unwrap();
        assert_eq!(le.as_luma16().unwrap().as_raw(), &vec![0x0201, 0x0403]);
        let be = decode_raw(&raw("16UC1", 2, 1, 4, &data, true)).unwrap();
        assert_eq!(be.as_luma16().unwrap().as_raw(), &vec![0x0102, 0x0304]);
    }

    #[test]
    fn unknown_encoding_is_named() {
        let err = decode_raw(&raw("bayer_rggb8", 1, 1, 1, &[0], false)).unwrap_err();
        assert!(err.to_string().contains("bayer_rggb8"), "{err}");
    }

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
        let err = decode_compressed(b"GIF89a", "gif").unwrap_err();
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
        assert_eq!(decode_compressed(&png, "png").unwrap(), img);
    }
}
