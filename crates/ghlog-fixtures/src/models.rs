//! Three test source models built in code, in three label spaces (CamVid-like, Cityscapes-like,
//! Freiburg-Forest-like), that classify pixels by colour: each class has a prototype colour and
//! the logit of class `c` is `-|x - mu_c|^2` up to a per-pixel constant, i.e. the linear
//! `2 mu_c . x - |mu_c|^2` (a 1x1 convolution). Different input sizes, a blur in one, and
//! "confuser" classes (Cityscapes `terrain` between plant and ground, CamVid `Building` between
//! ground and grey) make the sources disagree on some pixels, as real ones do.

use std::path::{Path, PathBuf};

use ghlog_infer::onnx::{linear_classifier, model_bytes, Attr, Dim, Graph};

/// One test model: its label space, prototype colours (RGB in [0, 1]) and input size.
pub struct TestModel {
    /// Source name in the config.
    pub name: &'static str,
    /// The preset whose label space it uses.
    pub preset: &'static str,
    /// Prototype colour of each class of the preset, in order.
    pub prototypes: Vec<[f32; 3]>,
    /// Input width.
    pub width: u32,
    /// Input height.
    pub height: u32,
    /// Whether a 3x3 box blur precedes the classifier.
    pub blur: bool,
}

const FAR: [f32; 3] = [1.0, 0.0, 1.0];

fn space(preset: &str, colours: &[(&str, [f32; 3])]) -> Vec<[f32; 3]> {
    let p = ghlog_infer::config::preset(preset).unwrap_or_else(|| unreachable!("built-in preset"));
    // Classes without a colour get far-away magentas (distinct so argmax never ties on them).
    p.classes
        .iter()
        .enumerate()
        .map(|(i, c)| {
            colours
                .iter()
                .find(|(n, _)| n == c)
                .map(|(_, v)| *v)
                .unwrap_or([FAR[0], FAR[1], FAR[2] + i as f32])
        })
        .collect()
}

/// The three test models.
pub fn test_models() -> Vec<TestModel> {
    vec![
        TestModel {
            name: "camvid",
            preset: "camvid",
            prototypes: space(
                "camvid",
                &[
                    ("Sky", [0.59, 0.77, 0.94]),
                    ("Tree", [0.23, 0.59, 0.20]),
                    ("Road", [0.51, 0.39, 0.27]),
                    ("Pole", [0.76, 0.76, 0.78]),
                    ("Building", [0.62, 0.55, 0.47]),
                ],
            ),
            width: 64,
            height: 48,
            blur: false,
        },
        TestModel {
            name: "cityscapes",
            preset: "cityscapes",
            prototypes: space(
                "cityscapes",
                &[
                    ("sky", [0.60, 0.76, 0.93]),
                    ("vegetation", [0.24, 0.62, 0.20]),
                    ("terrain", [0.38, 0.47, 0.24]),
                    ("road", [0.52, 0.40, 0.28]),
                    ("sidewalk", [0.56, 0.43, 0.31]),
                    ("pole", [0.75, 0.75, 0.78]),
                ],
            ),
            width: 80,
            height: 60,
            blur: true,
        },
        TestModel {
            name: "forest",
            preset: "forest",
            prototypes: space(
                "forest",
                &[
                    ("road", [0.50, 0.38, 0.26]),
                    ("grass", [0.30, 0.66, 0.25]),
                    ("tree", [0.18, 0.50, 0.15]),
                    ("sky", [0.60, 0.78, 0.95]),
                    ("obstacle", [0.78, 0.78, 0.80]),
                ],
            ),
            width: 96,
            height: 72,
            blur: false,
        },
    ]
}

/// The sizes of the bench models: the real models' inputs (ESPNetv2 Cityscapes 512x256, ESPNet
/// CamVid 480x360; Freiburg Forest models are commonly run at 480x288 or so).
pub const BENCH_SIZES: [(&str, u32, u32); 3] = [
    ("camvid", 480, 360),
    ("cityscapes", 512, 256),
    ("forest", 480, 288),
];

/// Width of the bench models' convolution trunk, and its number of 3x3 layers at 1/4 resolution.
const TRUNK: (i64, usize) = (64, 8);

