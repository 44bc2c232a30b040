//! Scoring for ghlog: per-class IoU, mIoU, pixel accuracy and, for predictions that leave pixels
//! unlabelled (pseudo-labels), coverage and the figures of the labelled pixels alone, against
//! coarse hand labels.
//!
//! A pixel is scored when its ground truth is a target class. Pixels whose ground truth is
//! ignore/other take no part in any count. This differs from the MS2PL authors' script, which
//! still counted the prediction of such pixels in that class's union (so their IoUs are a little
//! lower for the same prediction). A scored pixel the prediction leaves unlabelled counts as a
//! miss (FN) of its true class.
//!
//! ```
//! use ghlog_score::confusion::ConfusionMatrix;
//!
//! let mut m = ConfusionMatrix::new(3, 255);
//! m.add_frame(&[0, 0, 1, 2, 255], &[0, 1, 1, 255, 2]);
//! let x = m.metrics();
//! assert_eq!(x.iou[0], Some(0.5)); // TP 1, FN 1
//! assert_eq!(x.iou[2], Some(0.0)); // its one pixel left unlabelled
//! assert_eq!(x.coverage, Some(0.75));
//! ```
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod confusion;
pub mod job;
pub mod partial;
pub mod plot;
pub mod reliability;
pub mod report;
