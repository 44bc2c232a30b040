//! Without any shared data: freshly initialised networks exported to ONNX compute in ONNX
//! Runtime what their burn forward pass computes (every layer type of both networks, the
//! auxiliary output, non-integer adaptive pooling bins), and bad sizes are refused.

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode, Source};
use ghlog_infer::runtime::{init_runtime, SourceModel};
use ghlog_train::{Arch, SegModel};

fn noise(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / (1u32 << 24) as f32 * 4.0 - 2.0
        })
        .collect()
}

fn ort_run(
    onnx: &std::path::Path,
    output: &str,
    classes: usize,
    w: usize,
    h: usize,
    x: &[f32],
    n: usize,
) -> Vec<f32> {
    init_runtime(None, 0).unwrap();
    let mut s = SourceModel::load(Source {
        name: "fresh".into(),
        model: onnx.to_path_buf(),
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

fn close(name: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    let err = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    eprintln!("{name}: max |onnx - burn| = {err:.3e} (|logits| up to {scale:.1})");
    assert!(err <= 1e-4 * scale, "{name}: {err} at scale {scale}");
    // Not a constant map: the outputs vary over pixels.
    let first = want[0];
    assert!(
        want.iter().any(|v| (v - first).abs() > 1e-3),
        "{name}: constant output"
    );
}

#[test]
fn fresh_espnetv2_with_aux_exports_what_burn_computes() {
    // 96x64: pyramid levels 2x3 -> adaptive bins of unequal lengths; batch 2 (dynamic batch).
    let (w, h, c) = (96, 64, 3);
    let model = SegModel::new(
        Arch::EspNetV2 {
            scale: 0.5,
            aux: true,
        },
        c,
        None,
    )
    .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let onnx = tmp.path().join("m.onnx");
    std::fs::write(&onnx, model.to_onnx(w, h).unwrap()).unwrap();
    let x = noise(2 * 3 * w * h, 7);
    let ours = model.infer(&x, 2, h, w).unwrap();
    close(
        "espnetv2 logits",
        &ort_run(&onnx, "logits", c, w, h, &x, 2),
        &ours.out,
    );
    close(
        "espnetv2 aux",
        &ort_run(&onnx, "aux", c, w, h, &x, 2),
        ours.aux.as_ref().unwrap(),
    );
}

#[test]
fn fresh_espnet_exports_what_burn_computes() {
    let (w, h, c) = (48, 40, 5);
    let model = SegModel::new(Arch::EspNet { p: 1, q: 2 }, c, None).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let onnx = tmp.path().join("m.onnx");
    std::fs::write(&onnx, model.to_onnx(w, h).unwrap()).unwrap();
    let x = noise(3 * w * h, 11);
    let ours = model.infer(&x, 1, h, w).unwrap();
    assert!(ours.aux.is_none());
    close(
        "espnet logits",
        &ort_run(&onnx, "logits", c, w, h, &x, 1),
        &ours.out,
    );
}

#[test]
fn sizes_the_networks_cannot_take_are_refused() {
    let v2 = SegModel::new(
        Arch::EspNetV2 {
            scale: 0.5,
            aux: false,
        },
        3,
        None,
    )
    .unwrap();
    let e = v2.to_onnx(100, 64).unwrap_err().to_string();
    assert!(e.contains("multiples of 32"), "{e}");
    let e = SegModel::new(
        Arch::EspNetV2 {
            scale: 0.7,
            aux: false,
        },
        3,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("scale 0.7"), "{e}");
}

#[test]
fn networks_train_batch_norm_uses_batch_statistics_and_gradients_reach_the_input() {
    use burn::prelude::*;
    for arch in [
        Arch::EspNetV2 {
            scale: 0.5,
            aux: true,
        },
        Arch::EspNet { p: 1, q: 1 },
    ] {
        let (w, h) = (64, 64);
        let device = Device::flex().autodiff();
        let model = SegModel::new_on(arch, 3, None, device.clone()).unwrap();
        let data = noise(2 * 3 * w * h, 3);
        let x = Tensor::<4>::from_data(TensorData::new(data.clone(), [2, 3, h, w]), &device)
            .require_grad();
        let out = match &model {
            SegModel::EspNetV2(m) => {
                let o = m.forward(x.clone());
                o.out + o.aux.unwrap()
            }
            SegModel::EspNet(m) => m.forward(x.clone()),
        };
        let grads = out.clone().powi_scalar(2).mean().backward();
        let gx = x.grad(&grads).expect("a gradient for the input");
        let gx: Vec<f32> = gx.into_data().try_to_vec().unwrap();
        assert!(gx.iter().all(|v| v.is_finite()), "{arch:?}");
        assert!(gx.iter().any(|v| *v != 0.0), "{arch:?}: zero gradient");
        // Training mode normalises with the batch's statistics, so it differs from the eval
        // forward pass (running statistics) on the same input.
        let train: Vec<f32> = out.into_data().try_to_vec().unwrap();
        let eval = model.infer(&data, 2, h, w).unwrap();
        let eval_sum: Vec<f32> = match &eval.aux {
            Some(a) => eval.out.iter().zip(a).map(|(o, a)| o + a).collect(),
            None => eval.out.clone(),
        };
        let diff = train
            .iter()
            .zip(&eval_sum)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(diff > 1e-3, "{arch:?}: train and eval agree ({diff})");
    }
}
