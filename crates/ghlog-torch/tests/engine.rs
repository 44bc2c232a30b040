//! The libtorch engine against burn's: the same `state_dict` gives the same outputs, the same
//! loss and the same updates (within float tolerance), and on the golden inputs the libtorch
//! network computes what MS2PL's PyTorch model computed (when the test data is there).

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use ghlog_torch::net::{host, tensor, Net};
use ghlog_torch::TorchEngine;
use ghlog_train::engine::{Batch, Engine, Images};
use ghlog_train::espnetv2::{Config, Variant};
use ghlog_train::flex::FlexEngine;
use ghlog_train::train::{initial_state, TrainOptions};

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

fn engines(scale: f32, seed: u64) -> (TorchEngine, FlexEngine) {
    let opts = TrainOptions {
        scale,
        seed,
        ..TrainOptions::default()
    };
    let (start, _) = initial_state(&opts, 3).unwrap();
    let torch = TorchEngine::new(start.clone(), tch::Device::Cpu).unwrap();
    let flex = FlexEngine::new(start, burn::prelude::Device::flex().autodiff()).unwrap();
    (torch, flex)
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
        n,
        h,
        w,
    }
}

#[test]
fn same_weights_give_the_same_outputs_loss_and_updates() {
    let (mut torch, mut flex) = engines(0.5, 3);
    // PyTorch's count (798,870 at s=2.0, as MS2PL's model has); burn's also counts batch
    // norm's running statistics.
    let running: usize = torch
        .tensors()
        .iter()
        .filter(|(k, _)| ghlog_torch::net::is_buffer(k))
        .map(|(_, (_, v))| v.len())
        .sum();
    assert_eq!(torch.parameters() + running, flex.parameters());
    let (n, h, w) = (2, 64, 96);
    let b = batch(n, h, w);
    let before_t = torch.eval(b.images(), true).unwrap();
    let before_f = flex.eval(b.images(), true).unwrap();
    let e = max_rel(&before_t.probs, &before_f.probs);
    assert!(e < 1e-4, "eval probs differ by {e}");
    let e = max_rel(
        before_t.feat.as_ref().unwrap(),
        before_f.feat.as_ref().unwrap(),
    );
    assert!(e < 1e-4, "eval features differ by {e}");
    // Three steps on the same batch: the losses (before each update) agree, the first (no
    // update yet) to float rounding; then Adam's first updates, about `lr` per weight whatever
    // the gradient's size, turn the engines' rounding differences in near-zero gradients into
    // small differences of the weights.
    for (k, tol) in [1e-5f32, 1e-2, 1e-2].into_iter().enumerate() {
        let lt = torch.step(&b, true).unwrap().loss;
        let lf = flex.step(&b, true).unwrap().loss;
        eprintln!("step {k}: loss {lt} (libtorch) vs {lf} (burn)");
        assert!(
            (lt - lf).abs() <= tol * lf.abs(),
            "step {k}: loss {lt} (libtorch) vs {lf} (burn)"
        );
    }
    // The trained networks (batch norm's running statistics included) still agree.
    let after_t = torch.eval(b.images(), false).unwrap();
    let after_f = flex.eval(b.images(), false).unwrap();
    assert!(
        max_rel(&after_t.probs, &before_t.probs) > 1e-3,
        "training changed nothing"
    );
    let e = max_rel(&after_t.probs, &after_f.probs);
    assert!(e < 2e-2, "after 3 steps eval probs differ by {e}");
    // The unweighted loss (two cross entropies) agrees too.
    let lt = torch.step(&b, false).unwrap().loss;
    let lf = flex.step(&b, false).unwrap().loss;
    assert!((lt - lf).abs() <= 1e-2 * lf.abs(), "{lt} vs {lf}");
}

