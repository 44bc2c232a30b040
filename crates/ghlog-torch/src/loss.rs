//! The training loss with uncertainty-based weighting (paper eq. 6-7, Zheng and Yang 2021) in
//! libtorch operations: per pixel `exp(-D_kl) * CE + D_kl`, where
//! `D_kl = sum_c F_c log(F_c / F_aux,c)` is the KL divergence of the main branch's class
//! distribution from the auxiliary branch's and `CE` the main branch's cross entropy with the
//! pseudo-label. Pixels labelled [`IGNORE`] take no part (neither term); the loss is the mean
//! over the labelled pixels of the batch (0 when there are none). Gradients flow through both
//! terms into both branches, as in the equation. Without weighting the loss is the cross
//! entropy of the main branch plus that of the auxiliary branch (so the auxiliary output stays
//! a segmentation), each averaged the same way. With soft targets `Q` (MS2PL) each cross
//! entropy is `-sum_c Q_c log F_c` in place of `-log F_label`; the weighting is unchanged.

use ghlog_labels::IGNORE;
use tch::{Device, Kind, Tensor};

/// Class ids with ignored pixels at 0, the labelled mask, and the labelled count.
fn target_arrays(labels: &[u8]) -> (Vec<i64>, Vec<f32>, usize) {
    let index = labels
        .iter()
        .map(|&c| if c == IGNORE { 0 } else { i64::from(c) })
        .collect();
    let mask = labels
        .iter()
        .map(|&c| if c == IGNORE { 0.0 } else { 1.0 })
        .collect();
    let count = labels.iter().filter(|&&c| c != IGNORE).count();
    (index, mask, count)
}

/// Pseudo-labels of a batch on the device: class ids (ignored pixels 0) `[N, 1, H, W]`, the
/// soft targets `[N, C, H, W]` where the batch has them, the labelled mask, and the labelled
/// count.
#[derive(Debug)]
pub struct Targets {
    /// Class ids, `int64`.
    pub index: Tensor,
    /// The class distributions.
    pub soft: Option<Tensor>,
    /// 1 where labelled.
    pub mask: Tensor,
    /// Labelled pixels.
    pub count: usize,
}

impl Targets {
    /// From label ids `[N, H, W]` and soft targets `[N, C, H, W]` (row-major).
    pub fn new(labels: &[u8], soft: Option<&[f32]>, [n, h, w]: [usize; 3], device: Device) -> Self {
        let (index, mask, count) = target_arrays(labels);
        let shape = [n as i64, 1, h as i64, w as i64];
        let soft = soft.map(|q| {
            let classes = (q.len() / (n * h * w).max(1)) as i64;
            Tensor::from_slice(q)
                .reshape([n as i64, classes, h as i64, w as i64])
                .to_device(device)
        });
        Self {
            index: Tensor::from_slice(&index).reshape(shape).to_device(device),
            soft,
            mask: Tensor::from_slice(&mask).reshape(shape).to_device(device),
            count,
        }
    }

    /// The cross entropy per pixel `[N, 1, H, W]` of the log-probabilities `lp`.
    fn cross_entropy(&self, lp: &Tensor) -> Tensor {
        match &self.soft {
            Some(q) => -(q * lp).sum_dim_intlist(1, true, Kind::Float),
            None => -lp.gather(1, &self.index, false),
        }
    }
}

/// `D_kl` per pixel `[N, 1, H, W]` from the two branches' log-probabilities.
fn kl_map(lp: &Tensor, lq: &Tensor) -> Tensor {
    (lp.exp() * (lp - lq)).sum_dim_intlist(1, true, Kind::Float)
}

