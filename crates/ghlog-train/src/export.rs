//! Builds the ONNX graph of a network from its burn modules (the weights are read from the
//! modules, so a trained model exports the same way as an imported one). Opset 18, a dynamic
//! batch dimension, a fixed input size: every resize and pooling size is known at export time.
//!
//! Two PyTorch operations have no ONNX operator and are written with others:
//! `adaptive_avg_pool2d` is separable, so each axis is pooled on its own: an `AveragePool`
//! when the size divides evenly, else one stride-1 `AveragePool` per distinct bin length and a
//! `Gather` of each bin's window; channel shuffle is a `Gather` over channels.

use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::{BatchNorm, PRelu, PaddingConfig2d};
use burn::prelude::*;
use ghlog_infer::onnx::{model_bytes_opset, Attr, Dim, Graph};

use crate::ModelError;

/// A value of the graph under construction: its name and `[C, H, W]` (the batch is dynamic).
#[derive(Debug, Clone)]
pub struct Value {
    /// Name in the graph.
    pub name: String,
    /// Channels.
    pub c: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
}

/// The host values of a float parameter.
pub fn host<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Export(format!("reading a parameter: {e:?}")))
}

fn param<const D: usize>(p: &Param<Tensor<D>>) -> Result<(Vec<i64>, Vec<f32>), ModelError> {
    let t = p.val();
    let dims = t.dims().iter().map(|&d| d as i64).collect();
    Ok((dims, host(t)?))
}

/// The output size of a convolution along one axis.
pub fn conv_out(n: usize, k: usize, stride: usize, pad: usize, dilation: usize) -> usize {
    (n + 2 * pad - dilation * (k - 1) - 1) / stride + 1
}

/// Bins of PyTorch's `adaptive_avg_pool`: `[floor(i*n/out), ceil((i+1)*n/out))`.
pub fn adaptive_bins(n: usize, out: usize) -> Vec<(usize, usize)> {
    (0..out)
        .map(|i| (i * n / out, ((i + 1) * n).div_ceil(out)))
        .collect()
}

/// An ONNX graph being written.
pub struct OnnxBuilder {
    graph: Graph,
    next: usize,
    macs: u64,
}

impl OnnxBuilder {
    /// Starts a graph with input `input` `[batch, 3, height, width]`.
    pub fn new(name: &str, height: usize, width: usize) -> (Self, Value) {
        let mut graph = Graph {
            name: name.into(),
            ..Graph::default()
        };
        graph.inputs.push((
            "input".into(),
            vec![
                Dim::Param("batch".into()),
                Dim::Fixed(3),
                Dim::Fixed(height as i64),
                Dim::Fixed(width as i64),
            ],
        ));
        let input = Value {
            name: "input".into(),
            c: 3,
            h: height,
            w: width,
        };
        (
            Self {
                graph,
                next: 0,
                macs: 0,
            },
            input,
        )
    }

    fn fresh(&mut self, hint: &str) -> String {
        self.next += 1;
        format!("{hint}_{}", self.next)
    }

