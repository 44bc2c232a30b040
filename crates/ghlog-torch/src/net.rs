//! The networks of `ghlog_nets` computed on libtorch: [`Torch`] implements their operations on
//! tensors, so libtorch's autograd differentiates the one definition that `ghlog_nets` also
//! exports to ONNX. [`Net`] holds a `state_dict` under the networks' key names on a device.

use std::cell::RefCell;
use std::collections::BTreeMap;

use ghlog_nets::fresh::Tensors;
use ghlog_nets::ops::{ConvSpec, Ops};
use ghlog_nets::{Arch, ModelError, Outputs};
use tch::{Device, Kind, Tensor};

/// PyTorch's batch-norm momentum.
const MOMENTUM: f64 = 0.1;

/// A network and its tensors by key, on a device.
#[derive(Debug)]
pub struct Net {
    arch: Arch,
    classes: usize,
    tensors: BTreeMap<String, Tensor>,
    /// The channel orders of the gathers (the pyramids' shuffle), as index tensors on the
    /// device: made once, not on every forward pass.
    orders: RefCell<BTreeMap<Vec<usize>, Tensor>>,
}

/// Whether a key is a batch-norm running statistic (a buffer, not trained).
pub fn is_buffer(key: &str) -> bool {
    key.ends_with(".running_mean") || key.ends_with(".running_var")
}

impl Net {
    /// The network from a complete `state_dict` (as `ghlog_nets::Network` holds it) on
    /// `device`; parameters require gradients.
    pub fn new(
        arch: Arch,
        classes: usize,
        weights: &Tensors,
        device: Device,
    ) -> Result<Self, ModelError> {
        let params = arch.params(classes)?;
        let mut tensors = BTreeMap::new();
        for (k, p) in &params {
            let Some((shape, values)) = weights.get(k).filter(|(s, _)| *s == p.shape) else {
                return Err(ModelError::Layout(format!(
                    "no tensor `{k}` of shape {:?}",
                    p.shape
                )));
            };
            let t = tensor(values, shape, device);
            let t = if is_buffer(k) {
                t
            } else {
                t.set_requires_grad(true)
            };
            tensors.insert(k.clone(), t);
        }
        Ok(Self {
            arch,
            classes,
            tensors,
            orders: RefCell::default(),
        })
    }

    /// The tensors, by key (parameters and running statistics).
    pub fn tensors(&self) -> &BTreeMap<String, Tensor> {
        &self.tensors
    }

    /// The trainable parameters, by key.
    pub fn parameters(&self) -> impl Iterator<Item = (&String, &Tensor)> {
        self.tensors.iter().filter(|(k, _)| !is_buffer(k))
    }

    /// The forward pass on `[N, 3, H, W]`, batch norm in training mode (batch statistics,
    /// running statistics updated) or eval mode.
    pub fn forward(&self, x: &Tensor, training: bool) -> Result<Outputs<Tensor>, ModelError> {
        let mut ops = Torch {
            tensors: &self.tensors,
            orders: &self.orders,
            training,
        };
        self.arch.forward(self.classes, &mut ops, x)
    }
}

/// The networks' operations on libtorch tensors over a `state_dict`.
pub struct Torch<'a> {
    /// The tensors by key.
    pub tensors: &'a BTreeMap<String, Tensor>,
    /// Index tensors of channel orders, made on first use.
    pub orders: &'a RefCell<BTreeMap<Vec<usize>, Tensor>>,
    /// Batch norm normalises by the batch and updates its running statistics.
    pub training: bool,
}

impl Torch<'_> {
    fn t(&self, key: &str) -> Result<&Tensor, ModelError> {
        self.tensors
            .get(key)
            .ok_or_else(|| ModelError::Layout(format!("no tensor `{key}`")))
    }
}

#[allow(
    clippy::indexing_slicing,
    reason = "the networks' tensors are NCHW: `size()` has four entries"
)]
fn dims3(x: &Tensor) -> [usize; 3] {
    let s = x.size();
    [s[1] as usize, s[2] as usize, s[3] as usize]
}