impl TestModel {
    fn linear(&self) -> (Vec<[f32; 3]>, Vec<f32>) {
        let weights: Vec<[f32; 3]> = self
            .prototypes
            .iter()
            .map(|m| [2.0 * m[0], 2.0 * m[1], 2.0 * m[2]])
            .collect();
        let bias: Vec<f32> = self
            .prototypes
            .iter()
            .map(|m| -(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]))
            .collect();
        (weights, bias)
    }

    /// The ONNX model bytes.
    pub fn onnx(&self) -> Vec<u8> {
        let (weights, bias) = self.linear();
        linear_classifier(
            &weights,
            &bias,
            i64::from(self.height),
            i64::from(self.width),
            self.blur,
            self.name == "camvid",
        )
    }

    /// A model for benchmarks with the cost of a real segmentation network: the colour
    /// classifier plus a convolution trunk (3x3 stride 2 to 16 channels, 3x3 stride 2 to 64, eight
    /// 3x3 at 64, a 1x1 to the classes, bilinear upsampling by 4) whose small fixed
    /// pseudo-random weights leave the classification almost unchanged; so the labels still
    /// make sense while ONNX Runtime does the work of a real model (the multiply-adds per frame are
    /// given by [`TestModel::bench_macs`]). Width and height must be multiples of 4.
    pub fn bench_onnx(&self) -> Vec<u8> {
        let (weights, bias) = self.linear();
        let c = weights.len() as i64;
        let (h, w) = (i64::from(self.height), i64::from(self.width));
        let mut g = Graph {
            name: "ghlog_bench_model".into(),
            ..Graph::default()
        };
        let batch = || Dim::Param("batch".into());
        g.inputs.push((
            "input".into(),
            vec![batch(), Dim::Fixed(3), Dim::Fixed(h), Dim::Fixed(w)],
        ));
        g.constant(
            "w",
            &[c, 3, 1, 1],
            weights.iter().flatten().copied().collect(),
        );
        g.constant("b", &[c], bias);
        g.node(
            "Conv",
            &["input", "w", "b"],
            &["colour"],
            vec![("kernel_shape", Attr::Ints(vec![1, 1]))],
        );
        let mut rng = 0x9e37_79b9_7f4a_7c15_u64 ^ (c as u64);
        let mut random = |n: usize, scale: f32| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    rng = rng
                        .wrapping_mul(6_364_136_223_846_793_005)
                        .wrapping_add(1_442_695_040_888_963_407);
                    ((rng >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0 * scale
                })
                .collect()
        };
        let (d, layers) = TRUNK;
        let conv = |g: &mut Graph,
                    name: &str,
                    x: &str,
                    cin: i64,
                    cout: i64,
                    k: i64,
                    stride: i64,
                    w: Vec<f32>| {
            g.constant(&format!("{name}_w"), &[cout, cin, k, k], w);
            g.constant(&format!("{name}_b"), &[cout], vec![0.0; cout as usize]);
            let pad = k / 2;
            g.node(
                "Conv",
                &[x, &format!("{name}_w"), &format!("{name}_b")],
                &[&format!("{name}_conv")],
                vec![
                    ("kernel_shape", Attr::Ints(vec![k, k])),
                    ("strides", Attr::Ints(vec![stride, stride])),
                    ("pads", Attr::Ints(vec![pad, pad, pad, pad])),
                ],
            );
            g.node("Relu", &[&format!("{name}_conv")], &[name], vec![]);
        };
        conv(
            &mut g,
            "t1",
            "input",
            3,
            16,
            3,
            2,
            random((16 * 3 * 9) as usize, 0.3),
        );
        conv(
            &mut g,
            "t2",
            "t1",
            16,
            d,
            3,
            2,
            random((d * 16 * 9) as usize, 0.15),
        );
        let mut x = "t2".to_string();
        for l in 0..layers {
            let name = format!("t{}", l + 3);
            conv(
                &mut g,
                &name,
                &x,
                d,
                d,
                3,
                1,
                random((d * d * 9) as usize, 0.07),
            );
            x = name;
        }
        g.constant("head_w", &[c, d, 1, 1], random((c * d) as usize, 1e-3));
        g.constant("head_b", &[c], vec![0.0; c as usize]);
        g.node(
            "Conv",
            &[&x, "head_w", "head_b"],
            &["head"],
            vec![("kernel_shape", Attr::Ints(vec![1, 1]))],
        );
        g.constant("scales", &[4], vec![1.0, 1.0, 4.0, 4.0]);
        g.node(
            "Resize",
            &["head", "", "scales"],
            &["up"],
            vec![("mode", Attr::Str("linear".into()))],
        );
        g.node("Add", &["colour", "up"], &["logits"], vec![]);
        g.outputs.push((
            "logits".into(),
            vec![batch(), Dim::Fixed(c), Dim::Fixed(h), Dim::Fixed(w)],
        ));
        model_bytes(&g, "ghlog-bench-models")
    }

    /// Multiply-adds per frame of [`TestModel::bench_onnx`] (convolutions only).
    pub fn bench_macs(&self) -> u64 {
        let (h, w) = (u64::from(self.height), u64::from(self.width));
        let c = self.prototypes.len() as u64;
        let (d, layers) = (TRUNK.0 as u64, TRUNK.1 as u64);
        let (h2, w2, h4, w4) = (h.div_ceil(2), w.div_ceil(2), h.div_ceil(4), w.div_ceil(4));
        h * w * c * 3 + h2 * w2 * 16 * 27 + h4 * w4 * (d * 16 * 9 + layers * d * d * 9 + c * d)
    }

    /// The model's class for a normalised pixel (nearest prototype; first on ties), the
    /// reference the tests check ONNX Runtime's output against.
    pub fn classify(&self, x: [f32; 3]) -> usize {
        let d = |m: &[f32; 3]| x.iter().zip(m).map(|(a, b)| (a - b).powi(2)).sum::<f32>();
        let (mut best, mut best_d) = (0, f32::INFINITY);
        for (i, m) in self.prototypes.iter().enumerate() {
            if d(m) < best_d {
                (best, best_d) = (i, d(m));
            }
        }
        best
    }
}

