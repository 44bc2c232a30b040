//! Label images as files. ghlog writes class ids as an 8-bit palette PNG, the pixel value the
//! class id (what `ghlog score`, `ghlog train` and VOC/CVAT-style tools read), the palette
//! ([`crate::palette::png_palette`]) only showing it ([`encode`]). It reads PNGs of class ids
//! (8-bit grey, palette indices read as indices not colours, 1/2/4-bit packed) and RGB
//! colour-coded masks through a [`ColorTable`] ([`decode`]).
//!
//! The bytes read come from outside (hand labels, predictions, logs): the size is checked from
//! the header before anything is allocated, and no indexing can panic
//! (`clippy::indexing_slicing`), rows through `bytes_at`.

use std::io::Cursor;
use std::path::Path;

use crate::colors::ColorTable;
use crate::LabelMap;

/// Why a label image cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// Not a decodable PNG.
    #[error("not a readable PNG: {0}")]
    Png(png::DecodingError),
    /// A row shorter than the image's width (the decoder sized it wrong).
    #[error("not a readable PNG: a row of the image is shorter than its width")]
    ShortRow,
    /// An image without pixels.
    #[error("the image is empty ({width}x{height})")]
    Empty {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// An image with more pixels than the limit (read from its header, before decoding).
    #[error("the image is {width}x{height} ({:.1} Mpx), over the limit of {:.1} Mpx (`--max-pixels`)", *.width as f64 * *.height as f64 / 1e6, *.limit as f64 / 1e6)]
    TooLarge {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// The limit in pixels.
        limit: u64,
    },
    /// A colour mask without a colour table.
    #[error("an {0} label image needs a colour table (`--gt-colors`); class-id labels are 8-bit grey or palette PNGs")]
    NeedsColors(&'static str),
    /// A layout that cannot hold class ids.
    #[error("a {color:?} {depth:?}-bit PNG cannot hold class ids (use 8-bit grey, palette or RGB with a colour table)")]
    Unsupported {
        /// The PNG's colour type.
        color: png::ColorType,
        /// Its bit depth.
        depth: png::BitDepth,
    },
}

/// A decoded label image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decoded {
    /// The class ids.
    pub map: LabelMap,
    /// Pixels whose colour is not in the colour table (set to the ignore id).
    pub unknown_colors: u64,
}

/// Refuses an image of no pixels, or of more than `max_pixels`.
pub fn check_size(width: u32, height: u32, max_pixels: u64) -> Result<(), LabelError> {
    if width == 0 || height == 0 {
        return Err(LabelError::Empty { width, height });
    }
    if u64::from(width) * u64::from(height) > max_pixels {
        return Err(LabelError::TooLarge {
            width,
            height,
            limit: max_pixels,
        });
    }
    Ok(())
}

/// `len` bytes of `buf` from `start`: a row of a decoded image, which its decoder sized (an
/// error, never a panic, if it did not).
pub fn bytes_at(buf: &[u8], start: usize, len: usize) -> Result<&[u8], LabelError> {
    start
        .checked_add(len)
        .and_then(|end| buf.get(start..end))
        .ok_or(LabelError::ShortRow)
}

/// The class ids of a label PNG of at most `max_pixels` pixels (8-bit grey or palette, or
/// packed): [`decode`] without a colour table.
pub fn decode_ids(bytes: &[u8], max_pixels: u64) -> Result<LabelMap, LabelError> {
    decode(bytes, None, crate::IGNORE, max_pixels).map(|d| d.map)
}

