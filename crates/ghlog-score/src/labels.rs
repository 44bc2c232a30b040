//! Label images to class ids: PNGs of class ids (8-bit grey or palette indices, which are read
//! as indices, not colours), RGB colour-coded masks through a colour table, and raw mono8 label
//! messages. Resizing by nearest neighbour.
//!
//! These bytes come from outside (hand labels, predictions, logs): no indexing that could
//! panic (`clippy::indexing_slicing`, on for the crate and denied in CI), rows through
//! `bytes_at`.

use std::collections::BTreeMap;
use std::io::Cursor;

/// Why a label image cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LabelError {
    /// Not a decodable PNG.
    #[error("not a readable PNG: {0}")]
    Png(String),
    /// A colour mask without a colour table.
    #[error("an {0} label image needs a colour table (`--gt-colors`); class-id labels are 8-bit grey or palette PNGs")]
    NeedsColors(&'static str),
    /// A layout that cannot hold class ids.
    #[error(
        "a {0} PNG cannot hold class ids (use 8-bit grey, palette or RGB with a colour table)"
    )]
    Unsupported(String),
    /// A raw label message that is not 8-bit single channel.
    #[error("label message encoding `{0}` is not mono8 / 8UC1")]
    Encoding(String),
}

/// Maps RGB colours of a colour-coded mask to class ids.
pub type ColorTable = BTreeMap<[u8; 3], u8>;

/// A label map: one class id per pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelMap {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Class ids.
    pub ids: Vec<u8>,
    /// Pixels whose colour is not in the colour table (set to the ignore id).
    pub unknown_colors: u64,
}

impl LabelMap {
    /// Nearest-neighbour resize (pixel centres), as label maps must never be interpolated.
    pub fn resize_nearest(&self, width: u32, height: u32) -> LabelMap {
        let (sw, sh) = (self.width as u64, self.height as u64);
        if sw == 0 || sh == 0 || self.ids.len() as u64 != sw * sh {
            // Nothing to sample from (the decoders refuse such maps): every pixel unlabelled.
            return LabelMap {
                width,
                height,
                ids: vec![u8::MAX; width as usize * height as usize],
                unknown_colors: 0,
            };
        }
        let xs: Vec<usize> = (0..u64::from(width))
            .map(|x| ((2 * x + 1) * sw / (2 * u64::from(width))) as usize)
            .collect();
        let mut ids = Vec::with_capacity(width as usize * height as usize);
        for y in 0..u64::from(height) {
            let sy = ((2 * y + 1) * sh / (2 * u64::from(height))) as usize;
            // `ids` holds `sw * sh` values (checked above), `sy < sh` and every `x < sw`.
            let row = self
                .ids
                .get(sy * sw as usize..(sy + 1) * sw as usize)
                .unwrap_or_default();
            ids.extend(xs.iter().map(|&x| row.get(x).copied().unwrap_or(u8::MAX)));
        }
        LabelMap {
            width,
            height,
            ids,
            unknown_colors: 0,
        }
    }
}

/// `len` bytes of `buf` from `start`: a row of a decoded image, which its decoder sized (an
/// error, never a panic, if it did not).
fn bytes_at(buf: &[u8], start: usize, len: usize) -> Result<&[u8], LabelError> {
    start
        .checked_add(len)
        .and_then(|end| buf.get(start..end))
        .ok_or_else(short_row)
}

fn short_row() -> LabelError {
    LabelError::Png("a row of the image is shorter than its width".into())
}

/// Decodes a label PNG. Grey and palette images give their values / indices; RGB(A) images go
/// through `colors`, unknown colours becoming `ignore` (and counted).
pub fn decode_label_png(
    bytes: &[u8],
    colors: Option<&ColorTable>,
    ignore: u8,
) -> Result<LabelMap, LabelError> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::IDENTITY);
    let mut reader = decoder
        .read_info()
        .map_err(|e| LabelError::Png(e.to_string()))?;
    let (w, h) = (reader.info().width, reader.info().height);
    ghlog_mcap::frame::check_size(w, h).map_err(|e| LabelError::Png(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| LabelError::Png("image too large".into()))?;
    let mut buf = vec![0; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| LabelError::Png(e.to_string()))?;
    let (w, h) = (info.width as usize, info.height as usize);
    let line = info.line_size;
    use png::{BitDepth, ColorType};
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
                    let byte = *row.get(bit / 8).ok_or_else(short_row)?;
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
            let colors = colors.ok_or(LabelError::NeedsColors(
                if info.color_type == ColorType::Rgb {
                    "RGB"
                } else {
                    "RGBA"
                },
            ))?;
            let bpp = if info.color_type == ColorType::Rgb {
                3
            } else {
                4
            };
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
        (ct, depth) => return Err(LabelError::Unsupported(format!("{ct:?} {depth:?}-bit"))),
    }
    Ok(LabelMap {
        width: info.width,
        height: info.height,
        ids,
        unknown_colors: unknown,
    })
}

