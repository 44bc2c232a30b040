//! The networks against the original PyTorch implementations, on the reference data in
//! `../shared/golden` (real pretrained weights from `../shared/models`): for every model the
//! exported ONNX run by ONNX Runtime matches `logits.npy` (and `aux_logits.npy`) within 1e-3,
//! and on all 8 images its argmax agrees with `argmax_XX.png` on at least 99.9% of pixels and
//! its logits match `logits_sub8.npy` within 1e-3. (The trainer's libtorch computation of the
//! same definition is held to the same references in `ghlog-torch`'s tests.) Skips, saying so,
//! when `../shared` is not there.

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode, Source};
use ghlog_infer::runtime::{init_runtime, SourceModel};
use ghlog_nets::npy::read_f32;
use ghlog_nets::{Arch, Network};

const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
// ESPNet's CamVid statistics (BGR), by the float32 bit patterns its golden README gives
// (little-endian hex `80a9dc42` ...).
const CAMVID_MEAN_BGR: [f32; 3] = [
    f32::from_bits(u32::from_le_bytes([0x80, 0xa9, 0xdc, 0x42])),
    f32::from_bits(u32::from_le_bytes([0x5a, 0xd1, 0xd8, 0x42])),
    f32::from_bits(u32::from_le_bytes([0x02, 0x11, 0xd2, 0x42])),
];
const CAMVID_STD_BGR: [f32; 3] = [
    f32::from_bits(u32::from_le_bytes([0x5a, 0x40, 0x90, 0x42])),
    f32::from_bits(u32::from_le_bytes([0xac, 0x61, 0x91, 0x42])),
    f32::from_bits(u32::from_le_bytes([0x06, 0xcf, 0x8b, 0x42])),
];

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if p.join("golden").is_dir() && p.join("models").is_dir() {
        Some(p)
    } else {
        eprintln!("SKIPPED: {} (golden data) not found", p.display());
        None
    }
}

