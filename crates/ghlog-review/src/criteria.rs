//! What makes a frame worth a person's time, each criterion a number within 0..1 (higher: more
//! doubtful), from the frame's own maps and its topic's previous frame:
//!
//! - disagreement: the share of pixels where the sources' converted predictions are not all
//!   equal (needs the per-source topics of `--keep-sources`);
//! - low confidence: `1 - mean(confidence) / 255` over every pixel of the confidence map of
//!   `--maps` (an unlabelled pixel has confidence 0, so it counts as fully doubtful);
//! - flicker: `max(0, label_change - image_change)`, where `label_change` is the share of
//!   pixels whose fused label differs from the previous frame of the topic and `image_change`
//!   the mean absolute difference of the two frames' 32x24 grey thumbnails over 255: labels
//!   that change where the image barely does (the first frame of a topic: 0);
//! - rarity: `sum_c share_c * r_c` over the target classes, `share_c` the frame's share of
//!   pixels labelled `c` and `r_c = ln(1 / P_c) / max_c' ln(1 / P_c')`, `P_c` class `c`'s share
//!   of all labelled pixels of the inputs (from their metadata): frames rich in rare classes.

use serde::Serialize;

/// The criteria of one frame (`None`: the log lacks what it needs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Criteria {
    /// Share of pixels where the sources differ.
    pub disagreement: Option<f64>,
    /// One less the mean confidence.
    pub low_confidence: Option<f64>,
    /// Label change beyond image change.
    pub flicker: Option<f64>,
    /// Share of rare classes.
    pub rarity: Option<f64>,
}

/// How much each criterion weighs in a frame's score.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Weights {
    /// Of disagreement.
    pub disagreement: f64,
    /// Of low confidence.
    pub low_confidence: f64,
    /// Of flicker.
    pub flicker: f64,
    /// Of rarity.
    pub rarity: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            disagreement: 1.0,
            low_confidence: 1.0,
            flicker: 1.0,
            rarity: 1.0,
        }
    }
}

/// Why a `--weights` value is not one.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`--weights {given}`: {reason}; give `criterion=weight` pairs, e.g. `disagreement=2,flicker=0` (criteria: disagreement, confidence, flicker, rarity; weights at least 0)")]
pub struct BadWeights {
    /// The value given.
    pub given: String,
    /// What is wrong.
    pub reason: String,
}

impl std::str::FromStr for Weights {
    type Err = BadWeights;

    /// `name=w,...`: the named criteria get those weights, the others keep 1.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| BadWeights {
            given: s.to_string(),
            reason,
        };
        let mut w = Weights::default();
        for part in s.split(',') {
            let (name, v) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("`{part}` is not `criterion=weight`")))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| bad(format!("`{v}` is not a number")))?;
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!("{v} is not a weight")));
            }
            match name.trim() {
                "disagreement" => w.disagreement = v,
                "confidence" | "low_confidence" => w.low_confidence = v,
                "flicker" => w.flicker = v,
                "rarity" => w.rarity = v,
                other => return Err(bad(format!("`{other}` is no criterion"))),
            }
        }
        Ok(w)
    }
}

impl Weights {
    /// The weighted sum of the criteria a frame has (a missing one adds nothing).
    pub fn score(&self, c: &Criteria) -> f64 {
        [
            (self.disagreement, c.disagreement),
            (self.low_confidence, c.low_confidence),
            (self.flicker, c.flicker),
            (self.rarity, c.rarity),
        ]
        .iter()
        .map(|(w, v)| w * v.unwrap_or(0.0))
        .sum()
    }
}

/// Share of pixels where the sources' predictions are not all equal (`None` without sources).
pub fn disagreement(sources: &[Vec<u8>]) -> Option<f64> {
    let first = sources.first()?;
    if first.is_empty() {
        return Some(0.0);
    }
    let rest = sources.get(1..).unwrap_or_default();
    let differ = first
        .iter()
        .enumerate()
        .filter(|&(i, v)| rest.iter().any(|s| s.get(i) != Some(v)))
        .count();
    Some(differ as f64 / first.len() as f64)
}

/// `1 - mean(confidence) / 255`.
pub fn low_confidence(confidence: &[u8]) -> f64 {
    if confidence.is_empty() {
        return 0.0;
    }
    let sum: u64 = confidence.iter().map(|&v| u64::from(v)).sum();
    1.0 - sum as f64 / (255.0 * confidence.len() as f64)
}

/// Thumbnail width and height.
pub const THUMB: (usize, usize) = (32, 24);

/// A 32x24 grey thumbnail of an RGB8 frame (box average of each cell, luma 0.299/0.587/0.114).
#[allow(
    clippy::indexing_slicing,
    reason = "`rgb` holds `width * height` pixels (checked first), `y < height`, `x < width`, \
              `ty < th` and `tx < tw`"
)]
pub fn thumbnail(rgb: &[u8], width: usize, height: usize) -> Vec<u8> {
    let (tw, th) = THUMB;
    let mut out = vec![0u8; tw * th];
    if width == 0 || height == 0 || rgb.len() < width * height * 3 {
        return out;
    }
    for ty in 0..th {
        let (y0, y1) = (
            ty * height / th,
            ((ty + 1) * height / th).max(ty * height / th + 1),
        );
        for tx in 0..tw {
            let (x0, x1) = (
                tx * width / tw,
                ((tx + 1) * width / tw).max(tx * width / tw + 1),
            );
            let (mut sum, mut n) = (0f64, 0f64);
            for y in y0..y1.min(height) {
                for x in x0..x1.min(width) {
                    let p = &rgb[(y * width + x) * 3..][..3];
                    sum +=
                        0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
                    n += 1.0;
                }
            }
            out[ty * tw + tx] = if n > 0.0 { (sum / n).round() as u8 } else { 0 };
        }
    }
    out
}