/// The loss of a batch (a scalar tensor).
pub fn rect_loss(out: &Tensor, aux: &Tensor, t: &Targets, weighting: bool) -> Tensor {
    let lp = out.log_softmax(1, Kind::Float);
    let ce = t.cross_entropy(&lp);
    let lq = aux.log_softmax(1, Kind::Float);
    let per_pixel = if weighting {
        let kl = kl_map(&lp, &lq);
        (-&kl).exp() * ce + kl
    } else {
        ce + t.cross_entropy(&lq)
    };
    (per_pixel * &t.mask).sum(Kind::Float) / (t.count.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) {
        assert!((a - b).abs() < 1e-5, "{a} != {b}");
    }

    // One image, 2 classes, 1x3 pixels. Logits per pixel (class 0, class 1):
    //   main: (0, 0), (ln 3, 0), (0, ln 3)      -> p = (1/2, 1/2), (3/4, 1/4), (1/4, 3/4)
    //   aux:  (0, 0), (0, 0),    (ln 3, 0)      -> q = (1/2, 1/2), (1/2, 1/2), (3/4, 1/4)
    // Labels 0, 0, ignored.
    const L3: f32 = 1.098_612_3;
    const SHAPE: [i64; 4] = [1, 2, 1, 3];
    const MAIN: [f32; 6] = [0.0, L3, 0.0, 0.0, 0.0, L3];
    const AUX: [f32; 6] = [0.0, 0.0, L3, 0.0, 0.0, 0.0];
    const LABELS: [u8; 3] = [0, 0, IGNORE];

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v).reshape(SHAPE)
    }

    fn loss(out: &[f32], aux: &[f32], labels: &[u8], weighting: bool) -> f32 {
        soft_loss(out, aux, labels, None, weighting)
    }

    fn soft_loss(
        out: &[f32],
        aux: &[f32],
        labels: &[u8],
        soft: Option<&[f32]>,
        weighting: bool,
    ) -> f32 {
        let targets = Targets::new(labels, soft, [1, 1, 3], Device::Cpu);
        rect_loss(&t(out), &t(aux), &targets, weighting).double_value(&[]) as f32
    }

    fn kl(out: &[f32], aux: &[f32]) -> Vec<f32> {
        let k = kl_map(
            &t(out).log_softmax(1, Kind::Float),
            &t(aux).log_softmax(1, Kind::Float),
        );
        crate::net::host(&k)
    }

    #[test]
    fn kl_by_hand() {
        let k = kl(&MAIN, &AUX);
        // Pixel 0: equal distributions. Pixel 1: 3/4 ln(3/2) + 1/4 ln(1/2).
        // Pixel 2: 1/4 ln(1/3) + 3/4 ln(3).
        close(k[0], 0.0);
        close(k[1], 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln());
        close(k[2], 0.25 * (1.0f32 / 3.0).ln() + 0.75 * 3.0f32.ln());
        assert!(k.iter().all(|&v| v >= 0.0));
        // main == aux gives 0 everywhere.
        assert!(kl(&MAIN, &MAIN).iter().all(|v| v.abs() < 1e-6));
    }

    #[test]
    fn weighted_loss_by_hand_ignores_unlabelled_pixels() {
        let ce0 = 2.0f32.ln(); // -ln 1/2
        let ce1 = -(0.75f32.ln());
        let kl1 = 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln();
        // Pixel 0: KL 0, weight 1. Pixel 1: exp(-kl1) * ce1 + kl1. Pixel 2 ignored.
        let want = (ce0 + (-kl1).exp() * ce1 + kl1) / 2.0;
        close(loss(&MAIN, &AUX, &LABELS, true), want);
        // Whatever pixel 2's logits, the loss does not change.
        let mut other = MAIN;
        other[5] = 9.0;
        close(loss(&other, &AUX, &LABELS, true), want);
        // main == aux: plain cross entropy.
        close(loss(&MAIN, &MAIN, &LABELS, true), (ce0 + ce1) / 2.0);
    }

    #[test]
    fn soft_targets_take_the_place_of_the_label_in_both_cross_entropies() {
        // Soft targets, planes [class 0 | class 1] over the 3 pixels: pixel 0 certain of
        // class 0 (the hard label), pixel 1 (1/4, 3/4) where main says (3/4, 1/4), pixel 2
        // unlabelled.
        let q = [1.0, 0.25, 0.0, 0.0, 0.75, 0.0];
        let ce0 = 2.0f32.ln();
        let ce1 = -(0.25 * 0.75f32.ln() + 0.75 * 0.25f32.ln());
        let kl1 = 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln();
        let want = (ce0 + (-kl1).exp() * ce1 + kl1) / 2.0;
        close(soft_loss(&MAIN, &AUX, &LABELS, Some(&q), true), want);
        assert!((want - loss(&MAIN, &AUX, &LABELS, true)).abs() > 0.1);
        // A certain distribution is the hard label's loss, weighted or not.
        let hard = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        for weighting in [true, false] {
            close(
                soft_loss(&MAIN, &AUX, &LABELS, Some(&hard), weighting),
                loss(&MAIN, &AUX, &LABELS, weighting),
            );
        }
        // Unweighted: the aux branch's soft cross entropy too; aux is (1/2, 1/2) at both
        // pixels, so whatever the targets its cross entropy is ln 2 at each.
        let aux_ce = (2.0f32.ln() + 2.0f32.ln()) / 2.0;
        close(
            soft_loss(&MAIN, &AUX, &LABELS, Some(&q), false),
            (ce0 + ce1) / 2.0 + aux_ce,
        );
    }

    #[test]
    fn unweighted_loss_is_both_branches_cross_entropy() {
        let ce_main = (2.0f32.ln() - 0.75f32.ln()) / 2.0;
        let ce_aux = (2.0f32.ln() + 2.0f32.ln()) / 2.0;
        close(loss(&MAIN, &AUX, &LABELS, false), ce_main + ce_aux);
        // No labelled pixel: zero, not NaN.
        close(loss(&MAIN, &AUX, &[IGNORE; 3], true), 0.0);
    }
}
