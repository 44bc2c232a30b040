//! Writes ONNX models (protobuf `ModelProto`) without protoc or an ONNX library: enough of the
//! format to build small graphs in code (the test models) and, later, whole networks.
//!
//! Field numbers are those of `onnx.proto3` (ONNX IR version 7 with opset 13).

use ghlog_mcap::protobuf::ProtoWriter;

/// ONNX tensor element type `FLOAT`.
pub const FLOAT: i32 = 1;
/// ONNX tensor element type `INT64`.
pub const INT64: i32 = 7;

/// A dimension of a graph input or output.
#[derive(Debug, Clone)]
pub enum Dim {
    /// A fixed size.
    Fixed(i64),
    /// A named dynamic size (`"batch"`).
    Param(String),
}

/// A node attribute.
#[derive(Debug, Clone)]
pub enum Attr {
    /// `int`.
    Int(i64),
    /// `ints`.
    Ints(Vec<i64>),
    /// `float`.
    Float(f32),
    /// `string`.
    Str(String),
}

/// A node of the graph.
#[derive(Debug, Clone)]
pub struct Node {
    /// Operator type (`Conv`, `Relu`, ...).
    pub op: String,
    /// Input names.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
    /// Attributes.
    pub attrs: Vec<(String, Attr)>,
}

/// A constant tensor of the graph.
#[derive(Debug, Clone)]
pub struct Initializer {
    /// Name.
    pub name: String,
    /// Shape.
    pub dims: Vec<i64>,
    /// Element type.
    pub data: TensorData,
}

/// Initializer values.
#[derive(Debug, Clone)]
pub enum TensorData {
    /// float32 values (written as little-endian `raw_data`).
    F32(Vec<f32>),
    /// int64 values.
    I64(Vec<i64>),
}

/// A graph under construction.
#[derive(Debug, Clone, Default)]
pub struct Graph {
    /// Graph name.
    pub name: String,
    /// Nodes in topological order.
    pub nodes: Vec<Node>,
    /// Constants.
    pub initializers: Vec<Initializer>,
    /// Float inputs and their shapes.
    pub inputs: Vec<(String, Vec<Dim>)>,
    /// Float outputs and their shapes.
    pub outputs: Vec<(String, Vec<Dim>)>,
    /// The model's `metadata_props` (key, value), e.g. ghlog's models config of a trained
    /// model; ONNX Runtime returns them as custom metadata.
    pub metadata: Vec<(String, String)>,
}

impl Graph {
    /// Adds a node.
    pub fn node(&mut self, op: &str, inputs: &[&str], outputs: &[&str], attrs: Vec<(&str, Attr)>) {
        self.nodes.push(Node {
            op: op.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            attrs: attrs.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
        });
    }

    /// Adds a float constant.
    pub fn constant(&mut self, name: &str, dims: &[i64], values: Vec<f32>) {
        debug_assert_eq!(dims.iter().product::<i64>() as usize, values.len());
        self.initializers.push(Initializer {
            name: name.into(),
            dims: dims.to_vec(),
            data: TensorData::F32(values),
        });
    }

    /// Adds an int64 constant.
    pub fn constant_i64(&mut self, name: &str, dims: &[i64], values: Vec<i64>) {
        self.initializers.push(Initializer {
            name: name.into(),
            dims: dims.to_vec(),
            data: TensorData::I64(values),
        });
    }
}

fn value_info(name: &str, dims: &[Dim]) -> Vec<u8> {
    let mut shape = ProtoWriter::new();
    for d in dims {
        let mut dim = ProtoWriter::new();
        match d {
            Dim::Fixed(v) => dim.varint(1, *v as u64),
            Dim::Param(p) => dim.bytes(2, p.as_bytes()),
        }
        shape.bytes(1, &dim.finish());
    }
    let mut tensor = ProtoWriter::new();
    tensor.varint(1, FLOAT as u64);
    tensor.bytes(2, &shape.finish());
    let mut ty = ProtoWriter::new();
    ty.bytes(1, &tensor.finish());
    let mut vi = ProtoWriter::new();
    vi.bytes(1, name.as_bytes());
    vi.bytes(2, &ty.finish());
    vi.finish()
}

fn attribute(name: &str, attr: &Attr) -> Vec<u8> {
    let mut a = ProtoWriter::new();
    a.bytes(1, name.as_bytes());
    match attr {
        Attr::Float(f) => {
            a.fixed32(2, f.to_bits());
            a.varint(20, 1);
        }
        Attr::Int(i) => {
            a.varint(3, *i as u64);
            a.varint(20, 2);
        }
        Attr::Str(s) => {
            a.bytes(4, s.as_bytes());
            a.varint(20, 3);
        }
        Attr::Ints(v) => {
            for i in v {
                a.varint(8, *i as u64);
            }
            a.varint(20, 7);
        }
    }
    a.finish()
}

