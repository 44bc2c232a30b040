//! The libtorch engine: its computation of `ghlog_nets`' one network definition equals the
//! ONNX export of the same definition run by ONNX Runtime (fresh networks of both
//! architectures, the auxiliary output, non-integer adaptive pooling bins, and a trained
//! network through `ghlog model import`'s loader), and on the golden inputs it computes what
//! the original PyTorch models computed (when the test data is there); training mode uses the
//! batch's statistics and gradients reach the input; checkpoints restore a step bit for bit.

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode, Source};
use ghlog_infer::runtime::{init_runtime, SourceModel};
use ghlog_nets::npy::read_f32;
use ghlog_nets::{Arch, Network};
use ghlog_torch::net::{host, tensor, Net};
use ghlog_torch::TorchEngine;
use ghlog_train::engine::{Batch, Engine, Images};
use ghlog_train::train::{initial_state, TrainDevice, TrainOptions};
use tch::Device;

fn noise(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32 * 4.0 - 2.0
        })
        .collect()
}

fn max_rel(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    got.iter()
        .zip(want)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
        / scale
}

fn engine(scale: f32, seed: u64) -> TorchEngine {
    let opts = TrainOptions {
        scale,
        seed,
        ..TrainOptions::default()
    };
    let (start, _) = initial_state(&opts, 3).unwrap();
    TorchEngine::new(start, Device::Cpu).unwrap()
}

/// `output` of the ONNX model `net` exports at `w x h`, run by ONNX Runtime on `n` images.
fn ort_run(net: &Network, output: &str, w: usize, h: usize, x: &[f32], n: usize) -> Vec<f32> {
    let tmp = tempfile::tempdir().unwrap();
    let onnx = tmp.path().join("m.onnx");
    std::fs::write(&onnx, net.to_onnx(w, h).unwrap()).unwrap();
    init_runtime(None, 0).unwrap();
    let classes = net.classes();
    let mut s = SourceModel::load(Source {
        name: "net".into(),
        model: onnx,
        input: InputSpec {
            width: w as u32,
            height: h as u32,
            color: ColorOrder::Rgb,
            scale: 255.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ResizeMode::Bilinear,
        },
        classes: (0..classes).map(|i| i.to_string()).collect(),
        to_target: vec![0; classes],
        output: Some(output.into()),
        aux_output: None,
    })
    .unwrap();
    let (logits, shape) = s.run(x, n).unwrap();
    assert_eq!(shape, [n, classes, h, w]);
    logits
}

/// The network's outputs (main, and aux where it has one) on libtorch in eval mode.
fn torch_eval(net: &Network, x: &[f32], n: usize, h: usize, w: usize) -> Vec<Vec<f32>> {
    let t = Net::new(net.arch(), net.classes(), net.tensors(), Device::Cpu).unwrap();
    let o = tch::no_grad(|| t.forward(&tensor(x, &[n, 3, h, w], Device::Cpu), false)).unwrap();
    std::iter::once(o.out)
        .chain(o.aux)
        .map(|t| host(&t))
        .collect()
}

fn close(name: &str, got: &[f32], want: &[f32]) {
    let err = max_rel(got, want);
    eprintln!("{name}: max |libtorch - onnx| / max |onnx| = {err:.3e}");
    assert!(err <= 1e-4, "{name}: {err}");
    // Not a constant map: the outputs vary over pixels.
    let first = want[0];
    assert!(
        want.iter().any(|v| (v - first).abs() > 1e-3),
        "{name}: constant output"
    );
}

#[test]
fn fresh_networks_compute_on_libtorch_what_their_onnx_export_computes() {
    // ESPNetv2 at 96x64: pyramid levels 2x3, so adaptive bins of unequal lengths; batch 2
    // (the dynamic batch). ESPNet v1 at 48x40: its transposed convolutions.
    let cases = [
        (
            Arch::EspNetV2 {
                scale: 0.5,
                aux: true,
            },
            4,
            96,
            64,
            2,
        ),
        (
            Arch::EspNetV2 {
                scale: 1.0,
                aux: false,
            },
            6,
            64,
            64,
            1,
        ),
        (Arch::EspNet { p: 1, q: 2 }, 5, 48, 40, 1),
    ];
    for (arch, classes, w, h, n) in cases {
        let net = Network::fresh(arch, classes, 3).unwrap();
        let x = noise(n * 3 * w * h, 7);
        let ours = torch_eval(&net, &x, n, h, w);
        let outputs = if ours.len() == 2 {
            vec!["logits", "aux"]
        } else {
            vec!["logits"]
        };
        assert_eq!(ours.len(), outputs.len(), "{arch:?}");
        for (got, output) in ours.iter().zip(outputs) {
            close(
                &format!("{arch:?} {output}"),
                got,
                &ort_run(&net, output, w, h, &x, n),
            );
        }
    }
}

