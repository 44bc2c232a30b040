//! Three test source models built in code, in three label spaces (CamVid-like, Cityscapes-like,
//! Freiburg-Forest-like), that classify pixels by colour: each class has a prototype colour and
//! the logit of class `c` is `-|x - mu_c|^2` up to a per-pixel constant, i.e. the linear
//! `2 mu_c . x - |mu_c|^2` (a 1x1 convolution). Different input sizes, a blur in one, and
//! "confuser" classes (Cityscapes `terrain` between plant and ground, CamVid `Building` between
//! ground and grey) make the sources disagree on some pixels, as real ones do.

use std::path::{Path, PathBuf};

use ghlog_infer::onnx::linear_classifier;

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
            colours.iter().find(|(n, _)| n == c).map(|(_, v)| *v).unwrap_or([FAR[0], FAR[1], FAR[2] + i as f32])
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

impl TestModel {
    /// The ONNX model bytes.
    pub fn onnx(&self) -> Vec<u8> {
        let weights: Vec<[f32; 3]> = self.prototypes.iter().map(|m| [2.0 * m[0], 2.0 * m[1], 2.0 * m[2]]).collect();
        let bias: Vec<f32> = self.prototypes.iter().map(|m| -(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])).collect();
        linear_classifier(&weights, &bias, i64::from(self.height), i64::from(self.width), self.blur, self.name == "camvid")
    }

    /// The model's class for a normalised pixel (nearest prototype; first on ties), the
    /// reference the tests check ONNX Runtime's output against.
    pub fn classify(&self, x: [f32; 3]) -> usize {
        let d = |m: &[f32; 3]| (0..3).map(|k| (x[k] - m[k]).powi(2)).sum::<f32>();
        let mut best = 0;
        for (i, m) in self.prototypes.iter().enumerate() {
            if d(m) < d(&self.prototypes[best]) {
                best = i;
            }
        }
        best
    }
}

/// Writes `camvid.onnx`, `cityscapes.onnx`, `forest.onnx` and `models.json` (the models config,
/// with the presets' Table 1 conversions) into `dir`; returns the config's path.
pub fn write_test_models(dir: &Path) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut sources = Vec::new();
    for m in test_models() {
        std::fs::write(dir.join(format!("{}.onnx", m.name)), m.onnx())?;
        let mut source = serde_json::json!({
            "name": m.name,
            "model": format!("{}.onnx", m.name),
            "preset": m.preset,
            "input": { "width": m.width, "height": m.height, "color": "rgb", "scale": 255.0,
                       "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0] },
        });
        if m.name == "camvid" {
            source["output"] = "logits".into();
            source["aux_output"] = "aux".into();
        }
        sources.push(source);
    }
    let config = serde_json::json!({ "target_classes": ["plant", "artificial_object", "ground"], "sources": sources });
    let path = dir.join("models.json");
    std::fs::write(&path, serde_json::to_string_pretty(&config).unwrap_or_default())?;
    Ok(path)
}
