//! Fusion of per-source predictions, already converted to target class ids, into pseudo-labels.
//! Pure functions on slices; `IGNORE` (255) marks pixels left unlabelled.
//!
//! - [`fuse_unanimous`] (paper eq. 5): a pixel gets class `c` only where every source says `c`
//!   and `c` is not other.
//! - [`fuse_majority`]: more than half of the sources say `c` (not other).
//! - Confidence: a source's vote for class `c` counts only where its maximum softmax probability
//!   is at least the threshold of `c` (`thresholds[c]`, one per target class; a missing entry
//!   is 0); with unanimity a pixel then needs every source to vote, confidently.
//! - The doubt maps of a fused label ([`agreement`], [`vote_confidence`]): per pixel the number
//!   of sources whose prediction is the fused class, and the fused label's confidence: for
//!   unanimity and majority the minimum of the maximum softmax probabilities of the sources
//!   whose vote made it (prediction = fused class, confidence at least its threshold); for
//!   soft fusion the fused distribution's maximum `max_c Q(c)` ([`fuse_soft`] writes it). Both
//!   are 0 where the pixel is unlabelled.
//! - [`fuse_weighted`]: each source's vote for class `c` weighs `w_s(c)`, its measured
//!   reliability for `c` on hand-labelled frames ([`Reliability`], written by `ghlog score
//!   --reliability-out`); the support of `c` is `sum_{s votes c} w_s(c) / sum_s w_s(c)`, the
//!   share of the class's total reliability that voted for it, and the label is the class of
//!   largest support (first maximum wins) where that support is at least `min_support`, else
//!   `IGNORE` (a class no source is reliable for, `sum_s w_s(c) = 0`, is never given). With
//!   equal weights and `min_support` just above 0.5 this is majority fusion.
//! - [`fuse_soft`] (MS2PL, arXiv 2303.00979), the formula implemented:
//!   for source `i` with softmax `p_i(k)` over its classes `k` and conversion `xi_i`, the
//!   target score of class `c` is `s_i(c) = max { p_i(k) : xi_i(k) = c }` (0 when no class maps
//!   to `c`), renormalised over the target classes: `q_i(c) = s_i(c) / sum_c' s_i(c')` (a pixel
//!   where every class of the source maps to other gives `q_i = 0`). The source's weight is the
//!   inverse of its mean normalised entropy over the frame,
//!   `w_i = 1 / (eps + mean_pixels(H(q_i) / ln C))`, `eps = 1e-6`, `C` the number of target
//!   classes. The fused distribution is `Q(c) = sum_i w_i q_i(c) / sum_i w_i` and the label is
//!   `argmax_c Q(c)` (first maximum wins), or `IGNORE` when `Q` is all zero or its maximum is
//!   below the threshold of that class.
//!
//! ```
//! use ghlog_fuse::fuse_unanimous;
//! use ghlog_labels::IGNORE;
//! let a = [0, 1, 2, IGNORE];
//! let b = [0, 2, 2, IGNORE];
//! let mut out = [0; 4];
//! fuse_unanimous(&[&a, &b], &[None, None], &[], &mut out);
//! assert_eq!(out, [0, IGNORE, 2, IGNORE]);
//! ```
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

use ghlog_labels::IGNORE;
use serde::{Deserialize, Serialize};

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
    /// Votes weighted by each source's measured reliability per class.
    Weighted,
}

/// The threshold of a class (0 where none is given).
fn threshold_of(thresholds: &[f32], label: u8) -> f32 {
    thresholds.get(usize::from(label)).copied().unwrap_or(0.0)
}

#[allow(
    clippy::indexing_slicing,
    reason = "`i` is a pixel of the frame, and a confidence plane has the frame's pixels"
)]
fn vote(label: u8, conf: Option<&[f32]>, i: usize, thresholds: &[f32]) -> u8 {
    match conf {
        Some(c) if c[i] < threshold_of(thresholds, label) => IGNORE,
        _ => label,
    }
}

