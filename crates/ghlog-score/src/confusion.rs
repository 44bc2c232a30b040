//! The confusion matrix and the figures derived from it. Pure: no I/O.

use serde::Serialize;

/// Counts of (true class, predicted class) over scored pixels. Column `n` counts scored pixels
/// the prediction left unlabelled (a pseudo-label's 255, or any id outside the target classes).
///
/// A pixel is scored when its ground truth is one of the target classes; pixels whose ground
/// truth is `ignore` or another id take no part in any count.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfusionMatrix {
    n: usize,
    ignore: u8,
    /// Row-major `n x (n + 1)`.
    counts: Vec<u64>,
}

impl ConfusionMatrix {
    /// An empty matrix for `n` target classes (ids `0..n`, at most 255) and the id that marks
    /// ignored pixels (a ground truth of `ignore` is not scored; a prediction of `ignore` is
    /// unlabelled, as is any prediction outside `0..n`).
    pub fn new(n: usize, ignore: u8) -> Self {
        let n = n.min(255);
        Self {
            n,
            ignore,
            counts: vec![0; n * (n + 1)],
        }
    }

    /// The ignore id.
    pub fn ignore(&self) -> u8 {
        self.ignore
    }

    /// Number of target classes.
    pub fn classes(&self) -> usize {
        self.n
    }

    /// The count of true class `t` predicted as `p` (`p == n`: unlabelled).
    pub fn get(&self, t: usize, p: usize) -> u64 {
        let at = (p <= self.n).then(|| t * (self.n + 1) + p);
        at.and_then(|i| self.counts.get(i)).copied().unwrap_or(0)
    }

    /// Adds one frame. `truth` and `pred` have the same length (the caller resizes first).
    pub fn add_frame(&mut self, truth: &[u8], pred: &[u8]) {
        debug_assert_eq!(truth.len(), pred.len());
        let n = self.n;
        let stride = n + 1;
        // Count into a dense 256x256 table first: one increment per pixel, no branches on the
        // class count; then fold it into the matrix.
        let mut table = vec![0u64; 256 * 256];
        for (&t, &p) in truth.iter().zip(pred) {
            if let Some(c) = table.get_mut((usize::from(t) << 8) | usize::from(p)) {
                *c += 1;
            }
        }
        let ignore = usize::from(self.ignore);
        let rows = table.chunks_exact(256).take(n).enumerate();
        for (t, row) in rows.filter(|&(t, _)| t != ignore) {
            for (p, &c) in row.iter().enumerate() {
                if c == 0 {
                    continue;
                }
                let col = if p < n && p != ignore { p } else { n };
                if let Some(cell) = self.counts.get_mut(t * stride + col) {
                    *cell += c;
                }
            }
        }
    }

    /// Adds another matrix (associative and commutative: shards merge in any order).
    pub fn merge(&mut self, other: &ConfusionMatrix) {
        assert_eq!(
            (self.n, self.ignore),
            (other.n, other.ignore),
            "merging matrices of different class sets"
        );
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            *a += b;
        }
    }

    /// A matrix from [`ConfusionMatrix::rows`]: `n` rows of `n + 1` counts, else `None`.
    pub fn from_rows(n: usize, ignore: u8, rows: &[Vec<u64>]) -> Option<Self> {
        if n == 0 || n > 255 || rows.len() != n || rows.iter().any(|r| r.len() != n + 1) {
            return None;
        }
        Some(Self {
            n,
            ignore,
            counts: rows.concat(),
        })
    }

    /// The rows as nested vectors (for JSON).
    pub fn rows(&self) -> Vec<Vec<u64>> {
        self.counts
            .chunks(self.n + 1)
            .map(<[u64]>::to_vec)
            .collect()
    }

    /// Figures derived from the matrix.
    pub fn metrics(&self) -> Metrics {
        let n = self.n;
        let mut iou = Vec::with_capacity(n);
        let mut labelled_iou = Vec::with_capacity(n);
        let mut precision = Vec::with_capacity(n);
        let mut scored = 0u64;
        let mut unlabelled = 0u64;
        let mut correct = 0u64;
        for c in 0..n {
            let tp = self.get(c, c);
            let fp: u64 = (0..n).filter(|&r| r != c).map(|r| self.get(r, c)).sum();
            let fn_labelled: u64 = (0..n).filter(|&p| p != c).map(|p| self.get(c, p)).sum();
            let fn_unlabelled = self.get(c, n);
            let ratio = |num: u64, den: u64| {
                if den == 0 {
                    None
                } else {
                    Some(num as f64 / den as f64)
                }
            };
            iou.push(ratio(tp, tp + fp + fn_labelled + fn_unlabelled));
            labelled_iou.push(ratio(tp, tp + fp + fn_labelled));
            precision.push(ratio(tp, tp + fp));
            scored += (0..=n).map(|p| self.get(c, p)).sum::<u64>();
            unlabelled += fn_unlabelled;
            correct += tp;
        }
        let mean = |v: &[Option<f64>]| {
            let defined: Vec<f64> = v.iter().flatten().copied().collect();
            if defined.is_empty() {
                None
            } else {
                Some(defined.iter().sum::<f64>() / defined.len() as f64)
            }
        };
        let labelled = scored - unlabelled;
        Metrics {
            miou: mean(&iou),
            labelled_miou: mean(&labelled_iou),
            pixel_accuracy: if scored == 0 {
                None
            } else {
                Some(correct as f64 / scored as f64)
            },
            labelled_accuracy: if labelled == 0 {
                None
            } else {
                Some(correct as f64 / labelled as f64)
            },
            coverage: if scored == 0 {
                None
            } else {
                Some(labelled as f64 / scored as f64)
            },
            iou,
            labelled_iou,
            precision,
            scored_pixels: scored,
            labelled_pixels: labelled,
        }
    }
}

