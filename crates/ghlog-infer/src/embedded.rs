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
    /// The metadata is not a models config of one source.
    #[error("`{path}`: metadata `ghlog.models_config` {reason}")]
    Invalid {
        /// The model.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Reads the models config of a trained model (ONNX Runtime must be initialised), with its one
/// source pointing at the file as given, whatever it was called when it was trained.
pub fn embedded_config(model: &Path) -> Result<ModelsConfig, EmbeddedError> {
    let text = model_metadata(model, MODELS_CONFIG_KEY)?
        .ok_or_else(|| EmbeddedError::Missing(model.to_path_buf()))?;
    let invalid = |reason: String| EmbeddedError::Invalid {
        path: model.to_path_buf(),
        reason,
    };
    let mut config: ModelsConfig =
        serde_json::from_str(&text).map_err(|e| invalid(format!("is not a models config: {e}")))?;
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
