//! ghlog's segmentation networks, each written once over the operations of [`ops::Ops`]:
//!
//! - [`espnetv2`]: ESPNetv2 (EdgeNets) and the MS2PL variant with an auxiliary decoder.
//! - [`espnet`]: ESPNet v1 (`train/Model.py`).
//!
//! From that one definition follow the parameters (key, shape, fresh initialisation:
//! [`shapes`], [`fresh`]), strict and partial loading of PyTorch `state_dict`s ([`weights`]),
//! and the ONNX export ([`onnx`]); the trainer computes the same definition on libtorch.
//! Pure Rust: `ghlog model import` needs no framework.
//!
//! ```
//! use ghlog_nets::{Arch, Network};
//! // A fresh 3-class MS2PL ESPNetv2 (scale 0.5), exported to ONNX at 64x32.
//! let net = Network::fresh(Arch::EspNetV2 { scale: 0.5, aux: true }, 3, 0).unwrap();
//! let onnx = net.to_onnx(64, 32).unwrap();
//! assert!(onnx.len() > 10_000);
//! ```
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod espnet;
pub mod espnetv2;
pub mod fresh;
pub mod npy;
pub mod onnx;
pub mod ops;
pub mod rng;
pub mod shapes;
pub mod weights;

use fresh::Tensors;
use onnx::Onnx;
use ops::Ops;
use shapes::{Param, Shapes};
use weights::Weights;

/// What can go wrong building, loading or exporting a network.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read (the message names it).
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// An output could not be written.
    #[error(transparent)]
    Output(#[from] ghlog_output::OutputError),
    /// A weights file its reader refuses (a safetensors file, a PyTorch checkpoint).
    #[error("`{}` is not a readable {what}", path.display())]
    WeightsFormat {
        /// The file.
        path: PathBuf,
        /// What it was read as.
        what: &'static str,
        /// The reader's reason.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The weights file is malformed.
    #[error("{}: not a usable weights file: {reason}", path.display())]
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
    /// Not an ESPNetv2 scale.
    #[error("ESPNetv2 scale {0} is not one of 0.5, 1.0, 1.25, 1.5, 2.0")]
    Scale(f32),
    /// An input size the network cannot take.
    #[error(
        "input {width}x{height}: {arch} needs a width and height that are multiples of {multiple}"
    )]
    InputSize {
        /// The network's name.
        arch: &'static str,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// What they must be multiples of.
        multiple: usize,
    },
    /// Fewer classes than the network can split its last blocks into.
    #[error("{arch} needs at least {min} classes")]
    TooFewClasses {
        /// The network's name.
        arch: &'static str,
        /// The least it takes.
        min: usize,
    },
    /// A `state_dict` that does not fit the layer asking for it: a bug of ghlog's, since
    /// loading checks every tensor first.
    #[error("the network's tensors do not fit its layers: {0}")]
    Layout(String),
    /// The safetensors serialisation failed.
    #[error("writing safetensors failed{}", tensor.as_ref().map(|k| format!(" (tensor `{k}`)")).unwrap_or_default())]
    Serialize {
        /// The tensor, where one is at fault.
        tensor: Option<String>,
        /// Why.
        #[source]
        source: safetensors::SafeTensorError,
    },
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

/// The outputs of a forward pass of either network.
#[derive(Debug)]
pub struct Outputs<T> {
    /// Main logits `[N, classes, H, W]`.
    pub out: T,
    /// Auxiliary logits (MS2PL's ESPNetv2), `[N, classes, H, W]`.
    pub aux: Option<T>,
    /// The main decoder's last features (ESPNetv2), before its classifier: the feature space
    /// of MS2PL's prototypes.
    pub feat: Option<T>,
}