/// Decodes a label PNG of at most `max_pixels` pixels. Grey and palette images give their
/// values / indices; RGB(A) images go through `colors`, unknown colours becoming `ignore` (and
/// counted).
pub fn decode(
    bytes: &[u8],
    colors: Option<&ColorTable>,
    ignore: u8,
    max_pixels: u64,
) -> Result<Decoded, LabelError> {
    use png::{BitDepth, ColorType};
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(LabelError::Png)?;
    check_size(reader.info().width, reader.info().height, max_pixels)?;
    let size = reader.output_buffer_size().ok_or(LabelError::TooLarge {
        width: reader.info().width,
        height: reader.info().height,
        limit: max_pixels,
    })?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(LabelError::Png)?;
    let (w, h) = (info.width as usize, info.height as usize);
    let line = info.line_size;
    let mut ids = Vec::with_capacity(w * h);
    let mut unknown = 0u64;
    match (info.color_type, info.bit_depth) {
        (ColorType::Grayscale | ColorType::Indexed, BitDepth::Eight) => {
            for y in 0..h {
                ids.extend_from_slice(bytes_at(&buf, y * line, w)?);
            }
        }
        (
            ColorType::Grayscale | ColorType::Indexed,
            depth @ (BitDepth::One | BitDepth::Two | BitDepth::Four),
        ) => {
            let bits = depth as usize;
            let mask = (1u16 << bits) as u8 - 1;
            for y in 0..h {
                let row = bytes_at(&buf, y * line, line)?;
                for x in 0..w {
                    let bit = x * bits;
                    let byte = *row.get(bit / 8).ok_or(LabelError::ShortRow)?;
                    ids.push((byte >> (8 - bits - bit % 8)) & mask);
                }
            }
        }
        (ColorType::GrayscaleAlpha, BitDepth::Eight) => {
            for y in 0..h {
                ids.extend(bytes_at(&buf, y * line, 2 * w)?.iter().step_by(2).copied());
            }
        }
        (ColorType::Rgb | ColorType::Rgba, BitDepth::Eight) => {
            let (name, bpp) = if info.color_type == ColorType::Rgb {
                ("RGB", 3)
            } else {
                ("RGBA", 4)
            };
            let colors = colors.ok_or(LabelError::NeedsColors(name))?;
            for y in 0..h {
                for p in bytes_at(&buf, y * line, bpp * w)?.chunks_exact(bpp) {
                    let rgb: [u8; 3] = p
                        .get(..3)
                        .and_then(|c| c.try_into().ok())
                        .unwrap_or_default();
                    match colors.get(&rgb) {
                        Some(&id) => ids.push(id),
                        None => {
                            unknown += 1;
                            ids.push(ignore);
                        }
                    }
                }
            }
        }
        (color, depth) => return Err(LabelError::Unsupported { color, depth }),
    }
    Ok(Decoded {
        map: LabelMap {
            width: info.width,
            height: info.height,
            ids,
        },
        unknown_colors: unknown,
    })
}

/// `ids` (`width * height` class ids, row-major) as a palette PNG; `None` when `ids` does not
/// hold `width * height` values.
pub fn encode(width: u32, height: u32, ids: &[u8]) -> Option<Vec<u8>> {
    if ids.len() as u64 != u64::from(width) * u64::from(height) {
        return None;
    }
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(crate::palette::png_palette());
    let mut w = enc.write_header().ok()?;
    w.write_image_data(ids).ok()?;
    w.finish().ok()?;
    Some(bytes)
}

