//! The operations the networks are made of. A network's forward pass is written once, generic
//! over [`Ops`]; each implementation gives it a meaning: [`crate::shapes::Shapes`] records the
//! parameters (key, shape, how a fresh one is drawn), [`crate::onnx::Onnx`] appends ONNX nodes
//! over a `state_dict`, and the trainer's libtorch implementation computes (and differentiates)
//! it. Parameterised operations take the PyTorch key of their module and read
//! `{key}.weight`, `{key}.bias`, `{key}.running_mean`, `{key}.running_var` from it.

use crate::ModelError;

/// Convolution geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Square kernel size.
    pub k: usize,
    /// Stride.
    pub stride: usize,
    /// Dilation.
    pub dilation: usize,
    /// Groups.
    pub groups: usize,
    /// With a bias.
    pub bias: bool,
}

impl ConvSpec {
    /// A `k x k` convolution, stride 1, no dilation, one group, no bias.
    pub fn new(cin: usize, cout: usize, k: usize) -> Self {
        Self {
            cin,
            cout,
            k,
            stride: 1,
            dilation: 1,
            groups: 1,
            bias: false,
        }
    }
    /// With a stride.
    pub fn stride(self, stride: usize) -> Self {
        Self { stride, ..self }
    }
    /// With a dilation.
    pub fn dilation(self, dilation: usize) -> Self {
        Self { dilation, ..self }
    }
    /// With groups.
    pub fn groups(self, groups: usize) -> Self {
        Self { groups, ..self }
    }
    /// With or without a bias.
    pub fn bias(self, bias: bool) -> Self {
        Self { bias, ..self }
    }
    /// "Same" padding: `dilation * (k - 1) / 2` on every side.
    pub fn padding(&self) -> usize {
        self.dilation * (self.k - 1) / 2
    }
    /// The weight's shape, `[cout, cin / groups, k, k]`.
    pub fn weight_shape(&self) -> [usize; 4] {
        [self.cout, self.cin / self.groups.max(1), self.k, self.k]
    }
    /// The output size along an axis of `n`.
    pub fn out_len(&self, n: usize) -> usize {
        conv_out(n, self.k, self.stride, self.padding(), self.dilation)
    }
}

/// The output size of a convolution (or pooling) along one axis.
pub fn conv_out(n: usize, k: usize, stride: usize, pad: usize, dilation: usize) -> usize {
    (n + 2 * pad).saturating_sub(dilation * (k - 1) + 1) / stride.max(1) + 1
}

/// What the networks are written in. `T` is a value of the graph: an `[N, C, H, W]` tensor, a
/// node, or just a shape.
pub trait Ops {
    /// A value.
    type T;
    /// `[C, H, W]` of a value (the batch is the caller's).
    fn shape(&self, x: &Self::T) -> [usize; 3];
    /// A convolution with "same" padding ([`ConvSpec::padding`]) from `key.weight`
    /// `[cout, cin / groups, k, k]` (and `key.bias`).
    fn conv(&mut self, key: &str, x: &Self::T, s: ConvSpec) -> Result<Self::T, ModelError>;
    /// A 2x2 stride-2 transposed convolution without bias from `key.weight`
    /// `[cin, cout, 2, 2]`.
    fn conv_transpose_2x2(
        &mut self,
        key: &str,
        x: &Self::T,
        cout: usize,
    ) -> Result<Self::T, ModelError>;
    /// Batch norm from `key.{weight,bias,running_mean,running_var}`.
    fn batch_norm(&mut self, key: &str, x: &Self::T, eps: f64) -> Result<Self::T, ModelError>;
    /// Per-channel PReLU from `key.weight`.
    fn prelu(&mut self, key: &str, x: &Self::T) -> Result<Self::T, ModelError>;
    /// `AvgPool2d(3, stride 2, padding 1)` with `count_include_pad=True`.
    fn avg_pool_3x3s2(&mut self, x: &Self::T) -> Self::T;
    /// Bilinear resize with `align_corners=True` to `h x w`.
    fn resize_bilinear(&mut self, x: &Self::T, h: usize, w: usize) -> Self::T;
    /// PyTorch's `adaptive_avg_pool2d` to `h x w`.
    fn adaptive_avg_pool(&mut self, x: &Self::T, h: usize, w: usize) -> Self::T;
    /// Element-wise sum of two values of one shape.
    fn add(&mut self, a: &Self::T, b: &Self::T) -> Self::T;
    /// Product, `b` `[N, C, 1, 1]` broadcast over `a`.
    fn mul(&mut self, a: &Self::T, b: &Self::T) -> Self::T;
    /// Logistic sigmoid.
    fn sigmoid(&mut self, x: &Self::T) -> Self::T;
    /// Concatenation over channels.
    fn concat(&mut self, xs: &[&Self::T]) -> Self::T;
    /// Channel `i` of the output is channel `order[i]` of the input.
    fn gather_channels(&mut self, x: &Self::T, order: &[usize]) -> Self::T;
}