impl Arch {
    /// The network's name.
    pub fn name(&self) -> &'static str {
        match self {
            Arch::EspNetV2 { .. } => "espnetv2",
            Arch::EspNet { .. } => "espnet",
        }
    }

    /// What the input's width and height must be multiples of.
    pub fn multiple(&self) -> usize {
        match self {
            Arch::EspNetV2 { .. } => espnetv2::MULTIPLE,
            Arch::EspNet { .. } => espnet::MULTIPLE,
        }
    }

    /// The forward pass of the network with `classes` outputs on `x`, in `o`'s terms.
    pub fn forward<O: Ops>(
        &self,
        classes: usize,
        o: &mut O,
        x: &O::T,
    ) -> Result<Outputs<O::T>, ModelError> {
        match *self {
            Arch::EspNetV2 { scale, aux } => {
                espnetv2::forward(o, &espnetv2::Config::new(scale, aux, classes), x)
            }
            Arch::EspNet { p, q } => {
                let out = espnet::forward(o, &espnet::Config { classes, p, q }, x)?;
                Ok(Outputs {
                    out,
                    aux: None,
                    feat: None,
                })
            }
        }
    }

    /// The parameters of the network with `classes` outputs, by key.
    pub fn params(&self, classes: usize) -> Result<BTreeMap<String, Param>, ModelError> {
        let mut s = Shapes::default();
        let side = 2 * self.multiple();
        self.forward(classes, &mut s, &[3, side, side])?;
        if let Arch::EspNetV2 { scale, aux } = *self {
            let config = espnetv2::Config::new(scale, aux, classes);
            for (key, c) in espnetv2::unused_prelu(&config)? {
                s.prelu_param(&key, c)?;
            }
        }
        Ok(s.params)
    }

    /// Checks that `width x height` is an input this network takes.
    pub fn check_input(&self, width: usize, height: usize) -> Result<(), ModelError> {
        let m = self.multiple();
        if width == 0 || height == 0 || !width.is_multiple_of(m) || !height.is_multiple_of(m) {
            return Err(ModelError::InputSize {
                arch: self.name(),
                width,
                height,
                multiple: m,
            });
        }
        Ok(())
    }
}

/// A network and its `state_dict` (EdgeNets' or ESPNet's key names), complete and checked.
#[derive(Debug, Clone)]
pub struct Network {
    arch: Arch,
    classes: usize,
    tensors: Tensors,
}

impl Network {
    /// A fresh network: every tensor drawn under `seed` as EdgeNets initialises it.
    pub fn fresh(arch: Arch, classes: usize, seed: u64) -> Result<Self, ModelError> {
        let tensors = arch
            .params(classes)?
            .into_iter()
            .map(|(k, p)| {
                let v = fresh::draw(seed, &k, &p.shape, p.fill);
                (k, (p.shape, v))
            })
            .collect();
        Ok(Self {
            arch,
            classes,
            tensors,
        })
    }

    /// Loads a checkpoint (safetensors or PyTorch) strictly.
    pub fn load(arch: Arch, classes: usize, path: &Path) -> Result<Self, ModelError> {
        Self::from_weights(arch, classes, Weights::open(path)?)
    }

    /// The network from weights, loaded strictly.
    pub fn from_weights(arch: Arch, classes: usize, w: Weights) -> Result<Self, ModelError> {
        let tensors = w.strict(&arch.params(classes)?)?;
        Ok(Self {
            arch,
            classes,
            tensors,
        })
    }

    /// The architecture.
    pub fn arch(&self) -> Arch {
        self.arch
    }

    /// Output classes.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// The `state_dict`.
    pub fn tensors(&self) -> &Tensors {
        &self.tensors
    }

    /// The `state_dict`, taken.
    pub fn into_tensors(self) -> Tensors {
        self.tensors
    }

    /// The ONNX graph at a fixed input size (dynamic batch): input `input` `[N, 3, H, W]`,
    /// outputs `logits` (and `aux`) `[N, classes, H, W]`, with `metadata` entries; and the
    /// convolutions' multiply-adds per image.
    pub fn onnx(
        &self,
        width: usize,
        height: usize,
        metadata: &[(&str, &str)],
    ) -> Result<(Vec<u8>, u64), ModelError> {
        self.arch.check_input(width, height)?;
        let (mut b, x) = Onnx::new(self.arch.name(), height, width, &self.tensors);
        let out = self.arch.forward(self.classes, &mut b, &x)?;
        b.output(&out.out, "logits");
        if let Some(aux) = &out.aux {
            b.output(aux, "aux");
        }
        for (k, v) in metadata {
            b.metadata(k, v);
        }
        let macs = b.multiply_adds();
        Ok((b.finish("ghlog-nets"), macs))
    }

