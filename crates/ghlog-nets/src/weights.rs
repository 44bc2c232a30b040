//! PyTorch `state_dict`s, read by their original key names: safetensors files, and PyTorch
//! checkpoints (`.pth` / `.pt`, as `torch.save` writes them: zip, legacy or tar format) read
//! without Python, whether the `state_dict` is the whole file or under a wrapper key such as
//! `state_dict` or `model`. The file's first bytes decide which; anything else is refused,
//! saying what it looks like.
//!
//! Loading is strict, as PyTorch's `load_state_dict(strict=True)`: every float tensor of the
//! file must be taken by the network ([`Weights::strict`]), and every key the network asks for
//! must exist with the expected shape. The integer `num_batches_tracked` counters are not
//! weights and are ignored. A `module.` prefix on every key (a model saved from
//! `DataParallel`) is stripped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use crate::fresh::{draw, Tensors};
use crate::shapes::Param;
use crate::ModelError;

/// The wrapper keys a training script saves a `state_dict` under.
const PTH_WRAPPERS: [&str; 5] = ["state_dict", "model_state_dict", "model", "net", "network"];

/// What a weights file is, from its first bytes.
enum FileKind {
    Safetensors,
    Pytorch,
    /// Neither: what it looks like.
    Other(String),
}

impl FileKind {
    fn of(bytes: &[u8]) -> Self {
        let starts = |m: &[u8]| bytes.starts_with(m);
        if bytes.get(8) == Some(&b'{') {
            FileKind::Safetensors
        } else if starts(b"PK\x03\x04")
            || bytes.first() == Some(&0x80)
            || bytes.get(257..262) == Some(b"ustar")
        {
            FileKind::Pytorch
        } else if starts(b"\x89PNG") {
            FileKind::Other("a PNG image".into())
        } else if starts(b"\x08") && bytes.len() > 4 {
            FileKind::Other(
                "not a weights file (an ONNX model? `ghlog model import` makes ONNX from weights)"
                    .into(),
            )
        } else if matches!(
            bytes.iter().find(|b| !b.is_ascii_whitespace()),
            Some(b'{') | Some(b'[')
        ) {
            FileKind::Other(
                "a JSON file, not weights (a models config goes to `--models`; the weights are \
                 the `.safetensors` or `.pth` file beside it)"
                    .into(),
            )
        } else if bytes.is_empty() {
            FileKind::Other("an empty file".into())
        } else {
            FileKind::Other(format!(
                "an unknown file (it starts with {:02x?})",
                bytes.get(..8).unwrap_or(bytes)
            ))
        }
    }
}

/// The float tensors of a checkpoint, by key.
#[derive(Debug)]
pub struct Weights {
    path: PathBuf,
    tensors: Tensors,
}

/// What a partial load took and left (see [`Weights::partial`]).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LoadReport {
    /// Tensors loaded from the checkpoint.
    pub loaded: usize,
    /// Network tensors left at their fresh initialisation, with why (`fresh layer`, `not in
    /// the checkpoint`, `shape [..] in the checkpoint`).
    pub fresh: Vec<(String, String)>,
    /// Checkpoint tensors the network has no use for (the checkpoint's own classifiers, left
    /// out on purpose, are not counted).
    pub unused: Vec<String>,
}

impl Weights {
    /// Reads a safetensors file.
    pub fn open(path: &Path) -> Result<Self, ModelError> {
        let bytes = fs_err::read(path).map_err(|e| ModelError::Read {
            path: path.to_path_buf(),
            source: e,
        })?;
        match FileKind::of(&bytes) {
            FileKind::Safetensors => Self::from_bytes(path, &bytes),
            FileKind::Pytorch => {
                drop(bytes);
                Self::from_pytorch(path)
            }
            FileKind::Other(what) => Err(ModelError::Weights {
                path: path.to_path_buf(),
                reason: format!(
                    "{what}; expected a safetensors file or a PyTorch checkpoint (`.pth` / \
                     `.pt`: a `state_dict`, or one under `state_dict` / `model`, as \
                     `torch.save` writes it)"
                ),
            }),
        }
    }

