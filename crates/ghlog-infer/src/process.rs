//! Pre- and post-processing around a model: resize and normalise frames into NCHW tensors;
//! argmax, confidence and nearest resize of logits back to the frame; conversion to target ids.
//! Pure functions on slices.

use crate::config::{ColorOrder, InputSpec};

/// Bilinear resize of an RGB8 image with half-pixel centres (OpenCV `INTER_LINEAR`), then
/// normalisation `(v / scale - mean) / std` into `out` (`3 * H * W` floats, CHW, in the input's
/// colour order).
#[allow(
    clippy::indexing_slicing,
    reason = "`rgb` holds `width * height` pixels and `out` `3 * H * W` floats (debug-asserted; the decoder sizes both from the frame and the spec), the coordinates are clamped below `width` and `height`, and `c < 3` indexes the three-entry mean and std"
)]
pub fn preprocess(rgb: &[u8], width: u32, height: u32, spec: &InputSpec, out: &mut [f32]) {
    let (sw, sh) = (width as usize, height as usize);
    let (dw, dh) = (spec.width as usize, spec.height as usize);
    debug_assert_eq!(rgb.len(), sw * sh * 3);
    debug_assert_eq!(out.len(), 3 * dw * dh);
    let coords = |d: usize, s: usize| -> Vec<(usize, usize, f32)> {
        let scale = s as f32 / d as f32;
        (0..d)
            .map(|i| {
                let x = ((i as f32 + 0.5) * scale - 0.5).max(0.0);
                let x0 = (x.floor() as usize).min(s - 1);
                let x1 = (x0 + 1).min(s - 1);
                (x0, x1, x - x0 as f32)
            })
            .collect()
    };
    let xs = coords(dw, sw);
    let ys = coords(dh, sh);
    let order: [usize; 3] = match spec.color {
        ColorOrder::Rgb => [0, 1, 2],
        ColorOrder::Bgr => [2, 1, 0],
    };
    let mul: [f32; 3] = std::array::from_fn(|c| 1.0 / (spec.scale * spec.std[c]));
    let add: [f32; 3] = std::array::from_fn(|c| -spec.mean[c] / spec.std[c]);
    let plane = dw * dh;
    for (y, &(y0, y1, fy)) in ys.iter().enumerate() {
        let r0 = &rgb[y0 * sw * 3..(y0 + 1) * sw * 3];
        let r1 = &rgb[y1 * sw * 3..(y1 + 1) * sw * 3];
        for (x, &(x0, x1, fx)) in xs.iter().enumerate() {
            for (c, &src_c) in order.iter().enumerate() {
                let p = |row: &[u8], xx: usize| f32::from(row[xx * 3 + src_c]);
                let top = p(r0, x0) + (p(r0, x1) - p(r0, x0)) * fx;
                let bottom = p(r1, x0) + (p(r1, x1) - p(r1, x0)) * fx;
                let v = top + (bottom - top) * fy;
                out[c * plane + y * dw + x] = v * mul[c] + add[c];
            }
        }
    }
}

/// Per pixel of one image's logits `[C, h, w]`: the argmax class (first maximum wins) and, when
/// `confidence` is given, the maximum softmax probability.
#[allow(
    clippy::indexing_slicing,
    reason = "`logits` is `[classes, plane]` and `labels` (and `confidence`) hold `plane` values, as ONNX Runtime's output was checked to be; a block ends at `start + n <= plane` and `n <= BLOCK`"
)]
pub fn argmax(
    logits: &[f32],
    classes: usize,
    plane: usize,
    labels: &mut [u8],
    mut confidence: Option<&mut [f32]>,
) {
    // Channel by channel over blocks of pixels: every pass reads one contiguous row of logits
    // and compares lane by lane (vectorized), where a pixel-by-pixel loop strides across `C`
    // planes. Same result: the first maximum wins, and the softmax sum adds the classes in order.
    const BLOCK: usize = 1024;
    let mut best = [0f32; BLOCK];
    let mut start = 0;
    while start < plane {
        let n = BLOCK.min(plane - start);
        let (best, ids) = (&mut best[..n], &mut labels[start..start + n]);
        best.copy_from_slice(&logits[start..start + n]);
        ids.fill(0);
        for c in 1..classes {
            let row = &logits[c * plane + start..c * plane + start + n];
            let id = c as u8;
            for ((b, l), &v) in best.iter_mut().zip(ids.iter_mut()).zip(row) {
                let greater = v > *b;
                *b = if greater { v } else { *b };
                *l = if greater { id } else { *l };
            }
        }
        if let Some(conf) = confidence.as_deref_mut() {
            let sums = &mut conf[start..start + n];
            sums.fill(0.0);
            for c in 0..classes {
                let row = &logits[c * plane + start..c * plane + start + n];
                for ((s, &b), &v) in sums.iter_mut().zip(best.iter()).zip(row) {
                    *s += (v - b).exp();
                }
            }
            for s in sums.iter_mut() {
                *s = 1.0 / *s;
            }
        }
        start += n;
    }
}

