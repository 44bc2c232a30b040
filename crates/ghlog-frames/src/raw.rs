//! Raw pixels to an image, as `cv_bridge` converts them: packed RGB/BGR (8 and 16 bit, row
//! padding dropped, `is_bigendian` honoured), Bayer mosaics by OpenCV's bilinear demosaic, and
//! YUV (4:2:2 packed, NV12 / NV21 / NV24) by OpenCV's BT.601 limited-range formulas.

use image::{DynamicImage, ImageBuffer, Luma, LumaA, Rgb, Rgba};

use ghlog_mcap::image_msg::RawImage;
use ghlog_mcap::limits::Limits;
use ghlog_mcap::DecodeError;

use crate::encoding::{BayerPattern, Depth, Encoding, Layout, Order, SemiPlanar, Yuv422Order};

/// The encoding of a raw image, with its rows and planes checked against the data: the
/// encoding must be one ghlog converts, `step` must hold a row of `width` pixels and the data
/// every row (and chroma plane).
pub fn checked_encoding(raw: &RawImage<'_>, limits: Limits) -> Result<Encoding, DecodeError> {
    limits.check_size(raw.width, raw.height)?;
    let unsupported = || DecodeError::UnsupportedEncoding {
        encoding: raw.encoding.to_string(),
        supported: crate::encoding::DECODABLE,
    };
    let enc = Encoding::parse(&raw.encoding).ok_or_else(unsupported)?;
    if !enc.decodable() {
        return Err(unsupported());
    }
    let row = enc.row_bytes(raw.width);
    if u64::from(raw.step) < row {
        return Err(DecodeError::StepTooSmall {
            step: raw.step,
            width: raw.width,
            encoding: raw.encoding.to_string(),
            row,
        });
    }
    let expected = enc.image_bytes(raw.step, raw.height);
    if expected > raw.data.len() as u64 {
        return Err(DecodeError::DataTooShort {
            width: raw.width,
            height: raw.height,
            step: raw.step,
            expected,
            actual: raw.data.len() as u64,
        });
    }
    Ok(enc)
}

