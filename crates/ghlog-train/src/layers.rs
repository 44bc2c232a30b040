//! The layers both networks are made of, each built either fresh (random init, for training)
//! or from a checkpoint by its PyTorch key names, and each with a burn forward pass and an ONNX
//! export of the same computation.

use burn::module::{Param, RunningState};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PRelu, PReluConfig, PaddingConfig2d};
use burn::prelude::*;

use std::cell::RefCell;

use crate::export::{OnnxBuilder, Value};
use crate::fresh::{Fill, Tensors};
use crate::weights::Weights;
use crate::ModelError;

/// Where parameters come from: the device, a checkpoint or none, and how fresh tensors are
/// drawn.
pub struct Init<'a> {
    /// The device the modules live on.
    pub device: Device,
    /// The checkpoint, if loading.
    pub weights: Option<&'a Weights>,
    /// Tensors the checkpoint does not give are drawn from this seed by [`crate::fresh`] (as
    /// EdgeNets initialises them), the same on every engine; without a seed, burn's own
    /// initialisers draw them.
    pub seed: Option<u64>,
    /// Every tensor given (loaded or drawn), by key, when set: the network's full `state_dict`,
    /// for another engine to start from the same values.
    pub record: Option<RefCell<Tensors>>,
}

impl<'a> Init<'a> {
    /// Loading from `weights` (or fresh with burn's initialisers), nothing recorded.
    pub fn new(device: Device, weights: Option<&'a Weights>) -> Self {
        Self {
            device,
            weights,
            seed: None,
            record: None,
        }
    }

    fn tensor<const D: usize>(
        &self,
        key: &str,
        shape: [usize; D],
        fill: Fill,
    ) -> Result<Option<Tensor<D>>, ModelError> {
        let loaded = match self.weights {
            Some(w) => w.take_opt(key, &shape)?,
            None => None,
        };
        let values = match (loaded, self.seed) {
            (Some(v), _) => v,
            (None, Some(seed)) => crate::fresh::draw(seed, key, &shape, fill),
            (None, None) => return Ok(None),
        };
        if let Some(r) = &self.record {
            r.borrow_mut()
                .insert(key.to_string(), (shape.to_vec(), values.clone()));
        }
        Ok(Some(Tensor::from_data(
            TensorData::new(values, shape),
            &self.device,
        )))
    }
}

/// Convolution geometry.
#[derive(Debug, Clone, Copy)]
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
}

/// A convolution with "same" padding `dilation * (k - 1) / 2`, from `key.weight` (and
/// `key.bias`). Fresh weights are Kaiming-normal over the fan-out, biases zero, as EdgeNets'
/// `init_weights` does (burn's default would shrink the signal layer by layer).
pub fn conv(init: &Init, key: &str, s: ConvSpec) -> Result<Conv2d, ModelError> {
    let p = s.dilation * (s.k - 1) / 2;
    let mut c = Conv2dConfig::new([s.cin, s.cout], [s.k, s.k])
        .with_stride([s.stride, s.stride])
        .with_dilation([s.dilation, s.dilation])
        .with_groups(s.groups)
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(s.bias)
        .with_initializer(burn::nn::Initializer::KaimingNormal {
            gain: std::f64::consts::SQRT_2,
            fan_out_only: true,
        })
        .init(&init.device);
    if s.bias {
        if let Some(b) = &c.bias {
            c.bias = Some(Param::from_tensor(b.val().zeros_like()));
        }
    }
    if let Some(w) = init.tensor(
        &format!("{key}.weight"),
        [s.cout, s.cin / s.groups, s.k, s.k],
        Fill::KaimingFanOut,
    )? {
        c.weight = Param::from_tensor(w);
    }
    if s.bias {
        if let Some(b) = init.tensor(&format!("{key}.bias"), [s.cout], Fill::Zeros)? {
            c.bias = Some(Param::from_tensor(b));
        }
    }
    Ok(c)
}

/// A 2x2 stride-2 transposed convolution without bias (`key.weight`, `[in, out, 2, 2]`).
pub fn conv_transpose_2x2(
    init: &Init,
    key: &str,
    cin: usize,
    cout: usize,
) -> Result<ConvTranspose2d, ModelError> {
    let mut c = ConvTranspose2dConfig::new([cin, cout], [2, 2])
        .with_stride([2, 2])
        .with_bias(false)
        .init(&init.device);
    if let Some(w) = init.tensor(
        &format!("{key}.weight"),
        [cin, cout, 2, 2],
        Fill::KaimingFanOut,
    )? {
        c.weight = Param::from_tensor(w);
    }
    Ok(c)
}