#[test]
fn training_mode_uses_batch_statistics_and_gradients_reach_the_input() {
    let cases = [
        (
            Arch::EspNetV2 {
                scale: 0.5,
                aux: true,
            },
            3,
        ),
        (Arch::EspNet { p: 1, q: 1 }, 5),
    ];
    for (arch, classes) in cases {
        let (w, h) = (64, 64);
        let net = Network::fresh(arch, classes, 2).unwrap();
        let t = Net::new(arch, classes, net.tensors(), Device::Cpu).unwrap();
        let data = noise(2 * 3 * w * h, 3);
        let x = tensor(&data, &[2, 3, h, w], Device::Cpu).set_requires_grad(true);
        let o = t.forward(&x, true).unwrap();
        let out = match &o.aux {
            Some(a) => &o.out + a,
            None => o.out.shallow_clone(),
        };
        out.square().mean(tch::Kind::Float).backward();
        let gx = host(&x.grad());
        assert!(gx.iter().all(|v| v.is_finite()), "{arch:?}");
        assert!(gx.iter().any(|v| *v != 0.0), "{arch:?}: zero gradient");
        // Training mode normalises with the batch's statistics, so it differs from the eval
        // forward pass (running statistics) on the same input.
        let eval: Vec<f32> = torch_eval(&net, &data, 2, h, w)
            .into_iter()
            .reduce(|a, b| a.iter().zip(&b).map(|(x, y)| x + y).collect())
            .unwrap();
        let diff = host(&out)
            .iter()
            .zip(&eval)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff > 1e-3, "{arch:?}: train and eval agree ({diff})");
    }
}

#[test]
fn the_engine_has_pytorchs_parameter_count_and_its_steps_learn() {
    // 798,870 at s=2.0, as MS2PL's PyTorch model counts them.
    assert_eq!(engine(2.0, 0).parameters(), 798_870);
    let mut e = engine(0.5, 3);
    let b = batch(2, 64, 96);
    let before = e.eval(b.images(), true).unwrap();
    assert_eq!(before.dim, 16);
    assert_eq!(before.feat.as_ref().unwrap().len(), 2 * 16 * 64 * 96);
    let losses: Vec<f32> = (0..6).map(|_| e.step(&b, true).unwrap().loss).collect();
    eprintln!("losses on one batch: {losses:?}");
    assert!(losses.iter().all(|l| l.is_finite()));
    // Measured: 1.93 to 1.59 in six steps at the default learning rate.
    assert!(losses.windows(2).all(|w| w[1] < w[0]), "{losses:?}");
    assert!(losses[5] < 0.9 * losses[0], "{losses:?}");
    let after = e.eval(b.images(), false).unwrap();
    assert!(
        max_rel(&after.probs, &before.probs) > 1e-3,
        "training changed nothing"
    );
    // The unweighted loss (two cross entropies) is finite too.
    assert!(e.step(&b, false).unwrap().loss.is_finite());
}

#[test]
fn the_trained_state_dict_is_what_model_import_reads() {
    let mut torch = engine(0.5, 8);
    torch.step(&batch(2, 64, 64), true).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("target.safetensors");
    let sd = torch.state_dict().unwrap();
    std::fs::write(&path, ghlog_nets::weights::safetensors_bytes(&sd).unwrap()).unwrap();
    // `ghlog model import`'s loader: strict, EdgeNets' key names; its ONNX in ONNX Runtime.
    let net = Network::load(
        Arch::EspNetV2 {
            scale: 0.5,
            aux: true,
        },
        3,
        &path,
    )
    .unwrap();
    let x = noise(3 * 64 * 64, 12);
    let theirs = ort_run(&net, "logits", 64, 64, &x, 1);
    let ours = torch
        .eval(
            Images {
                x,
                n: 1,
                h: 64,
                w: 64,
            },
            false,
        )
        .unwrap();
    let softmax = |logits: &[f32]| -> Vec<f32> {
        let plane = 64 * 64;
        let mut p = logits.to_vec();
        for i in 0..plane {
            let m = (0..3)
                .map(|c| logits[c * plane + i])
                .fold(f32::MIN, f32::max);
            let z: f32 = (0..3).map(|c| (logits[c * plane + i] - m).exp()).sum();
            for c in 0..3 {
                p[c * plane + i] = (logits[c * plane + i] - m).exp() / z;
            }
        }
        p
    };
    let e = max_rel(&softmax(&theirs), &ours.probs);
    assert!(e < 1e-4, "{e}");
}

