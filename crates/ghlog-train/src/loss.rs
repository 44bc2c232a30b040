//! The training loss with uncertainty-based weighting (paper eq. 6-7, Zheng and Yang 2021):
//! per pixel `exp(-D_kl) * CE + D_kl`, where `D_kl = sum_c F_c log(F_c / F_aux,c)` is the
//! KL divergence of the main branch's class distribution from the auxiliary branch's and `CE`
//! the main branch's cross entropy with the pseudo-label. Pixels labelled [`IGNORE`] take no
//! part (neither term); the loss is the mean over the labelled pixels of the batch (0 when
//! there are none). Gradients flow through both terms into both branches, as in the equation.
//! Without weighting the loss is the cross entropy of the main branch plus that of the
//! auxiliary branch (so the auxiliary output stays a segmentation), each averaged the same way.

use burn::prelude::*;
use burn::tensor::activation::log_softmax;

use crate::data::IGNORE;

/// Pseudo-labels of a batch as tensors: class indices (ignored pixels set to 0) and a mask.
#[derive(Debug, Clone)]
pub struct Targets {
    /// `[N, 1, H, W]` class ids.
    pub index: Tensor<4, Int>,
    /// `[N, 1, H, W]`, 1 where labelled.
    pub mask: Tensor<4>,
    /// Labelled pixels.
    pub count: usize,
}

impl Targets {
    /// From label ids `[N, H, W]`.
    pub fn new(labels: &[u8], n: usize, h: usize, w: usize, device: &Device) -> Self {
        let (index, mask, count) = target_arrays(labels);
        Self {
            index: Tensor::from_data(TensorData::new(index, [n, 1, h, w]), device),
            mask: Tensor::from_data(TensorData::new(mask, [n, 1, h, w]), device),
            count,
        }
    }
}

/// Label ids as the loss takes them: class indices (ignored pixels 0), the labelled mask (1
/// where labelled) and the labelled count; every engine builds its targets from these.
pub fn target_arrays(labels: &[u8]) -> (Vec<i64>, Vec<f32>, usize) {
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

/// Per-pixel `D_kl(main || aux)` from the two branches' logits, `[N, 1, H, W]`.
pub fn kl_map(out: Tensor<4>, aux: Tensor<4>) -> Tensor<4> {
    let lp = log_softmax(out, 1);
    let lq = log_softmax(aux, 1);
    (lp.clone().exp() * (lp - lq)).sum_dim(1)
}

/// The loss of a batch (a scalar tensor `[1]`). `weighting` selects eq. 7; it needs `aux`.
pub fn rect_loss(
    out: Tensor<4>,
    aux: Option<Tensor<4>>,
    t: &Targets,
    weighting: bool,
) -> Tensor<1> {
    let lp = log_softmax(out, 1);
    let ce = lp.clone().gather(1, t.index.clone()).neg();
    let per_pixel = match aux {
        Some(aux) if weighting => {
            let lq = log_softmax(aux, 1);
            let kl = (lp.clone().exp() * (lp - lq)).sum_dim(1);
            kl.clone().neg().exp() * ce + kl
        }
        Some(aux) => ce + log_softmax(aux, 1).gather(1, t.index.clone()).neg(),
        None => ce,
    };
    (per_pixel * t.mask.clone())
        .sum()
        .div_scalar(t.count.max(1) as f32)
}

/// [`rect_loss`] on host arrays (logits `[N, C, H, W]`, labels `[N, H, W]`), on the CPU.
pub fn rect_loss_values(
    out: &[f32],
    aux: Option<&[f32]>,
    labels: &[u8],
    shape: [usize; 4],
    weighting: bool,
) -> f32 {
    let device = Device::flex();
    let [n, _, h, w] = shape;
    let t = |v: &[f32]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), shape), &device);
    let targets = Targets::new(labels, n, h, w, &device);
    rect_loss(t(out), aux.map(t), &targets, weighting).into_scalar::<f32>()
}

/// [`kl_map`] on host arrays: `[N, H, W]` values.
pub fn kl_values(out: &[f32], aux: &[f32], shape: [usize; 4]) -> Vec<f32> {
    let device = Device::flex();
    let t = |v: &[f32]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), shape), &device);
    kl_map(t(out), t(aux))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default()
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
    // Labels 0, 0, 255.
    const L3: f32 = 1.098_612_3;
    const SHAPE: [usize; 4] = [1, 2, 1, 3];
    const MAIN: [f32; 6] = [0.0, L3, 0.0, 0.0, 0.0, L3];
    const AUX: [f32; 6] = [0.0, 0.0, L3, 0.0, 0.0, 0.0];
    const LABELS: [u8; 3] = [0, 0, IGNORE];

    #[test]
    fn kl_by_hand() {
        let kl = kl_values(&MAIN, &AUX, SHAPE);
        // Pixel 0: equal distributions. Pixel 1: 3/4 ln(3/2) + 1/4 ln(1/2).
        // Pixel 2: 1/4 ln(1/3) + 3/4 ln(3).
        close(kl[0], 0.0);
        close(kl[1], 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln());
        close(kl[2], 0.25 * (1.0f32 / 3.0).ln() + 0.75 * 3.0f32.ln());
        assert!(kl.iter().all(|&v| v >= 0.0));
        // main == aux gives 0 everywhere.
        assert!(kl_values(&MAIN, &MAIN, SHAPE)
            .iter()
            .all(|v| v.abs() < 1e-6));
    }

    #[test]
    fn weighted_loss_by_hand_ignores_unlabelled_pixels() {
        let ce0 = 2.0f32.ln(); // -ln 1/2
        let ce1 = -(0.75f32.ln());
        let kl1 = 0.75 * 1.5f32.ln() + 0.25 * 0.5f32.ln();
        // Pixel 0: KL 0, weight 1. Pixel 1: exp(-kl1) * ce1 + kl1. Pixel 2 ignored.
        let want = (ce0 + (-kl1).exp() * ce1 + kl1) / 2.0;
        close(
            rect_loss_values(&MAIN, Some(&AUX), &LABELS, SHAPE, true),
            want,
        );
        // Whatever pixel 2's logits, the loss does not change.
        let mut other = MAIN;
        other[5] = 9.0;
        close(
            rect_loss_values(&other, Some(&AUX), &LABELS, SHAPE, true),
            want,
        );
        // main == aux: plain cross entropy.
        close(
            rect_loss_values(&MAIN, Some(&MAIN), &LABELS, SHAPE, true),
            (ce0 + ce1) / 2.0,
        );
    }

    #[test]
    fn unweighted_loss_is_both_branches_cross_entropy() {
        let ce_main = (2.0f32.ln() - 0.75f32.ln()) / 2.0;
        let ce_aux = (2.0f32.ln() + 2.0f32.ln()) / 2.0;
        close(
            rect_loss_values(&MAIN, Some(&AUX), &LABELS, SHAPE, false),
            ce_main + ce_aux,
        );
        close(
            rect_loss_values(&MAIN, None, &LABELS, SHAPE, false),
            ce_main,
        );
        // No labelled pixel: zero, not NaN.
        close(
            rect_loss_values(&MAIN, Some(&AUX), &[IGNORE; 3], SHAPE, true),
            0.0,
        );
    }
}
