//! ghlog's fast training engine: MS2PL's ESPNetv2 ([`net`]) with the paper's loss ([`loss`])
//! and Adam ([`adam`]) on libtorch's kernels and autograd, on the CPU or an NVIDIA GPU, behind
//! `ghlog_train`'s [`Engine`] interface. The training loop (data, label update, validation,
//! checkpoints, ONNX export) is `ghlog_train`'s; the trained weights go back to its burn
//! modules for the ONNX writer, under EdgeNets' key names.
//!
//! libtorch comes from the `torch` wheel (`scripts/setup.sh`); the binary `ghlog-torch-train`
//! links it, so that `ghlog` itself starts without loading it.
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod adam;
pub mod loss;
pub mod net;
pub mod worker;

use std::path::Path;
use std::time::Instant;

use ghlog_train::engine::{Batch, Engine, Images, Start, StepFigures};
use ghlog_train::espnetv2::{self, EspNetV2};
use ghlog_train::fresh::Tensors;
use ghlog_train::relabel::EvalOut;
use ghlog_train::train::TrainError;
use ghlog_train::weights::safetensors_bytes;
use safetensors::SafeTensors;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::loss::{rect_loss, Targets};
use crate::net::{host, tensor, Net};

/// Where the engine runs, from `cpu` or `cuda[:N]`.
pub fn device(name: &str) -> Result<Device, TrainError> {
    let cuda = |i: usize| {
        let available = tch::Cuda::device_count().max(0) as usize;
        if available == 0 {
            return Err(TrainError::Torch(format!(
                "`--device {name}`: no CUDA device is usable here (libtorch finds no NVIDIA \
                 GPU, or no driver for one); train on `--device cpu`, or on a machine with a GPU"
            )));
        }
        if i >= available {
            return Err(TrainError::Torch(format!(
                "`--device {name}`: there are {available} CUDA devices (0..{})",
                available - 1
            )));
        }
        Ok(Device::Cuda(i))
    };
    match name {
        "cpu" => Ok(Device::Cpu),
        "cuda" => cuda(0),
        other => match other.strip_prefix("cuda:").map(str::parse::<usize>) {
            Some(Ok(i)) => cuda(i),
            _ => Err(TrainError::Torch(format!(
                "`--device {other}`: expected `cpu`, `cuda` or `cuda:N`"
            ))),
        },
    }
}

/// Runs `f`, turning a libtorch exception (which tch raises as a panic) into an error.
fn guard<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TrainError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "unknown failure".into());
        // libtorch's messages carry a C++ backtrace after the first lines.
        let short: Vec<&str> = msg.lines().take(3).collect();
        TrainError::Torch(format!("{what}: {}", short.join(" ")))
    })
}

/// The libtorch engine.
pub struct TorchEngine {
    config: espnetv2::Config,
    device: Device,
    net: Net,
    adam: Adam,
}

impl TorchEngine {
    /// The network of `start` on `device`.
    pub fn new(start: Start, device: Device) -> Result<Self, TrainError> {
        let net = guard("building the network", || {
            Net::new(start.config, &start.weights, device)
        })?
        .map_err(|e| TrainError::Torch(e.to_string()))?;
        Ok(Self {
            config: start.config,
            device,
            net,
            adam: Adam::new(start.lr),
        })
    }

    fn sync(&self) {
        if let Device::Cuda(i) = self.device {
            tch::Cuda::synchronize(i as i64);
        }
    }

    /// The network's `state_dict` as host arrays.
    pub fn tensors(&self) -> Tensors {
        self.net
            .tensors()
            .iter()
            .map(|(k, t)| (k.clone(), (dims(t), host(t))))
            .collect()
    }

    fn optim_state(&self) -> Tensors {
        let mut out = Tensors::new();
        for (prefix, map) in [
            ("exp_avg", &self.adam.exp_avg),
            ("exp_avg_sq", &self.adam.exp_avg_sq),
        ] {
            for (k, t) in map {
                out.insert(format!("{prefix}.{k}"), (dims(t), host(t)));
            }
        }
        out.insert("step".into(), (vec![1], vec![self.adam.steps as f32]));
        out
    }
}

fn dims(t: &Tensor) -> Vec<usize> {
    t.size().iter().map(|&d| d as usize).collect()
}

fn write(path: &Path, t: &Tensors) -> Result<(), TrainError> {
    let bytes = safetensors_bytes(t)?;
    ghlog_train::write_atomic(path, &bytes)?;
    Ok(())
}