fn batch(n: usize, h: usize, w: usize) -> Batch {
    let labels = noise(n * h * w, 9)
        .iter()
        .map(|v| match (v * 10.0) as i32 % 4 {
            0 => 0,
            1 | -1 => 1,
            2 | -2 => 2,
            _ => 255,
        })
        .collect();
    Batch {
        x: noise(n * 3 * h * w, 5),
        labels,
        soft: None,
        n,
        h,
        w,
    }
}

#[test]
fn checkpoints_restore_weights_and_adam_state() {
    let dir = tempfile::tempdir().unwrap();
    let (m, o) = (
        dir.path().join("m.safetensors"),
        dir.path().join("o.safetensors"),
    );
    let b = batch(2, 64, 64);
    let mut a = engine(0.5, 6);
    a.step(&b, true).unwrap();
    a.save(&m, &o).unwrap();
    let mut resumed = engine(0.5, 6);
    resumed.load(&m, &o).unwrap();
    // The next step is the same step, bit for bit.
    let la = a.step(&b, true).unwrap().loss;
    let lr = resumed.step(&b, true).unwrap().loss;
    assert_eq!(la.to_bits(), lr.to_bits(), "{la} vs {lr}");
    assert_eq!(a.tensors(), resumed.tensors());
    // A file of another network is refused, naming the file.
    let other = engine(1.0, 6);
    other.save(&m, &o).unwrap();
    let err = resumed.load(&m, &o).unwrap_err().to_string();
    assert!(err.contains("m.safetensors"), "{err}");
}

#[test]
fn an_absent_cuda_device_is_a_clear_error() {
    if tch::Cuda::device_count() > 0 {
        eprintln!("a CUDA device is present: nothing to check");
        return;
    }
    let err = ghlog_torch::device(TrainDevice::Cuda(0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("no CUDA device"), "{err}");
    assert_eq!(
        ghlog_torch::device(TrainDevice::Cpu).unwrap(),
        tch::Device::Cpu
    );
}

fn shared() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if p.join("golden").is_dir() {
        return Some(p);
    }
    if std::env::var_os("GHLOG_REQUIRE_SHARED").is_some() {
        panic!("GHLOG_REQUIRE_SHARED is set but {} is missing", p.display());
    }
    eprintln!("skipped: no test data at {}", p.display());
    None
}

#[test]
fn the_libtorch_networks_match_the_original_models_on_the_golden_input() {
    let Some(shared) = shared() else { return };
    let models = [
        (
            "espnetv2_s2.0_city_512x256",
            Arch::EspNetV2 {
                scale: 2.0,
                aux: false,
            },
            20,
        ),
        (
            "espnetv2_s2.0_pascal_256x256",
            Arch::EspNetV2 {
                scale: 2.0,
                aux: false,
            },
            21,
        ),
        (
            "ms2pl_espnetv2_s2.0_greenhouse3_no_norm",
            Arch::EspNetV2 {
                scale: 2.0,
                aux: true,
            },
            3,
        ),
        ("espnet_p2_q8_camvid", Arch::EspNet { p: 2, q: 8 }, 12),
    ];
    for (name, arch, classes) in models {
        let net = Network::load(
            arch,
            classes,
            &shared.join(format!("models/{name}.safetensors")),
        )
        .unwrap();
        let dir = shared.join("golden").join(name);
        let input = read_f32(&dir.join("input.npy")).unwrap();
        let [n, _, h, w] = input.shape[..] else {
            panic!("{:?}", input.shape)
        };
        let ours = torch_eval(&net, &input.data, n, h, w);
        for (got, file) in ours.iter().zip(["logits.npy", "aux_logits.npy"]) {
            let want = read_f32(&dir.join(file)).unwrap();
            assert_eq!(got.len(), want.data.len(), "{name} {file}");
            let err = got
                .iter()
                .zip(&want.data)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            eprintln!("{name} libtorch vs {file}: max |err| {err:.3e}");
            assert!(err <= 1e-3, "{name} {file}: max |err| {err}");
        }
    }
}
