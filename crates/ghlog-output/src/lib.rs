//! Writing outputs so that nothing is lost, the one way every ghlog command writes a file:
//! every file is written under a temporary name beside its destination (locked while it is
//! written, removed if the writer fails), then published under its final name ([`mod@file`]).
//! Without `overwrite` publishing never replaces a file that is there, even one another process
//! published a moment earlier (a hard link, which the kernel refuses to make over an existing
//! name); with it, a rename. An output is never one of the command's inputs ([`dest`]).
//!
//! Temporary names are `.<name>.<tag>.<pid>.tmp` (`tag` may be empty, then `.<name>.<pid>-<n>.tmp`)
//! so that a later run can find and remove what a killed one left, or resume from it
//! ([`stale`]): a temporary file whose lock nobody holds belongs to a dead writer.
//!
//! Beside them: image files ([`image`]), the SHA-256 that names inputs and models
//! ([`digest`]), and the file-name spelling of a topic ([`name`]).
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

pub mod dest;
pub mod digest;
pub mod file;
pub mod image;
pub mod name;
pub mod stale;

pub use dest::{check_dest, refuse_input, same_file};
pub use file::{publish, temp_name, write_file, write_file_in_dir, write_file_parts, TempFile};
pub use image::{pixels_png_bytes, png_bytes, rgb_jpeg_bytes, write_png};
pub use stale::{partials_of, partials_tagged, remove_stale, remove_stale_in};

/// Why an output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The destination exists and `overwrite` was not given.
    #[error("`{0}` exists (pass `--overwrite` to replace it)")]
    Exists(PathBuf),
    /// The destination is one of the inputs.
    #[error("the output `{0}` is one of the inputs: ghlog never writes over an input")]
    IsInput(PathBuf),
    /// The file system refused.
    #[error("cannot write `{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

impl OutputError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The file name of `dest`, lossily.
pub(crate) fn file_name(dest: &Path) -> String {
    dest.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// The directory of `dest` (`.` for a bare name).
pub(crate) fn parent_dir(dest: &Path) -> PathBuf {
    match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}
