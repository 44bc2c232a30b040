//! The [`Ops`] that writes an ONNX graph, its weights read from a `state_dict`: a trained model
//! exports the same way as an imported one. Opset 18, a dynamic batch dimension, a fixed input
//! size: every resize and pooling size is known at export time.
//!
//! Two PyTorch operations have no ONNX operator and are written with others:
//! `adaptive_avg_pool2d` is separable, so each axis is pooled on its own: an `AveragePool`
//! when the size divides evenly, else one stride-1 `AveragePool` per distinct bin length and a
//! `Gather` of each bin's window; channel shuffle is a `Gather` over channels.

use ghlog_infer::onnx::{model_bytes_opset, Attr, Dim, Graph};

use crate::fresh::Tensors;
use crate::ops::{adaptive_bins, conv_out, ConvSpec, Ops};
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

/// An ONNX graph being written over the weights of `tensors`.
pub struct Onnx<'a> {
    graph: Graph,
    tensors: &'a Tensors,
    next: usize,
    macs: u64,
}

impl<'a> Onnx<'a> {
    /// Starts a graph named `name` with input `input` `[batch, 3, height, width]`.
    pub fn new(name: &str, height: usize, width: usize, tensors: &'a Tensors) -> (Self, Value) {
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
        let b = Self {
            graph,
            tensors,
            next: 0,
            macs: 0,
        };
        (b, input)
    }

    fn fresh(&mut self, hint: &str) -> String {
        self.next += 1;
        format!("{hint}_{}", self.next)
    }

    /// The values of `key`, which must have `shape`.
    fn weight(&self, key: &str, shape: &[usize]) -> Result<&'a [f32], ModelError> {
        match self.tensors.get(key) {
            Some((s, v)) if s == shape => Ok(v),
            Some((s, _)) => Err(ModelError::Layout(format!(
                "`{key}` has shape {s:?}, the layer {shape:?}"
            ))),
            None => Err(ModelError::Layout(format!("no tensor `{key}`"))),
        }
    }

    fn constant(&mut self, hint: &str, shape: &[usize], values: &[f32]) -> String {
        let name = self.fresh(hint);
        let dims: Vec<i64> = shape.iter().map(|&d| d as i64).collect();
        self.graph.constant(&name, &dims, values.to_vec());
        name
    }

    fn param(&mut self, hint: &str, key: &str, shape: &[usize]) -> Result<String, ModelError> {
        let values = self.weight(key, shape)?;
        Ok(self.constant(hint, shape, values))
    }

    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<(&str, Attr)>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.graph.node(op, inputs, &[&out], attrs);
        out
    }

    fn like(x: &Value, name: String) -> Value {
        Value { name, ..x.clone() }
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

impl Ops for Onnx<'_> {
    type T = Value;

    fn shape(&self, x: &Value) -> [usize; 3] {
        [x.c, x.h, x.w]
    }

    fn conv(&mut self, key: &str, x: &Value, s: ConvSpec) -> Result<Value, ModelError> {
        let shape = s.weight_shape();
        let w = self.param("w", &format!("{key}.weight"), &shape)?;
        let mut inputs = vec![x.name.clone(), w];
        if s.bias {
            inputs.push(self.param("b", &format!("{key}.bias"), &[s.cout])?);
        }
        let p = s.padding() as i64;
        let refs: Vec<&str> = inputs.iter().map(String::as_str).collect();
        let (k, st, d) = (s.k as i64, s.stride as i64, s.dilation as i64);
        let name = self.node(
            "Conv",
            &refs,
            vec![
                ("kernel_shape", Attr::Ints(vec![k, k])),
                ("strides", Attr::Ints(vec![st, st])),
                ("dilations", Attr::Ints(vec![d, d])),
                ("pads", Attr::Ints(vec![p, p, p, p])),
                ("group", Attr::Int(s.groups as i64)),
            ],
        );
        let y = Value {
            name,
            c: s.cout,
            h: s.out_len(x.h),
            w: s.out_len(x.w),
        };
        // Each output value takes in/groups*k*k products.
        self.macs += shape.iter().product::<usize>() as u64 * (y.h * y.w) as u64;
        Ok(y)
    }

    fn conv_transpose_2x2(
        &mut self,
        key: &str,
        x: &Value,
        cout: usize,
    ) -> Result<Value, ModelError> {
        let shape = [x.c, cout, 2, 2];
        let w = self.param("wt", &format!("{key}.weight"), &shape)?;
        let name = self.node(
            "ConvTranspose",
            &[&x.name, &w],
            vec![
                ("kernel_shape", Attr::Ints(vec![2, 2])),
                ("strides", Attr::Ints(vec![2, 2])),
                ("group", Attr::Int(1)),
            ],
        );
        // Each input value feeds out*k*k products.
        self.macs += shape.iter().product::<usize>() as u64 * (x.h * x.w) as u64;
        Ok(Value {
            name,
            c: cout,
            h: 2 * x.h,
            w: 2 * x.w,
        })
    }

    fn batch_norm(&mut self, key: &str, x: &Value, eps: f64) -> Result<Value, ModelError> {
        let c = [x.c];
        let g = self.param("bn_scale", &format!("{key}.weight"), &c)?;
        let b = self.param("bn_bias", &format!("{key}.bias"), &c)?;
        let m = self.param("bn_mean", &format!("{key}.running_mean"), &c)?;
        let v = self.param("bn_var", &format!("{key}.running_var"), &c)?;
        let name = self.node(
            "BatchNormalization",
            &[&x.name, &g, &b, &m, &v],
            vec![("epsilon", Attr::Float(eps as f32))],
        );
        Ok(Self::like(x, name))
    }

    fn prelu(&mut self, key: &str, x: &Value) -> Result<Value, ModelError> {
        let values = self.weight(&format!("{key}.weight"), &[x.c])?;
        let slope = self.constant("slope", &[x.c, 1, 1], values);
        let name = self.node("PRelu", &[&x.name, &slope], vec![]);
        Ok(Self::like(x, name))
    }

    fn avg_pool_3x3s2(&mut self, x: &Value) -> Value {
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

    fn resize_bilinear(&mut self, x: &Value, h: usize, w: usize) -> Value {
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

    fn adaptive_avg_pool(&mut self, x: &Value, h: usize, w: usize) -> Value {
        if (h, w) == (1, 1) {
            let name = self.node("GlobalAveragePool", &[&x.name], vec![]);
            return Value { name, c: x.c, h, w };
        }
        let y = self.adaptive_axis(x, 2, h);
        self.adaptive_axis(&y, 3, w)
    }

    fn add(&mut self, a: &Value, b: &Value) -> Value {
        let name = self.node("Add", &[&a.name, &b.name], vec![]);
        Self::like(a, name)
    }

    fn mul(&mut self, a: &Value, b: &Value) -> Value {
        let name = self.node("Mul", &[&a.name, &b.name], vec![]);
        Self::like(a, name)
    }

    fn sigmoid(&mut self, x: &Value) -> Value {
        let name = self.node("Sigmoid", &[&x.name], vec![]);
        Self::like(x, name)
    }

    fn concat(&mut self, xs: &[&Value]) -> Value {
        let refs: Vec<&str> = xs.iter().map(|v| v.name.as_str()).collect();
        let name = self.node("Concat", &refs, vec![("axis", Attr::Int(1))]);
        Value {
            name,
            c: xs.iter().map(|v| v.c).sum(),
            h: xs.first().map_or(0, |v| v.h),
            w: xs.first().map_or(0, |v| v.w),
        }
    }

    fn gather_channels(&mut self, x: &Value, order: &[usize]) -> Value {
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
}