/// Unanimity: `out[i] = c` where every source predicts `c != IGNORE` (with confidence at least
/// `thresholds[c]` where a confidence map is given), else `IGNORE`.
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction and confidence plane has the frame's pixels, `out.len()` (post-processing resizes every source to the frame first), and there is at least one source"
)]
pub fn fuse_unanimous(
    preds: &[&[u8]],
    confs: &[Option<&[f32]>],
    thresholds: &[f32],
    out: &mut [u8],
) {
    for (i, o) in out.iter_mut().enumerate() {
        let first = vote(preds[0][i], confs.first().copied().flatten(), i, thresholds);
        let agree =
            first != IGNORE
                && preds.iter().enumerate().skip(1).all(|(s, p)| {
                    vote(p[i], confs.get(s).copied().flatten(), i, thresholds) == first
                });
        *o = if agree { first } else { IGNORE };
    }
}

/// Majority: `out[i] = c` where more than half of all sources vote `c != IGNORE`, else
/// `IGNORE`. Low-confidence votes are abstentions but still count in the total.
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction and confidence plane has the frame's pixels, `out.len()` (post-processing resizes every source to the frame first); `counts` has an entry per `u8` label and `nt <= touched.len()`"
)]
pub fn fuse_majority(
    preds: &[&[u8]],
    confs: &[Option<&[f32]>],
    thresholds: &[f32],
    out: &mut [u8],
) {
    let m = preds.len();
    let mut counts = [0u16; 256];
    for (i, o) in out.iter_mut().enumerate() {
        let mut touched = [0u8; 16];
        let mut nt = 0;
        let mut best = IGNORE;
        for (s, p) in preds.iter().enumerate() {
            let v = vote(p[i], confs.get(s).copied().flatten(), i, thresholds);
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

/// Weighted vote: see the crate docs. `weights[s][c]` is source `s`'s weight for class `c`
/// (missing: 0).
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction and confidence plane has the frame's pixels, `out.len()` (post-processing resizes every source to the frame first)"
)]
pub fn fuse_weighted(
    preds: &[&[u8]],
    confs: &[Option<&[f32]>],
    thresholds: &[f32],
    weights: &[Vec<f32>],
    min_support: f32,
    out: &mut [u8],
) {
    let classes = weights.iter().map(Vec::len).max().unwrap_or(0);
    let totals: Vec<f32> = (0..classes)
        .map(|c| {
            weights
                .iter()
                .map(|w| w.get(c).copied().unwrap_or(0.0))
                .sum()
        })
        .collect();
    let mut support = vec![0f32; classes];
    for (i, o) in out.iter_mut().enumerate() {
        support.iter_mut().for_each(|v| *v = 0.0);
        for (s, p) in preds.iter().enumerate() {
            let v = vote(p[i], confs.get(s).copied().flatten(), i, thresholds);
            if let Some(slot) = support.get_mut(usize::from(v)) {
                *slot += weights
                    .get(s)
                    .and_then(|w| w.get(usize::from(v)))
                    .copied()
                    .unwrap_or(0.0);
            }
        }
        let mut best = IGNORE;
        let mut best_v = 0f32;
        for (c, (&v, &t)) in support.iter().zip(&totals).enumerate() {
            if t > 0.0 && v / t > best_v {
                best_v = v / t;
                best = c as u8;
            }
        }
        *o = if best != IGNORE && best_v >= min_support {
            best
        } else {
            IGNORE
        };
    }
}

/// How reliable each source is per target class, measured on hand-labelled frames (`ghlog
/// score --reliability-out`): the weights of [`fuse_weighted`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reliability {
    /// Target classes, ids 0, 1, 2, ...
    pub classes: Vec<String>,
    /// Hand-labelled frames the figures come from.
    pub frames: u64,
    /// Per source (by the name it was scored under, which must be its name in the models
    /// config): precision and IoU per class, `null` where undefined.
    pub sources: std::collections::BTreeMap<String, SourceReliability>,
}

