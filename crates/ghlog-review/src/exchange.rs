//! `ghlog export-labels` and `ghlog import-labels`: frames and their pseudo-labels out to an
//! annotation tool as pre-annotations (CVAT's "Segmentation mask 1.1", Label Studio tasks), and
//! the corrected masks back as `<log_time_ns>.png` class-id labels that `ghlog score --gt`,
//! `ghlog train --val` and `ghlog train --labels` read.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::cvat;
use crate::error::ReviewError;
use crate::label_studio;
use crate::samples::{read_samples, time_of_name, Sample};

/// An annotation tool's format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// CVAT "Segmentation mask 1.1".
    Cvat,
    /// Label Studio tasks (brush labels).
    LabelStudio,
}

/// The mapping from an export's frame names to their log times, topics and logs (CVAT does not
/// carry it; `import-labels` falls back to the log time every name ends in).
pub const FRAMES: &str = "ghlog-frames.jsonl";

/// What `export-labels` is asked to do.
#[derive(Debug, Clone)]
pub struct ExportSettings {
    /// A `ghlog select` or `ghlog pseudolabel --export` directory.
    pub input: PathBuf,
    /// The output directory (new or empty, or `overwrite`).
    pub output: PathBuf,
    /// The tool.
    pub format: Format,
    /// Class names overriding the input's.
    pub classes: Option<Vec<String>>,
    /// Label Studio: the URL prefix of the images (default
    /// `/data/local-files/?d=<output directory name>/`).
    pub image_url: Option<String>,
    /// Write into a directory that holds files.
    pub overwrite: bool,
    /// The largest label image read (`--max-pixels`).
    pub limits: ghlog_mcap::limits::Limits,
}

/// What an export wrote.
#[derive(Debug, Serialize)]
pub struct ExportReport {
    /// The tool.
    pub format: Format,
    /// Frames written.
    pub frames: usize,
    /// The classes, ids 0..
    pub classes: Vec<String>,
    /// The output directory.
    pub output: PathBuf,
}