/// Writes class ids as a label PNG ([`encode`]) atomically, creating its directory, as
/// [`ghlog_output::write_png`] does: the one way ghlog writes label image files.
pub fn write(
    dest: &Path,
    (width, height): (u32, u32),
    ids: &[u8],
    overwrite: bool,
) -> Result<(), ghlog_output::OutputError> {
    let bytes = encode(width, height, ids).ok_or_else(|| ghlog_output::OutputError::Io {
        path: dest.to_path_buf(),
        source: std::io::Error::other(format!(
            "{} class ids for a {width}x{height} label",
            ids.len()
        )),
    })?;
    ghlog_output::write_file_in_dir(dest, &bytes, overwrite)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_bytes(
        w: u32,
        h: u32,
        ct: png::ColorType,
        depth: png::BitDepth,
        palette: Option<Vec<u8>>,
        data: &[u8],
    ) -> Vec<u8> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(ct);
            enc.set_depth(depth);
            if let Some(p) = palette {
                enc.set_palette(p);
            }
            let mut wr = enc.write_header().unwrap();
            wr.write_image_data(data).unwrap();
        }
        out
    }

    fn ids(bytes: &[u8]) -> Vec<u8> {
        decode(bytes, None, 255, u64::MAX).unwrap().map.ids
    }

    #[test]
    fn palette_pngs_give_indices_not_colours() {
        // Palette: index 0 green, 1 grey, 2 brown; pixels 2 0 1 0.
        let palette = vec![0, 200, 0, 128, 128, 128, 120, 80, 40];
        let bytes = png_bytes(
            2,
            2,
            png::ColorType::Indexed,
            png::BitDepth::Eight,
            Some(palette),
            &[2, 0, 1, 0],
        );
        assert_eq!(ids(&bytes), vec![2, 0, 1, 0]);
    }

    #[test]
    fn packed_two_bit_palette_rows_unpack() {
        // width 3 at 2 bits: one byte per row, pixels 1 2 3 then padding.
        let palette = vec![0; 12];
        let bytes = png_bytes(
            3,
            1,
            png::ColorType::Indexed,
            png::BitDepth::Two,
            Some(palette),
            &[0b0110_1100],
        );
        assert_eq!(ids(&bytes), vec![1, 2, 3]);
    }

    #[test]
    fn colour_masks_go_through_the_table_and_unknown_colours_are_ignored() {
        let table =
            crate::colors::parse_color_table(r##"{"#00ff00": 0, "128,128,128": 1}"##).unwrap();
        let data = [0, 255, 0, 128, 128, 128, 1, 2, 3];
        let bytes = png_bytes(3, 1, png::ColorType::Rgb, png::BitDepth::Eight, None, &data);
        let m = decode(&bytes, Some(&table), 255, u64::MAX).unwrap();
        assert_eq!(m.map.ids, vec![0, 1, 255]);
        assert_eq!(m.unknown_colors, 1);
        let err = decode(&bytes, None, 255, u64::MAX).unwrap_err();
        assert!(err.to_string().contains("--gt-colors"), "{err}");
    }

    #[test]
    fn an_image_over_the_limit_is_refused_from_its_header() {
        let bytes = encode(4, 4, &[0; 16]).unwrap();
        let err = decode(&bytes, None, 255, 15).unwrap_err();
        assert!(
            matches!(
                err,
                LabelError::TooLarge {
                    width: 4,
                    height: 4,
                    limit: 15
                }
            ),
            "{err}"
        );
        assert_eq!(decode(&bytes, None, 255, 16).unwrap().map.ids, vec![0; 16]);
        let sixteen = png_bytes(
            1,
            1,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            None,
            &[0, 1],
        );
        assert!(matches!(
            decode(&sixteen, None, 255, 16),
            Err(LabelError::Unsupported { .. })
        ));
    }

    #[test]
    fn the_pixel_is_the_class_id_and_the_palette_ghlogs() {
        let ids = [0, 1, 2, crate::IGNORE, 6, 7];
        let bytes = encode(3, 2, &ids).expect("encodes");
        let mut reader = png::Decoder::new(std::io::Cursor::new(&bytes))
            .read_info()
            .expect("a PNG");
        assert_eq!(reader.info().color_type, png::ColorType::Indexed);
        assert_eq!(
            reader.info().palette.as_deref(),
            Some(&crate::palette::png_palette()[..])
        );
        let mut buf = vec![0; reader.output_buffer_size().expect("sized")];
        let info = reader.next_frame(&mut buf).expect("a frame");
        let rows: Vec<u8> = (0..2)
            .flat_map(|y| buf[y * info.line_size..y * info.line_size + 3].to_vec())
            .collect();
        assert_eq!(rows, ids);
        assert!(encode(3, 3, &ids).is_none());
    }
}