/// One source's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceReliability {
    /// TP / (TP + FP) per class: of the pixels it gave the class, the share that are.
    pub precision: Vec<Option<f64>>,
    /// IoU per class (unlabelled pixels count as misses).
    pub iou: Vec<Option<f64>>,
}

/// Which figure weighs a vote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ReliabilityMetric {
    /// Precision per class.
    #[default]
    Precision,
    /// IoU per class.
    Iou,
}

impl Reliability {
    /// The weights of `source` per class (undefined figures: 0), or `None` for a source the
    /// file does not have.
    pub fn weights(&self, source: &str, metric: ReliabilityMetric) -> Option<Vec<f32>> {
        let s = self.sources.get(source)?;
        let v = match metric {
            ReliabilityMetric::Precision => &s.precision,
            ReliabilityMetric::Iou => &s.iou,
        };
        Some(v.iter().map(|x| x.unwrap_or(0.0) as f32).collect())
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
/// formula. Writes the fused distribution's maximum into `confidence` where given (0 where
/// unlabelled), and into `distribution` where given the soft target of every labelled pixel:
/// `Q` renormalised to sum 1 and quantised to 0-255 (`round(255 Q(c) / sum_c' Q(c'))`),
/// interleaved `[pixels, classes]`, all zero where the pixel is unlabelled. Returns the source
/// weights used.
#[allow(
    clippy::indexing_slicing,
    reason = "every source's `probs` is `[to_target.len(), pixels]`, `q` is `[classes, pixels]` and only targets below `classes` are written, `confidence` has `pixels` entries and `distribution` `pixels * classes`"
)]
pub fn fuse_soft(
    sources: &[SoftSource<'_>],
    classes: usize,
    pixels: usize,
    thresholds: &[f32],
    out: &mut [u8],
    mut confidence: Option<&mut [f32]>,
    mut distribution: Option<&mut [u8]>,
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
    let mut fused = vec![0f64; classes];
    for (i, o) in out.iter_mut().enumerate().take(pixels) {
        let mut best = IGNORE;
        let mut best_v = 0f64;
        for (c, slot) in fused.iter_mut().enumerate() {
            let v: f64 = qs
                .iter()
                .zip(&weights)
                .map(|(q, w)| w * f64::from(q[c * pixels + i]))
                .sum::<f64>()
                / wsum;
            *slot = v;
            if v > best_v {
                best_v = v;
                best = c as u8;
            }
        }
        let keep = best_v > 0.0 && best_v >= f64::from(threshold_of(thresholds, best));
        *o = if keep { best } else { IGNORE };
        if let Some(c) = confidence.as_deref_mut() {
            c[i] = if keep { best_v as f32 } else { 0.0 };
        }
        if let Some(d) = distribution.as_deref_mut() {
            let total: f64 = fused.iter().sum();
            for (c, &v) in fused.iter().enumerate() {
                d[i * classes + c] = if keep {
                    (255.0 * v / total).round() as u8
                } else {
                    0
                };
            }
        }
    }
    weights
}

/// Per pixel, how many sources predict the fused class (0 where `fused` is `IGNORE`).
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction plane has the pixels of `fused`"
)]
pub fn agreement(preds: &[&[u8]], fused: &[u8], out: &mut [u8]) {
    for (i, (o, &f)) in out.iter_mut().zip(fused).enumerate() {
        *o = if f == IGNORE {
            0
        } else {
            preds.iter().filter(|p| p[i] == f).count().min(255) as u8
        };
    }
}

