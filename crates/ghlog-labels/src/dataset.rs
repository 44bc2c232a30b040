//! The training dataset `ghlog pseudolabel --export DIR` writes and `ghlog train` reads, as
//! types shared by the writer and the readers: the sample list `DIR/manifest.jsonl`, one
//! [`SampleLine`] per line (`schemas/dataset-sample.schema.json`), and `DIR/dataset.json`
//! ([`DatasetInfo`]). Three files are called "manifest": this sample list, `ghlog extract`'s
//! frame list (`FrameLine` of `ghlog-extract`) and `ghlog plan`'s log list (`Entry` of
//! `ghlog-fleet`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The export's sample list file, relative to its directory.
pub const SAMPLES_FILE: &str = "manifest.jsonl";
/// The export's description file, relative to its directory.
pub const INFO_FILE: &str = "dataset.json";

/// The exports a folder holds: the folder itself when it is one (it holds [`SAMPLES_FILE`]),
/// else every export found in its sub-folders, searched by name and recursively (folders named
/// `.*` are not): so the folder given to `--export`, which holds one export per recording
/// (`DIR/<stem>/`), reads as all of them. Empty when there is none.
pub fn exports_in(dir: &Path) -> Vec<PathBuf> {
    if dir.join(SAMPLES_FILE).is_file() {
        return vec![dir.to_path_buf()];
    }
    sub_folders(dir)
        .iter()
        .flat_map(|d| exports_in(d))
        .collect()
}

/// The sub-folders of a folder, by name, less those named `.*`; empty when it cannot be read.
pub fn sub_folders(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut subdirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && !p
                    .file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with('.'))
        })
        .collect();
    subdirs.sort();
    subdirs
}

/// The names of recordings read together, one a path (an export folder, a pseudo-label MCAP):
/// its file name less `.mcap` and `.pseudo`, and `-2`, `-3`, ... where two are named alike.
/// `ghlog train` prefixes a frame's name with it where names clash (`<recording>__<frame>`),
/// `export-labels` names the annotation tool's frames so, and `import-labels` writes each
/// recording's hand labels into a folder of this name, which `train --labels` matches.
pub fn recording_names(parts: &[PathBuf]) -> Vec<String> {
    let mut used: std::collections::HashMap<String, usize> = Default::default();
    parts
        .iter()
        .map(|p| {
            let base = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "data".into());
            let base = base.trim_end_matches(".mcap").trim_end_matches(".pseudo");
            let n = used.entry(base.to_string()).or_insert(0);
            *n += 1;
            if *n == 1 {
                base.to_string()
            } else {
                format!("{base}-{n}")
            }
        })
        .collect()
}

/// One training sample of an export: a frame and its pseudo-label.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SampleLine {
    /// The camera message's log time.
    pub log_time_ns: u64,
    /// The camera topic as a file-name part.
    pub topic_slug: String,
    /// The frame (lossless PNG), relative to the export directory.
    pub image: String,
    /// The pseudo-label (an 8-bit palette PNG whose pixel values are the class ids, 255
    /// unlabelled), relative to the export directory.
    pub label: String,
    /// The label again, under the name `ghlog score --gt` reads manifests by.
    pub file: String,
}

impl SampleLine {
    /// The line of sample `<topic_slug>_<log_time_ns>` (`images/<name>.png`,
    /// `labels/<name>.png`).
    pub fn new(topic_slug: &str, log_time_ns: u64) -> Self {
        let name = format!("{topic_slug}_{log_time_ns}");
        Self {
            log_time_ns,
            topic_slug: topic_slug.to_string(),
            image: format!("images/{name}.png"),
            label: format!("labels/{name}.png"),
            file: format!("labels/{name}.png"),
        }
    }
}

/// `dataset.json`: what the export holds and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// The pseudo-labelled log.
    pub source_log: String,
    /// The pseudo-label MCAP written beside the export.
    pub pseudolabel_log: String,
    /// Target class names, ids 0, 1, 2, ... in order.
    pub classes: Vec<String>,
    /// The colour of each class in the label PNGs' palette (`ghlog_labels::palette`), in `classes`'
    /// order (empty in exports from before palette PNGs).
    #[serde(default)]
    pub colors: Vec<[u8; 3]>,
    /// The id of unlabelled pixels.
    pub ignore_id: u8,
    /// Frames labelled per camera topic.
    pub frames: BTreeMap<String, u64>,
    /// Fused label pixels by class name, and `unlabelled` (empty when read from an export of
    /// before class names, which listed them by id).
    #[serde(default, deserialize_with = "counts_by_name")]
    pub pixel_counts: BTreeMap<String, u64>,
}

/// Pixel counts by class id (the ids of `classes`, then unlabelled last) keyed by class name,
/// unlabelled as `unlabelled`: the one shape of pixel counts in reports, `dataset.json` and
/// the pseudo-label metadata record.
pub fn pixel_counts_by_class(classes: &[String], counts: &[u64]) -> BTreeMap<String, u64> {
    let mut out: BTreeMap<String, u64> = classes
        .iter()
        .cloned()
        .zip(counts.iter().copied())
        .collect();
    out.insert(
        "unlabelled".into(),
        counts.get(classes.len()).copied().unwrap_or(0),
    );
    out
}

/// `pixel_counts` keyed by name, or an older export's list by id (read as empty: the names
/// it lacks cannot be told apart from its ids safely).
fn counts_by_name<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, u64>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Counts {
        ByName(BTreeMap<String, u64>),
        ById(serde::de::IgnoredAny),
    }
    Ok(match Counts::deserialize(d)? {
        Counts::ByName(m) => m,
        Counts::ById(_) => BTreeMap::new(),
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// `schemas/dataset-sample.schema.json` must describe exactly the fields that are written.
    #[test]
    fn the_checked_in_schema_lists_exactly_the_sample_fields() {
        let schema: serde_json::Value =
            serde_json::from_str(include_str!("../../../schemas/dataset-sample.schema.json"))
                .unwrap();
        let value = serde_json::to_value(SampleLine::new("camera_image_raw", 7)).unwrap();
        let mut written: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        let mut required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut properties: Vec<&str> = schema["properties"]
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        written.sort();
        required.sort();
        properties.sort();
        assert_eq!(written, required);
        assert_eq!(written, properties);
        for (key, v) in value.as_object().unwrap() {
            let ty = schema["properties"][key]["type"].as_str().unwrap();
            let ok = match ty {
                "string" => v.is_string(),
                "integer" => v.is_u64(),
                _ => false,
            };
            assert!(ok, "{key}: {v} is not {ty}");
        }
    }

    #[test]
    fn a_sample_line_round_trips_and_unknown_fields_are_refused() {
        let line = SampleLine::new("cam", 42);
        let text = serde_json::to_string(&line).unwrap();
        assert_eq!(serde_json::from_str::<SampleLine>(&text).unwrap(), line);
        assert_eq!(line.label, "labels/cam_42.png");
        let extra = text.replace('}', r#","oops":1}"#);
        assert!(serde_json::from_str::<SampleLine>(&extra).is_err());
    }
}
