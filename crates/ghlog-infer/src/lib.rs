//! Inference for ghlog: the models config and the built-in label spaces (the paper's Table 1),
//! ONNX Runtime sessions (loaded at run time from the `onnxruntime` wheel, one global thread
//! pool), pre-processing of frames into model inputs and post-processing of logits into target
//! class ids, and an ONNX writer for models built in code.
//!
//! ```
//! use ghlog_infer::config::preset;
//! let city = preset("cityscapes").unwrap();
//! let i = city.classes.iter().position(|c| *c == "vegetation").unwrap();
//! assert_eq!(city.targets[i], "plant");
//! ```
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod config;
pub mod embedded;
pub mod onnx;
pub mod process;
pub mod runtime;
