//! Label images, the one place for what every crate that reads or writes them shares: the id of
//! unlabelled pixels ([`IGNORE`]), the class colours ([`palette`]), the label PNG ([`png`]) and
//! the colourised views drawn over the camera frame ([`overlay`]). A label image holds one class id per pixel,
//! `0..classes`, or [`IGNORE`].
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

pub mod overlay;
pub mod palette;
pub mod png;

/// The id of a pixel without a target class: "other" (every source said so) or unlabelled (the
/// sources disagree, or a vote was not confident). Fusion writes it, scoring and training leave
/// it out, and it has no colour.
pub const IGNORE: u8 = 255;