/// A label map from an image message of a log (raw mono8 / 8UC1, or a PNG payload).
pub fn decode_label_message(
    msg: &ghlog_mcap::image_msg::ImageMessage<'_>,
    ignore: u8,
) -> Result<LabelMap, LabelError> {
    use ghlog_mcap::image_msg::ImagePayload;
    match &msg.payload {
        ImagePayload::Raw(raw) => {
            if raw.encoding != "mono8" && raw.encoding != "8UC1" {
                return Err(LabelError::Encoding(raw.encoding.to_string()));
            }
            ghlog_mcap::frame::check_size(raw.width, raw.height)
                .map_err(|e| LabelError::Png(e.to_string()))?;
            raw.check_layout()
                .map_err(|e| LabelError::Png(e.to_string()))?;
            let (w, h, step) = (raw.width as usize, raw.height as usize, raw.step as usize);
            let mut ids = Vec::with_capacity(w * h);
            for y in 0..h {
                ids.extend_from_slice(bytes_at(&raw.data, y * step, w)?);
            }
            Ok(LabelMap {
                width: raw.width,
                height: raw.height,
                ids,
                unknown_colors: 0,
            })
        }
        ImagePayload::Compressed { data, .. } => decode_label_png(data, None, ignore),
    }
}

/// Parses a colour table: a JSON object from `#rrggbb` (or `r,g,b`) to a class id.
pub fn parse_color_table(text: &str) -> Result<ColorTable, String> {
    let value: Pairs = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let mut table = ColorTable::new();
    for (key, id) in value.0 {
        let rgb = if let Some(hex) = key.strip_prefix('#') {
            let v = u32::from_str_radix(hex, 16).ok().filter(|_| hex.len() == 6);
            v.map(|v| [(v >> 16) as u8, (v >> 8) as u8, v as u8])
        } else {
            let parts: Vec<Option<u8>> = key.split(',').map(|p| p.trim().parse().ok()).collect();
            match parts.as_slice() {
                [Some(r), Some(g), Some(b)] => Some([*r, *g, *b]),
                _ => None,
            }
        };
        let rgb = rgb.ok_or_else(|| format!("`{key}` is not a colour (`#rrggbb` or `r,g,b`)"))?;
        if let Some(before) = table.insert(rgb, id) {
            return Err(format!(
                "colour `{key}` ({},{},{}) is mapped twice (to {before} and to {id})",
                rgb[0], rgb[1], rgb[2]
            ));
        }
    }
    Ok(table)
}

/// A JSON object's pairs in order, duplicates kept (a map would keep only the last silently).
struct Pairs(Vec<(String, u8)>);

impl<'de> serde::Deserialize<'de> for Pairs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Pairs;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an object of colours to class ids")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Pairs, A::Error> {
                let mut out = Vec::new();
                while let Some(pair) = m.next_entry::<String, u8>()? {
                    out.push(pair);
                }
                Ok(Pairs(out))
            }
        }
        d.deserialize_map(V)
    }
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
        assert_eq!(
            decode_label_png(&bytes, None, 255).unwrap().ids,
            vec![2, 0, 1, 0]
        );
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
        assert_eq!(
            decode_label_png(&bytes, None, 255).unwrap().ids,
            vec![1, 2, 3]
        );
    }

    #[test]
    fn colour_masks_go_through_the_table_and_unknown_colours_are_ignored() {
        let table = parse_color_table(r##"{"#00ff00": 0, "128,128,128": 1}"##).unwrap();
        let data = [0, 255, 0, 128, 128, 128, 1, 2, 3];
        let bytes = png_bytes(3, 1, png::ColorType::Rgb, png::BitDepth::Eight, None, &data);
        let m = decode_label_png(&bytes, Some(&table), 255).unwrap();
        assert_eq!(m.ids, vec![0, 1, 255]);
        assert_eq!(m.unknown_colors, 1);
        let err = decode_label_png(&bytes, None, 255).unwrap_err();
        assert!(err.to_string().contains("--gt-colors"), "{err}");
    }

    #[test]
    fn nearest_resize_picks_pixel_centres() {
        let m = LabelMap {
            width: 4,
            height: 2,
            ids: vec![0, 1, 2, 3, 4, 5, 6, 7],
            unknown_colors: 0,
        };
        // Destination centre (0.5, 0.5) maps to source (1.0, 1.0): column 1, row 1.
        assert_eq!(m.resize_nearest(2, 1).ids, vec![5, 7]);
        assert_eq!(
            m.resize_nearest(8, 2).ids,
            vec![0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7]
        );
    }

    #[test]
    fn bad_colour_keys_are_named() {
        assert!(parse_color_table(r#"{"green": 0}"#)
            .unwrap_err()
            .contains("green"));
    }
}
