//! The companion training crate of ghlog: the segmentation networks of the method, written in
//! [burn] so that they can be trained (batch norm in train and eval modes, autodiff on the
//! `flex` CPU backend), loaded from the original PyTorch checkpoints by their key names, and
//! exported to ONNX for `ghlog pseudolabel`.
//!
//! - [`espnetv2`]: ESPNetv2 (EdgeNets) and the MS2PL variant with an auxiliary decoder.
//! - [`espnet`]: ESPNet v1 (`train/Model.py`).
//! - [`weights`]: strict loading of safetensors `state_dict`s.
//! - [`export`]: the ONNX graph, written from the same modules.
//! - [`train`]: target-model training (the paper's stage 3) on [`data`], with the loss of
//!   [`loss`] and the label update of [`proto`].
//!
//! ```
//! use ghlog_train::{Arch, SegModel};
//! // A fresh 3-class MS2PL ESPNetv2 (scale 0.5), exported to ONNX at 64x32.
//! let model = SegModel::new(Arch::EspNetV2 { scale: 0.5, aux: true }, 3, None).unwrap();
//! let onnx = model.to_onnx(64, 32).unwrap();
//! assert!(onnx.len() > 10_000);
//! ```
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use burn::prelude::*;

mod checkpoint;
pub mod data;
pub mod engine;
mod epoch;
mod error;
pub mod espnet;
pub mod espnetv2;
pub mod export;
pub mod flex;
pub mod fresh;
pub mod layers;
pub mod loss;
pub mod npy;
mod options;
pub mod proto;
pub mod relabel;
pub mod remote;
pub mod rng;
pub mod train;
mod validation;
pub mod weights;

use export::OnnxBuilder;
use layers::Init;
use weights::Weights;

/// What can go wrong building, loading or exporting a network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written (the message names it).
    #[error("{0}")]
    Io(String),
    /// The safetensors file is malformed.
    #[error("{}: not a usable safetensors file: {reason}", path.display())]
    Weights {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The network needs a key the checkpoint lacks.
    #[error("{}: no tensor `{key}`", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
    },
    /// A tensor has another shape than the network's layer.
    #[error("{}: tensor `{key}` has shape {actual:?}, the network expects {expected:?}", path.display())]
    KeyShape {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The layer's shape.
        expected: Vec<usize>,
        /// The checkpoint's shape.
        actual: Vec<usize>,
    },
    /// The checkpoint has tensors the network does not use (strict loading).
    #[error("{}: {count} tensors are not used by the network, first {first:?}", path.display())]
    UnusedKeys {
        /// The file.
        path: PathBuf,
        /// How many.
        count: usize,
        /// The first few.
        first: Vec<String>,
    },
    /// A `.npy` file is malformed.
    #[error("{}: {reason}", path.display())]
    Npy {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// An impossible configuration.
    #[error("{0}")]
    Config(String),
    /// The ONNX export failed.
    #[error("ONNX export: {0}")]
    Export(String),
}

impl ModelError {
    /// What the user can do about it, where there is something.
    pub fn hint(&self) -> Option<&'static str> {
        match self {
            ModelError::MissingKey { .. } | ModelError::KeyShape { .. } => Some(
                "check `--arch`, `--classes` and `--aux` against the checkpoint's key list \
                 (MS2PL checkpoints have `aux_decoder.*` keys and need `--aux`)",
            ),
            ModelError::UnusedKeys { .. } => {
                Some("unused `aux_decoder.*` keys mean an MS2PL checkpoint: add `--aux`")
            }
            _ => None,
        }
    }
}

/// A network architecture and its options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arch {
    /// ESPNetv2 at a scale; `aux` selects MS2PL's layout with the auxiliary decoder.
    EspNetV2 {
        /// Network scale `s`.
        scale: f32,
        /// MS2PL variant with an auxiliary decoder.
        aux: bool,
    },
    /// ESPNet v1 with `p` and `q` blocks at levels 2 and 3.
    EspNet {
        /// Level-2 blocks.
        p: usize,
        /// Level-3 blocks.
        q: usize,
    },
}

/// One of the networks, on a device. Built once per process, so the two sizes of the variants
/// cost nothing worth a box.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)]
pub enum SegModel {
    /// ESPNetv2.
    EspNetV2(espnetv2::EspNetV2),
    /// ESPNet v1.
    EspNet(espnet::EspNet),
}

/// Logits of a forward pass (host copies, NCHW).
#[derive(Debug, Clone)]
pub struct Logits {
    /// `[N, C, H, W]`.
    pub shape: [usize; 4],
    /// Main logits.
    pub out: Vec<f32>,
    /// Auxiliary logits, same shape, for MS2PL models.
    pub aux: Option<Vec<f32>>,
}

impl SegModel {
    /// Builds a network on the CPU (`flex`): fresh, or loaded strictly from `weights`.
    pub fn new(arch: Arch, classes: usize, weights: Option<&Weights>) -> Result<Self, ModelError> {
        Self::new_on(arch, classes, weights, Device::flex())
    }