/// Converts a raw image to pixels: colour as RGB(A), 8 or 16 bit as stored; Bayer demosaiced;
/// YUV converted to 8-bit RGB; single channels kept single.
pub fn decode_raw(raw: &RawImage<'_>, limits: Limits) -> Result<DynamicImage, DecodeError> {
    let enc = checked_encoding(raw, limits)?;
    let (w, h) = (raw.width as usize, raw.height as usize);
    let step = raw.step as usize;
    let rows = Rows {
        data: &raw.data,
        step,
    };
    let image = match enc.layout {
        Layout::Packed {
            channels,
            depth,
            order,
        } => {
            let row = w * usize::from(channels) * depth.bytes();
            let mut packed = Vec::with_capacity(row * h);
            for y in 0..h {
                packed.extend_from_slice(rows.row(y, row)?);
            }
            match depth {
                Depth::U8 => packed_u8(raw, channels, order, packed)?,
                _ => packed_u16(raw, channels, order, &packed)?,
            }
        }
        Layout::Bayer { pattern, depth } => {
            let samples = match depth {
                Depth::U8 => {
                    let mut s = Vec::with_capacity(w * h);
                    for y in 0..h {
                        s.extend(rows.row(y, w)?.iter().map(|&b| u16::from(b)));
                    }
                    s
                }
                _ => {
                    let mut s = Vec::with_capacity(w * h);
                    for y in 0..h {
                        s.extend(u16_samples(rows.row(y, w * 2)?, raw.is_bigendian));
                    }
                    s
                }
            };
            let rgb = demosaic_bilinear(&samples, w, h, pattern);
            match depth {
                Depth::U8 => DynamicImage::ImageRgb8(buffer(
                    raw,
                    rgb.into_iter().map(|v| v as u8).collect(),
                )?),
                _ => DynamicImage::ImageRgb16(buffer(raw, rgb)?),
            }
        }
        Layout::Yuv422(order) => {
            // Where a 4-byte group holds its two lumas and its chroma pair.
            let (iy0, iu, iy1, iv) = match order {
                Yuv422Order::Uyvy => (1, 0, 3, 2),
                Yuv422Order::Yuyv => (0, 1, 2, 3),
            };
            let mut rgb = vec![0u8; w * h * 3];
            for (y, out) in rgb.chunks_exact_mut(w * 3).enumerate() {
                let line = rows.row(y, w.div_ceil(2) * 4)?;
                for (quad, px) in line.chunks_exact(4).zip(out.chunks_mut(6)) {
                    let uv = Chroma::new(quad[iu], quad[iv]);
                    uv.write(quad[iy0], &mut px[..3]);
                    if let Some(second) = px.get_mut(3..6) {
                        uv.write(quad[iy1], second);
                    }
                }
            }
            DynamicImage::ImageRgb8(buffer(raw, rgb)?)
        }
        Layout::SemiPlanar(kind) => {
            let chroma = Rows {
                data: raw.data.get(step * h..).unwrap_or_default(),
                step: if kind == SemiPlanar::Nv24 {
                    step * 2
                } else {
                    step
                },
            };
            // NV21 stores V before U.
            let (iu, iv) = if kind == SemiPlanar::Nv21 {
                (1, 0)
            } else {
                (0, 1)
            };
            let mut rgb = vec![0u8; w * h * 3];
            for (y, out) in rgb.chunks_exact_mut(w * 3).enumerate() {
                let luma = rows.row(y, w)?;
                if kind == SemiPlanar::Nv24 {
                    // A chroma pair a pixel.
                    let uv_row = chroma.row(y, w * 2)?;
                    for ((px, &l), uv) in out
                        .chunks_exact_mut(3)
                        .zip(luma)
                        .zip(uv_row.chunks_exact(2))
                    {
                        Chroma::new(uv[iu], uv[iv]).write(l, px);
                    }
                } else {
                    // A chroma pair for each 2x2 block.
                    let uv_row = chroma.row(y / 2, w.div_ceil(2) * 2)?;
                    for ((px, l), uv) in out
                        .chunks_mut(6)
                        .zip(luma.chunks(2))
                        .zip(uv_row.chunks_exact(2))
                    {
                        let c = Chroma::new(uv[iu], uv[iv]);
                        for (p, &l) in px.chunks_exact_mut(3).zip(l) {
                            c.write(l, p);
                        }
                    }
                }
            }
            DynamicImage::ImageRgb8(buffer(raw, rgb)?)
        }
    };
    Ok(image)
}

/// Rows of `step` bytes.
struct Rows<'d> {
    data: &'d [u8],
    step: usize,
}

impl<'d> Rows<'d> {
    /// The first `len` bytes of row `y` (`checked_encoding` made sure they are there).
    fn row(&self, y: usize, len: usize) -> Result<&'d [u8], DecodeError> {
        self.data
            .get(y * self.step..y * self.step + len)
            .ok_or_else(|| DecodeError::Codec(format!("row {y} is past the image data")))
    }
}

fn u16_samples(bytes: &[u8], big_endian: bool) -> impl Iterator<Item = u16> + '_ {
    bytes.chunks_exact(2).map(move |b| {
        let pair = [b[0], b[1]];
        if big_endian {
            u16::from_be_bytes(pair)
        } else {
            u16::from_le_bytes(pair)
        }
    })
}

fn buffer<P: image::Pixel>(
    raw: &RawImage<'_>,
    samples: Vec<P::Subpixel>,
) -> Result<ImageBuffer<P, Vec<P::Subpixel>>, DecodeError> {
    ImageBuffer::from_raw(raw.width, raw.height, samples)
        .ok_or_else(|| DecodeError::Codec("image dimensions overflow".into()))
}