    /// [`Network::onnx`] without metadata.
    pub fn to_onnx(&self, width: usize, height: usize) -> Result<Vec<u8>, ModelError> {
        Ok(self.onnx(width, height, &[])?.0)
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
    let net = Network::load(arch, classes, weights)?;
    let (bytes, multiply_adds) = net.onnx(width, height, &[])?;
    ghlog_output::write_file(out, &bytes, true)?;
    Ok(Imported {
        bytes: bytes.len(),
        multiply_adds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v2(scale: f32, aux: bool) -> Arch {
        Arch::EspNetV2 { scale, aux }
    }

    #[test]
    fn ms2pl_has_pytorchs_parameter_count() {
        // MS2PL's ESPNetv2 at s=2.0 with 3 classes: 798,870 trainable parameters, as PyTorch
        // counts them (batch norm's running statistics are buffers, not parameters).
        let params = v2(2.0, true).params(3).unwrap();
        let trainable: usize = params
            .iter()
            .filter(|(k, _)| !k.ends_with(".running_mean") && !k.ends_with(".running_var"))
            .map(|(_, p)| p.shape.iter().product::<usize>())
            .sum();
        assert_eq!(trainable, 798_870);
        assert!(params.contains_key("aux_decoder.merge_layer.3.weight"));
        assert!(params.contains_key("base_net.level2_0.eesp.module_act.weight"));
        // EdgeNets' layout has a biased classifier and no auxiliary decoder.
        let edgenets = v2(2.0, false).params(20).unwrap();
        assert!(edgenets.contains_key("bu_dec_l4.merge_layer.3.bias"));
        assert!(!edgenets.keys().any(|k| k.starts_with("aux_decoder.")));
    }

    #[test]
    fn fresh_networks_are_a_function_of_the_seed() {
        let a = Network::fresh(Arch::EspNet { p: 1, q: 1 }, 5, 7).unwrap();
        let b = Network::fresh(Arch::EspNet { p: 1, q: 1 }, 5, 7).unwrap();
        let c = Network::fresh(Arch::EspNet { p: 1, q: 1 }, 5, 8).unwrap();
        assert_eq!(a.tensors(), b.tensors());
        assert_ne!(a.tensors(), c.tensors());
        assert_eq!(a.to_onnx(48, 40).unwrap(), b.to_onnx(48, 40).unwrap());
    }

    #[test]
    fn strict_loading_takes_its_own_state_dict_and_refuses_extras() {
        let net = Network::fresh(v2(0.5, true), 3, 1).unwrap();
        let mut tensors = net.tensors().clone();
        let back = Network::from_weights(
            net.arch(),
            3,
            Weights::from_tensors(Path::new("mem"), tensors.clone()),
        )
        .unwrap();
        assert_eq!(back.tensors(), net.tensors());
        tensors.insert("extra.weight".into(), (vec![1], vec![0.0]));
        let e = Network::from_weights(
            net.arch(),
            3,
            Weights::from_tensors(Path::new("mem"), tensors),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("1 tensors are not used") && e.contains("extra.weight"),
            "{e}"
        );
    }

    #[test]
    fn sizes_and_scales_the_networks_cannot_take_are_refused() {
        let net = Network::fresh(v2(0.5, false), 3, 0).unwrap();
        let e = net.to_onnx(100, 64).unwrap_err().to_string();
        assert!(e.contains("multiples of 32"), "{e}");
        let e = Network::fresh(Arch::EspNet { p: 1, q: 1 }, 5, 0)
            .unwrap()
            .to_onnx(44, 40)
            .unwrap_err()
            .to_string();
        assert!(e.contains("multiples of 8"), "{e}");
        let e = Network::fresh(Arch::EspNet { p: 1, q: 1 }, 4, 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least 5 classes"), "{e}");
        let e = Network::fresh(v2(0.7, false), 3, 0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("scale 0.7"), "{e}");
    }
}
