//! What is read of a rosbag2 bag directory's `metadata.yaml`: that a directory is a bag, the
//! order of its files, and how its messages are stored (each compressed on its own with
//! `--compression-mode message`). Below the readers ([`crate::read`], [`crate::scan`]), which
//! ask it, and beside [`crate::bag`], which writes an output bag's `metadata.yaml`.

use std::path::{Path, PathBuf};

use serde_yaml::Value;

/// The name of a bag directory's description.
pub const METADATA_YAML: &str = "metadata.yaml";

/// Whether a directory is a rosbag2 bag (it holds `metadata.yaml`).
pub fn is_bag(dir: &Path) -> bool {
    dir.join(METADATA_YAML).is_file()
}

/// The bag directory a file lies in, if it lies in one.
pub fn bag_of(file: &Path) -> Option<&Path> {
    file.parent().filter(|d| is_bag(d))
}

/// How a log file stores its messages' bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Payloads {
    /// As serialized.
    #[default]
    Plain,
    /// Each message compressed on its own as a zstd frame: a rosbag2 bag recorded with
    /// `--compression-mode message` (zstd is the format rosbag2 compresses with).
    Zstd,
}

/// How the messages of the log `file` are stored: [`Payloads::Zstd`] where the bag directory it
/// lies in says `compression_mode: message` with `compression_format: zstd` in its
/// `metadata.yaml`, else [`Payloads::Plain`].
pub fn payloads_of(file: &Path) -> Payloads {
    let Some(doc) = bag_of(file).and_then(metadata) else {
        return Payloads::Plain;
    };
    let info = at(&doc, &["rosbag2_bagfile_information"]);
    let field = |key: &str| {
        info.and_then(|i| at(i, &[key])?.as_str())
            .map(str::to_ascii_lowercase)
    };
    match (field("compression_mode"), field("compression_format")) {
        (Some(mode), Some(format)) if mode == "message" && format == "zstd" => Payloads::Zstd,
        _ => Payloads::Plain,
    }
}

/// The files `metadata.yaml` lists (`relative_file_paths`, else `files[].path`), in its order;
/// empty when it lists none or cannot be read (the directory's files are then taken by name).
pub fn listed_files(dir: &Path) -> Vec<PathBuf> {
    let Some(doc) = metadata(dir) else {
        return Vec::new();
    };
    let info = at(&doc, &["rosbag2_bagfile_information"]);
    let from_paths = info
        .and_then(|i| at(i, &["relative_file_paths"])?.as_sequence())
        .map(|s| s.iter().filter_map(Value::as_str).collect::<Vec<_>>())
        .unwrap_or_default();
    let names = if from_paths.is_empty() {
        info.and_then(|i| at(i, &["files"])?.as_sequence())
            .map(|s| {
                s.iter()
                    .filter_map(|f| at(f, &["path"])?.as_str())
                    .collect()
            })
            .unwrap_or_default()
    } else {
        from_paths
    };
    names
        .into_iter()
        // Names only: a path that leaves the directory is not the bag's.
        .filter(|n| Path::new(n).components().count() == 1)
        .map(|n| dir.join(n))
        .collect()
}

/// A bag directory's `metadata.yaml`, parsed; `None` where it cannot be read or parsed.
fn metadata(dir: &Path) -> Option<Value> {
    let text = std::fs::read_to_string(dir.join(METADATA_YAML)).ok()?;
    serde_yaml::from_str(&text).ok()
}

/// `v[k1][k2]...`, without indexing (a missing key is `None`).
pub(crate) fn at<'v>(v: &'v Value, keys: &[&str]) -> Option<&'v Value> {
    keys.iter().try_fold(v, |v, k| v.get(*k))
}