impl Ops for Torch<'_> {
    type T = Tensor;

    fn shape(&self, x: &Tensor) -> [usize; 3] {
        dims3(x)
    }

    fn conv(&mut self, key: &str, x: &Tensor, s: ConvSpec) -> Result<Tensor, ModelError> {
        let p = s.padding() as i64;
        let (st, d) = (s.stride as i64, s.dilation as i64);
        let bias = if s.bias {
            Some(self.t(&format!("{key}.bias"))?)
        } else {
            None
        };
        Ok(x.conv2d(
            self.t(&format!("{key}.weight"))?,
            bias,
            [st, st],
            [p, p],
            [d, d],
            s.groups as i64,
        ))
    }

    fn conv_transpose_2x2(
        &mut self,
        key: &str,
        x: &Tensor,
        _cout: usize,
    ) -> Result<Tensor, ModelError> {
        Ok(x.conv_transpose2d(
            self.t(&format!("{key}.weight"))?,
            None::<&Tensor>,
            [2, 2],
            [0, 0],
            [0, 0],
            1,
            [1, 1],
        ))
    }

    fn batch_norm(&mut self, key: &str, x: &Tensor, eps: f64) -> Result<Tensor, ModelError> {
        Ok(x.batch_norm(
            Some(self.t(&format!("{key}.weight"))?),
            Some(self.t(&format!("{key}.bias"))?),
            Some(self.t(&format!("{key}.running_mean"))?),
            Some(self.t(&format!("{key}.running_var"))?),
            self.training,
            MOMENTUM,
            eps,
            true,
        ))
    }

    fn prelu(&mut self, key: &str, x: &Tensor) -> Result<Tensor, ModelError> {
        Ok(x.prelu(self.t(&format!("{key}.weight"))?))
    }

    fn avg_pool_3x3s2(&mut self, x: &Tensor) -> Tensor {
        x.avg_pool2d([3, 3], [2, 2], [1, 1], false, true, None::<i64>)
    }

    fn resize_bilinear(&mut self, x: &Tensor, h: usize, w: usize) -> Tensor {
        resize_bilinear(x, h as i64, w as i64)
    }

    fn adaptive_avg_pool(&mut self, x: &Tensor, h: usize, w: usize) -> Tensor {
        x.adaptive_avg_pool2d([h as i64, w as i64])
    }

    fn add(&mut self, a: &Tensor, b: &Tensor) -> Tensor {
        a + b
    }

    fn mul(&mut self, a: &Tensor, b: &Tensor) -> Tensor {
        a * b
    }

    fn sigmoid(&mut self, x: &Tensor) -> Tensor {
        x.sigmoid()
    }

    fn concat(&mut self, xs: &[&Tensor]) -> Tensor {
        Tensor::cat(xs, 1)
    }

    fn gather_channels(&mut self, x: &Tensor, order: &[usize]) -> Tensor {
        let mut orders = self.orders.borrow_mut();
        let index = orders.entry(order.to_vec()).or_insert_with(|| {
            let order: Vec<i64> = order.iter().map(|&i| i as i64).collect();
            Tensor::from_slice(&order).to_device(x.device())
        });
        x.index_select(1, index)
    }
}

/// Bilinear resize with `align_corners=True` (none when the size is already `h x w`).
pub fn resize_bilinear(x: &Tensor, h: i64, w: i64) -> Tensor {
    let [_, xh, xw] = dims3(x);
    if xh as i64 == h && xw as i64 == w {
        return x.shallow_clone();
    }
    x.upsample_bilinear2d([h, w], true, None::<f64>, None::<f64>)
}

/// A host array as a tensor of `shape` on `device`.
pub fn tensor(values: &[f32], shape: &[usize], device: Device) -> Tensor {
    let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
    Tensor::from_slice(values).reshape(&dims).to_device(device)
}

/// A tensor as a host array (`f32`, contiguous).
pub fn host(t: &Tensor) -> Vec<f32> {
    let t = t.to_kind(Kind::Float).to_device(Device::Cpu).contiguous();
    let mut out = vec![0.0f32; t.numel()];
    t.copy_data(&mut out, t.numel());
    out
}
