//! The loop back to a person: which pseudo-labelled frames are doubtful, and which few to
//! hand-label next.
//!
//! - [`frames`] reads a pseudo-label MCAP (`ghlog pseudolabel`'s output) frame by frame: the
//!   fused labels, the per-source predictions (`--keep-sources`), the confidence map
//!   (`--maps`) and the camera frame.
//! - [`criteria`] scores a frame, each criterion within 0..1 (pure functions).
//! - [`pick`] chooses frames by score under the diversity rules.
//! - [`select`] is `ghlog select`: both passes and the output directory.
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod criteria;
pub mod cvat;
pub mod error;
pub mod exchange;
pub mod frames;
pub mod label_studio;
pub mod pick;
pub mod rle;
pub mod samples;
pub mod select;
