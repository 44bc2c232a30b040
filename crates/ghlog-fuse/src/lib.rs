//! Fusion of per-source predictions, already converted to target class ids, into pseudo-labels.
//! Pure functions on slices; `IGNORE` (255) marks pixels left unlabelled.
//!
//! - [`fuse_unanimous`] (paper eq. 5): a pixel gets class `c` only where every source says `c`
//!   and `c` is not other.
//! - [`fuse_majority`]: more than half of the sources say `c` (not other).
//! - Confidence: a source's vote counts only where its maximum softmax probability is at least
//!   the threshold; with unanimity a pixel then needs every source to vote, confidently.
//! - [`fuse_soft`] (MS2PL, arXiv 2303.00979), the formula implemented:
//!   for source `i` with softmax `p_i(k)` over its classes `k` and conversion `xi_i`, the
//!   target score of class `c` is `s_i(c) = max { p_i(k) : xi_i(k) = c }` (0 when no class maps
//!   to `c`), renormalised over the target classes: `q_i(c) = s_i(c) / sum_c' s_i(c')` (a pixel
//!   where every class of the source maps to other gives `q_i = 0`). The source's weight is the
//!   inverse of its mean normalised entropy over the frame,
//!   `w_i = 1 / (eps + mean_pixels(H(q_i) / ln C))`, `eps = 1e-6`, `C` the number of target
//!   classes. The fused distribution is `Q(c) = sum_i w_i q_i(c) / sum_i w_i` and the label is
//!   `argmax_c Q(c)` (first maximum wins), or `IGNORE` when `Q` is all zero or its maximum is
//!   below the confidence threshold.
//!
//! ```
//! use ghlog_fuse::{fuse_unanimous, IGNORE};
//! let a = [0, 1, 2, IGNORE];
//! let b = [0, 2, 2, IGNORE];
//! let mut out = [0; 4];
//! fuse_unanimous(&[&a, &b], &[None, None], 0.0, &mut out);
//! assert_eq!(out, [0, IGNORE, 2, IGNORE]);
//! ```
#![deny(missing_docs)]

use serde::{Deserialize, Serialize};

/// Unlabelled / other.
pub const IGNORE: u8 = 255;

/// How sources are fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// Every source agrees (paper eq. 5).
    Unanimity,
    /// More than half of the sources agree.
    Majority,
    /// Entropy-weighted soft fusion (MS2PL).
    Soft,
}

fn vote(label: u8, conf: Option<&[f32]>, i: usize, threshold: f32) -> u8 {
    match conf {
        Some(c) if c[i] < threshold => IGNORE,
        _ => label,
    }
}

/// Unanimity: `out[i] = c` where every source predicts `c != IGNORE` (with confidence at least
/// `threshold` where a confidence map is given), else `IGNORE`.
pub fn fuse_unanimous(preds: &[&[u8]], confs: &[Option<&[f32]>], threshold: f32, out: &mut [u8]) {
    for (i, o) in out.iter_mut().enumerate() {
        let first = vote(preds[0][i], confs.first().copied().flatten(), i, threshold);
        let agree =
            first != IGNORE
                && preds.iter().enumerate().skip(1).all(|(s, p)| {
                    vote(p[i], confs.get(s).copied().flatten(), i, threshold) == first
                });
        *o = if agree { first } else { IGNORE };
    }
}

/// Majority: `out[i] = c` where more than half of all sources vote `c != IGNORE`, else
/// `IGNORE`. Low-confidence votes are abstentions but still count in the total.
pub fn fuse_majority(preds: &[&[u8]], confs: &[Option<&[f32]>], threshold: f32, out: &mut [u8]) {
    let m = preds.len();
    let mut counts = [0u16; 256];
    for (i, o) in out.iter_mut().enumerate() {
        let mut touched = [0u8; 16];
        let mut nt = 0;
        let mut best = IGNORE;
        for (s, p) in preds.iter().enumerate() {
            let v = vote(p[i], confs.get(s).copied().flatten(), i, threshold);
            if v == IGNORE {
                continue;
            }
            counts[usize::from(v)] += 1;
            if nt < touched.len() {
                touched[nt] = v;
                nt += 1;
            }
            if usize::from(counts[usize::from(v)]) * 2 > m {
                best = v;
            }
        }
        for &t in &touched[..nt] {
            counts[usize::from(t)] = 0;
        }
        // More than 16 sources: clear the rest the slow way.
        if preds.len() > touched.len() {
            counts = [0; 256];
        }
        *o = best;
    }
}

