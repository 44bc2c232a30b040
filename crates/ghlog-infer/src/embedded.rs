//! The models config a trained ONNX model carries in its metadata (`ghlog train` writes it,
//! `ghlog segment` reads it): its input size, normalisation and classes, so the model runs as it
//! was trained without a config file beside it.

use std::path::{Path, PathBuf};

use crate::config::ModelsConfig;
use crate::runtime::{model_metadata, InferError};

/// The ONNX `metadata_props` key under which a trained model carries its models config.
pub const MODELS_CONFIG_KEY: &str = "ghlog.models_config";

/// Why a model's embedded config cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum EmbeddedError {
    /// ONNX Runtime cannot open the model.
    #[error(transparent)]
    Infer(#[from] InferError),
    /// The model has no such metadata (it was not written by `ghlog train`).
    #[error("`{0}` carries no `ghlog.models_config` metadata (its input size, normalisation and classes)")]
    Missing(PathBuf),
    /// The path is not an ONNX file: a directory, nothing, or another kind of file.
    #[error("`{}` {what}: `--model` takes the `target.onnx` that `ghlog train` wrote{}", path.display(), inside.as_ref().map(|p| format!(" (here: `{}`)", p.display())).unwrap_or_default())]
    NotAModel {
        /// The path.
        path: PathBuf,
        /// What it is.
        what: &'static str,
        /// The trained model inside it, for a training directory.
        inside: Option<PathBuf>,
    },
    /// The metadata does not parse as a models config.
    #[error("`{}`: metadata `ghlog.models_config` is not a models config", path.display())]
    Json {
        /// The model.
        path: PathBuf,
        /// Why not.
        #[source]
        source: serde_json::Error,
    },
    /// The metadata is not a models config of one source.
    #[error("`{path}`: metadata `ghlog.models_config` {reason}")]
    Invalid {
        /// The model.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Checks that `model` is a file that can be an ONNX model, before ONNX Runtime is asked (a
/// directory, a missing path or another kind of file is named as what it is).
pub fn check_model_path(model: &Path) -> Result<(), EmbeddedError> {
    let not = |what, inside| EmbeddedError::NotAModel {
        path: model.to_path_buf(),
        what,
        inside,
    };
    if model.is_dir() {
        let inside = model.join("target.onnx");
        return Err(not("is a directory", inside.is_file().then_some(inside)));
    }
    if !model.exists() {
        return Err(not("does not exist", None));
    }
    let mut head = [0u8; 1];
    if std::fs::File::open(model)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .is_ok_and(|n| n == 1 && !crate::config::looks_like_onnx(&head))
    {
        return Err(not("is not an ONNX model", None));
    }
    Ok(())
}

/// Reads the models config of a trained model (ONNX Runtime must be initialised), with its one
/// source pointing at the file as given, whatever it was called when it was trained.
pub fn embedded_config(model: &Path) -> Result<ModelsConfig, EmbeddedError> {
    check_model_path(model)?;
    let text = model_metadata(model, MODELS_CONFIG_KEY)?
        .ok_or_else(|| EmbeddedError::Missing(model.to_path_buf()))?;
    let invalid = |reason: String| EmbeddedError::Invalid {
        path: model.to_path_buf(),
        reason,
    };
    let mut config: ModelsConfig =
        serde_json::from_str(&text).map_err(|source| EmbeddedError::Json {
            path: model.to_path_buf(),
            source,
        })?;
    if config.sources.len() != 1 {
        return Err(invalid(format!(
            "must name exactly one source, it names {}",
            config.sources.len()
        )));
    }
    let file = model
        .file_name()
        .ok_or_else(|| invalid("belongs to a path that is not a file".into()))?;
    if let Some(source) = config.sources.first_mut() {
        source.model = file.into();
    }
    Ok(config)
}
