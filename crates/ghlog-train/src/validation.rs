//! Validation after every round: the model labels the frames with hand labels, the predictions
//! are written as `<log_time_ns>.png` and scored by `ghlog-score`.

use std::path::Path;

use ghlog_labels::IGNORE;

use crate::checkpoint::save_png_atomic;
use crate::data::{self, Dataset};
use crate::engine::{Engine, Images};
use crate::error::ck_file;
use crate::error::TrainError;
use crate::options::{TrainJob, TrainOptions};
use ghlog_labels::LabelMap;

pub(crate) struct Validation {
    gt: ghlog_score::job::FrameSource,
    /// (log time, frame) pairs with a hand label.
    frames: Vec<(u64, data::RgbFrame)>,
    /// The largest label read.
    limits: ghlog_mcap::limits::Limits,
}

impl Validation {
    /// The log times of the validation frames.
    pub(crate) fn times(&self) -> impl Iterator<Item = u64> + '_ {
        self.frames.iter().map(|(t, _)| *t)
    }
}

pub(crate) fn validation(job: &TrainJob, ds: &Dataset) -> Result<Option<Validation>, TrainError> {
    let Some(val) = &job.val else {
        return Ok(None);
    };
    let gt = ghlog_score::job::FrameSource::parse(&val.display().to_string());
    let times = ghlog_score::job::label_times(&gt)?;
    let pool: Vec<(u64, data::RgbFrame)> = match &job.val_frames {
        Some(p) => data::load(p, Some(&ds.classes), &Default::default(), job.limits)?
            .samples
            .into_iter()
            .map(|s| (s.log_time_ns, s.image))
            .collect(),
        None => {
            // The training frames: a label's time must name one recording's frame.
            for t in &times {
                let recordings: std::collections::BTreeSet<&str> = ds
                    .samples
                    .iter()
                    .filter(|s| s.log_time_ns == *t)
                    .map(|s| s.recording.as_str())
                    .collect();
                if recordings.len() > 1 {
                    return Err(TrainError::ValidationAmbiguous {
                        labels: val.to_path_buf(),
                        log_time_ns: *t,
                        recordings: recordings.into_iter().map(str::to_string).collect(),
                    });
                }
            }
            ds.samples
                .iter()
                .map(|s| (s.log_time_ns, s.image.clone()))
                .collect()
        }
    };
    let mut frames: Vec<(u64, data::RgbFrame)> = Vec::new();
    for (t, img) in pool {
        if times.contains(&t) && !frames.iter().any(|(u, _)| *u == t) {
            frames.push((t, img));
        }
    }
    if frames.is_empty() {
        return Err(TrainError::NoValidationFrames {
            frames: job
                .val_frames
                .clone()
                .or_else(|| job.data.first().cloned())
                .unwrap_or_default(),
            labels: val.to_path_buf(),
        });
    }
    Ok(Some(Validation {
        gt,
        frames,
        limits: job.limits,
    }))
}

#[allow(
    clippy::indexing_slicing,
    reason = "`k` counts the frames of `chunk`, and the engine's `eval` gives `chunk.len()` images of `c * plane` probabilities (the network's output at the input size)"
)]
pub(crate) fn validate(
    engine: &dyn Engine,
    v: &Validation,
    opts: &TrainOptions,
    classes: &[String],
    dir: &Path,
) -> Result<ghlog_score::confusion::Metrics, TrainError> {
    fs_err::create_dir_all(dir).map_err(|e| ck_file(dir, "create", e))?;
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    for chunk in v.frames.chunks(opts.batch.max(1)) {
        let frames: Vec<_> = chunk.iter().map(|(_, img)| img).collect();
        let probs = engine.eval(Images::whole(&frames, &spec), false)?.probs;
        for (k, (t, img)) in chunk.iter().enumerate() {
            let c = classes.len();
            let mut ids = vec![0u8; plane];
            ghlog_infer::process::argmax(
                &probs[k * c * plane..(k + 1) * c * plane],
                c,
                plane,
                &mut ids,
                None,
            );
            let pred = LabelMap {
                width: opts.width,
                height: opts.height,
                ids,
            }
            .resize_nearest(img.width, img.height);
            save_png_atomic(&dir.join(format!("{t}.png")), &pred)?;
        }
    }
    let report = ghlog_score::job::score(&ghlog_score::job::ScoreSettings {
        gt: v.gt.clone(),
        preds: vec![(
            "target".into(),
            ghlog_score::job::FrameSource::Dir(dir.to_path_buf()),
        )],
        classes: classes.to_vec(),
        ignore: IGNORE,
        gt_colors: None,
        strict: false,
        per_frame: false,
        limits: v.limits,
    })?;
    report
        .predictions
        .into_iter()
        .next()
        .map(|p| p.metrics)
        .ok_or(TrainError::NoValidationScore)
}