fn swap_red_blue<T>(samples: &mut [T], channels: usize) {
    for px in samples.chunks_exact_mut(channels) {
        px.swap(0, 2);
    }
}

fn packed_u8(
    raw: &RawImage<'_>,
    channels: u8,
    order: Order,
    mut packed: Vec<u8>,
) -> Result<DynamicImage, DecodeError> {
    if order == Order::Bgr {
        swap_red_blue(&mut packed, usize::from(channels));
    }
    Ok(match channels {
        1 => DynamicImage::ImageLuma8(buffer::<Luma<u8>>(raw, packed)?),
        2 => DynamicImage::ImageLumaA8(buffer::<LumaA<u8>>(raw, packed)?),
        3 => DynamicImage::ImageRgb8(buffer::<Rgb<u8>>(raw, packed)?),
        _ => DynamicImage::ImageRgba8(buffer::<Rgba<u8>>(raw, packed)?),
    })
}

fn packed_u16(
    raw: &RawImage<'_>,
    channels: u8,
    order: Order,
    packed: &[u8],
) -> Result<DynamicImage, DecodeError> {
    let mut values: Vec<u16> = u16_samples(packed, raw.is_bigendian).collect();
    if order == Order::Bgr {
        swap_red_blue(&mut values, usize::from(channels));
    }
    Ok(match channels {
        1 => DynamicImage::ImageLuma16(buffer::<Luma<u16>>(raw, values)?),
        2 => DynamicImage::ImageLumaA16(buffer::<LumaA<u16>>(raw, values)?),
        3 => DynamicImage::ImageRgb16(buffer::<Rgb<u16>>(raw, values)?),
        _ => DynamicImage::ImageRgba16(buffer::<Rgba<u16>>(raw, values)?),
    })
}

/// OpenCV's fixed-point BT.601 limited-range YUV to RGB (`color_yuv`: `ITUR_BT_601_*`), the
/// formulas `cv_bridge` uses for `yuv422`, `yuv422_yuy2` and `nv21`.
#[derive(Clone, Copy)]
struct Chroma {
    r: i32,
    g: i32,
    b: i32,
}

const SHIFT: i32 = 20;
const CY: i32 = 1_220_542;
const CUB: i32 = 2_116_026;
const CUG: i32 = -409_993;
const CVG: i32 = -852_492;
const CVR: i32 = 1_673_527;

/// `max(Y - 16, 0) * CY` for each luma.
const LUMA: [i32; 256] = {
    let mut t = [0i32; 256];
    let mut i = 16;
    while i < 256 {
        t[i] = (i as i32 - 16) * CY;
        i += 1;
    }
    t
};

/// `clamp(v, 0, 255)` for `v + 512` in `0..1024` (the sums above shift into -260..482).
const SATURATE: [u8; 1024] = {
    let mut t = [0u8; 1024];
    let mut i = 512;
    while i < 1024 {
        t[i] = if i - 512 > 255 { 255 } else { (i - 512) as u8 };
        i += 1;
    }
    t
};

impl Chroma {
    fn new(u: u8, v: u8) -> Self {
        let (u, v) = (i32::from(u) - 128, i32::from(v) - 128);
        let half = 1 << (SHIFT - 1);
        Chroma {
            r: half + CVR * v,
            g: half + CVG * v + CUG * u,
            b: half + CUB * u,
        }
    }

    /// The RGB of `luma` with this chroma, into `px` (3 bytes). Saturation is a table lookup,
    /// not a branch: camera noise makes a branch on it unpredictable.
    fn write(self, luma: u8, px: &mut [u8]) {
        let y = LUMA[usize::from(luma)];
        let sat = |v: i32| SATURATE[((v >> SHIFT) + 512) as usize & 1023];
        if let [r, g, b] = px {
            (*r, *g, *b) = (sat(y + self.r), sat(y + self.g), sat(y + self.b));
        }
    }
}

