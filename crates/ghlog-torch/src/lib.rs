//! ghlog's training engine: MS2PL's ESPNetv2 as `ghlog_nets` defines it, computed on libtorch's
//! kernels and differentiated by its autograd ([`net`]), with the paper's loss ([`loss`]) and
//! Adam ([`adam`]), on the CPU or an NVIDIA GPU, behind `ghlog_train`'s [`Engine`] interface.
//! The training loop (data, label update, validation, checkpoints, ONNX export) is
//! `ghlog_train`'s; the trained `state_dict` goes back to it under EdgeNets' key names.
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

use ghlog_nets::fresh::Tensors;
use ghlog_nets::weights::safetensors_bytes;
use ghlog_nets::Arch;
use ghlog_train::engine::{Batch, Engine, EvalOut, Images, Start, StepFigures};
use ghlog_train::train::{TrainDevice, TrainError};
use safetensors::SafeTensors;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::loss::{rect_loss, Targets};
use crate::net::{host, tensor, Net};

/// The libtorch device of `device`, or why this machine has none such.
pub fn device(device: TrainDevice) -> Result<Device, TrainError> {
    let TrainDevice::Cuda(i) = device else {
        return Ok(Device::Cpu);
    };
    let available = tch::Cuda::device_count().max(0) as usize;
    if available == 0 {
        return Err(TrainError::NoCuda(device));
    }
    if i >= available {
        return Err(TrainError::CudaIndex { device, available });
    }
    Ok(Device::Cuda(i))
}

/// Runs `f`, turning a libtorch exception (which tch raises as a panic) into an error.
fn guard<T>(during: &'static str, f: impl FnOnce() -> T) -> Result<T, TrainError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "unknown failure".into());
        // libtorch's messages carry a C++ backtrace after the first lines.
        let short: Vec<&str> = msg.lines().take(3).collect();
        TrainError::Torch {
            during,
            message: short.join(" "),
        }
    })
}

/// The libtorch engine.
pub struct TorchEngine {
    device: Device,
    net: Net,
    adam: Adam,
}

impl TorchEngine {
    /// The network of `start` on `device`.
    pub fn new(start: Start, device: Device) -> Result<Self, TrainError> {
        if start.config.variant != ghlog_nets::espnetv2::Variant::Ms2pl {
            return Err(TrainError::Unsupported(
                "the EdgeNets layout (no auxiliary decoder)",
            ));
        }
        let arch = Arch::EspNetV2 {
            scale: start.config.scale,
            aux: true,
        };
        let net = guard("building the network", || {
            Net::new(arch, start.config.classes, &start.weights, device)
        })??;
        Ok(Self {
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
    let bytes = fs_err::read(path).map_err(|e| ghlog_train::ck_file(path, "read", e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| ghlog_train::ck_file(path, "read", e))?;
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

    fn set_lr(&mut self, lr: f64) {
        self.adam.lr = lr;
    }

    fn step(&mut self, b: &Batch, weighting: bool) -> Result<StepFigures, TrainError> {
        guard("training step", || -> Result<StepFigures, TrainError> {
            let t0 = Instant::now();
            let x = tensor(&b.x, &[b.n, 3, b.h, b.w], self.device);
            let targets = Targets::new(&b.labels, b.soft.as_deref(), [b.n, b.h, b.w], self.device);
            let o = self.net.forward(&x, true)?;
            let aux = o.aux.ok_or(TrainError::NoOutput("auxiliary output"))?;
            self.sync();
            let t1 = Instant::now();
            let loss = rect_loss(&o.out, &aux, &targets, weighting);
            let value = loss.double_value(&[]) as f32;
            let t2 = Instant::now();
            loss.backward();
            self.sync();
            let t3 = Instant::now();
            self.adam.step(self.net.parameters());
            self.sync();
            let t4 = Instant::now();
            Ok(StepFigures::timed(value, [t0, t1, t2, t3, t4]))
        })?
    }

    fn eval(&self, images: Images, want_feat: bool) -> Result<EvalOut, TrainError> {
        let Images { x, n, h, w } = images;
        guard("evaluation", || {
            tch::no_grad(|| -> Result<EvalOut, TrainError> {
                let x = tensor(&x, &[n, 3, h, w], self.device);
                let o = self.net.forward(&x, false)?;
                let probs = host(&o.out.softmax(1, Kind::Float));
                let feat = o.feat.ok_or(TrainError::NoOutput("decoder features"))?;
                let dim = feat.size().get(1).copied().unwrap_or(0) as usize;
                let feat =
                    want_feat.then(|| host(&net::resize_bilinear(&feat, h as i64, w as i64)));
                Ok(EvalOut { probs, feat, dim })
            })
        })?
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

    fn state_dict(&self) -> Result<Tensors, TrainError> {
        guard("reading the weights", || self.tensors())
    }
}
