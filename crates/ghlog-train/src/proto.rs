//! Prototype-based pseudo-label denoising (paper eq. 8-10, after Zhang et al. 2021).
//!
//! - Prototypes (eq. 8): `eta_c` is the mean feature `f` over every pixel of the training set
//!   whose current label is `c` ([`PrototypeSum`], summed in `f64`).
//! - Weights (eq. 10): `omega_c = softmax_c(-||f - eta_c|| / tau)` (Euclidean distance). A class
//!   without any labelled pixel has no prototype and weight 0.
//! - Update (eq. 9): `q_c = omega_c p_c / sum_c' omega_c' p_c'`; the new label is `argmax_c q_c`
//!   (first maximum) where `max_c q_c > alpha`, else ignore.
//!
//! [`UpdateRule`] switches the parts as the paper's ablation does: without denoising `q = p`
//! and `alpha` is not applied; the confidence threshold, when on, additionally keeps a label
//! only where the model's own `max_c p_c` is above it.

use ghlog_labels::IGNORE;

/// Running sums for the prototypes of `classes` classes in a `dim`-dimensional feature space.
#[derive(Debug, Clone, PartialEq)]
pub struct PrototypeSum {
    dim: usize,
    classes: usize,
    sums: Vec<f64>,
    counts: Vec<u64>,
}

/// Class prototypes; `None` for a class no pixel was labelled with.
#[derive(Debug, Clone, PartialEq)]
pub struct Prototypes {
    /// Feature dimension.
    pub dim: usize,
    /// One centre per class.
    pub centres: Vec<Option<Vec<f32>>>,
    /// Pixels behind each centre.
    pub counts: Vec<u64>,
}

impl PrototypeSum {
    /// Empty sums.
    pub fn new(dim: usize, classes: usize) -> Self {
        Self {
            dim,
            classes,
            sums: vec![0.0; dim * classes],
            counts: vec![0; classes],
        }
    }

    /// Adds one image: features `[dim, P]` (channel planes) and labels `[P]`.
    #[allow(
        clippy::indexing_slicing,
        reason = "`feat` is `[dim, P]` for the `P = labels.len()` labels (debug-asserted), and `c < classes` indexes the `classes` counts and `dim * classes` sums"
    )]
    pub fn add(&mut self, feat: &[f32], labels: &[u8]) {
        let p = labels.len();
        debug_assert_eq!(feat.len(), self.dim * p);
        for (i, &c) in labels.iter().enumerate() {
            let c = c as usize;
            if c >= self.classes {
                continue;
            }
            self.counts[c] += 1;
            for d in 0..self.dim {
                self.sums[c * self.dim + d] += f64::from(feat[d * p + i]);
            }
        }
    }

    /// The means.
    #[allow(
        clippy::indexing_slicing,
        reason = "`c < classes` and `d < dim` index the `classes` counts and `dim * classes` sums"
    )]
    pub fn finish(&self) -> Prototypes {
        let centres = (0..self.classes)
            .map(|c| {
                (self.counts[c] > 0).then(|| {
                    (0..self.dim)
                        .map(|d| (self.sums[c * self.dim + d] / self.counts[c] as f64) as f32)
                        .collect()
                })
            })
            .collect();
        Prototypes {
            dim: self.dim,
            centres,
            counts: self.counts.clone(),
        }
    }
}

/// Which parts of the label update run, and their parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UpdateRule {
    /// Rectify the probabilities with the prototypes' weights (eq. 9-10).
    pub denoise: bool,
    /// Temperature `tau` of eq. 10.
    pub tau: f32,
    /// Threshold `alpha` of eq. 9.
    pub alpha: f32,
    /// Confidence thresholding: keep a label only where `max_c p_c` exceeds this.
    pub confidence: Option<f32>,
}

impl Default for UpdateRule {
    fn default() -> Self {
        Self {
            denoise: true,
            tau: 1.0,
            alpha: 0.9,
            confidence: Some(0.9),
        }
    }
}