/// `max(0, label_change - image_change)` between a topic's previous frame and this one (both
/// labels of one size; another size: 0).
pub fn flicker(prev_labels: &[u8], labels: &[u8], prev_thumb: &[u8], thumb: &[u8]) -> f64 {
    if prev_labels.len() != labels.len() || labels.is_empty() {
        return 0.0;
    }
    let changed = prev_labels
        .iter()
        .zip(labels)
        .filter(|(a, b)| a != b)
        .count();
    let label_change = changed as f64 / labels.len() as f64;
    let diff: u64 = prev_thumb
        .iter()
        .zip(thumb)
        .map(|(&a, &b)| u64::from(a.abs_diff(b)))
        .sum();
    let image_change = diff as f64 / (255.0 * thumb.len().max(1) as f64);
    (label_change - image_change).max(0.0)
}

/// The rarity weight `r_c` of each class from its pixel count over the inputs (`None` when no
/// class has a pixel).
pub fn rarity_weights(counts: &[u64]) -> Option<Vec<f64>> {
    let total: u64 = counts.iter().sum();
    if total == 0 {
        return None;
    }
    let info: Vec<f64> = counts
        .iter()
        .map(|&n| {
            if n == 0 {
                // A class never labelled: as rare as one pixel of it would be.
                (total as f64).ln()
            } else {
                (total as f64 / n as f64).ln()
            }
        })
        .collect();
    let max = info.iter().copied().fold(0.0, f64::max);
    Some(if max > 0.0 {
        info.iter().map(|v| v / max).collect()
    } else {
        vec![0.0; counts.len()]
    })
}

/// `sum_c share_c * r_c` of a frame's fused labels.
pub fn rarity(labels: &[u8], weights: &[f64]) -> f64 {
    if labels.is_empty() {
        return 0.0;
    }
    let sum: f64 = labels
        .iter()
        .filter_map(|&l| weights.get(usize::from(l)))
        .sum();
    sum / labels.len() as f64
}

#[cfg(test)]
mod tests {
    use ghlog_labels::IGNORE;

    use super::*;

    #[test]
    fn disagreement_counts_pixels_where_any_source_differs() {
        let s = vec![vec![0, 1, 2, 2], vec![0, 1, 1, 2], vec![0, 2, 2, 2]];
        assert_eq!(disagreement(&s), Some(0.5));
        assert_eq!(disagreement(&[]), None);
        assert_eq!(disagreement(&[vec![1, 2]]), Some(0.0));
    }

    #[test]
    fn confidence_flicker_and_rarity_by_hand() {
        assert!((low_confidence(&[255, 0]) - 0.5).abs() < 1e-12);
        // Half the labels change, the image does not: flicker 0.5; the same label change
        // with an image change of 0.5: nothing.
        let (a, b) = ([0, 0, 1, 1], [0, 1, 1, 0]);
        let t0 = vec![100u8; 4];
        assert!((flicker(&a, &b, &t0, &t0) - 0.5).abs() < 1e-12);
        let t1: Vec<u8> = t0.iter().map(|v| v + 127).collect();
        assert!(flicker(&a, &b, &t0, &t1) < 1e-2);
        assert_eq!(flicker(&a, &b[..3], &t0, &t0), 0.0);
        // Counts 90, 9, 1: the rarest class weighs 1, the commonest ln(100/90)/ln(100).
        let w = rarity_weights(&[90, 9, 1]).unwrap();
        assert!((w[2] - 1.0).abs() < 1e-12);
        assert!((w[0] - (100.0f64 / 90.0).ln() / 100f64.ln()).abs() < 1e-12);
        assert!((rarity(&[2, 2, IGNORE, 0], &w) - (2.0 + w[0]) / 4.0).abs() < 1e-12);
        assert_eq!(rarity_weights(&[0, 0]), None);
    }

    #[test]
    fn thumbnails_average_cells_and_weights_parse() {
        let rgb = vec![200u8; 64 * 48 * 3];
        assert!(thumbnail(&rgb, 64, 48).iter().all(|&v| v == 200));
        let w: Weights = "disagreement=2,flicker=0".parse().unwrap_or_default();
        assert_eq!((w.disagreement, w.flicker, w.rarity), (2.0, 0.0, 1.0));
        assert!("speed=1".parse::<Weights>().is_err());
        assert!("flicker=-1".parse::<Weights>().is_err());
        let c = Criteria {
            disagreement: Some(0.5),
            low_confidence: None,
            flicker: Some(1.0),
            rarity: Some(0.25),
        };
        assert!((w.score(&c) - 1.25).abs() < 1e-12);
    }
}
