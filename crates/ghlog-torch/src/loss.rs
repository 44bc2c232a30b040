//! The paper's loss (eq. 6-7) in libtorch operations, the computation of
//! `ghlog_train::loss::rect_loss`: per pixel `exp(-D_kl) * CE + D_kl` over the labelled pixels,
//! their mean; without weighting the two branches' cross entropies.

use ghlog_train::loss::target_arrays;
use tch::{Device, Kind, Tensor};

/// Pseudo-labels of a batch on the device: class ids (ignored pixels 0) `[N, 1, H, W]`, the
/// labelled mask, and the labelled count.
#[derive(Debug)]
pub struct Targets {
    /// Class ids, `int64`.
    pub index: Tensor,
    /// 1 where labelled.
    pub mask: Tensor,
    /// Labelled pixels.
    pub count: usize,
}

impl Targets {
    /// From label ids `[N, H, W]`.
    pub fn new(labels: &[u8], n: usize, h: usize, w: usize, device: Device) -> Self {
        let (index, mask, count) = target_arrays(labels);
        let shape = [n as i64, 1, h as i64, w as i64];
        Self {
            index: Tensor::from_slice(&index).reshape(shape).to_device(device),
            mask: Tensor::from_slice(&mask).reshape(shape).to_device(device),
            count,
        }
    }
}

/// The loss of a batch (a scalar tensor).
pub fn rect_loss(out: &Tensor, aux: &Tensor, t: &Targets, weighting: bool) -> Tensor {
    let lp = out.log_softmax(1, Kind::Float);
    let ce = -lp.gather(1, &t.index, false);
    let lq = aux.log_softmax(1, Kind::Float);
    let per_pixel = if weighting {
        let kl = (lp.exp() * (&lp - &lq)).sum_dim_intlist(1, true, Kind::Float);
        (-&kl).exp() * ce + kl
    } else {
        ce - lq.gather(1, &t.index, false)
    };
    (per_pixel * &t.mask).sum(Kind::Float) / (t.count.max(1) as f64)
}