    /// A PyTorch checkpoint (`torch.save`'s zip format, or the legacy and tar formats), read
    /// without Python: a plain `state_dict`, or one under a wrapper key (`state_dict`,
    /// `model_state_dict`, `model`, `net`, `network`), `module.` prefixes stripped.
    pub fn from_pytorch(path: &Path) -> Result<Self, ModelError> {
        let bad = |reason: String| ModelError::Weights {
            path: path.to_path_buf(),
            reason,
        };
        // The reader parses pickles from outside; a panic in it is a malformed file.
        let guarded = |key: Option<&str>| {
            std::panic::catch_unwind(|| match key {
                None => pytorch_reader::PytorchReader::new(path),
                Some(k) => pytorch_reader::PytorchReader::with_top_level_key(path, k),
            })
            .map_err(|_| bad("not a readable PyTorch checkpoint (its pickle is malformed)".into()))?
            .map_err(|e| ModelError::WeightsFormat {
                path: path.to_path_buf(),
                what: "PyTorch checkpoint",
                source: Box::new(e),
            })
        };
        let mut reader = guarded(None)?;
        let keys = reader.keys();
        if let Some(w) = PTH_WRAPPERS
            .iter()
            .find(|w| keys.iter().any(|k| k.starts_with(&format!("{w}."))))
        {
            reader = guarded(Some(w))?;
        }
        let mut tensors = BTreeMap::new();
        let all = reader.into_tensors();
        let strip = !all.is_empty() && all.keys().all(|k| k.starts_with("module."));
        for (key, t) in all {
            let key = if strip {
                key.strip_prefix("module.").unwrap_or(&key).to_string()
            } else {
                key
            };
            let raw = t.read().map_err(|e| ModelError::WeightsFormat {
                path: path.to_path_buf(),
                what: "PyTorch checkpoint",
                source: Box::new(e),
            })?;
            let values: Vec<f32> = match t.dtype() {
                pytorch_reader::DType::F32 => crate::npy::f32s_le(&raw),
                pytorch_reader::DType::F64 => raw
                    .as_chunks::<8>()
                    .0
                    .iter()
                    .map(|b| f64::from_le_bytes(*b) as f32)
                    .collect(),
                pytorch_reader::DType::I64 if key.ends_with("num_batches_tracked") => continue,
                other => {
                    return Err(bad(format!(
                        "tensor `{key}` has dtype {other:?}; only float weights (and I64 \
                         `num_batches_tracked`) are expected"
                    )))
                }
            };
            if Some(values.len()) != t.shape().iter().try_fold(1usize, |n, &d| n.checked_mul(d)) {
                return Err(bad(format!(
                    "tensor `{key}`: its data does not fill its shape"
                )));
            }
            tensors.insert(key, (t.shape().to_vec(), values));
        }
        if tensors.is_empty() {
            return Err(bad("a PyTorch file with no float tensors".into()));
        }
        Ok(Self::from_tensors(path, tensors))
    }