/// Softmax over classes for one image's logits `[C, h, w]`, into `probs` (same layout).
#[allow(
    clippy::indexing_slicing,
    reason = "`logits` and `probs` are `[classes, plane]`; `c < classes`, `i < plane`"
)]
pub fn softmax(logits: &[f32], classes: usize, plane: usize, probs: &mut [f32]) {
    for i in 0..plane {
        let max = (0..classes)
            .map(|c| logits[c * plane + i])
            .fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for c in 0..classes {
            let e = (logits[c * plane + i] - max).exp();
            probs[c * plane + i] = e;
            sum += e;
        }
        for c in 0..classes {
            probs[c * plane + i] /= sum;
        }
    }
}

/// Maps source class ids to target ids through the source's table (ids beyond it: other).
pub fn to_target(labels: &mut [u8], table: &[u8]) {
    for l in labels {
        *l = table
            .get(usize::from(*l))
            .copied()
            .unwrap_or(ghlog_labels::IGNORE);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ResizeMode;

    fn spec(w: u32, h: u32, color: ColorOrder) -> InputSpec {
        InputSpec {
            width: w,
            height: h,
            color,
            scale: 1.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ResizeMode::Bilinear,
        }
    }

    #[test]
    fn same_size_is_identity_and_bgr_swaps_planes() {
        let rgb = [1, 2, 3, 4, 5, 6];
        let mut out = [0.0; 6];
        preprocess(&rgb, 2, 1, &spec(2, 1, ColorOrder::Rgb), &mut out);
        assert_eq!(out, [1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        preprocess(&rgb, 2, 1, &spec(2, 1, ColorOrder::Bgr), &mut out);
        assert_eq!(out, [3.0, 6.0, 2.0, 5.0, 1.0, 4.0]);
    }

    #[test]
    fn halving_averages_pixel_pairs_like_opencv() {
        // 4x1 grey ramp 0 10 20 30 -> 2x1: centres at 0.5 and 2.5 -> 5 and 25.
        let rgb: Vec<u8> = [0u8, 10, 20, 30].iter().flat_map(|&v| [v, v, v]).collect();
        let mut out = [0.0; 6];
        preprocess(&rgb, 4, 1, &spec(2, 1, ColorOrder::Rgb), &mut out);
        assert_eq!(&out[..2], &[5.0, 25.0]);
        // Normalisation: (v / 255 - 0.5) / 0.25.
        let s = InputSpec {
            scale: 255.0,
            mean: [0.5; 3],
            std: [0.25; 3],
            ..spec(4, 1, ColorOrder::Rgb)
        };
        let mut out = [0.0; 12];
        preprocess(&rgb, 4, 1, &s, &mut out);
        assert!((out[3] - (30.0 / 255.0 - 0.5) / 0.25).abs() < 1e-6);
    }

    #[test]
    fn argmax_by_blocks_equals_the_pixel_by_pixel_reduction_bit_for_bit() {
        // The plain per-pixel loop, as the reference; a plane over several blocks with ties.
        let (classes, plane) = (12, 2500);
        let mut state = 7u32;
        let logits: Vec<f32> = (0..classes * plane)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                ((state >> 20) % 64) as f32 / 8.0 - 4.0
            })
            .collect();
        let mut want_l = vec![0u8; plane];
        let mut want_c = vec![0f32; plane];
        for i in 0..plane {
            let (mut best, mut best_v) = (0, logits[i]);
            for c in 1..classes {
                if logits[c * plane + i] > best_v {
                    (best, best_v) = (c, logits[c * plane + i]);
                }
            }
            want_l[i] = best as u8;
            let sum: f32 = (0..classes)
                .map(|c| (logits[c * plane + i] - best_v).exp())
                .sum();
            want_c[i] = 1.0 / sum;
        }
        let mut l = vec![0u8; plane];
        let mut c = vec![0f32; plane];
        argmax(&logits, classes, plane, &mut l, Some(&mut c));
        assert_eq!(l, want_l);
        assert!(c
            .iter()
            .zip(&want_c)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        let mut l2 = vec![0u8; plane];
        argmax(&logits, classes, plane, &mut l2, None);
        assert_eq!(l2, want_l);
    }

    #[test]
    fn argmax_takes_the_first_maximum_and_softmax_confidence() {
        // 2 pixels, 3 classes: pixel 0 logits (1, 3, 3) -> class 1; pixel 1 (0, 0, 0) -> 0.
        let logits = [1.0, 0.0, 3.0, 0.0, 3.0, 0.0];
        let mut l = [9u8; 2];
        let mut c = [0f32; 2];
        argmax(&logits, 3, 2, &mut l, Some(&mut c));
        assert_eq!(l, [1, 0]);
        let e = |x: f32| x.exp();
        assert!((c[0] - e(3.0) / (e(1.0) + 2.0 * e(3.0))).abs() < 1e-6);
        assert!((c[1] - 1.0 / 3.0).abs() < 1e-6);
        let mut p = [0f32; 6];
        softmax(&logits, 3, 2, &mut p);
        assert!((p[2] - c[0]).abs() < 1e-6 && (p[0] + p[2] + p[4] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn conversion_maps_through_the_table_and_unknown_ids_are_other() {
        let mut l = [0, 1, 2, 7];
        to_target(&mut l, &[2, 255, 0]);
        assert_eq!(l, [2, 255, 0, 255]);
    }
}
