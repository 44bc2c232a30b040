//! Label images, the one place for what every crate that reads or writes them shares: the id of
//! unlabelled pixels ([`IGNORE`]), the label map in memory and its resize ([`map`]), the class
//! colours ([`palette`]), the label PNG written and read ([`png`]), colour tables of
//! colour-coded hand labels ([`colors`]), the colourised views drawn over the camera frame
//! ([`overlay`]), the topics labels go to ([`topic`]) and the training dataset's files
//! ([`dataset`]). A label image holds one class id per pixel, `0..classes`, or [`IGNORE`].
//!
//! ```
//! use ghlog_labels::{palette, IGNORE};
//! assert_eq!(palette::colour(IGNORE), None);
//! assert_eq!(palette::png_palette().len(), 768);
//! ```
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]
#![deny(missing_docs)]

pub mod colors;
pub mod dataset;
pub mod map;
pub mod overlay;
pub mod palette;
pub mod png;
pub mod topic;

pub use map::{LabelMap, SoftTargets};

/// The id of a pixel without a target class: "other" (every source said so) or unlabelled (the
/// sources disagree, or a vote was not confident). Fusion writes it, scoring and training leave
/// it out, and it has no colour.
pub const IGNORE: u8 = 255;
