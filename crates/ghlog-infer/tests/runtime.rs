//! A real ONNX Runtime (the onnxruntime wheel's library) runs graphs built in code, and the
//! session's shape checks catch configs that do not fit the model.

// Test helpers outside #[test] fns: a failed unwrap is a failed test.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use ghlog_infer::config::{ColorOrder, InputSpec, ResizeMode, Source};
use ghlog_infer::onnx::linear_classifier;
use ghlog_infer::runtime::{init_runtime, InferError, SourceModel};

fn runtime_or_skip() -> bool {
    match init_runtime(None, 1) {
        Ok(_) => true,
        Err(e) => {
            assert!(
                std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
                "ONNX Runtime is required here: {e}"
            );
            eprintln!("SKIPPED: {e} (run scripts/setup.sh)");
            false
        }
    }
}

fn source(dir: &Path, classes: usize, w: u32, h: u32, model: Vec<u8>) -> Source {
    let path = dir.join("m.onnx");
    std::fs::write(&path, model).unwrap();
    Source {
        name: "test".into(),
        model: path,
        input: InputSpec {
            width: w,
            height: h,
            color: ColorOrder::Rgb,
            scale: 1.0,
            mean: [0.0; 3],
            std: [1.0; 3],
            resize: ResizeMode::Bilinear,
        },
        classes: (0..classes).map(|i| format!("c{i}")).collect(),
        to_target: vec![0; classes],
        output: None,
        aux_output: None,
    }
}

#[test]
fn a_linear_classifier_built_in_code_gives_the_hand_computed_logits() {
    if !runtime_or_skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let weights = [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-1.0, 0.5, 3.0]];
    let bias = [0.5, -1.0, 0.0];
    let mut model = SourceModel::load(source(
        dir.path(),
        3,
        2,
        1,
        linear_classifier(&weights, &bias, 1, 2, false, true),
    ))
    .unwrap();
    // Batch of 2 images of 2x1 pixels, CHW.
    let x = vec![
        1.0, 2.0, /* R */ 3.0, 4.0, /* G */ 5.0, 6.0, /* B */
        0.0, 1.0, 0.0, 1.0, 0.0, 1.0,
    ];
    let (logits, shape) = model.run(&x, 2).unwrap();
    assert_eq!(shape, [2, 3, 1, 2]);
    for n in 0..2 {
        for p in 0..2 {
            let px = [x[n * 6 + p], x[n * 6 + 2 + p], x[n * 6 + 4 + p]];
            for c in 0..3 {
                let want =
                    weights[c][0] * px[0] + weights[c][1] * px[1] + weights[c][2] * px[2] + bias[c];
                let got = logits[n * 6 + c * 2 + p];
                assert!((got - want).abs() < 1e-5, "n{n} c{c} p{p}: {got} vs {want}");
            }
        }
    }
}

#[test]
fn shapes_that_do_not_fit_the_config_are_named() {
    if !runtime_or_skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The model takes 8x6 but the config says 16x12.
    let err = SourceModel::load(source(
        dir.path(),
        2,
        16,
        12,
        linear_classifier(&[[1.0; 3]; 2], &[0.0; 2], 6, 8, false, false),
    ))
    .err()
    .unwrap();
    assert!(matches!(err, InferError::Shape { .. }), "{err}");
    assert!(
        err.to_string().contains("[?, 3, 12, 16]") && err.to_string().contains("[?, 3, 6, 8]"),
        "{err}"
    );
    // Three classes in the config, two logits channels in the model.
    let err = SourceModel::load(source(
        dir.path(),
        3,
        8,
        6,
        linear_classifier(&[[1.0; 3]; 2], &[0.0; 2], 6, 8, false, false),
    ))
    .err()
    .unwrap();
    assert!(err.to_string().contains("one channel per class"), "{err}");
    // A named output that does not exist.
    let mut s = source(
        dir.path(),
        2,
        8,
        6,
        linear_classifier(&[[1.0; 3]; 2], &[0.0; 2], 6, 8, false, true),
    );
    s.output = Some("main".into());
    let err = SourceModel::load(s).err().unwrap();
    assert!(err.to_string().contains("`logits`, `aux`"), "{err}");
}

#[test]
fn a_second_caller_asking_for_another_runtime_setup_is_told_not_given_the_first() {
    if !runtime_or_skip() {
        return;
    }
    // The first set-up (1 thread) holds for the process: asking for 2 is an error, not a
    // silent 1.
    let err = init_runtime(None, 2).unwrap_err();
    assert!(err.to_string().contains("1 threads, not 2"), "{err}");
    // Another library, by a path with a colon in it, is named whole.
    let odd = Path::new("/tmp/lib:with:colons/libonnxruntime.so");
    match init_runtime(Some(odd), 1).unwrap_err() {
        InferError::LoadRuntime { path, reason } => {
            assert_eq!(path, odd);
            assert!(reason.contains("already runs ONNX Runtime"), "{reason}");
        }
        other => panic!("{other}"),
    }
    assert!(init_runtime(None, 1).is_ok());
}