struct Golden {
    name: &'static str,
    arch: Arch,
    classes: usize,
    width: usize,
    height: usize,
    /// ESPNet: inputs from the CamVid PNGs, BGR, CamVid statistics; else `resized_XX.png`
    /// with ImageNet statistics.
    espnet: bool,
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The documented normalization, in float32 and in the documented order of operations.
fn model_input(g: &Golden, shared: &Path, dir: &Path, i: usize) -> Vec<f32> {
    let (w, h) = (g.width, g.height);
    let mut out = vec![0.0f32; 3 * w * h];
    if g.espnet {
        let names = std::fs::read_to_string(dir.join("images.txt")).unwrap();
        let file = names
            .lines()
            .find(|l| l.starts_with(&format!("{i:02} ")))
            .unwrap()
            .split_whitespace()
            .nth(1)
            .unwrap()
            .to_string();
        let img = image::open(shared.join("data/camvid/test").join(file))
            .unwrap()
            .to_rgb8();
        assert_eq!((img.width() as usize, img.height() as usize), (w, h));
        for (x, y, p) in img.enumerate_pixels() {
            for c in 0..3 {
                // BGR channel c is RGB channel 2 - c.
                let v = f32::from(p.0[2 - c]);
                let v = ((v - CAMVID_MEAN_BGR[c]) / CAMVID_STD_BGR[c]) / 255.0;
                out[c * w * h + y as usize * w + x as usize] = v;
            }
        }
    } else {
        let img = image::open(dir.join(format!("resized_{i:02}.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!((img.width() as usize, img.height() as usize), (w, h));
        for (x, y, p) in img.enumerate_pixels() {
            for c in 0..3 {
                let v = f32::from(p.0[c]) / 255.0;
                let v = (v - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
                out[c * w * h + y as usize * w + x as usize] = v;
            }
        }
    }
    out
}

fn argmax(logits: &[f32], c: usize, plane: usize) -> Vec<u8> {
    (0..plane)
        .map(|p| {
            let mut best = 0;
            for k in 1..c {
                if logits[k * plane + p] > logits[best * plane + p] {
                    best = k;
                }
            }
            best as u8
        })
        .collect()
}

fn session(g: &Golden, onnx: &Path, output: &str) -> SourceModel {
    init_runtime(None, 0).unwrap();
    SourceModel::load(Source {
        name: g.name.into(),
        model: onnx.to_path_buf(),
        input: InputSpec {
            width: g.width as u32,
            height: g.height as u32,
            color: ColorOrder::Rgb,
            scale: 255.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ResizeMode::Bilinear,
        },
        classes: (0..g.classes).map(|i| i.to_string()).collect(),
        to_target: vec![0; g.classes],
        output: Some(output.into()),
        aux_output: None,
    })
    .unwrap()
}

fn check(g: Golden) {
    let Some(shared) = shared() else { return };
    let dir = shared.join("golden").join(g.name);
    let weights = shared
        .join("models")
        .join(format!("{}.safetensors", g.name));
    let model = Network::load(g.arch, g.classes, &weights).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let onnx = tmp.path().join(format!("{}.onnx", g.name));
    std::fs::write(&onnx, model.to_onnx(g.width, g.height).unwrap()).unwrap();

    let input = read_f32(&dir.join("input.npy")).unwrap();
    assert_eq!(input.shape, vec![1, 3, g.height, g.width]);
    let plane = g.width * g.height;
    let mut outputs = vec![("logits", "logits.npy", "argmax", "logits_sub8.npy")];
    if matches!(g.arch, Arch::EspNetV2 { aux: true, .. }) {
        outputs.push(("aux", "aux_logits.npy", "aux_argmax", "aux_logits_sub8.npy"));
    }

    for (output, reference, argmax_prefix, sub8) in &outputs {
        let mut s = session(&g, &onnx, output);
        // Image 00 from input.npy, full resolution.
        let (logits, shape) = s.run(&input.data, 1).unwrap();
        assert_eq!(shape, [1, g.classes, g.height, g.width]);
        let want = read_f32(&dir.join(reference)).unwrap();
        let err = max_abs(&logits, &want.data);
        eprintln!(
            "{} onnx {output}: max |err| vs {reference} = {err:.3e}",
            g.name
        );
        assert!(err <= 1e-3, "{} onnx {output}: max |err| {err}", g.name);

        // All 8 images from their documented inputs.
        let sub = read_f32(&dir.join(sub8)).unwrap();
        let (sh, sw) = (g.height.div_ceil(8), g.width.div_ceil(8));
        assert_eq!(sub.shape, vec![8, g.classes, sh, sw]);
        let (mut worst_sub, mut worst_agree) = (0.0f32, 1.0f64);
        for i in 0..8 {
            let x = model_input(&g, &shared, &dir, i);
            if i == 0 {
                assert_eq!(max_abs(&x, &input.data), 0.0, "rebuilt input 00 differs");
            }
            let (logits, _) = s.run(&x, 1).unwrap();
            for c in 0..g.classes {
                for y in 0..sh {
                    for xx in 0..sw {
                        let got = logits[c * plane + y * 8 * g.width + xx * 8];
                        let want = sub.data[((i * g.classes + c) * sh + y) * sw + xx];
                        worst_sub = worst_sub.max((got - want).abs());
                    }
                }
            }
            let ours = argmax(&logits, g.classes, plane);
            let golden = image::open(dir.join(format!("{argmax_prefix}_{i:02}.png")))
                .unwrap()
                .to_luma8()
                .into_raw();
            let agree =
                ours.iter().zip(&golden).filter(|(a, b)| a == b).count() as f64 / plane as f64;
            worst_agree = worst_agree.min(agree);
            assert!(
                agree >= 0.999,
                "{} {output} image {i:02}: argmax agrees on {:.4}%",
                g.name,
                agree * 100.0
            );
        }
        eprintln!(
            "{} onnx {output}, 8 images: max |err| vs {sub8} = {worst_sub:.3e}, \
             argmax agreement >= {:.4}%",
            g.name,
            worst_agree * 100.0
        );
        assert!(
            worst_sub <= 1e-3,
            "{} {output}: sub8 max |err| {worst_sub}",
            g.name
        );
    }
}

#[test]
fn espnetv2_cityscapes_matches_edgenets() {
    check(Golden {
        name: "espnetv2_s2.0_city_512x256",
        arch: Arch::EspNetV2 {
            scale: 2.0,
            aux: false,
        },
        classes: 20,
        width: 512,
        height: 256,
        espnet: false,
    });
}

#[test]
fn espnetv2_pascal_matches_edgenets() {
    check(Golden {
        name: "espnetv2_s2.0_pascal_256x256",
        arch: Arch::EspNetV2 {
            scale: 2.0,
            aux: false,
        },
        classes: 21,
        width: 256,
        height: 256,
        espnet: false,
    });
}

#[test]
fn ms2pl_greenhouse_matches_ms2pl_main_and_aux() {
    check(Golden {
        name: "ms2pl_espnetv2_s2.0_greenhouse3_no_norm",
        arch: Arch::EspNetV2 {
            scale: 2.0,
            aux: true,
        },
        classes: 3,
        width: 480,
        height: 256,
        espnet: false,
    });
}

#[test]
fn espnet_camvid_matches_espnet() {
    check(Golden {
        name: "espnet_p2_q8_camvid",
        arch: Arch::EspNet { p: 2, q: 8 },
        classes: 12,
        width: 480,
        height: 360,
        espnet: true,
    });
}

#[test]
fn strict_loading_names_the_key_and_the_shapes() {
    let Some(shared) = shared() else { return };
    let city = shared.join("models/espnetv2_s2.0_city_512x256.safetensors");
    let v2 = |aux| Arch::EspNetV2 { scale: 2.0, aux };
    // Wrong class count: the classifier's shape is named.
    let e = Network::load(v2(false), 19, &city).unwrap_err().to_string();
    assert!(
        e.contains("`bu_dec_l1.merge_layer.0.br.0.bias` has shape [50], the network expects [45]"),
        "{e}"
    );
    // ESPNet keys are not in an ESPNetv2 checkpoint.
    let e = Network::load(Arch::EspNet { p: 2, q: 8 }, 20, &city)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no tensor `br.bias`"), "{e}");
    // An MS2PL checkpoint without `--aux`: its aux decoder would be left over.
    let ms2pl = shared.join("models/ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors");
    let w = ghlog_nets::weights::Weights::open(&ms2pl).unwrap();
    assert!(
        w.tensors().contains_key("aux_decoder.merge_layer.3.weight"),
        "prefix `module.` stripped"
    );
    let e = Network::load(v2(false), 3, &ms2pl).unwrap_err();
    assert!(e.hint().unwrap().contains("--aux"), "{e}");
}
