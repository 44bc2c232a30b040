//! `ghlog model import X.pth`: PyTorch checkpoints as `torch.save` writes them (the real
//! `torch` package, the one `scripts/setup.sh` installs into `.torch/`), read without Python:
//! a plain `state_dict`, one under `state_dict` beside other entries, one under `model` with
//! `module.` prefixes, and the legacy (pre-zip) format all import to the same ONNX bytes as the
//! safetensors file of the same weights; other files are refused, saying what they are. With
//! the test data present, the shared pretrained weights converted back to `.pth` too.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::{ghlog, s, workspace};

/// Python with `torch`, or `None` (a panic when interop tests are required).
fn torch_python() -> Option<(PathBuf, PathBuf)> {
    let py = workspace().join(".venv/bin/python");
    let torch = workspace().join(".torch");
    let ok = py.exists()
        && Command::new(&py)
            .args(["-c", "import torch"])
            .env("PYTHONPATH", &torch)
            .output()
            .is_ok_and(|o| o.status.success());
    if ok {
        return Some((py, torch));
    }
    assert!(
        std::env::var_os("GHLOG_REQUIRE_INTEROP").is_none(),
        "GHLOG_REQUIRE_INTEROP is set but Python with torch (scripts/setup.sh) is missing"
    );
    eprintln!("skipped: no Python with torch (run scripts/setup.sh)");
    None
}

/// Writes `src` (safetensors) as PyTorch checkpoints in several layouts; returns their paths.
const TO_PTH: &str = r#"
import json, struct, sys
import numpy as np, torch
src, out = sys.argv[1], sys.argv[2]
raw = open(src, "rb").read()
n = struct.unpack("<Q", raw[:8])[0]
hdr = json.loads(raw[8:8 + n]); base = 8 + n
dtypes = {"F32": np.float32, "I64": np.int64}
sd = {k: torch.from_numpy(np.frombuffer(raw[base + v["data_offsets"][0]:base + v["data_offsets"][1]],
                                         dtype=dtypes[v["dtype"]]).reshape(v["shape"]).copy())
      for k, v in hdr.items() if k != "__metadata__"}
# What a PyTorch model's state_dict has beside the weights.
for k in list(sd):
    nbt = k[:-len("running_var")] + "num_batches_tracked"
    if k.endswith("running_var") and nbt not in sd:
        sd[nbt] = torch.tensor(7, dtype=torch.int64)
torch.save(sd, f"{out}/plain.pth")
opt = {"state": {0: {"exp_avg": torch.zeros(3)}}, "param_groups": [{"lr": 5e-4}]}
torch.save({"epoch": 12, "state_dict": sd, "optimizer": opt, "best_miou": 0.61}, f"{out}/wrapped.pth")
dp = {(k if k.startswith("module.") else "module." + k): v for k, v in sd.items()}
torch.save({"model": dp}, f"{out}/dataparallel.pth")
torch.save(sd, f"{out}/legacy.pth", _use_new_zipfile_serialization=False)
"#;

fn import(weights: &Path, extra: &[&str], out: &Path) -> Output {
    let mut args = vec!["model", "import"];
    let w = s(weights);
    let o = s(out);
    args.push(&w);
    args.extend_from_slice(extra);
    args.extend_from_slice(&["-o", &o]);
    ghlog(&args)
}

fn convert(py: &Path, torch: &Path, src: &Path, out: &Path) {
    let o = Command::new(py)
        .args(["-c", TO_PTH, &s(src), &s(out)])
        .env("PYTHONPATH", torch)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn imports_the_same(weights: &Path, extra: &[&str], dir: &Path) {
    let want_path = dir.join("from-safetensors.onnx");
    let mut with_json = extra.to_vec();
    with_json.push("--json");
    let o = import(weights, &with_json, &want_path);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let want = std::fs::read(&want_path).unwrap();
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["bytes"], want.len() as u64, "{report}");
    for name in ["plain", "wrapped", "dataparallel", "legacy"] {
        let out = dir.join(format!("{name}.onnx"));
        let o = import(&dir.join(format!("{name}.pth")), extra, &out);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{name}.pth: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            std::fs::read(&out).unwrap() == want,
            "{name}.pth imports to other bytes"
        );
    }
}

#[test]
fn pth_checkpoints_import_like_their_safetensors() {
    let Some((py, torch)) = torch_python() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // A fresh MS2PL ESPNetv2 (s=0.5, 3 classes), as ghlog's trainer starts it.
    let opts = ghlog_train::train::TrainOptions {
        scale: 0.5,
        seed: 3,
        ..Default::default()
    };
    let (start, _) = ghlog_train::train::initial_state(&opts, 3).unwrap();
    let st = dir.join("fresh.safetensors");
    std::fs::write(
        &st,
        ghlog_nets::weights::safetensors_bytes(&start.weights).unwrap(),
    )
    .unwrap();
    convert(&py, &torch, &st, dir);
    let extra = [
        "--arch",
        "espnetv2",
        "--scale",
        "0.5",
        "--aux",
        "--classes",
        "3",
        "--input",
        "64x32",
    ];
    imports_the_same(&st, &extra, dir);

    // Strict as for safetensors: the wrong architecture names the key.
    let o = import(
        &dir.join("wrapped.pth"),
        &[
            "--arch",
            "espnetv2",
            "--scale",
            "1.0",
            "--aux",
            "--classes",
            "3",
            "--input",
            "64x32",
        ],
        &dir.join("wrong.onnx"),
    );
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("wrapped.pth") && err.contains("shape"),
        "{err}"
    );
    assert!(!dir.join("wrong.onnx").exists());

    // Files that are neither say what they are and what is accepted.
    for (name, bytes, says) in [
        (
            "image.pth",
            b"\x89PNG\r\n\x1a\n0000".to_vec(),
            "a PNG image",
        ),
        ("empty.pth", Vec::new(), "an empty file"),
        ("text.pth", b"hello, weights".to_vec(), "an unknown file"),
        (
            "cut.pth",
            std::fs::read(dir.join("plain.pth")).unwrap()[..300].to_vec(),
            "PyTorch",
        ),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let o = import(&p, &extra, &dir.join("x.onnx"));
        assert_eq!(o.status.code(), Some(1), "{name}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(name) && err.contains(says), "{name}: {err}");
        assert!(!dir.join("x.onnx").exists());
    }
}

#[test]
fn the_shared_pretrained_weights_import_from_pth() {
    let shared = workspace().join("../shared/models");
    if !shared.is_dir() {
        eprintln!("skipped: no test data at {}", shared.display());
        return;
    }
    let Some((py, torch)) = torch_python() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let st = shared.join("ms2pl_espnetv2_s2.0_greenhouse3_no_norm.safetensors");
    convert(&py, &torch, &st, dir);
    imports_the_same(
        &st,
        &[
            "--arch",
            "espnetv2",
            "--aux",
            "--classes",
            "3",
            "--input",
            "480x256",
        ],
        dir,
    );
}