fn tensor(init: &Initializer) -> Vec<u8> {
    let mut t = ProtoWriter::new();
    for d in &init.dims {
        t.varint(1, *d as u64);
    }
    match &init.data {
        TensorData::F32(v) => {
            t.varint(2, FLOAT as u64);
            t.bytes(8, init.name.as_bytes());
            let raw: Vec<u8> = v.iter().flat_map(|f| f.to_le_bytes()).collect();
            t.bytes(9, &raw);
        }
        TensorData::I64(v) => {
            t.varint(2, INT64 as u64);
            t.bytes(8, init.name.as_bytes());
            let raw: Vec<u8> = v.iter().flat_map(|f| f.to_le_bytes()).collect();
            t.bytes(9, &raw);
        }
    }
    t.finish()
}

/// Serializes a graph as an ONNX model (IR 7, opset 13).
pub fn model_bytes(graph: &Graph, producer: &str) -> Vec<u8> {
    model_bytes_opset(graph, producer, 13, 7)
}

/// Serializes a graph as an ONNX model with the given default-domain opset and IR version
/// (opset 18 needs IR 8).
pub fn model_bytes_opset(graph: &Graph, producer: &str, opset: i64, ir_version: i64) -> Vec<u8> {
    let mut g = ProtoWriter::new();
    for (i, n) in graph.nodes.iter().enumerate() {
        let mut node = ProtoWriter::new();
        for input in &n.inputs {
            node.bytes(1, input.as_bytes());
        }
        for output in &n.outputs {
            node.bytes(2, output.as_bytes());
        }
        node.bytes(3, format!("{}_{i}", n.op).as_bytes());
        node.bytes(4, n.op.as_bytes());
        for (k, v) in &n.attrs {
            node.bytes(5, &attribute(k, v));
        }
        g.bytes(1, &node.finish());
    }
    g.bytes(2, graph.name.as_bytes());
    for init in &graph.initializers {
        g.bytes(5, &tensor(init));
    }
    for (name, dims) in &graph.inputs {
        g.bytes(11, &value_info(name, dims));
    }
    for (name, dims) in &graph.outputs {
        g.bytes(12, &value_info(name, dims));
    }
    let mut opset_id = ProtoWriter::new();
    opset_id.bytes(1, b"");
    opset_id.varint(2, opset as u64);
    let mut m = ProtoWriter::new();
    m.varint(1, ir_version as u64);
    m.bytes(2, producer.as_bytes());
    m.bytes(3, env!("CARGO_PKG_VERSION").as_bytes());
    m.bytes(7, &g.finish());
    m.bytes(8, &opset_id.finish());
    for (k, v) in &graph.metadata {
        let mut entry = ProtoWriter::new();
        entry.bytes(1, k.as_bytes());
        entry.bytes(2, v.as_bytes());
        m.bytes(14, &entry.finish());
    }
    m.finish()
}

/// A per-pixel linear classifier as a 1x1 convolution: `logits[c] = sum_k w[c][k] * x[k] + b[c]`
/// over the 3 input channels, input `input` `[batch, 3, H, W]`, output `logits`
/// `[batch, C, H, W]`; an optional 3x3 box blur of the input first (`blur`), and an optional
/// second output `aux` (the logits scaled by 0.5, to exercise output selection).
pub fn linear_classifier(
    weights: &[[f32; 3]],
    bias: &[f32],
    height: i64,
    width: i64,
    blur: bool,
    aux: bool,
) -> Vec<u8> {
    let c = weights.len() as i64;
    let mut g = Graph {
        name: "ghlog_test_classifier".into(),
        ..Graph::default()
    };
    let batch = || Dim::Param("batch".into());
    g.inputs.push((
        "input".into(),
        vec![
            batch(),
            Dim::Fixed(3),
            Dim::Fixed(height),
            Dim::Fixed(width),
        ],
    ));
    let mut x = "input";
    if blur {
        g.constant("blur_w", &[3, 1, 3, 3], vec![1.0 / 9.0; 27]);
        g.node(
            "Conv",
            &["input", "blur_w"],
            &["blurred"],
            vec![
                ("group", Attr::Int(3)),
                ("kernel_shape", Attr::Ints(vec![3, 3])),
                ("pads", Attr::Ints(vec![1, 1, 1, 1])),
            ],
        );
        x = "blurred";
    }
    g.constant(
        "w",
        &[c, 3, 1, 1],
        weights.iter().flatten().copied().collect(),
    );
    g.constant("b", &[c], bias.to_vec());
    g.node(
        "Conv",
        &[x, "w", "b"],
        &["logits"],
        vec![("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    g.outputs.push((
        "logits".into(),
        vec![
            batch(),
            Dim::Fixed(c),
            Dim::Fixed(height),
            Dim::Fixed(width),
        ],
    ));
    if aux {
        g.constant("half", &[1], vec![0.5]);
        g.node("Mul", &["logits", "half"], &["aux"], vec![]);
        g.outputs.push((
            "aux".into(),
            vec![
                batch(),
                Dim::Fixed(c),
                Dim::Fixed(height),
                Dim::Fixed(width),
            ],
        ));
    }
    model_bytes(&g, "ghlog-test-models")
}