/// Writes `camvid.onnx`, `cityscapes.onnx`, `forest.onnx` and `models.json` (the models config,
/// with the presets' Table 1 conversions) into `dir`; returns the config's path.
pub fn write_test_models(dir: &Path) -> std::io::Result<PathBuf> {
    write_models(dir, test_models(), false)
}

/// The bench models ([`TestModel::bench_onnx`], at [`BENCH_SIZES`]) and their `models.json`.
pub fn write_bench_models(dir: &Path) -> std::io::Result<PathBuf> {
    let models = test_models()
        .into_iter()
        .map(|mut m| {
            if let Some((_, w, h)) = BENCH_SIZES.iter().find(|(n, _, _)| *n == m.name) {
                (m.width, m.height) = (*w, *h);
            }
            m
        })
        .collect();
    write_models(dir, models, true)
}

fn write_models(dir: &Path, models: Vec<TestModel>, bench: bool) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut sources = Vec::new();
    let mut macs = serde_json::Map::new();
    for m in models {
        std::fs::write(
            dir.join(format!("{}.onnx", m.name)),
            if bench { m.bench_onnx() } else { m.onnx() },
        )?;
        let mut source = serde_json::json!({
            "name": m.name,
            "model": format!("{}.onnx", m.name),
            "preset": m.preset,
            "input": { "width": m.width, "height": m.height, "color": "rgb", "scale": 255.0,
                       "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0] },
        });
        if bench {
            macs.insert(m.name.to_string(), m.bench_macs().into());
        }
        if let Some(source) = source
            .as_object_mut()
            .filter(|_| m.name == "camvid" && !bench)
        {
            source.insert("output".into(), "logits".into());
            source.insert("aux_output".into(), "aux".into());
        }
        sources.push(source);
    }
    let config = serde_json::json!({ "target_classes": ["plant", "artificial_object", "ground"], "sources": sources });
    if bench {
        std::fs::write(
            dir.join("macs.json"),
            serde_json::Value::Object(macs).to_string(),
        )?;
    }
    let path = dir.join("models.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&config).unwrap_or_default(),
    )?;
    Ok(path)
}