/// New labels for one image from its class probabilities `[C, P]` (softmax of the main
/// branch) and features `[dim, P]`.
#[allow(
    clippy::indexing_slicing,
    reason = "`probs` is `[C, P]` (debug-asserted) and `feat` `[dim, P]` for the `P = out.len()` pixels, the network's outputs, `q` has one entry per class and every centre `dim` entries"
)]
pub fn update_labels(
    probs: &[f32],
    feat: &[f32],
    protos: &Prototypes,
    rule: &UpdateRule,
    out: &mut [u8],
) {
    let p = out.len();
    let classes = protos.centres.len();
    debug_assert_eq!(probs.len(), classes * p);
    let mut q = vec![0.0f32; classes];
    for (i, o) in out.iter_mut().enumerate() {
        let mut best_p = 0.0f32;
        for c in 0..classes {
            best_p = best_p.max(probs[c * p + i]);
        }
        if rule.denoise {
            // Distances, then a softmax of -d / tau over the classes with a prototype.
            let mut d_min = f32::INFINITY;
            for (c, centre) in protos.centres.iter().enumerate() {
                q[c] = match centre {
                    Some(eta) => {
                        let d2: f32 = (0..protos.dim)
                            .map(|k| {
                                let v = feat[k * p + i] - eta[k];
                                v * v
                            })
                            .sum();
                        let d = d2.sqrt();
                        d_min = d_min.min(d);
                        d
                    }
                    None => f32::INFINITY,
                };
            }
            let mut z = 0.0f32;
            for d in q.iter_mut() {
                // Shifted by the smallest distance for stability; the softmax is unchanged.
                *d = if d.is_finite() {
                    (-(*d - d_min) / rule.tau).exp()
                } else {
                    0.0
                };
                z += *d;
            }
            for (c, w) in q.iter_mut().enumerate() {
                *w = *w / z * probs[c * p + i];
            }
        } else {
            for (c, v) in q.iter_mut().enumerate() {
                *v = probs[c * p + i];
            }
        }
        let mu: f32 = q.iter().sum();
        let (mut arg, mut max) = (0usize, f32::NEG_INFINITY);
        for (c, &v) in q.iter().enumerate() {
            if v > max {
                (arg, max) = (c, v);
            }
        }
        let keep_rect = !rule.denoise || (mu > 0.0 && max / mu > rule.alpha);
        let keep_conf = rule.confidence.is_none_or(|t| best_p > t);
        *o = if keep_rect && keep_conf {
            arg as u8
        } else {
            IGNORE
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototypes_are_class_means_over_all_images() {
        // dim 2, 2 classes; image A: 3 pixels, image B: 1 pixel.
        let mut s = PrototypeSum::new(2, 2);
        // Features as planes: d0 = [1, 3, 10], d1 = [2, 4, 20]; labels 0, 0, ignore.
        s.add(&[1.0, 3.0, 10.0, 2.0, 4.0, 20.0], &[0, 0, IGNORE]);
        s.add(&[5.0, 6.0], &[0]);
        let p = s.finish();
        // Class 0: mean of (1,2), (3,4), (5,6) = (3, 4). Class 1: no pixel.
        assert_eq!(p.centres[0], Some(vec![3.0, 4.0]));
        assert_eq!(p.centres[1], None);
        assert_eq!(p.counts, vec![3, 0]);
    }

    fn protos() -> Prototypes {
        Prototypes {
            dim: 1,
            centres: vec![Some(vec![0.0]), Some(vec![2.0])],
            counts: vec![1, 1],
        }
    }

    #[test]
    fn rectified_update_by_hand() {
        // Two pixels, 1-d features 0 and 1.5, probabilities (0.6, 0.4) and (0.95, 0.05).
        let probs = [0.6, 0.95, 0.4, 0.05];
        let feat = [0.0, 1.5];
        let rule = UpdateRule {
            denoise: true,
            tau: 1.0,
            alpha: 0.7,
            confidence: None,
        };
        let mut out = [0u8; 2];
        update_labels(&probs, &feat, &protos(), &rule, &mut out);
        // Pixel 0: d = (0, 2), omega = (1, e^-2) / (1 + e^-2); q ~ (0.6, 0.4 e^-2) normalised:
        // 0.6 / (0.6 + 0.0541) = 0.917 > 0.7 -> class 0.
        // Pixel 1: d = (1.5, 0.5), omega ~ (e^-1.5, e^-0.5); q ~ (0.95 e^-1.5, 0.05 e^-0.5):
        // 0.2120 / (0.2120 + 0.0303) = 0.875 > 0.7 -> class 0.
        assert_eq!(out, [0, 0]);
        let q0 = 0.6 / (0.6 + 0.4 * (-2.0f32).exp());
        let q1 = 0.95 * (-1.5f32).exp() / (0.95 * (-1.5f32).exp() + 0.05 * (-0.5f32).exp());
        assert!((q0 - 0.917).abs() < 1e-3 && (q1 - 0.875).abs() < 1e-3);
        // alpha between the two: pixel 1 is dropped.
        let rule = UpdateRule { alpha: 0.9, ..rule };
        update_labels(&probs, &feat, &protos(), &rule, &mut out);
        assert_eq!(out, [0, IGNORE]);
        // The prototypes can overturn the argmax: feature at class 1's centre, p = (0.55, 0.45).
        let mut one = [0u8; 1];
        update_labels(
            &[0.55, 0.45],
            &[2.0],
            &protos(),
            &UpdateRule { alpha: 0.5, ..rule },
            &mut one,
        );
        // omega = (e^-2, 1) / z; q ~ (0.55 e^-2, 0.45) -> class 1 with 0.45 / 0.5244 = 0.858.
        assert_eq!(one, [1]);
    }

    #[test]
    fn switches_without_denoising_and_with_confidence() {
        let probs = [0.6, 0.95, 0.4, 0.05];
        let feat = [0.0, 1.5];
        let mut out = [0u8; 2];
        // Plain argmax, no threshold at all.
        let plain = UpdateRule {
            denoise: false,
            tau: 1.0,
            alpha: 0.99,
            confidence: None,
        };
        update_labels(&probs, &feat, &protos(), &plain, &mut out);
        assert_eq!(out, [0, 0]);
        // Confidence 0.9 keeps only the confident pixel.
        let conf = UpdateRule {
            confidence: Some(0.9),
            ..plain
        };
        update_labels(&probs, &feat, &protos(), &conf, &mut out);
        assert_eq!(out, [IGNORE, 0]);
        // A class without a prototype can not be chosen when denoising.
        let half = Prototypes {
            dim: 1,
            centres: vec![None, Some(vec![2.0])],
            counts: vec![0, 1],
        };
        let rule = UpdateRule {
            denoise: true,
            alpha: 0.5,
            confidence: None,
            tau: 1.0,
        };
        update_labels(&probs, &feat, &half, &rule, &mut out);
        assert_eq!(out, [1, 1]);
    }
}
