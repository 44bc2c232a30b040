//! A label map in memory (one class id per pixel, row-major) and the nearest-neighbour resize
//! of any per-pixel map: label maps, confidences and votes are never interpolated.

use crate::IGNORE;

/// A label map: one class id (or [`IGNORE`]) per pixel, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelMap {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Class ids, `width * height` of them.
    pub ids: Vec<u8>,
}

impl LabelMap {
    /// The map at `width x height`, by nearest neighbour (pixel centres). A map whose `ids` do
    /// not hold `width * height` values, or that has no pixels, has nothing to sample from:
    /// every pixel of the result is [`IGNORE`].
    pub fn resize_nearest(&self, width: u32, height: u32) -> LabelMap {
        let (sw, sh) = (self.width as usize, self.height as usize);
        let ids = if sw == 0 || sh == 0 || self.ids.len() as u64 != sw as u64 * sh as u64 {
            vec![IGNORE; width as usize * height as usize]
        } else if (sw, sh) == (width as usize, height as usize) {
            self.ids.clone()
        } else {
            resize_nearest(&self.ids, sw, sh, width as usize, height as usize)
        };
        LabelMap { width, height, ids }
    }
}

/// Soft targets: per pixel a class distribution quantised to 0-255 a class (all zero where
/// unlabelled), interleaved `[height, width, classes]` as a ROS `8UC<classes>` image holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SoftTargets {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Classes a pixel.
    pub classes: usize,
    /// `width * height * classes` values.
    pub values: Vec<u8>,
}

/// The source pixel each of `dst` destination pixels takes in a nearest-neighbour resize from
/// `src` pixels (pixel centres: destination `i` samples source `(i + 0.5) * src / dst`).
pub fn nearest_index(src: usize, dst: usize) -> Vec<usize> {
    (0..dst)
        .map(|i| ((2 * i + 1) * src / (2 * dst)).min(src.saturating_sub(1)))
        .collect()
}

/// Nearest-neighbour resize of a per-pixel map of `sw x sh` values (row-major) to `dw x dh`.
///
/// # Panics
/// When `map` does not hold `sw * sh` values, or `sw` or `sh` is 0 with `dw * dh > 0`: the
/// callers resize maps they computed; [`LabelMap::resize_nearest`] takes maps from outside.
#[allow(
    clippy::indexing_slicing,
    reason = "`map` holds `sw * sh` values (documented); `nearest_index` gives rows below `sh` and columns below `sw`"
)]
pub fn resize_nearest<T: Copy>(map: &[T], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<T> {
    let xs = nearest_index(sw, dw);
    let ys = nearest_index(sh, dh);
    let mut out = Vec::with_capacity(dw * dh);
    for &y in &ys {
        let row = &map[y * sw..(y + 1) * sw];
        out.extend(xs.iter().map(|&x| row[x]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_resize_picks_pixel_centres() {
        let m = LabelMap {
            width: 4,
            height: 2,
            ids: vec![0, 1, 2, 3, 4, 5, 6, 7],
        };
        // Destination centre (0.5, 0.5) maps to source (1.0, 1.0): column 1, row 1.
        assert_eq!(m.resize_nearest(2, 1).ids, vec![5, 7]);
        assert_eq!(
            m.resize_nearest(8, 2).ids,
            vec![0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7]
        );
        assert_eq!(m.resize_nearest(4, 2), m);
        assert_eq!(
            resize_nearest(&[1.0, 2.0], 2, 1, 4, 1),
            vec![1.0, 1.0, 2.0, 2.0]
        );
    }

    #[test]
    fn a_map_without_its_pixels_resizes_to_unlabelled() {
        let bad = LabelMap {
            width: 3,
            height: 2,
            ids: vec![1, 2],
        };
        assert_eq!(bad.resize_nearest(2, 2).ids, vec![IGNORE; 4]);
        assert_eq!(bad.resize_nearest(3, 2).ids, vec![IGNORE; 6]);
        let empty = LabelMap {
            width: 0,
            height: 0,
            ids: vec![],
        };
        assert_eq!(empty.resize_nearest(1, 1).ids, vec![IGNORE]);
    }
}