fn read(path: &Path) -> Result<Tensors, TrainError> {
    let bad = |e: String| TrainError::Checkpoint {
        path: path.to_path_buf(),
        reason: e,
    };
    let bytes = fs_err::read(path).map_err(|e| bad(e.to_string()))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let mut out = Tensors::new();
    for (k, v) in st.tensors() {
        if v.dtype() != safetensors::Dtype::F32 {
            return Err(bad(format!("tensor `{k}` is not F32")));
        }
        let values = v
            .data()
            .as_chunks::<4>()
            .0
            .iter()
            .map(|b| f32::from_le_bytes(*b))
            .collect();
        out.insert(k, (v.shape().to_vec(), values));
    }
    Ok(out)
}

impl Engine for TorchEngine {
    fn name(&self) -> &'static str {
        "libtorch"
    }

    fn parameters(&self) -> usize {
        self.net.parameters().map(|(_, t)| t.numel()).sum()
    }

    fn step(&mut self, b: &Batch, weighting: bool) -> Result<StepFigures, TrainError> {
        guard("training step", || {
            let t0 = Instant::now();
            let x = tensor(&b.x, &[b.n, 3, b.h, b.w], self.device);
            let targets = Targets::new(&b.labels, b.n, b.h, b.w, self.device);
            let o = self.net.forward(&x, true);
            self.sync();
            let t1 = Instant::now();
            let loss = rect_loss(&o.out, &o.aux, &targets, weighting);
            let value = loss.double_value(&[]) as f32;
            let t2 = Instant::now();
            loss.backward();
            self.sync();
            let t3 = Instant::now();
            self.adam.step(self.net.parameters());
            self.sync();
            let t4 = Instant::now();
            StepFigures::timed(value, [t0, t1, t2, t3, t4])
        })
    }

    fn eval(&self, images: Images, want_feat: bool) -> Result<EvalOut, TrainError> {
        let Images { x, n, h, w } = images;
        guard("evaluation", || {
            tch::no_grad(|| {
                let x = tensor(&x, &[n, 3, h, w], self.device);
                let o = self.net.forward(&x, false);
                let probs = host(&o.out.softmax(1, Kind::Float));
                let dim = o.feat.size().get(1).copied().unwrap_or(0) as usize;
                let feat =
                    want_feat.then(|| host(&net::resize_bilinear(&o.feat, h as i64, w as i64)));
                EvalOut { probs, feat, dim }
            })
        })
    }

    fn file_extension(&self) -> &'static str {
        "safetensors"
    }

    fn save(&self, model: &Path, optim: &Path) -> Result<(), TrainError> {
        let (m, o) = guard("reading the weights", || {
            (self.tensors(), self.optim_state())
        })?;
        write(model, &m)?;
        write(optim, &o)
    }

    fn load(&mut self, model: &Path, optim: &Path) -> Result<(), TrainError> {
        let m = read(model)?;
        let o = read(optim)?;
        let missing = |path: &Path, key: &str| TrainError::Checkpoint {
            path: path.to_path_buf(),
            reason: format!("no tensor `{key}` of the right shape"),
        };
        guard("loading the checkpoint", || -> Result<(), TrainError> {
            tch::no_grad(|| {
                for (k, t) in self.net.tensors() {
                    let Some((shape, values)) = m.get(k).filter(|(s, _)| *s == dims(t)) else {
                        return Err(missing(model, k));
                    };
                    let mut t = t.shallow_clone();
                    t.copy_(&tensor(values, shape, self.device));
                }
                self.adam.exp_avg.clear();
                self.adam.exp_avg_sq.clear();
                for (k, (shape, values)) in &o {
                    let t = tensor(values, shape, self.device);
                    if let Some(key) = k.strip_prefix("exp_avg_sq.") {
                        self.adam.exp_avg_sq.insert(key.to_string(), t);
                    } else if let Some(key) = k.strip_prefix("exp_avg.") {
                        self.adam.exp_avg.insert(key.to_string(), t);
                    }
                }
                let steps = o.get("step").and_then(|(_, v)| v.first().copied());
                self.adam.steps = steps.ok_or_else(|| missing(optim, "step"))? as u64;
                Ok(())
            })
        })?
    }

    fn state_dict(&self) -> Result<Option<Tensors>, TrainError> {
        guard("reading the weights", || Some(self.tensors()))
    }

    fn network(&self) -> Result<EspNetV2, TrainError> {
        let tensors = guard("reading the weights", || self.tensors())?;
        Ok(EspNetV2::from_state_dict(
            self.config,
            tensors,
            "trained weights",
        )?)
    }
}