/// The colour (0 red, 1 green, 2 blue) of the filter over pixel `(x, y)`.
fn filter_colour(pattern: BayerPattern, x: usize, y: usize) -> usize {
    let top: [usize; 4] = match pattern {
        BayerPattern::Rggb => [0, 1, 1, 2],
        BayerPattern::Bggr => [2, 1, 1, 0],
        BayerPattern::Gbrg => [1, 2, 0, 1],
        BayerPattern::Grbg => [1, 0, 2, 1],
    };
    top[(y % 2) * 2 + x % 2]
}

/// Bilinear demosaic as OpenCV's `COLOR_Bayer*2RGB`: at a green pixel the two other colours
/// are the means of its horizontal and its vertical neighbours, at a red or blue one green is
/// the mean of the four beside it and the third colour of the four diagonal ones (rounded
/// half up); the one-pixel border repeats its inner neighbour, as OpenCV's does.
fn demosaic_bilinear(s: &[u16], w: usize, h: usize, pattern: BayerPattern) -> Vec<u16> {
    if w < 3 || h < 3 || s.len() < w * h {
        return demosaic_any(s, w, h, pattern);
    }
    let mut out = vec![0u16; w * h * 3];
    // The inner pixels, whose neighbours are all inside: row by row, the colours of a row
    // alternating with the column's parity.
    for y in 1..h - 1 {
        let (up, mid, down) = (
            &s[(y - 1) * w..y * w],
            &s[y * w..(y + 1) * w],
            &s[(y + 1) * w..(y + 2) * w],
        );
        let own = [filter_colour(pattern, 0, y), filter_colour(pattern, 1, y)];
        // At a green pixel: the colour of its row neighbours and of its column neighbours.
        let across = [filter_colour(pattern, 1, y), filter_colour(pattern, 0, y)];
        let along = [
            filter_colour(pattern, 0, y + 1),
            filter_colour(pattern, 1, y + 1),
        ];
        let row = &mut out[y * w * 3..(y + 1) * w * 3];
        for x in 1..w - 1 {
            let px = &mut row[x * 3..x * 3 + 3];
            let o = own[x % 2];
            px[o] = mid[x];
            let (l, r, u, d) = (
                u32::from(mid[x - 1]),
                u32::from(mid[x + 1]),
                u32::from(up[x]),
                u32::from(down[x]),
            );
            if o == 1 {
                px[across[x % 2]] = ((l + r + 1) >> 1) as u16;
                px[along[x % 2]] = ((u + d + 1) >> 1) as u16;
            } else {
                let diagonal = u32::from(up[x - 1])
                    + u32::from(up[x + 1])
                    + u32::from(down[x - 1])
                    + u32::from(down[x + 1]);
                px[1] = ((l + r + u + d + 2) >> 2) as u16;
                px[2 - o] = ((diagonal + 2) >> 2) as u16;
            }
        }
    }
    repeat_border(&mut out, w, h);
    out
}

/// The one-pixel border repeats its inner neighbour, as OpenCV's demosaic does (`w`, `h` at
/// least 3).
fn repeat_border(out: &mut [u16], w: usize, h: usize) {
    for y in 0..h {
        let row = y * w * 3;
        out.copy_within(row + 3..row + 6, row);
        out.copy_within(row + (w - 2) * 3..row + (w - 1) * 3, row + (w - 1) * 3);
    }
    out.copy_within(w * 3..w * 6, 0);
    out.copy_within((h - 2) * w * 3..(h - 1) * w * 3, (h - 1) * w * 3);
}