/// Batch norm from `key.{weight,bias,running_mean,running_var}`.
pub fn batch_norm(init: &Init, key: &str, c: usize, eps: f64) -> Result<BatchNorm, ModelError> {
    let mut bn = BatchNormConfig::new(c).with_epsilon(eps).init(&init.device);
    if let Some(g) = init.tensor(&format!("{key}.weight"), [c], Fill::Ones)? {
        bn.gamma = Param::from_tensor(g);
    }
    if let Some(b) = init.tensor(&format!("{key}.bias"), [c], Fill::Zeros)? {
        bn.beta = Param::from_tensor(b);
    }
    if let Some(m) = init.tensor(&format!("{key}.running_mean"), [c], Fill::Zeros)? {
        bn.running_mean = RunningState::new(m);
    }
    if let Some(v) = init.tensor(&format!("{key}.running_var"), [c], Fill::Ones)? {
        bn.running_var = RunningState::new(v);
    }
    Ok(bn)
}

/// Per-channel PReLU from `key.weight` (PyTorch's initial slope 0.25 when fresh).
pub fn prelu(init: &Init, key: &str, c: usize) -> Result<PRelu, ModelError> {
    let mut p = PReluConfig::new()
        .with_num_parameters(c)
        .with_alpha(0.25)
        .init(&init.device);
    if let Some(a) = init.tensor(&format!("{key}.weight"), [c], Fill::Const(0.25))? {
        p.alpha = Param::from_tensor(a);
    }
    Ok(p)
}

/// How a conv-BN-PReLU block names its parts in the checkpoint.
#[derive(Debug, Clone, Copy)]
pub enum Keys {
    /// `.conv`, `.bn`, `.act` (EdgeNets' base net, ESPNet).
    Named,
    /// `.cbr.0`, `.cbr.1`, `.cbr.2` (EdgeNets' `cnn_utils.CBR`).
    Sequential,
}

/// Convolution, batch norm, and PReLU when `act` (`CBR`, or `CB` without it).
#[derive(Module, Debug)]
pub struct Cbr {
    /// The convolution.
    pub conv: Conv2d,
    /// Its batch norm.
    pub bn: BatchNorm,
    /// The activation (absent in a `CB`).
    pub act: Option<PRelu>,
}

impl Cbr {
    /// Builds a block under `key`.
    pub fn new(
        init: &Init,
        key: &str,
        keys: Keys,
        spec: ConvSpec,
        act: bool,
        eps: f64,
    ) -> Result<Self, ModelError> {
        let (c, b, a) = match keys {
            Keys::Named => ("conv", "bn", "act"),
            Keys::Sequential => ("cbr.0", "cbr.1", "cbr.2"),
        };
        Ok(Self {
            conv: conv(init, &format!("{key}.{c}"), spec)?,
            bn: batch_norm(init, &format!("{key}.{b}"), spec.cout, eps)?,
            act: if act {
                Some(prelu(init, &format!("{key}.{a}"), spec.cout)?)
            } else {
                None
            },
        })
    }

    /// Forward pass.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.bn.forward(self.conv.forward(x));
        match &self.act {
            Some(a) => a.forward(y),
            None => y,
        }
    }

    /// ONNX export.
    pub fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let y = b.conv(x, &self.conv)?;
        let y = b.batch_norm(&y, &self.bn)?;
        match &self.act {
            Some(a) => b.prelu(&y, a),
            None => Ok(y),
        }
    }
}

/// Batch norm then PReLU (`BR`).
#[derive(Module, Debug)]
pub struct Br {
    /// The batch norm.
    pub bn: BatchNorm,
    /// The activation.
    pub act: PRelu,
}

impl Br {
    /// Builds a block from `bn_key` and `act_key`.
    pub fn new(
        init: &Init,
        bn_key: &str,
        act_key: &str,
        c: usize,
        eps: f64,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            bn: batch_norm(init, bn_key, c, eps)?,
            act: prelu(init, act_key, c)?,
        })
    }

    /// Forward pass.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.act.forward(self.bn.forward(x))
    }

    /// ONNX export.
    pub fn onnx(&self, b: &mut OnnxBuilder, x: &Value) -> Result<Value, ModelError> {
        let y = b.batch_norm(x, &self.bn)?;
        b.prelu(&y, &self.act)
    }
}

/// `AvgPool2d(3, stride 2, padding 1)`, `count_include_pad=True`.
pub fn avg_pool_3x3s2(x: Tensor<4>) -> Tensor<4> {
    burn::tensor::module::avg_pool2d(
        x,
        burn::tensor::ops::AvgPoolOptions::new([3, 3])
            .with_stride([2, 2])
            .with_padding([1, 1])
            .with_count_include_pad(true),
    )
}

/// Bilinear resize with `align_corners=True`.
pub fn resize_bilinear(x: Tensor<4>, h: usize, w: usize) -> Tensor<4> {
    let [_, _, xh, xw] = x.dims();
    if (xh, xw) == (h, w) {
        return x;
    }
    let mut options =
        burn::tensor::ops::InterpolateOptions::new(burn::tensor::ops::InterpolateMode::Bilinear);
    options.align_corners = true;
    options.output_size = Some([h, w]);
    burn::tensor::module::interpolate(x, options)
}