    /// [`SegModel::new`] on a device.
    pub fn new_on(
        arch: Arch,
        classes: usize,
        weights: Option<&Weights>,
        device: Device,
    ) -> Result<Self, ModelError> {
        let init = Init::new(device, weights);
        let model = match arch {
            Arch::EspNetV2 { scale, aux } => SegModel::EspNetV2(espnetv2::EspNetV2::new(
                &init,
                espnetv2::Config {
                    scale,
                    classes,
                    variant: if aux {
                        espnetv2::Variant::Ms2pl
                    } else {
                        espnetv2::Variant::EdgeNets
                    },
                },
            )?),
            Arch::EspNet { p, q } => SegModel::EspNet(espnet::EspNet::new(
                &init,
                espnet::Config { classes, p, q },
            )?),
        };
        if let Some(w) = weights {
            w.check_all_taken()?;
        }
        Ok(model)
    }

    /// Loads a safetensors checkpoint strictly.
    pub fn load(arch: Arch, classes: usize, path: &Path) -> Result<Self, ModelError> {
        let w = Weights::open(path)?;
        Self::new(arch, classes, Some(&w))
    }

    /// Runs the network in eval mode (running batch-norm statistics, no autodiff, whatever
    /// the device) on `input` `[n, 3, h, w]`.
    pub fn infer(&self, input: &[f32], n: usize, h: usize, w: usize) -> Result<Logits, ModelError> {
        if input.len() != n * 3 * h * w {
            return Err(ModelError::Config(format!(
                "input has {} values, [{n}, 3, {h}, {w}] needs {}",
                input.len(),
                n * 3 * h * w
            )));
        }
        let tensor = |devices: Vec<Device>| {
            let device = devices.into_iter().next().unwrap_or_else(Device::flex);
            Tensor::<4>::from_data(TensorData::new(input.to_vec(), [n, 3, h, w]), &device)
        };
        let (out, aux) = match self {
            SegModel::EspNetV2(m) => {
                let m = m.valid();
                let o = m.forward(tensor(m.devices()));
                (o.out, o.aux)
            }
            SegModel::EspNet(m) => {
                let m = m.valid();
                (m.forward(tensor(m.devices())), None)
            }
        };
        let dims = out.dims();
        Ok(Logits {
            shape: dims,
            out: export::host(out)?,
            aux: aux.map(export::host).transpose()?,
        })
    }

    /// The ONNX model at a fixed input size (dynamic batch): input `input` `[N, 3, H, W]`,
    /// outputs `logits` (and `aux`) `[N, classes, H, W]`.
    pub fn to_onnx(&self, width: usize, height: usize) -> Result<Vec<u8>, ModelError> {
        Ok(self.to_onnx_counted(width, height)?.0)
    }

    /// [`SegModel::to_onnx`] and the convolutions' multiply-adds per image at that size.
    pub fn to_onnx_counted(
        &self,
        width: usize,
        height: usize,
    ) -> Result<(Vec<u8>, u64), ModelError> {
        let (arch_name, multiple) = match self {
            SegModel::EspNetV2(_) => ("espnetv2", 32),
            SegModel::EspNet(_) => ("espnet", 8),
        };
        if width == 0
            || height == 0
            || !width.is_multiple_of(multiple)
            || !height.is_multiple_of(multiple)
        {
            return Err(ModelError::Config(format!(
                "input {width}x{height}: {arch_name} needs a width and height that are \
                 multiples of {multiple}"
            )));
        }
        let (mut b, x) = OnnxBuilder::new(arch_name, height, width);
        match self {
            SegModel::EspNetV2(m) => m.onnx(&mut b, &x)?,
            SegModel::EspNet(m) => m.onnx(&mut b, &x)?,
        }
        let macs = b.multiply_adds();
        Ok((b.finish("ghlog-train"), macs))
    }
}

/// What [`import`] wrote.
#[derive(Debug, Clone, Copy)]
pub struct Imported {
    /// Size of the ONNX file.
    pub bytes: usize,
    /// Convolution multiply-adds per image.
    pub multiply_adds: u64,
}

/// `ghlog model import`: a checkpoint to an ONNX file, written atomically.
pub fn import(
    weights: &Path,
    arch: Arch,
    classes: usize,
    width: usize,
    height: usize,
    out: &Path,
) -> Result<Imported, ModelError> {
    let model = SegModel::load(arch, classes, weights)?;
    let (bytes, multiply_adds) = model.to_onnx_counted(width, height)?;
    write_atomic(out, &bytes)?;
    Ok(Imported {
        bytes: bytes.len(),
        multiply_adds,
    })
}

/// Writes a file through a temporary sibling and a rename (`ghlog_mcap::write::write_atomic`).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    ghlog_mcap::write::write_atomic(path, bytes).map_err(|e| ModelError::Io(e.to_string()))
}