/// [`demosaic_bilinear`] for any size, mirroring at the edges: the frames too small for the
/// inner loop.
fn demosaic_any(s: &[u16], w: usize, h: usize, pattern: BayerPattern) -> Vec<u16> {
    // Mirrored without repeating the edge (-1 -> 1), which keeps the mosaic's parity.
    let at = |x: isize, y: isize| -> u32 {
        let reflect = |i: isize, n: usize| -> usize {
            let n = n as isize;
            let i = if i < 0 { -i } else { i };
            let i = if i >= n { 2 * (n - 1) - i } else { i };
            i.clamp(0, n - 1) as usize
        };
        u32::from(s[reflect(y, h) * w + reflect(x, w)])
    };
    let mut out = vec![0u16; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let (xi, yi) = (x as isize, y as isize);
            let own = filter_colour(pattern, x, y);
            let px = &mut out[(y * w + x) * 3..(y * w + x) * 3 + 3];
            px[own] = at(xi, yi) as u16;
            if own == 1 {
                let horizontal = (at(xi - 1, yi) + at(xi + 1, yi) + 1) >> 1;
                let vertical = (at(xi, yi - 1) + at(xi, yi + 1) + 1) >> 1;
                px[filter_colour(pattern, x + 1, y)] = horizontal as u16;
                px[filter_colour(pattern, x, y + 1)] = vertical as u16;
            } else {
                let cross =
                    (at(xi - 1, yi) + at(xi + 1, yi) + at(xi, yi - 1) + at(xi, yi + 1) + 2) >> 2;
                let diagonal = (at(xi - 1, yi - 1)
                    + at(xi + 1, yi - 1)
                    + at(xi - 1, yi + 1)
                    + at(xi + 1, yi + 1)
                    + 2)
                    >> 2;
                px[1] = cross as u16;
                px[2 - own] = diagonal as u16;
            }
        }
    }
    if w >= 3 && h >= 3 {
        repeat_border(&mut out, w, h);
    }
    out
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
        let img = decode_raw(&raw("bgr8", 2, 2, 8, &data, false), Limits::default()).unwrap();
        assert_eq!(
            img.to_rgb8().into_raw(),
            vec![3, 2, 1, 6, 5, 4, 9, 8, 7, 12, 11, 10]
        );
    }

    #[test]
    fn bgra8_swaps_red_and_blue_only() {
        let data = [10, 20, 30, 40];
        let img = decode_raw(&raw("bgra8", 1, 1, 4, &data, false), Limits::default()).unwrap();
        assert_eq!(img.as_rgba8().unwrap().as_raw(), &vec![30, 20, 10, 40]);
    }

    #[test]
    fn sixteen_bit_honours_endianness_and_colour_order() {
        let data = [0x01, 0x02, 0x03, 0x04];
        let le = decode_raw(&raw("mono16", 2, 1, 4, &data, false), Limits::default()).unwrap();
        assert_eq!(le.as_luma16().unwrap().as_raw(), &vec![0x0201, 0x0403]);
        let be = decode_raw(&raw("16UC1", 2, 1, 4, &data, true), Limits::default()).unwrap();
        assert_eq!(be.as_luma16().unwrap().as_raw(), &vec![0x0102, 0x0304]);
        let bgr = [0, 1, 0, 2, 0, 3];
        let img = decode_raw(&raw("bgr16", 1, 1, 6, &bgr, true), Limits::default()).unwrap();
        assert_eq!(img.as_rgb16().unwrap().as_raw(), &vec![3, 2, 1]);
    }

    #[test]
    fn yuv_uses_bt601_limited_range() {
        // Black (16), white (235) and a pure chroma pair, computed by hand from the formulas:
        // Y=81 U=90 V=240 is BT.601 red: R = 1.164*65 + 1.596*112 = 254.4, G = 1.164*65 -
        // 0.813*112 - 0.391*(-38) = 0.3, B = 75.7 + 2.018*(-38) = -1.0.
        let uyvy = [128, 16, 128, 235, 90, 81, 240, 81];
        let img = decode_raw(&raw("yuv422", 4, 1, 8, &uyvy, false), Limits::default()).unwrap();
        assert_eq!(
            img.to_rgb8().into_raw(),
            vec![0, 0, 0, 255, 255, 255, 254, 0, 0, 254, 0, 0]
        );
        let yuyv = [16, 128, 235, 128, 81, 90, 81, 240];
        let same = decode_raw(
            &raw("yuv422_yuy2", 4, 1, 8, &yuyv, false),
            Limits::default(),
        )
        .unwrap();
        assert_eq!(same, img);
        // NV21: V before U in the chroma plane; NV12 the other way round.
        let nv21 = [81, 81, 81, 81, 240, 90];
        let red = decode_raw(&raw("nv21", 2, 2, 2, &nv21, false), Limits::default()).unwrap();
        assert_eq!(red.to_rgb8().into_raw(), [254, 0, 0].repeat(4));
        let nv12 = [81, 81, 81, 81, 90, 240];
        assert_eq!(
            decode_raw(&raw("nv12", 2, 2, 2, &nv12, false), Limits::default()).unwrap(),
            red
        );
    }

    #[test]
    fn bayer_keeps_each_sample_and_interpolates_the_rest() {
        // A flat grey mosaic demosaics to flat grey whatever the pattern.
        for e in ["bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8"] {
            let img = decode_raw(&raw(e, 4, 4, 4, &[77; 16], false), Limits::default()).unwrap();
            assert_eq!(img.to_rgb8().into_raw(), vec![77; 48], "{e}");
        }
        // RGGB 4x4 with red 200, green 100, blue 50: the inner pixels are exact.
        let mut mosaic = [0u8; 16];
        for y in 0..4 {
            for x in 0..4 {
                mosaic[y * 4 + x] = [200, 100, 100, 50][(y % 2) * 2 + x % 2];
            }
        }
        let img = decode_raw(
            &raw("bayer_rggb8", 4, 4, 4, &mosaic, false),
            Limits::default(),
        )
        .unwrap();
        assert_eq!(img.to_rgb8().into_raw(), [200, 100, 50].repeat(16));
        // 16-bit keeps 16 bits.
        let wide: Vec<u8> = [1000u16; 4].iter().flat_map(|v| v.to_le_bytes()).collect();
        let img = decode_raw(
            &raw("bayer_bggr16", 2, 2, 4, &wide, false),
            Limits::default(),
        )
        .unwrap();
        assert_eq!(img.as_rgb16().unwrap().as_raw(), &vec![1000; 12]);
    }

    #[test]
    fn layouts_that_do_not_fit_the_data_are_errors() {
        let err = decode_raw(&raw("nv12", 2, 2, 2, &[0; 5], false), Limits::default()).unwrap_err();
        assert!(
            matches!(err, DecodeError::DataTooShort { expected: 6, .. }),
            "{err:?}"
        );
        let err =
            decode_raw(&raw("yuv422", 3, 1, 4, &[0; 8], false), Limits::default()).unwrap_err();
        assert!(
            matches!(err, DecodeError::StepTooSmall { row: 8, .. }),
            "{err:?}"
        );
        let err =
            decode_raw(&raw("32FC1", 1, 1, 4, &[0; 4], false), Limits::default()).unwrap_err();
        assert!(err.to_string().contains("32FC1"), "{err}");
        let err =
            decode_raw(&raw("bayer_xyzw8", 1, 1, 1, &[0], false), Limits::default()).unwrap_err();
        assert!(err.to_string().contains("bayer_xyzw8"), "{err}");
    }

    #[test]
    fn the_inner_loop_demosaics_as_the_mirrored_one() {
        let (w, h) = (7, 5);
        let mosaic: Vec<u16> = (0..w * h).map(|i| ((i * 37 + 11) % 251) as u16).collect();
        for pattern in [
            BayerPattern::Rggb,
            BayerPattern::Bggr,
            BayerPattern::Gbrg,
            BayerPattern::Grbg,
        ] {
            assert_eq!(
                demosaic_bilinear(&mosaic, w, h, pattern),
                demosaic_any(&mosaic, w, h, pattern),
                "{pattern:?}"
            );
        }
    }
}