/// One source's input to soft fusion.
#[derive(Clone, Copy)]
pub struct SoftSource<'a> {
    /// Softmax probabilities `[K, pixels]` over the source classes.
    pub probs: &'a [f32],
    /// Target id (or `IGNORE`) of each source class.
    pub to_target: &'a [u8],
}

/// Soft fusion over `classes` target classes for `pixels` pixels; see the crate docs for the
/// formula. Returns the source weights used.
pub fn fuse_soft(
    sources: &[SoftSource<'_>],
    classes: usize,
    pixels: usize,
    threshold: f32,
    out: &mut [u8],
) -> Vec<f64> {
    let eps = 1e-6;
    let ln_c = (classes.max(2) as f64).ln();
    let mut qs: Vec<Vec<f32>> = Vec::with_capacity(sources.len());
    let mut weights = Vec::with_capacity(sources.len());
    for s in sources {
        let k = s.to_target.len();
        let mut q = vec![0f32; classes * pixels];
        let mut entropy_sum = 0f64;
        for i in 0..pixels {
            let mut total = 0f32;
            for kk in 0..k {
                let t = s.to_target[kk];
                if usize::from(t) < classes {
                    let p = s.probs[kk * pixels + i];
                    let slot = &mut q[usize::from(t) * pixels + i];
                    if p > *slot {
                        *slot = p;
                    }
                }
            }
            for c in 0..classes {
                total += q[c * pixels + i];
            }
            if total > 0.0 {
                let mut h = 0f64;
                for c in 0..classes {
                    let v = q[c * pixels + i] / total;
                    q[c * pixels + i] = v;
                    if v > 0.0 {
                        h -= f64::from(v) * f64::from(v).ln();
                    }
                }
                entropy_sum += h / ln_c;
            } else {
                // All mass on other: no information, maximal uncertainty.
                entropy_sum += 1.0;
            }
        }
        weights.push(1.0 / (eps + entropy_sum / pixels.max(1) as f64));
        qs.push(q);
    }
    let wsum: f64 = weights.iter().sum();
    for (i, o) in out.iter_mut().enumerate().take(pixels) {
        let mut best = IGNORE;
        let mut best_v = 0f64;
        for c in 0..classes {
            let v: f64 = qs
                .iter()
                .zip(&weights)
                .map(|(q, w)| w * f64::from(q[c * pixels + i]))
                .sum::<f64>()
                / wsum;
            if v > best_v {
                best_v = v;
                best = c as u8;
            }
        }
        *o = if best_v > 0.0 && best_v >= f64::from(threshold) {
            best
        } else {
            IGNORE
        };
    }
    weights
}

#[cfg(test)]
mod tests {
    use super::*;

    const I: u8 = IGNORE;

    #[test]
    fn unanimity_needs_every_source_and_never_labels_other() {
        let a = [0, 1, 2, I, 1];
        let b = [0, 1, 1, I, 1];
        let c = [0, 2, 1, I, 1];
        let mut out = [9; 5];
        fuse_unanimous(&[&a, &b, &c], &[None, None, None], 0.0, &mut out);
        assert_eq!(out, [0, I, I, I, 1]);
        // One source: its own labels.
        fuse_unanimous(&[&a], &[None], 0.0, &mut out);
        assert_eq!(out, a);
    }

    #[test]
    fn a_low_confidence_vote_breaks_unanimity() {
        let a = [0, 0];
        let b = [0, 0];
        let conf_b = [0.9, 0.4];
        let mut out = [9; 2];
        fuse_unanimous(&[&a, &b], &[None, Some(&conf_b)], 0.5, &mut out);
        assert_eq!(out, [0, I]);
    }

    #[test]
    fn majority_needs_more_than_half_and_ties_are_unlabelled() {
        let a = [0, 0, 1, I, 2];
        let b = [0, 1, 1, I, 2];
        let c = [1, 2, 0, 0, I];
        let d = [1, 2, 0, 0, I];
        let mut out = [9; 5];
        fuse_majority(&[&a, &b, &c], &[None, None, None], 0.0, &mut out);
        assert_eq!(out, [0, I, 1, I, 2]);
        // 2 of 4 is not more than half: ties give nothing.
        fuse_majority(&[&a, &b, &c, &d], &[None; 4], 0.0, &mut out);
        assert_eq!(out, [I, I, I, I, I]);
        // All-other pixels stay unlabelled.
        fuse_majority(&[&[I, I], &[I, I]], &[None, None], 0.0, &mut out[..2]);
        assert_eq!(&out[..2], &[I, I]);
    }

    #[test]
    fn soft_fusion_matches_a_hand_computed_pixel() {
        // 2 target classes, 1 pixel... two pixels so entropies differ per source.
        // Source A: classes (x->0, y->1, z->other), probs px0 (0.6, 0.3, 0.1), px1 (0.5, 0.5, 0).
        // Source B: classes (u->1, v->0), probs px0 (0.2, 0.8), px1 (0.9, 0.1).
        let pa = [0.6, 0.5, 0.3, 0.5, 0.1, 0.0];
        let pb = [0.2, 0.9, 0.8, 0.1];
        let sa = SoftSource {
            probs: &pa,
            to_target: &[0, 1, I],
        };
        let sb = SoftSource {
            probs: &pb,
            to_target: &[1, 0],
        };
        let mut out = [9; 2];
        let w = fuse_soft(&[sa, sb], 2, 2, 0.0, &mut out);
        // q_A: px0 (2/3, 1/3), px1 (0.5, 0.5); q_B: px0 (0.8, 0.2), px1 (0.1, 0.9).
        let h = |p: f64| -(p * p.ln() + (1.0 - p) * (1.0 - p).ln()) / 2f64.ln();
        let wa = 1.0 / (1e-6 + (h(2.0 / 3.0) + h(0.5)) / 2.0);
        let wb = 1.0 / (1e-6 + (h(0.8) + h(0.1)) / 2.0);
        assert!(
            (w[0] - wa).abs() < 1e-3 && (w[1] - wb).abs() < 1e-3,
            "{w:?} vs {wa} {wb}"
        );
        // px0: Q(0) = (wa*2/3 + wb*0.8)/(wa+wb) > 0.5 -> 0; px1: Q(0) = (wa*0.5 + wb*0.1)/.. < 0.5 -> 1.
        assert_eq!(out, [0, 1]);
        // A threshold above the fused maximum leaves the pixel unlabelled.
        let q1 = (wa * 0.5 + wb * 0.9) / (wa + wb);
        fuse_soft(&[sa, sb], 2, 2, (q1 + 0.01) as f32, &mut out);
        assert_eq!(out[1], I);
    }

    #[test]
    fn soft_fusion_of_one_source_ties_and_all_other_pixels() {
        // One source, 3 classes (a->0, b->1, c->other), 3 pixels: a clear 1, a tie between the
        // two target classes (the first wins), and a pixel all of whose mass is on `other`.
        let p = [0.1, 0.4, 0.0, 0.8, 0.4, 0.0, 0.1, 0.2, 1.0];
        let s = SoftSource {
            probs: &p,
            to_target: &[0, 1, I],
        };
        let mut out = [9; 3];
        fuse_soft(&[s], 2, 3, 0.0, &mut out);
        assert_eq!(out, [1, 0, I]);
    }
}
