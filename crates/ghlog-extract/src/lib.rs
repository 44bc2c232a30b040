//! The `info` and `extract` jobs of ghlog, over [`ghlog_mcap`]'s reader and decoders.
//!
//! [`extract::extract`] streams one or several logs, picks image topics by glob, subsamples,
//! converts frames without loss and writes `DIR/<topic-slug>/<log_time_ns>.<ext>` plus
//! `DIR/manifest.jsonl`, each file atomically. Bad frames are skipped and reported, never
//! fatal; a broken log structure is an error after everything before it has been written.
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod extract;
pub mod info;
pub mod layout;

use std::path::PathBuf;

use serde::Serialize;

/// Something that did not stop the job but that the user must hear about.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Warning {
    /// The input file.
    pub file: PathBuf,
    /// The topic, when the warning is about a message.
    pub topic: Option<String>,
    /// The message's log time.
    pub log_time_ns: Option<u64>,
    /// What happened.
    pub message: String,
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}`", self.file.display())?;
        if let Some(t) = &self.topic {
            write!(f, " topic `{t}`")?;
        }
        if let Some(t) = self.log_time_ns {
            write!(f, " at log time {t}")?;
        }
        write!(f, ": {}", self.message)
    }
}

pub use ghlog_output::name::topic_slug;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slugs_are_flat_and_safe() {
        assert_eq!(
            topic_slug("/camera/image_raw/compressed"),
            "camera_image_raw_compressed"
        );
        assert_eq!(topic_slug("/../etc"), "_etc");
        assert_eq!(topic_slug("/"), "root");
        assert_eq!(topic_slug("/cam 1/img"), "cam_1_img");
    }
}
