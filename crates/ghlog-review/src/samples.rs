//! The frames an export of labels starts from: a `ghlog select` directory or a `ghlog
//! pseudolabel --export` directory, both a `manifest.jsonl` of lines with `image`, `label`
//! (paths relative to the directory) and `log_time_ns`, and the class names in `report.json`
//! or `dataset.json`. The folder given to `--export`, which holds one export per log, reads as
//! all of them.

use std::path::{Path, PathBuf};

use crate::error::ReviewError;

/// One frame to annotate.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Its name in the annotation tool (the label file's stem).
    pub name: String,
    /// The camera frame.
    pub image: PathBuf,
    /// Its pseudo-label (mono8 class ids, 255 unlabelled).
    pub label: PathBuf,
    /// The frame's log time.
    pub log_time_ns: u64,
    /// Its camera topic, where the manifest says.
    pub topic: Option<String>,
    /// Its log, where the manifest says.
    pub log: Option<String>,
    /// Its recording's export folder, where the frames are of several (a folder of exports):
    /// `import-labels` writes each recording's labels into a folder of this name.
    pub recording: Option<String>,
}

/// The samples and class names of a directory.
#[derive(Debug, Clone)]
pub struct Samples {
    /// The frames, in the manifest's order.
    pub samples: Vec<Sample>,
    /// Target class names, ids 0, 1, 2, ...
    pub classes: Vec<String>,
}

fn bad(path: &Path, reason: impl std::fmt::Display) -> ReviewError {
    ReviewError::Annotation {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Reads `dir/manifest.jsonl` and the classes (`classes` overrides those the directory names);
/// `dir` may also be the manifest itself, or a folder of exports (`--export DIR`, one
/// `DIR/<log>/` per log), read in name order as one set. Their classes must agree; where two
/// hold a frame of one name (two simulated runs, two robots), every frame's name is prefixed
/// with its recording's name (`<recording>__<frame>`,
/// [`ghlog_labels::dataset::recording_names`]), as `ghlog train` names them.
pub fn read_samples(dir: &Path, classes: Option<&[String]>) -> Result<Samples, ReviewError> {
    if !dir.exists() {
        return Err(ReviewError::Missing(dir.to_path_buf()));
    }
    if dir.is_dir() && !dir.join(ghlog_labels::dataset::SAMPLES_FILE).is_file() {
        let exports = ghlog_labels::dataset::exports_in(dir);
        if !exports.is_empty() {
            return read_exports(&exports, classes);
        }
    }
    read_one(dir, classes)
}

fn read_exports(exports: &[PathBuf], classes: Option<&[String]>) -> Result<Samples, ReviewError> {
    let mut parts: Vec<(PathBuf, Samples)> = Vec::with_capacity(exports.len());
    for e in exports {
        let part = read_one(e, classes)?;
        if let Some((first, set)) = parts.first() {
            if set.classes != part.classes {
                return Err(bad(
                    e,
                    format!(
                        "its classes ({}) are not those of `{}` ({}); pass `--classes` to name them",
                        part.classes.join(", "),
                        first.display(),
                        set.classes.join(", ")
                    ),
                ));
            }
        }
        parts.push((e.clone(), part));
    }
    let mut seen = std::collections::HashSet::new();
    let clash = parts
        .iter()
        .flat_map(|(_, p)| &p.samples)
        .any(|s| !seen.insert(s.name.clone()));
    let classes = parts
        .first()
        .map(|(_, p)| p.classes.clone())
        .unwrap_or_default();
    let mut samples = Vec::new();
    let several = exports.len() > 1;
    let names = ghlog_labels::dataset::recording_names(exports);
    for ((_, part), folder) in parts.into_iter().zip(names) {
        samples.extend(part.samples.into_iter().map(|mut s| {
            if clash {
                s.name = format!("{folder}__{}", s.name);
            }
            if several {
                s.recording = Some(folder.clone());
            }
            s
        }));
    }
    Ok(Samples { samples, classes })
}

fn read_one(dir: &Path, classes: Option<&[String]>) -> Result<Samples, ReviewError> {
    let (dir, manifest) = match dir.parent() {
        Some(parent) if dir.is_file() => (parent, dir.to_path_buf()),
        _ => (dir, dir.join("manifest.jsonl")),
    };
    let text = std::fs::read_to_string(&manifest).map_err(|e| ReviewError::io(&manifest, e))?;
    let mut samples = Vec::new();
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let v: serde_json::Value = serde_json::from_str(line)
            .map_err(|e| ReviewError::json(&manifest, Some(n + 1), "a JSON line", e))?;
        let text = |k: &str| v.get(k).and_then(serde_json::Value::as_str);
        let field = |k: &str| {
            text(k)
                .map(str::to_string)
                .ok_or_else(|| bad(&manifest, format!("line {}: no `{k}`", n + 1)))
        };
        let (image, label) = (field("image")?, field("label")?);
        let log_time_ns = v
            .get("log_time_ns")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| bad(&manifest, format!("line {}: no `log_time_ns`", n + 1)))?;
        // Paths stay inside the directory.
        for p in [&image, &label] {
            if Path::new(p).is_absolute() || p.split('/').any(|c| c == "..") {
                return Err(bad(
                    &manifest,
                    format!("line {}: `{p}` leaves the directory", n + 1),
                ));
            }
        }
        let name = Path::new(&label)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        samples.push(Sample {
            name,
            image: dir.join(image),
            label: dir.join(label),
            log_time_ns,
            topic: text("topic").map(str::to_string),
            log: text("log").map(str::to_string),
            recording: None,
        });
    }
    let classes = match classes {
        Some(c) => c.to_vec(),
        None => named_classes(dir)?,
    };
    if classes.is_empty() {
        return Err(bad(
            dir,
            "names no classes (no `report.json` or `dataset.json` with them); pass `--classes`",
        ));
    }
    Ok(Samples { samples, classes })
}

/// The `classes` of `report.json` (select) or `dataset.json` (export).
fn named_classes(dir: &Path) -> Result<Vec<String>, ReviewError> {
    for f in ["report.json", "dataset.json"] {
        let p = dir.join(f);
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ReviewError::json(&p, None, "a JSON report", e))?;
        if let Some(a) = v.get("classes").and_then(serde_json::Value::as_array) {
            return Ok(a
                .iter()
                .filter_map(|c| c.as_str().map(str::to_string))
                .collect());
        }
    }
    Ok(Vec::new())
}

/// The log time at the end of a sample name (`..._<log_time_ns>`), as ghlog names frames.
pub fn time_of_name(name: &str) -> Option<u64> {
    name.rsplit('_').next()?.parse().ok()
}