#[test]
fn the_trained_network_goes_back_to_burn_modules_exactly() {
    let (mut torch, _) = engines(0.5, 4);
    let b = batch(2, 64, 64);
    torch.step(&b, true).unwrap();
    let burn = torch.network().unwrap();
    let x = noise(3 * 64 * 64, 11);
    let images = |x: &[f32]| Images {
        x: x.to_vec(),
        n: 1,
        h: 64,
        w: 64,
    };
    let ours = torch.eval(images(&x), false).unwrap();
    let theirs = ghlog_train::relabel::eval_batch(&burn, images(&x), false).unwrap();
    let e = max_rel(&ours.probs, &theirs.probs);
    assert!(e < 1e-4, "{e}");
}

#[test]
fn the_saved_state_dict_is_what_model_import_reads() {
    let (mut torch, _) = engines(0.5, 8);
    torch.step(&batch(2, 64, 64), true).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("target.safetensors");
    let sd = torch.state_dict().unwrap().unwrap();
    std::fs::write(&path, ghlog_train::weights::safetensors_bytes(&sd).unwrap()).unwrap();
    // `ghlog model import`'s loader: strict, EdgeNets' key names.
    let arch = ghlog_train::Arch::EspNetV2 {
        scale: 0.5,
        aux: true,
    };
    let model = ghlog_train::SegModel::load(arch, 3, &path).unwrap();
    let x = noise(3 * 64 * 64, 12);
    let theirs = model.infer(&x, 1, 64, 64).unwrap();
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
    let e = max_rel(&softmax(&theirs.out), &ours.probs);
    assert!(e < 1e-4, "{e}");
}

#[test]
fn checkpoints_restore_weights_and_adam_state() {
    let dir = tempfile::tempdir().unwrap();
    let (m, o) = (
        dir.path().join("m.safetensors"),
        dir.path().join("o.safetensors"),
    );
    let b = batch(2, 64, 64);
    let (mut a, _) = engines(0.5, 6);
    a.step(&b, true).unwrap();
    a.save(&m, &o).unwrap();
    let (mut resumed, _) = engines(0.5, 6);
    resumed.load(&m, &o).unwrap();
    // The next step is the same step, bit for bit.
    let la = a.step(&b, true).unwrap().loss;
    let lr = resumed.step(&b, true).unwrap().loss;
    assert_eq!(la.to_bits(), lr.to_bits(), "{la} vs {lr}");
    assert_eq!(a.tensors(), resumed.tensors());
    // A file of another network is refused, naming the file.
    let (other, _) = engines(1.0, 6);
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
    let err = ghlog_torch::device("cuda").unwrap_err().to_string();
    assert!(err.contains("no CUDA device"), "{err}");
    let err = ghlog_torch::device("cuda:x").unwrap_err().to_string();
    assert!(err.contains("expected `cpu`, `cuda` or `cuda:N`"), "{err}");
    assert_eq!(ghlog_torch::device("cpu").unwrap(), tch::Device::Cpu);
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
fn the_libtorch_network_matches_ms2pl_on_the_golden_input() {
    let Some(shared) = shared() else { return };
    let name = "ms2pl_espnetv2_s2.0_greenhouse3_no_norm";
    let weights =
        ghlog_train::weights::Weights::open(&shared.join(format!("models/{name}.safetensors")))
            .unwrap();
    let config = Config {
        scale: 2.0,
        classes: 3,
        variant: Variant::Ms2pl,
    };
    let net = Net::new(config, weights.tensors(), tch::Device::Cpu).unwrap();
    let dir = shared.join("golden").join(name);
    let input = ghlog_train::npy::read_f32(&dir.join("input.npy")).unwrap();
    let o =
        tch::no_grad(|| net.forward(&tensor(&input.data, &input.shape, tch::Device::Cpu), false));
    for (got, file) in [(&o.out, "logits.npy"), (&o.aux, "aux_logits.npy")] {
        let want = ghlog_train::npy::read_f32(&dir.join(file)).unwrap();
        let got = host(got);
        let err = got
            .iter()
            .zip(&want.data)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        eprintln!("{name} libtorch vs {file}: max |err| {err:.3e}");
        assert!(err <= 1e-3, "{file}: max |err| {err}");
    }
}
