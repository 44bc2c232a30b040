//! `ghlog select`: the frames of one or many pseudo-label MCAPs a person should hand-label
//! next. A first pass scores every labelled frame ([`crate::criteria`]) keeping a few numbers
//! per frame; [`crate::pick`] chooses; a second pass writes the chosen frames (camera image and
//! pseudo-label as lossless PNG), `manifest.jsonl` and `report.json`. Memory: the per-frame
//! numbers, the previous frame of each topic (flicker) and the frames in flight.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use ghlog_labels::topic::label_base;
use ghlog_mcap::progress::Progress;
use ghlog_output::name::topic_slug;
use serde::Serialize;

use crate::criteria::{self, Criteria, Weights};
use crate::error::ReviewError;
use crate::frames::{log_labels, read_frames, Cameras, LabelledFrame};
use crate::pick::{pick, Candidate};
use ghlog_frames::labelled::{FrameFault, LabelledError};

/// The manifest of the chosen frames.
pub const MANIFEST: &str = "manifest.jsonl";
/// The run's report.
pub const REPORT: &str = "report.json";

/// What a run is asked to do.
#[derive(Debug, Clone)]
pub struct SelectSettings {
    /// Pseudo-label MCAPs (never modified).
    pub inputs: Vec<PathBuf>,
    /// The output directory (new or empty; with `overwrite` a used one).
    pub output: PathBuf,
    /// How many frames to choose.
    pub count: usize,
    /// No two chosen frames of one topic of one log closer than this, seconds.
    pub min_gap_s: f64,
    /// The criteria's weights.
    pub weights: Weights,
    /// The label topics' name (`pseudolabel`, or `segmentation` for `ghlog segment` output).
    pub label: String,
    /// Choose at random instead (the seed), under the same gap and spread rules: the baseline
    /// the criteria are measured against.
    pub random: Option<u64>,
    /// Write into a directory that holds files.
    pub overwrite: bool,
    /// The largest frame decoded (`--max-pixels`).
    pub limits: ghlog_mcap::limits::Limits,
}

/// A chosen frame, as its manifest line.
#[derive(Debug, Clone, Serialize)]
pub struct ChosenFrame {
    /// Its rank, from 1 (the most doubtful chosen), as the console shows it.
    pub rank: usize,
    /// The log it is from.
    pub log: PathBuf,
    /// Its camera topic.
    pub topic: String,
    /// Its log time.
    pub log_time_ns: u64,
    /// The camera frame, relative to the output directory.
    pub image: String,
    /// Its pseudo-label (mono8 class ids, 255 unlabelled), relative to the output directory.
    pub label: String,
    /// The same as `label`: `ghlog score --pred NAME=manifest.jsonl` scores the chosen frames'
    /// pseudo-labels.
    pub file: String,
    /// The weighted score it was chosen by.
    pub score: f64,
    /// Its criteria (`null`: the log lacks what one needs).
    pub criteria: Criteria,
}

/// What a run did.
#[derive(Debug, Serialize)]
pub struct SelectReport {
    /// The inputs.
    pub logs: Vec<PathBuf>,
    /// The target classes.
    pub classes: Vec<String>,
    /// Labelled frames scored.
    pub frames: u64,
    /// The chosen frames, best first.
    pub chosen: Vec<ChosenFrame>,
    /// The weights used (`null` with `--random`).
    pub weights: Option<Weights>,
    /// The seed of a random choice.
    pub random: Option<u64>,
    /// The minimum gap, seconds.
    pub min_gap_s: f64,
    /// Criteria that could not be computed for some frames, and what would give them.
    pub missing: Vec<String>,
    /// Cut or damaged inputs.
    pub warnings: Vec<String>,
    /// The output directory.
    pub output: PathBuf,
    /// Wall time, seconds.
    pub elapsed_s: f64,
}

/// The previous frame of a topic, for flicker.
struct Previous {
    labels: Vec<u8>,
    thumb: Vec<u8>,
}