/// How a conv-BN-PReLU block names its parts in the checkpoint.
#[derive(Debug, Clone, Copy)]
pub enum Keys {
    /// `.conv`, `.bn`, `.act` (EdgeNets' base net, ESPNet).
    Named,
    /// `.cbr.0`, `.cbr.1`, `.cbr.2` (EdgeNets' `cnn_utils.CBR`).
    Sequential,
}

/// Convolution, batch norm, and PReLU when `act` (`CBR`, or `CB` without it), under `key`.
pub fn cbr<O: Ops>(
    o: &mut O,
    key: &str,
    keys: Keys,
    x: &O::T,
    spec: ConvSpec,
    act: bool,
    eps: f64,
) -> Result<O::T, ModelError> {
    let (c, b, a) = match keys {
        Keys::Named => ("conv", "bn", "act"),
        Keys::Sequential => ("cbr.0", "cbr.1", "cbr.2"),
    };
    let y = o.conv(&format!("{key}.{c}"), x, spec)?;
    let y = o.batch_norm(&format!("{key}.{b}"), &y, eps)?;
    if act {
        o.prelu(&format!("{key}.{a}"), &y)
    } else {
        Ok(y)
    }
}

/// Batch norm under `bn`, then PReLU under `act` (`BR`).
pub fn br<O: Ops>(o: &mut O, bn: &str, act: &str, x: &O::T, eps: f64) -> Result<O::T, ModelError> {
    let y = o.batch_norm(bn, x, eps)?;
    o.prelu(act, &y)
}

/// Bins of PyTorch's `adaptive_avg_pool` along an axis of `n`:
/// `[floor(i*n/out), ceil((i+1)*n/out))`.
pub fn adaptive_bins(n: usize, out: usize) -> Vec<(usize, usize)> {
    (0..out)
        .map(|i| (i * n / out, ((i + 1) * n).div_ceil(out)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adaptive_bins_follow_pytorch() {
        // 24 -> 16 (scale 1.5 pyramid level): overlapping bins of 2.
        let b = adaptive_bins(24, 16);
        assert_eq!(&b[..4], &[(0, 2), (1, 3), (3, 5), (4, 6)]);
        // 128 -> 13: lengths 10 and 11, the last bin ends at the edge.
        let b = adaptive_bins(128, 13);
        assert_eq!(b[0], (0, 10));
        assert_eq!(b[1], (9, 20));
        assert_eq!(b[12], (118, 128));
        assert!(b.iter().all(|(s, e)| (10..=11).contains(&(e - s))));
    }

    #[test]
    fn conv_sizes() {
        assert_eq!(conv_out(256, 3, 2, 1, 1), 128);
        assert_eq!(conv_out(45, 3, 2, 1, 1), 23);
        assert_eq!(conv_out(90, 3, 1, 16, 16), 90);
        assert_eq!(ConvSpec::new(8, 8, 3).stride(2).out_len(45), 23);
    }
}