fn annotation(path: &Path, reason: impl std::fmt::Display) -> ReviewError {
    ReviewError::Annotation {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn check_output(output: &Path, inputs: &[PathBuf], overwrite: bool) -> Result<(), ReviewError> {
    ghlog_output::refuse_input(output, inputs)?;
    let holds_files = std::fs::read_dir(output).is_ok_and(|mut rd| rd.next().is_some());
    if holds_files && !overwrite {
        return Err(ReviewError::NotEmpty(output.to_path_buf()));
    }
    Ok(())
}

fn write(path: &Path, bytes: &[u8], overwrite: bool) -> Result<(), ReviewError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| ghlog_output::OutputError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    Ok(ghlog_output::write_file(path, bytes, overwrite)?)
}

/// A sample's label ids and size, checked against its image's size.
fn sample_label(
    s: &Sample,
    classes: usize,
    limits: ghlog_mcap::limits::Limits,
) -> Result<(u32, u32, Vec<u8>, Vec<u8>), ReviewError> {
    let bytes = std::fs::read(&s.label).map_err(|e| ReviewError::io(&s.label, e))?;
    let label = ghlog_labels::png::decode_ids(&bytes, limits.max_pixels).map_err(|source| {
        ReviewError::Label {
            path: s.label.clone(),
            source,
        }
    })?;
    let image = std::fs::read(&s.image).map_err(|e| ReviewError::io(&s.image, e))?;
    let (iw, ih) = image::ImageReader::new(std::io::Cursor::new(&image))
        .with_guessed_format()
        .map_err(|e| ReviewError::io(&s.image, e))?
        .into_dimensions()
        .map_err(|e| ReviewError::image(&s.image, e))?;
    if (label.width, label.height) != (iw, ih) {
        return Err(annotation(
            &s.label,
            format!(
                "the label is {}x{} but its frame `{}` is {iw}x{ih}",
                label.width,
                label.height,
                s.image.display()
            ),
        ));
    }
    let ids = label.ids;
    if let Some(bad) = ids.iter().find(|&&l| l != 255 && usize::from(l) >= classes) {
        return Err(annotation(
            &s.label,
            format!("label id {bad}, but there are {classes} classes (and 255 unlabelled)"),
        ));
    }
    Ok((iw, ih, ids, image))
}

/// Exports the frames of `settings.input`, counting them into `progress`.
pub fn export_labels(
    settings: &ExportSettings,
    progress: &ghlog_mcap::progress::Progress,
) -> Result<ExportReport, ReviewError> {
    let set = read_samples(&settings.input, settings.classes.as_deref())?;
    progress.expect(set.samples.len() as u64);
    let inputs: Vec<PathBuf> = set
        .samples
        .iter()
        .flat_map(|s| [s.image.clone(), s.label.clone()])
        .collect();
    check_output(&settings.output, &inputs, settings.overwrite)?;
    let (out, ow) = (&settings.output, settings.overwrite);
    let n = set.classes.len();
    let mut frames_lines = String::new();
    let mut names = String::new();
    let mut tasks = Vec::new();
    let dir_name = out
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = settings
        .image_url
        .clone()
        .unwrap_or_else(|| format!("/data/local-files/?d={dir_name}/"));
    for s in &set.samples {
        let (w, h, ids, image) = sample_label(s, n, settings.limits)?;
        let ext = s
            .image
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_else(|| "png".into());
        progress.tick();
        frames_lines.push_str(
            &serde_json::json!({
                "name": s.name, "log_time_ns": s.log_time_ns, "topic": s.topic, "log": s.log,
                "recording": s.recording,
            })
            .to_string(),
        );
        frames_lines.push('\n');
        match settings.format {
            Format::Cvat => {
                write(
                    &out.join(format!("JPEGImages/{}.{ext}", s.name)),
                    &image,
                    ow,
                )?;
                let mask = image::RgbImage::from_raw(w, h, cvat::class_mask(&ids, n))
                    .ok_or_else(|| annotation(&s.label, "mask size"))?;
                let path = out.join(format!("SegmentationClass/{}.png", s.name));
                ghlog_output::write_png(&path, &image::DynamicImage::ImageRgb8(mask), ow)?;
                names.push_str(&s.name);
                names.push('\n');
            }
            Format::LabelStudio => {
                let rel = format!("images/{}.{ext}", s.name);
                write(&out.join(&rel), &image, ow)?;
                tasks.push(serde_json::json!({
                    "data": {
                        "image": format!("{prefix}{rel}"),
                        "ghlog_name": s.name,
                        "ghlog_log_time_ns": s.log_time_ns,
                        "ghlog_topic": s.topic,
                        "ghlog_log": s.log,
                        "ghlog_recording": s.recording,
                    },
                    "predictions": [{
                        "model_version": "ghlog-pseudolabel",
                        "result": label_studio::results(&ids, w, h, &set.classes),
                    }],
                }));
            }
        }
    }
    match settings.format {
        Format::Cvat => {
            write(
                &out.join("ImageSets/Segmentation/default.txt"),
                names.as_bytes(),
                ow,
            )?;
            write(
                &out.join("labelmap.txt"),
                cvat::labelmap(&set.classes).as_bytes(),
                ow,
            )?;
        }
        Format::LabelStudio => {
            write(
                &out.join("config.xml"),
                label_studio::config(&set.classes).as_bytes(),
                ow,
            )?;
            let text = serde_json::to_string(&tasks).unwrap_or_default() + "\n";
            write(&out.join("tasks.json"), text.as_bytes(), ow)?;
        }
    }
    write(&out.join(FRAMES), frames_lines.as_bytes(), ow)?;
    Ok(ExportReport {
        format: settings.format,
        frames: set.samples.len(),
        classes: set.classes,
        output: out.clone(),
    })
}

/// What `import-labels` is asked to do.
#[derive(Debug, Clone)]
pub struct ImportSettings {
    /// A CVAT export directory, or a Label Studio export (JSON).
    pub input: PathBuf,
    /// The tool.
    pub format: Format,
    /// The output directory of `<log_time_ns>.png` labels (new or empty, or `overwrite`).
    pub output: PathBuf,
    /// Target class names, ids 0..
    pub classes: Vec<String>,
    /// Label Studio: take a task's prediction where it has no annotation.
    pub predictions: bool,
    /// Write into a directory that holds files.
    pub overwrite: bool,
}

/// What an import wrote.
#[derive(Debug, Serialize)]
pub struct ImportReport {
    /// Labels written.
    pub frames: usize,
    /// Tasks or images without a mask to import, by name.
    pub skipped: Vec<String>,
    /// The recordings whose labels went to folders of their own (`OUT/<recording>/`), where
    /// the frames are of several.
    pub recordings: Vec<String>,
    /// The output directory.
    pub output: PathBuf,
}

/// One imported frame.
struct Imported {
    name: String,
    log_time_ns: u64,
    /// Its recording, where the export's frames are of several.
    recording: Option<String>,
    width: u32,
    height: u32,
    ids: Vec<u8>,
}

/// Imports corrected masks, counting the frames written into `progress`.
pub fn import_labels(
    settings: &ImportSettings,
    progress: &ghlog_mcap::progress::Progress,
) -> Result<ImportReport, ReviewError> {
    if !settings.input.exists() {
        return Err(ReviewError::Missing(settings.input.clone()));
    }
    check_output(
        &settings.output,
        std::slice::from_ref(&settings.input),
        settings.overwrite,
    )?;
    let (frames, skipped) = match settings.format {
        Format::Cvat => import_cvat(&settings.input, &settings.classes)?,
        Format::LabelStudio => {
            import_label_studio(&settings.input, &settings.classes, settings.predictions)?
        }
    };
    // Frames of several recordings (an export of several, whose log times may coincide):
    // each recording's labels in a folder of its name, `OUT/<recording>/<log_time_ns>.png`.
    let recordings: std::collections::BTreeSet<&str> = frames
        .iter()
        .filter_map(|f| f.recording.as_deref())
        .collect();
    let folder_of = |f: &Imported| {
        (recordings.len() > 1)
            .then(|| f.recording.clone())
            .flatten()
            .unwrap_or_default()
    };
    let mut by_time: BTreeMap<(String, u64), &str> = BTreeMap::new();
    let mut manifests: BTreeMap<String, String> = BTreeMap::new();
    progress.expect(frames.len() as u64);
    for f in &frames {
        progress.tick();
        let folder = folder_of(f);
        if folder.contains(['/', '\\']) || folder == "." || folder == ".." {
            return Err(annotation(
                &settings.input,
                format!(
                    "frame `{}`: its recording `{folder}` is not a folder name",
                    f.name
                ),
            ));
        }
        if let Some(other) = by_time.insert((folder.clone(), f.log_time_ns), &f.name) {
            return Err(annotation(
                &settings.input,
                format!(
                    "`{other}` and `{}` are both of log time {}: labels are matched by log time, so import them into separate directories{}",
                    f.name,
                    f.log_time_ns,
                    if recordings.is_empty() {
                        format!(" (if they are frames of several recordings, put the export's `{FRAMES}` beside the masks: each recording's labels then go to a folder of its own)")
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        let file = format!("{}.png", f.log_time_ns);
        let path = settings.output.join(&folder).join(&file);
        ghlog_labels::png::write(&path, (f.width, f.height), &f.ids, settings.overwrite)?;
        let manifest = manifests.entry(folder).or_default();
        manifest.push_str(
            &serde_json::json!({"log_time_ns": f.log_time_ns, "file": file, "name": f.name})
                .to_string(),
        );
        manifest.push('\n');
    }
    if manifests.is_empty() {
        manifests.insert(String::new(), String::new());
    }
    for (folder, manifest) in &manifests {
        write(
            &settings.output.join(folder).join("manifest.jsonl"),
            manifest.as_bytes(),
            settings.overwrite,
        )?;
    }
    Ok(ImportReport {
        frames: frames.len(),
        skipped,
        recordings: manifests.into_keys().filter(|k| !k.is_empty()).collect(),
        output: settings.output.clone(),
    })
}

/// What the export said of a frame (`ghlog-frames.jsonl`): its log time and recording.
type Listed = BTreeMap<String, (u64, Option<String>)>;

/// The log time and recording of a frame name: the export's `ghlog-frames.jsonl`, else the
/// name's end (and no recording).
fn name_time(
    names: &Listed,
    name: &str,
    file: &Path,
) -> Result<(u64, Option<String>), ReviewError> {
    names
        .get(name)
        .cloned()
        .or_else(|| Some((time_of_name(name)?, None)))
        .ok_or_else(|| {
            annotation(
                file,
                format!("frame `{name}`: its name does not end in `_<log_time_ns>` (as ghlog names frames), and `{FRAMES}` does not list it"),
            )
        })
}

fn frame_names(dir: &Path) -> Listed {
    let Ok(text) = std::fs::read_to_string(dir.join(FRAMES)) else {
        return BTreeMap::new();
    };
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| {
            let recording = v
                .get("recording")
                .and_then(serde_json::Value::as_str)
                .map(str::to_string);
            Some((
                v.get("name")?.as_str()?.to_string(),
                (v.get("log_time_ns")?.as_u64()?, recording),
            ))
        })
        .collect()
}

fn import_cvat(
    dir: &Path,
    classes: &[String],
) -> Result<(Vec<Imported>, Vec<String>), ReviewError> {
    let colours = cvat::read_labelmap(&dir.join("labelmap.txt"), classes)?;
    let names = frame_names(dir);
    let list = dir.join("ImageSets/Segmentation/default.txt");
    let mut stems: Vec<String> = match std::fs::read_to_string(&list) {
        Ok(text) => text
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(str::to_string)
            .collect(),
        Err(_) => {
            let masks = dir.join("SegmentationClass");
            let rd = std::fs::read_dir(&masks).map_err(|e| ReviewError::io(&masks, e))?;
            rd.flatten()
                .filter_map(|e| {
                    let p = e.path();
                    if p.extension()? != "png" {
                        return None;
                    }
                    Some(p.file_stem()?.to_string_lossy().into_owned())
                })
                .collect()
        }
    };
    stems.sort();
    let (mut out, mut skipped) = (Vec::new(), Vec::new());
    for stem in stems {
        if stem.contains('/') || stem.contains("..") {
            return Err(annotation(&list, format!("`{stem}` is not a file name")));
        }
        let mask = dir.join(format!("SegmentationClass/{stem}.png"));
        if !mask.exists() {
            skipped.push(stem);
            continue;
        }
        let (width, height, ids) = cvat::read_class_mask(&mask, &colours)?;
        // The frame, where the export has it, must be of the mask's size.
        if let Some(img) = std::fs::read_dir(dir.join("JPEGImages"))
            .ok()
            .and_then(|rd| {
                rd.flatten()
                    .map(|e| e.path())
                    .find(|p| p.file_stem().is_some_and(|s| s.to_string_lossy() == stem))
            })
        {
            let (iw, ih) =
                image::image_dimensions(&img).map_err(|e| ReviewError::image(&img, e))?;
            if (iw, ih) != (width, height) {
                return Err(annotation(
                    &mask,
                    format!(
                        "the mask is {width}x{height} but its frame `{}` is {iw}x{ih}",
                        img.display()
                    ),
                ));
            }
        }
        let (log_time_ns, recording) = name_time(&names, &stem, &mask)?;
        out.push(Imported {
            log_time_ns,
            recording,
            name: stem,
            width,
            height,
            ids,
        });
    }
    Ok((out, skipped))
}

fn import_label_studio(
    file: &Path,
    classes: &[String],
    predictions: bool,
) -> Result<(Vec<Imported>, Vec<String>), ReviewError> {
    let text = std::fs::read_to_string(file).map_err(|e| ReviewError::io(file, e))?;
    let tasks: Vec<serde_json::Value> = serde_json::from_str(&text).map_err(|e| {
        ReviewError::json(
            file,
            None,
            "a Label Studio JSON export (a list of tasks)",
            e,
        )
    })?;
    let (mut out, mut skipped) = (Vec::new(), Vec::new());
    for (k, task) in tasks.iter().enumerate() {
        let data = &task["data"];
        let url_name = data["image"].as_str().and_then(|u| {
            Path::new(u.rsplit('/').next()?)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
        });
        let name = data["ghlog_name"]
            .as_str()
            .map(str::to_string)
            .or(url_name)
            .unwrap_or_else(|| format!("task {k}"));
        let what = format!(
            "task {} (`{name}`)",
            task["id"].as_u64().map_or(k.to_string(), |i| i.to_string())
        );
        let Some(results) = label_studio::chosen_results(task, predictions) else {
            skipped.push(name);
            continue;
        };
        let read = label_studio::read_results(results, classes)
            .map_err(|e| label_studio::error(file, format!("{what}: {e}")))?;
        let Some((width, height, ids)) = read else {
            skipped.push(name);
            continue;
        };
        let recording = data["ghlog_recording"].as_str().map(str::to_string);
        let log_time_ns = match data["ghlog_log_time_ns"].as_u64() {
            Some(t) => t,
            None => name_time(&BTreeMap::new(), &name, file)?.0,
        };
        out.push(Imported {
            name,
            log_time_ns,
            recording,
            width,
            height,
            ids,
        });
    }
    Ok((out, skipped))
}