    /// Parses safetensors bytes; `path` is used in errors only.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, ModelError> {
        let bad = |reason: String| ModelError::Weights {
            path: path.to_path_buf(),
            reason,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| ModelError::WeightsFormat {
            path: path.to_path_buf(),
            what: "safetensors file",
            source: Box::new(e),
        })?;
        let mut tensors = BTreeMap::new();
        let all = st.tensors();
        let strip = !all.is_empty() && all.iter().all(|(k, _)| k.starts_with("module."));
        for (key, view) in all {
            let key = if strip {
                key.strip_prefix("module.").unwrap_or(&key).to_string()
            } else {
                key
            };
            match view.dtype() {
                Dtype::F32 => {
                    let values = crate::npy::f32s_le(view.data());
                    tensors.insert(key, (view.shape().to_vec(), values));
                }
                Dtype::I64 if key.ends_with("num_batches_tracked") => {}
                other => {
                    return Err(bad(format!(
                        "tensor `{key}` has dtype {other:?}; only F32 weights (and I64 \
                         `num_batches_tracked`) are expected"
                    )))
                }
            }
        }
        Ok(Self::from_tensors(path, tensors))
    }

    /// Weights held in memory (another engine's `state_dict`); `path` names them in errors.
    pub fn from_tensors(path: &Path, tensors: Tensors) -> Self {
        Self {
            path: path.to_path_buf(),
            tensors,
        }
    }

    /// Every tensor of the file, by key.
    pub fn tensors(&self) -> &Tensors {
        &self.tensors
    }

    /// Strict loading (PyTorch's `strict=True`): the network's `params`, each from the file
    /// with its shape, and no tensor of the file left over.
    pub fn strict(self, params: &BTreeMap<String, Param>) -> Result<Tensors, ModelError> {
        for (key, p) in params {
            match self.tensors.get(key) {
                None => {
                    return Err(ModelError::MissingKey {
                        path: self.path,
                        key: key.clone(),
                    })
                }
                Some((actual, _)) if *actual != p.shape => {
                    return Err(ModelError::KeyShape {
                        path: self.path,
                        key: key.clone(),
                        expected: p.shape.clone(),
                        actual: actual.clone(),
                    })
                }
                Some(_) => {}
            }
        }
        let unused: Vec<String> = self
            .tensors
            .keys()
            .filter(|k| !params.contains_key(*k))
            .cloned()
            .collect();
        if !unused.is_empty() {
            return Err(ModelError::UnusedKeys {
                path: self.path,
                count: unused.len(),
                first: unused.into_iter().take(5).collect(),
            });
        }
        Ok(self.tensors)
    }

    /// How many of the parameters whose keys start with `prefix` the checkpoint lacks or has
    /// in another shape (0: it fills them all).
    pub fn mismatched(&self, params: &BTreeMap<String, Param>, prefix: &str) -> usize {
        params
            .iter()
            .filter(|(k, p)| {
                k.starts_with(prefix)
                    && self
                        .tensors
                        .get(*k)
                        .is_none_or(|(shape, _)| *shape != p.shape)
            })
            .count()
    }

    /// Partial loading, for fine-tuning (PyTorch's `strict=False` with a report): a parameter
    /// is loaded when the file has it with the same shape and its key does not start with one
    /// of the `fresh` prefixes (the classifier layers); otherwise it is drawn fresh under
    /// `seed` ([`crate::fresh`]).
    pub fn partial(
        &self,
        params: &BTreeMap<String, Param>,
        fresh: &[&str],
        seed: u64,
    ) -> (Tensors, LoadReport) {
        let mut out = Tensors::new();
        let mut report = LoadReport::default();
        for (key, p) in params {
            let why = if fresh.iter().any(|f| key.starts_with(f)) {
                Some("fresh layer".to_string())
            } else {
                match self.tensors.get(key) {
                    None => Some("not in the checkpoint".to_string()),
                    Some((actual, _)) if *actual != p.shape => Some(format!(
                        "shape {actual:?} in the checkpoint, {:?} here",
                        p.shape
                    )),
                    Some(_) => None,
                }
            };
            let values = match (why, self.tensors.get(key)) {
                (None, Some((_, v))) => {
                    report.loaded += 1;
                    v.clone()
                }
                (why, _) => {
                    report.fresh.push((key.clone(), why.unwrap_or_default()));
                    draw(seed, key, &p.shape, p.fill)
                }
            };
            out.insert(key.clone(), (p.shape.clone(), values));
        }
        report.unused = self
            .tensors
            .keys()
            .filter(|k| !params.contains_key(*k) && !fresh.iter().any(|f| k.starts_with(f)))
            .cloned()
            .collect();
        (out, report)
    }
}

/// `safetensors.torch.load_file` reads as a `state_dict`.
pub fn safetensors_bytes(tensors: &Tensors) -> Result<Vec<u8>, ModelError> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, (shape, v))| {
            (
                k.clone(),
                shape.clone(),
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(k, shape, b)| {
            safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), b)
                .map(|v| (k.clone(), v))
                .map_err(|source| ModelError::Serialize {
                    tensor: Some(k.clone()),
                    source,
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, None).map_err(|source| ModelError::Serialize {
        tensor: None,
        source,
    })
}
