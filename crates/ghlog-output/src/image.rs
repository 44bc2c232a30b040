//! Image files and image bytes: PNG of an `image` buffer, of 8-bit grey or RGB pixels, and RGB
//! JPEG, the encoders every command that writes a frame, a mask or a chart uses.

use std::path::Path;

use crate::file::write_file_in_dir;
use crate::OutputError;

/// `img` as PNG bytes (the `image` crate's encoder, its default compression).
pub fn png_bytes(img: &image::DynamicImage) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    Ok(bytes)
}

/// Writes `img` as a PNG file atomically, as [`crate::write_file`] does, creating its directory: the
/// one way ghlog writes mask, frame and chart images.
pub fn write_png(
    dest: &Path,
    img: &image::DynamicImage,
    overwrite: bool,
) -> Result<(), OutputError> {
    let bytes = png_bytes(img).map_err(|e| OutputError::io(dest, std::io::Error::other(e)))?;
    write_file_in_dir(dest, &bytes, overwrite)
}

/// 8-bit pixels, `channels` of them a pixel (1 grey, 3 RGB), as PNG bytes with fast
/// compression: how ghlog writes label images and colour views into logs. `None` when `data`
/// does not hold `width * height * channels` values.
pub fn pixels_png_bytes(width: u32, height: u32, channels: u8, data: &[u8]) -> Option<Vec<u8>> {
    let color = match channels {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        _ => return None,
    };
    if data.len() as u64 != u64::from(width) * u64::from(height) * u64::from(channels) {
        return None;
    }
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().ok()?;
    w.write_image_data(data).ok()?;
    w.finish().ok()?;
    Some(bytes)
}

/// RGB pixels as JPEG bytes at `quality` (1-100). `None` when `rgb` does not hold
/// `width * height * 3` values.
pub fn rgb_jpeg_bytes(width: u32, height: u32, rgb: &[u8], quality: u8) -> Option<Vec<u8>> {
    if rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return None;
    }
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(rgb, width, height, image::ExtendedColorType::Rgb8)
        .ok()?;
    Some(bytes)
}