/// The confidence of a fused label from unanimity or majority: per pixel the minimum maximum
/// softmax probability of the sources whose vote made it (prediction = fused class, confidence
/// at least its threshold); 0 where `fused` is `IGNORE`. A source without a confidence map
/// counts as 1.
#[allow(
    clippy::indexing_slicing,
    reason = "every prediction and confidence plane has the frame's pixels, the pixels of `fused` (post-processing resizes every source to the frame first)"
)]
pub fn vote_confidence(
    preds: &[&[u8]],
    confs: &[Option<&[f32]>],
    thresholds: &[f32],
    fused: &[u8],
    out: &mut [f32],
) {
    for (i, (o, &f)) in out.iter_mut().zip(fused).enumerate() {
        if f == IGNORE {
            *o = 0.0;
            continue;
        }
        let t = threshold_of(thresholds, f);
        *o = preds
            .iter()
            .enumerate()
            .filter(|(_, p)| p[i] == f)
            .map(|(s, _)| confs.get(s).copied().flatten().map_or(1.0, |c| c[i]))
            .filter(|&c| c >= t)
            .fold(1.0, f32::min);
    }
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
        fuse_unanimous(&[&a, &b, &c], &[None, None, None], &[], &mut out);
        assert_eq!(out, [0, I, I, I, 1]);
        // One source: its own labels.
        fuse_unanimous(&[&a], &[None], &[], &mut out);
        assert_eq!(out, a);
    }

    #[test]
    fn a_low_confidence_vote_breaks_unanimity() {
        let a = [0, 0];
        let b = [0, 0];
        let conf_b = [0.9, 0.4];
        let mut out = [9; 2];
        fuse_unanimous(&[&a, &b], &[None, Some(&conf_b)], &[0.5], &mut out);
        assert_eq!(out, [0, I]);
        // A threshold of another class leaves class 0 alone.
        fuse_unanimous(&[&a, &b], &[None, Some(&conf_b)], &[0.0, 0.95], &mut out);
        assert_eq!(out, [0, 0]);
    }

    #[test]
    fn majority_needs_more_than_half_and_ties_are_unlabelled() {
        let a = [0, 0, 1, I, 2];
        let b = [0, 1, 1, I, 2];
        let c = [1, 2, 0, 0, I];
        let d = [1, 2, 0, 0, I];
        let mut out = [9; 5];
        fuse_majority(&[&a, &b, &c], &[None, None, None], &[], &mut out);
        assert_eq!(out, [0, I, 1, I, 2]);
        // 2 of 4 is not more than half: ties give nothing.
        fuse_majority(&[&a, &b, &c, &d], &[None; 4], &[], &mut out);
        assert_eq!(out, [I, I, I, I, I]);
        // All-other pixels stay unlabelled.
        fuse_majority(&[&[I, I], &[I, I]], &[None, None], &[], &mut out[..2]);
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
        let mut conf = [9f32; 2];
        let mut dist = [9u8; 4];
        let w = fuse_soft(
            &[sa, sb],
            2,
            2,
            &[],
            &mut out,
            Some(&mut conf),
            Some(&mut dist),
        );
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
        let q0 = (wa * 2.0 / 3.0 + wb * 0.8) / (wa + wb);
        let q1 = (wa * 0.5 + wb * 0.9) / (wa + wb);
        assert!((f64::from(conf[0]) - q0).abs() < 1e-5 && (f64::from(conf[1]) - q1).abs() < 1e-5);
        // Both sources put all their mass on the target classes, so Q sums to 1 and the soft
        // targets are Q itself, quantised: px0 (q0, 1 - q0), px1 (1 - q1, q1).
        let u8_of = |v: f64| (255.0 * v).round() as u8;
        assert_eq!(
            dist,
            [u8_of(q0), u8_of(1.0 - q0), u8_of(1.0 - q1), u8_of(q1)]
        );
        // A threshold of class 1 above the fused maximum leaves that pixel unlabelled (and its
        // confidence 0), class 0's pixel keeps its label.
        fuse_soft(
            &[sa, sb],
            2,
            2,
            &[0.0, (q1 + 0.01) as f32],
            &mut out,
            Some(&mut conf),
            Some(&mut dist),
        );
        assert_eq!(out, [0, I]);
        assert_eq!(conf[1], 0.0);
        // The unlabelled pixel has no soft target.
        assert_eq!(&dist[2..], &[0, 0]);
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
        let mut dist = [9u8; 6];
        fuse_soft(&[s], 2, 3, &[], &mut out, None, Some(&mut dist));
        assert_eq!(out, [1, 0, I]);
        // One source's Q is its own renormalised scores: px0 (0.1, 0.8) / 0.9, px1 a tie.
        assert_eq!(dist, [28, 227, 128, 128, 0, 0]);
    }

    #[test]
    fn agreement_counts_the_sources_of_the_fused_class_and_confidence_is_their_minimum() {
        let a = [0, 1, 2, 0];
        let b = [0, 1, 1, 0];
        let c = [0, 2, 1, I];
        let ca = [0.9, 0.8, 0.7, 0.6];
        let cb = [0.5, 0.95, 0.6, 0.9];
        let cc = [0.7, 0.9, 0.99, 0.9];
        let preds: [&[u8]; 3] = [&a, &b, &c];
        let confs = [Some(&ca[..]), Some(&cb[..]), Some(&cc[..])];
        let mut fused = [9; 4];
        fuse_majority(&preds, &confs, &[], &mut fused);
        assert_eq!(fused, [0, 1, 1, 0]);
        let mut agree = [9; 4];
        agreement(&preds, &fused, &mut agree);
        assert_eq!(agree, [3, 2, 2, 2]);
        let mut conf = [9f32; 4];
        vote_confidence(&preds, &confs, &[], &fused, &mut conf);
        assert_eq!(conf, [0.5, 0.8, 0.6, 0.6]);
        // A vote below its class's threshold made nothing: pixel 0's source b (0.5) is left
        // out of the minimum; unlabelled pixels have 0 for both.
        vote_confidence(&preds, &confs, &[0.55], &fused, &mut conf);
        assert_eq!(conf[0], 0.7);
        let unlabelled = [I, 1, I, I];
        agreement(&preds, &unlabelled, &mut agree);
        vote_confidence(&preds, &confs, &[], &unlabelled, &mut conf);
        assert_eq!((agree[0], conf[0], agree[1]), (0, 0.0, 2));
    }

    #[test]
    fn weighted_votes_follow_the_reliability_and_the_minimum_support() {
        // Two classes. Source a is reliable for class 0 only, b for class 1 only, c for both.
        let a = [0, 1, 0, 1];
        let b = [1, 1, 0, 0];
        let c = [0, 0, 1, 1];
        let w = vec![vec![0.9, 0.1], vec![0.1, 0.9], vec![0.5, 0.5]];
        let preds: [&[u8]; 3] = [&a, &b, &c];
        let mut out = [9; 4];
        fuse_weighted(&preds, &[None; 3], &[], &w, 0.5, &mut out);
        // Pixel 0: class 0 gets (0.9 + 0.5) / 1.5, class 1 gets 0.1 / 1.5 -> 0.
        // Pixel 1: 0 gets 0.5 / 1.5, 1 gets (0.1 + 0.9) / 1.5 -> 1.
        // Pixel 2: 0 gets (0.9 + 0.1) / 1.5, 1 gets 0.5 / 1.5 -> 0.
        // Pixel 3: 0 gets 0.1 / 1.5, 1 gets (0.1 + 0.5) / 1.5 = 0.4 < 0.5 -> unlabelled.
        assert_eq!(out, [0, 1, 0, I]);
        fuse_weighted(&preds, &[None; 3], &[], &w, 0.35, &mut out);
        assert_eq!(out[3], 1);
        // Equal weights: majority.
        let eq = vec![vec![1.0, 1.0]; 3];
        let mut maj = [9; 4];
        fuse_weighted(&preds, &[None; 3], &[], &eq, 0.51, &mut out);
        fuse_majority(&preds, &[None; 3], &[], &mut maj);
        assert_eq!(out, maj);
        // A class no source is reliable for is never given; other never is.
        let none = vec![vec![1.0, 0.0]; 3];
        fuse_weighted(
            &[&[1, 1], &[1, I], &[1, 0]],
            &[None; 3],
            &[],
            &none,
            0.0,
            &mut out[..2],
        );
        assert_eq!(&out[..2], &[I, 0]);
    }
}