/// Runs the job.
#[allow(
    clippy::indexing_slicing,
    reason = "`pick` returns indices into `candidates` (and `scored`, one per candidate); a \
              candidate's `log` is its input's position in `settings.inputs` (and `stems`, one \
              per input)"
)]
pub fn run(settings: &SelectSettings, progress: &Progress) -> Result<SelectReport, ReviewError> {
    let started = Instant::now();
    check_output(settings)?;
    // Classes and pixel counts of every input, for rarity; one models config for all.
    let mut classes: Vec<String> = Vec::new();
    let mut counts: Option<Vec<u64>> = Some(Vec::new());
    for (i, log) in settings.inputs.iter().enumerate() {
        let l = log_labels(log, &settings.label)?;
        if i == 0 {
            classes = l.classes.clone();
        } else if l.classes != classes {
            return Err(ReviewError::Classes {
                first: settings.inputs.first().cloned().unwrap_or_default(),
                ours: classes.join(", "),
                second: log.clone(),
                theirs: l.classes.join(", "),
            });
        }
        counts = match (counts, l.pixel_counts) {
            (Some(mut sum), Some(c)) => {
                sum.resize(c.len(), 0);
                for (s, n) in sum.iter_mut().zip(c) {
                    *s += n;
                }
                Some(sum)
            }
            _ => None,
        };
    }
    let rarity = counts.as_deref().and_then(criteria::rarity_weights);
    let flicker = settings.weights.flicker > 0.0;
    let mut missing: HashSet<&'static str> = HashSet::new();
    if rarity.is_none() && settings.weights.rarity > 0.0 {
        missing.insert(
            "rarity: an input has no `ghlog.pseudolabel` metadata record with pixel counts",
        );
    }
    let mut candidates: Vec<Candidate> = Vec::new();
    let mut scored: Vec<Criteria> = Vec::new();
    let mut warnings = Vec::new();
    for (li, log) in settings.inputs.iter().enumerate() {
        let mut previous: HashMap<String, Previous> = HashMap::new();
        let mut each = |f: LabelledFrame| -> Result<(), ReviewError> {
            let sources: Vec<Vec<u8>> = f.sources.values().cloned().collect();
            let mut c = Criteria {
                disagreement: criteria::disagreement(&sources),
                low_confidence: f.confidence.as_deref().map(criteria::low_confidence),
                flicker: None,
                rarity: rarity.as_deref().map(|w| criteria::rarity(&f.fused, w)),
            };
            if c.disagreement.is_none() && settings.weights.disagreement > 0.0 {
                missing.insert("disagreement: run `ghlog pseudolabel` with `--keep-sources`");
            }
            if c.low_confidence.is_none() && settings.weights.low_confidence > 0.0 {
                missing.insert("confidence: run `ghlog pseudolabel` with `--maps`");
            }
            if flicker {
                match &f.camera {
                    Some(img) => {
                        let thumb = criteria::thumbnail(
                            img.as_raw(),
                            img.width() as usize,
                            img.height() as usize,
                        );
                        c.flicker = Some(previous.get(&f.topic).map_or(0.0, |p| {
                            criteria::flicker(&p.labels, &f.fused, &p.thumb, &thumb)
                        }));
                        previous.insert(
                            f.topic.clone(),
                            Previous {
                                labels: f.fused.clone(),
                                thumb,
                            },
                        );
                    }
                    None => {
                        missing.insert("flicker: the log holds no camera frames beside the labels");
                    }
                }
            }
            let score = match settings.random {
                Some(seed) => random_score(seed, li, &f.topic, f.log_time_ns),
                None => settings.weights.score(&c),
            };
            candidates.push(Candidate {
                log: li,
                topic: f.topic,
                log_time_ns: f.log_time_ns,
                score,
            });
            scored.push(c);
            progress.tick();
            Ok(())
        };
        // The camera images only for the flicker score.
        let camera = match flicker {
            true => Cameras::Where(&|_, _| true),
            false => Cameras::None,
        };
        let w = read_frames(log, &settings.label, settings.limits, camera, &mut each)?;
        warnings.extend(w.into_iter().map(|w| format!("`{}`: {w}", log.display())));
    }
    let min_gap_ns = (settings.min_gap_s.max(0.0) * 1e9).round() as u64;
    let chosen = pick(&candidates, settings.count, min_gap_ns);

    // Second pass: the chosen frames' images and labels.
    let stems = log_stems(&settings.inputs);
    let mut out: Vec<ChosenFrame> = Vec::with_capacity(chosen.len());
    for &i in &chosen {
        let c = &candidates[i];
        let name = format!(
            "{}_{}_{}.png",
            stems[c.log],
            topic_slug(&c.topic),
            c.log_time_ns
        );
        out.push(ChosenFrame {
            rank: out.len() + 1,
            log: settings.inputs[c.log].clone(),
            topic: c.topic.clone(),
            log_time_ns: c.log_time_ns,
            image: format!("images/{name}"),
            label: format!("labels/{name}"),
            file: format!("labels/{name}"),
            score: c.score,
            criteria: scored[i],
        });
    }
    for (li, log) in settings.inputs.iter().enumerate() {
        let wanted: HashMap<(String, u64), usize> = out
            .iter()
            .enumerate()
            .filter(|(k, _)| candidates[chosen[*k]].log == li)
            .map(|(k, c)| ((label_base(&c.topic).to_string(), c.log_time_ns), k))
            .collect();
        if wanted.is_empty() {
            continue;
        }
        let camera = |base: &str, t: u64| wanted.contains_key(&(base.to_string(), t));
        let mut each = |f: LabelledFrame| -> Result<(), ReviewError> {
            let Some(&k) = wanted.get(&(label_base(&f.topic).to_string(), f.log_time_ns)) else {
                return Ok(());
            };
            let c = &out[k];
            let Some(img) = f.camera else {
                return Err(LabelledError::Frame {
                    path: log.clone(),
                    topic: c.topic.clone(),
                    log_time_ns: c.log_time_ns,
                    reason: FrameFault::NoCamera,
                }
                .into());
            };
            save_png(
                &settings.output.join(&c.image),
                image::DynamicImage::ImageRgb8(img),
                settings.overwrite,
            )?;
            Ok(ghlog_labels::png::write(
                &settings.output.join(&c.label),
                (f.width, f.height),
                &f.fused,
                settings.overwrite,
            )?)
        };
        read_frames(
            log,
            &settings.label,
            settings.limits,
            Cameras::Where(&camera),
            &mut each,
        )?;
    }
    let mut manifest = String::new();
    for c in &out {
        manifest.push_str(&serde_json::to_string(c).unwrap_or_default());
        manifest.push('\n');
    }
    ghlog_output::write_file(
        &settings.output.join(MANIFEST),
        manifest.as_bytes(),
        settings.overwrite,
    )?;
    let mut missing: Vec<String> = missing.into_iter().map(str::to_string).collect();
    missing.sort();
    let report = SelectReport {
        logs: settings.inputs.clone(),
        classes,
        frames: candidates.len() as u64,
        chosen: out,
        weights: settings.random.is_none().then_some(settings.weights),
        random: settings.random,
        min_gap_s: settings.min_gap_s,
        missing,
        warnings,
        output: settings.output.clone(),
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    ghlog_output::write_file(
        &settings.output.join(REPORT),
        (serde_json::to_string_pretty(&report).unwrap_or_default() + "\n").as_bytes(),
        settings.overwrite,
    )?;
    Ok(report)
}

/// A frame's score for `--random`: uniform in 0..1 from the seed and the frame (SplitMix64
/// over its log, topic bytes and time), so the choice is the same for the same inputs.
fn random_score(seed: u64, log: usize, topic: &str, t: u64) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut h = mix(seed ^ mix(log as u64));
    for b in topic.bytes() {
        h = mix(h ^ u64::from(b));
    }
    h = mix(h ^ t);
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// The output directory is new or empty (or `overwrite`), and no input.
fn check_output(settings: &SelectSettings) -> Result<(), ReviewError> {
    ghlog_output::refuse_input(&settings.output, &settings.inputs)?;
    let holds_files = std::fs::read_dir(&settings.output).is_ok_and(|mut rd| rd.next().is_some());
    if holds_files && !settings.overwrite {
        return Err(ReviewError::NotEmpty(settings.output.clone()));
    }
    Ok(())
}

/// A file-name part per input: its stem (as a slug), with `-<n>` where two inputs share one.
fn log_stems(inputs: &[PathBuf]) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    inputs
        .iter()
        .map(|p| {
            let stem = topic_slug(
                &p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            );
            let n = seen.entry(stem.clone()).or_default();
            *n += 1;
            if *n == 1 {
                stem
            } else {
                format!("{stem}-{n}")
            }
        })
        .collect()
}

fn save_png(path: &Path, img: image::DynamicImage, overwrite: bool) -> Result<(), ReviewError> {
    Ok(ghlog_output::write_png(path, &img, overwrite)?)
}