    fn constant(&mut self, hint: &str, dims: Vec<i64>, values: Vec<f32>) -> String {
        let name = self.fresh(hint);
        self.graph.constant(&name, &dims, values);
        name
    }

    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<(&str, Attr)>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.graph.node(op, inputs, &[&out], attrs);
        out
    }

    fn like(x: &Value, name: String) -> Value {
        Value { name, ..x.clone() }
    }

    /// A `Conv2d` (groups, dilation, stride, explicit symmetric padding, optional bias).
    #[allow(
        clippy::indexing_slicing,
        reason = "a convolution's weight is 4-D (`[out, in / groups, kh, kw]`), `dilation` and `stride` have two entries"
    )]
    pub fn conv(&mut self, x: &Value, conv: &Conv2d) -> Result<Value, ModelError> {
        let (wd, wv) = param(&conv.weight)?;
        let w = self.constant("w", wd.clone(), wv);
        let mut inputs = vec![x.name.clone(), w];
        if let Some(b) = &conv.bias {
            let (bd, bv) = param(b)?;
            inputs.push(self.constant("b", bd, bv));
        }
        let (t, l, b, r) = match conv.padding {
            PaddingConfig2d::Explicit(t, l, b, r) => (t, l, b, r),
            PaddingConfig2d::Valid => (0, 0, 0, 0),
            PaddingConfig2d::Same => {
                return Err(ModelError::Export(
                    "`Same` padding is not exported; layers use explicit padding".into(),
                ))
            }
        };
        let [kh, kw] = conv.kernel_size;
        let refs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let name = self.node(
            "Conv",
            &refs,
            vec![
                ("kernel_shape", Attr::Ints(vec![kh as i64, kw as i64])),
                (
                    "strides",
                    Attr::Ints(conv.stride.iter().map(|&s| s as i64).collect()),
                ),
                (
                    "dilations",
                    Attr::Ints(conv.dilation.iter().map(|&s| s as i64).collect()),
                ),
                (
                    "pads",
                    Attr::Ints(vec![t as i64, l as i64, b as i64, r as i64]),
                ),
                ("group", Attr::Int(conv.groups as i64)),
            ],
        );
        let y = Value {
            name,
            c: wd[0] as usize,
            h: (x.h + t + b - conv.dilation[0] * (kh - 1) - 1) / conv.stride[0] + 1,
            w: (x.w + l + r - conv.dilation[1] * (kw - 1) - 1) / conv.stride[1] + 1,
        };
        // weight [out, in/groups, kh, kw]: each output value takes in/groups*kh*kw products.
        self.macs += (wd.iter().product::<i64>() as u64) * (y.h * y.w) as u64;
        Ok(y)
    }

    /// A `ConvTranspose2d` without padding (ESPNet's 2x2 stride-2 up-sampling).
    #[allow(
        clippy::indexing_slicing,
        reason = "a transposed convolution's weight is 4-D (`[in, out / groups, kh, kw]`), `stride` has two entries"
    )]
    pub fn conv_transpose(
        &mut self,
        x: &Value,
        conv: &ConvTranspose2d,
    ) -> Result<Value, ModelError> {
        if conv.padding != [0, 0] || conv.padding_out != [0, 0] || conv.dilation != [1, 1] {
            return Err(ModelError::Export(
                "only unpadded, undilated transposed convolutions are exported".into(),
            ));
        }
        let (wd, wv) = param(&conv.weight)?;
        let w = self.constant("wt", wd.clone(), wv);
        let mut inputs = vec![x.name.clone(), w];
        if let Some(b) = &conv.bias {
            let (bd, bv) = param(b)?;
            inputs.push(self.constant("b", bd, bv));
        }
        let [kh, kw] = conv.kernel_size;
        let refs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let name = self.node(
            "ConvTranspose",
            &refs,
            vec![
                ("kernel_shape", Attr::Ints(vec![kh as i64, kw as i64])),
                (
                    "strides",
                    Attr::Ints(conv.stride.iter().map(|&s| s as i64).collect()),
                ),
                ("group", Attr::Int(conv.groups as i64)),
            ],
        );
        // weight [in, out/groups, kh, kw]: each input value feeds out/groups*kh*kw products.
        self.macs += (wd.iter().product::<i64>() as u64) * (x.h * x.w) as u64;
        Ok(Value {
            name,
            c: wd[1] as usize * conv.groups,
            h: (x.h - 1) * conv.stride[0] + kh,
            w: (x.w - 1) * conv.stride[1] + kw,
        })
    }

    /// `BatchNormalization` with the running statistics (inference form).
    pub fn batch_norm(&mut self, x: &Value, bn: &BatchNorm) -> Result<Value, ModelError> {
        let (d, gamma) = param(&bn.gamma)?;
        let (_, beta) = param(&bn.beta)?;
        let mean = host(bn.running_mean.value())?;
        let var = host(bn.running_var.value())?;
        let g = self.constant("bn_scale", d.clone(), gamma);
        let b = self.constant("bn_bias", d.clone(), beta);
        let m = self.constant("bn_mean", d.clone(), mean);
        let v = self.constant("bn_var", d, var);
        let name = self.node(
            "BatchNormalization",
            &[&x.name, &g, &b, &m, &v],
            vec![("epsilon", Attr::Float(bn.epsilon as f32))],
        );
        Ok(Self::like(x, name))
    }

    /// Per-channel `PRelu`.
    #[allow(
        clippy::indexing_slicing,
        reason = "a PReLU's slopes are 1-D, one per channel"
    )]
    pub fn prelu(&mut self, x: &Value, act: &PRelu) -> Result<Value, ModelError> {
        let (d, alpha) = param(&act.alpha)?;
        let slope = self.constant("slope", vec![d[0], 1, 1], alpha);
        let name = self.node("PRelu", &[&x.name, &slope], vec![]);
        Ok(Self::like(x, name))
    }

    /// `AvgPool2d(3, stride 2, padding 1)` with `count_include_pad=True`.
    pub fn avg_pool_3x3s2(&mut self, x: &Value) -> Value {
        let name = self.node(
            "AveragePool",
            &[&x.name],
            vec![
                ("kernel_shape", Attr::Ints(vec![3, 3])),
                ("strides", Attr::Ints(vec![2, 2])),
                ("pads", Attr::Ints(vec![1, 1, 1, 1])),
                ("count_include_pad", Attr::Int(1)),
            ],
        );
        Value {
            name,
            c: x.c,
            h: conv_out(x.h, 3, 2, 1, 1),
            w: conv_out(x.w, 3, 2, 1, 1),
        }
    }

    /// Bilinear resize with `align_corners=True` to `h x w`.
    pub fn resize_bilinear(&mut self, x: &Value, h: usize, w: usize) -> Value {
        if (x.h, x.w) == (h, w) {
            return x.clone();
        }
        let sizes = self.fresh("sizes");
        self.graph
            .constant_i64(&sizes, &[2], vec![h as i64, w as i64]);
        let name = self.node(
            "Resize",
            &[&x.name, "", "", &sizes],
            vec![
                ("mode", Attr::Str("linear".into())),
                (
                    "coordinate_transformation_mode",
                    Attr::Str("align_corners".into()),
                ),
                ("axes", Attr::Ints(vec![2, 3])),
            ],
        );
        Value { name, c: x.c, h, w }
    }

    #[allow(
        clippy::indexing_slicing,
        reason = "`slot` is a position in `lengths`, and `offsets` has one entry per length"
    )]
    fn adaptive_axis(&mut self, x: &Value, axis: usize, out: usize) -> Value {
        let n = if axis == 2 { x.h } else { x.w };
        let with_len = |v: Value, len: usize| {
            if axis == 2 {
                Value { h: len, ..v }
            } else {
                Value { w: len, ..v }
            }
        };
        let kernel = |k: usize| {
            if axis == 2 {
                vec![k as i64, 1]
            } else {
                vec![1, k as i64]
            }
        };
        if n == out {
            return x.clone();
        }
        if n % out == 0 {
            let k = n / out;
            let name = self.node(
                "AveragePool",
                &[&x.name],
                vec![
                    ("kernel_shape", Attr::Ints(kernel(k))),
                    ("strides", Attr::Ints(kernel(k))),
                ],
            );
            return with_len(Self::like(x, name), out);
        }
        let bins = adaptive_bins(n, out);
        let mut lengths: Vec<usize> = bins.iter().map(|(s, e)| e - s).collect();
        lengths.sort_unstable();
        lengths.dedup();
        let mut pooled = Vec::new();
        let mut offsets = Vec::new();
        let mut offset = 0;
        for &k in &lengths {
            let name = self.node(
                "AveragePool",
                &[&x.name],
                vec![
                    ("kernel_shape", Attr::Ints(kernel(k))),
                    ("strides", Attr::Ints(vec![1, 1])),
                ],
            );
            pooled.push(name);
            offsets.push(offset);
            offset += n - k + 1;
        }
        let all = if pooled.len() == 1 {
            pooled.remove(0)
        } else {
            let refs: Vec<&str> = pooled.iter().map(String::as_str).collect();
            self.node("Concat", &refs, vec![("axis", Attr::Int(axis as i64))])
        };
        let indices: Vec<i64> = bins
            .iter()
            .map(|&(s, e)| {
                let slot = lengths.iter().position(|&k| k == e - s).unwrap_or(0);
                (offsets[slot] + s) as i64
            })
            .collect();
        let idx = self.fresh("bins");
        self.graph.constant_i64(&idx, &[out as i64], indices);
        let name = self.node(
            "Gather",
            &[&all, &idx],
            vec![("axis", Attr::Int(axis as i64))],
        );
        with_len(Self::like(x, name), out)
    }

    /// PyTorch's `adaptive_avg_pool2d` to `h x w`.
    pub fn adaptive_avg_pool(&mut self, x: &Value, h: usize, w: usize) -> Value {
        let y = self.adaptive_axis(x, 2, h);
        self.adaptive_axis(&y, 3, w)
    }

    /// Global average pooling to `[N, C, 1, 1]`.
    pub fn global_avg_pool(&mut self, x: &Value) -> Value {
        let name = self.node("GlobalAveragePool", &[&x.name], vec![]);
        Value {
            name,
            c: x.c,
            h: 1,
            w: 1,
        }
    }

    /// Element-wise sum (same shapes).
    pub fn add(&mut self, a: &Value, b: &Value) -> Value {
        let name = self.node("Add", &[&a.name, &b.name], vec![]);
        Self::like(a, name)
    }

    /// Product, `b` broadcast (`[N, C, 1, 1]` weights).
    pub fn mul(&mut self, a: &Value, b: &Value) -> Value {
        let name = self.node("Mul", &[&a.name, &b.name], vec![]);
        Self::like(a, name)
    }

    /// Logistic sigmoid.
    pub fn sigmoid(&mut self, x: &Value) -> Value {
        let name = self.node("Sigmoid", &[&x.name], vec![]);
        Self::like(x, name)
    }

    /// Concatenation over channels.
    pub fn concat(&mut self, xs: &[&Value]) -> Value {
        let refs: Vec<&str> = xs.iter().map(|v| v.name.as_str()).collect();
        let name = self.node("Concat", &refs, vec![("axis", Attr::Int(1))]);
        Value {
            name,
            c: xs.iter().map(|v| v.c).sum(),
            h: xs.first().map_or(0, |v| v.h),
            w: xs.first().map_or(0, |v| v.w),
        }
    }

    /// Channel `i` of the output is channel `order[i]` of the input.
    pub fn gather_channels(&mut self, x: &Value, order: &[usize]) -> Value {
        let idx = self.fresh("order");
        self.graph.constant_i64(
            &idx,
            &[order.len() as i64],
            order.iter().map(|&i| i as i64).collect(),
        );
        let name = self.node("Gather", &[&x.name, &idx], vec![("axis", Attr::Int(1))]);
        Value {
            name,
            c: order.len(),
            ..x.clone()
        }
    }

    /// Names a value as a graph output.
    pub fn output(&mut self, x: &Value, name: &str) {
        self.graph.node("Identity", &[&x.name], &[name], vec![]);
        self.graph.outputs.push((
            name.into(),
            vec![
                Dim::Param("batch".into()),
                Dim::Fixed(x.c as i64),
                Dim::Fixed(x.h as i64),
                Dim::Fixed(x.w as i64),
            ],
        ));
    }

    /// Multiply-adds of the convolutions written so far, per image (the figure papers quote
    /// as "FLOPs"; batch norm, activations, pooling and resizing are not counted).
    pub fn multiply_adds(&self) -> u64 {
        self.macs
    }

    /// Adds a `metadata_props` entry.
    pub fn metadata(&mut self, key: &str, value: &str) {
        self.graph.metadata.push((key.into(), value.into()));
    }

    /// The serialized model (opset 18, IR 8).
    pub fn finish(self, producer: &str) -> Vec<u8> {
        model_bytes_opset(&self.graph, producer, 18, 8)
    }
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
    }
}