/// Per-class and overall figures. `None` where a ratio's denominator is zero: a class absent
/// from both the ground truth and the prediction has no IoU, and is left out of the mean.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// IoU per class: TP / (TP + FP + FN), an unlabelled scored pixel counting as a miss (FN).
    pub iou: Vec<Option<f64>>,
    /// Mean of the defined IoUs.
    pub miou: Option<f64>,
    /// Correct pixels / scored pixels.
    pub pixel_accuracy: Option<f64>,
    /// Labelled scored pixels / scored pixels.
    pub coverage: Option<f64>,
    /// IoU over the labelled pixels alone (unlabelled pixels are not misses).
    pub labelled_iou: Vec<Option<f64>>,
    /// Mean of the defined labelled IoUs.
    pub labelled_miou: Option<f64>,
    /// Precision per class: TP / (TP + FP).
    pub precision: Vec<Option<f64>>,
    /// Correct pixels / labelled scored pixels.
    pub labelled_accuracy: Option<f64>,
    /// Pixels whose ground truth is a target class.
    pub scored_pixels: u64,
    /// Scored pixels that the prediction labelled.
    pub labelled_pixels: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const I: u8 = 255;

    fn close(a: Option<f64>, b: f64) {
        let a = a.expect("defined");
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    #[test]
    fn hand_computed_matrix_with_ignore_and_unlabelled_pixels() {
        // 3 classes. Ground truth / prediction, pixel by pixel:
        //   t: 0 0 0 1 1 2 2 I I 7
        //   p: 0 0 1 1 I 2 0 0 2 1
        // Pixels with truth I (ignore) or 7 (another id) are not scored.
        let t = [0, 0, 0, 1, 1, 2, 2, I, I, 7];
        let p = [0, 0, 1, 1, I, 2, 0, 0, 2, 1];
        let mut m = ConfusionMatrix::new(3, I);
        m.add_frame(&t, &p);
        assert_eq!(
            m.rows(),
            vec![vec![2, 1, 0, 0], vec![0, 1, 0, 1], vec![1, 0, 1, 0]]
        );
        let x = m.metrics();
        // class 0: TP 2, FP 1 (a 2 predicted as 0), FN 1 -> 2/4
        close(x.iou[0], 0.5);
        // class 1: TP 1, FP 1 (a 0 predicted 1), FN 1 (unlabelled) -> 1/3
        close(x.iou[1], 1.0 / 3.0);
        // class 2: TP 1, FP 0, FN 1 -> 1/2
        close(x.iou[2], 0.5);
        close(x.miou, (0.5 + 1.0 / 3.0 + 0.5) / 3.0);
        close(x.pixel_accuracy, 4.0 / 7.0);
        close(x.coverage, 6.0 / 7.0);
        // Labelled only: class 1 loses its unlabelled miss -> 1/2; precision 1/2.
        close(x.labelled_iou[1], 0.5);
        close(x.precision[1], 0.5);
        close(x.precision[0], 2.0 / 3.0);
        close(x.labelled_accuracy, 4.0 / 6.0);
        assert_eq!((x.scored_pixels, x.labelled_pixels), (7, 6));
    }

    #[test]
    fn a_class_absent_from_both_sides_has_no_iou_and_is_left_out_of_the_mean() {
        let t = [0, 0, 1, 1];
        let p = [0, 1, 1, 1];
        let mut m = ConfusionMatrix::new(3, I);
        m.add_frame(&t, &p);
        let x = m.metrics();
        assert_eq!(x.iou[2], None);
        close(x.iou[0], 0.5);
        close(x.iou[1], 2.0 / 3.0);
        close(x.miou, (0.5 + 2.0 / 3.0) / 2.0);
    }

    #[test]
    fn a_class_only_predicted_has_iou_zero() {
        let mut m = ConfusionMatrix::new(3, I);
        m.add_frame(&[0, 0], &[2, 0]);
        let x = m.metrics();
        close(x.iou[2], 0.0);
        close(x.iou[0], 0.5);
        assert_eq!(x.iou[1], None);
    }

    #[test]
    fn all_unlabelled_prediction_scores_zero_with_zero_coverage() {
        let mut m = ConfusionMatrix::new(3, I);
        m.add_frame(&[0, 1, 2, I], &[I, I, I, I]);
        let x = m.metrics();
        assert_eq!(x.iou, vec![Some(0.0); 3]);
        close(x.coverage, 0.0);
        assert_eq!(x.labelled_iou, vec![None; 3]);
        assert_eq!(x.labelled_accuracy, None);
    }

    #[test]
    fn an_ignore_id_inside_the_class_range_removes_that_class() {
        let mut m = ConfusionMatrix::new(3, 1);
        m.add_frame(&[0, 1, 2, 2], &[0, 0, 1, 2]);
        assert_eq!(
            m.rows(),
            vec![vec![1, 0, 0, 0], vec![0, 0, 0, 0], vec![0, 0, 1, 1]]
        );
    }

    #[test]
    fn merging_equals_accumulating_together() {
        let (t1, p1) = ([0u8, 1, 2, 2], [0u8, 2, 2, I]);
        let (t2, p2) = ([1u8, 1, 0, I], [1u8, 0, 0, 1]);
        let mut a = ConfusionMatrix::new(3, I);
        a.add_frame(&t1, &p1);
        let mut b = ConfusionMatrix::new(3, I);
        b.add_frame(&t2, &p2);
        let mut both = ConfusionMatrix::new(3, I);
        both.add_frame(&[t1, t2].concat(), &[p1, p2].concat());
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        assert_eq!(ab, both);
        assert_eq!(ba, both);
    }
}
