//! One epoch of training: a shuffle of its own, an augmentation stream per (epoch, sample),
//! the batches made on a thread of their own while the engine steps, the step figures summed
//! into the epoch's record.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use ghlog_labels::IGNORE;

use crate::data::{self, Dataset};
use crate::engine::{Batch, Engine};
use crate::error::TrainError;
use crate::options::TrainOptions;
use crate::report::{EpochRecord, Progress};
use ghlog_labels::LabelMap;
use ghlog_nets::rng::stream;

/// Builds a batch: the augmented crops of `chunk` for epoch `e`, labels from `labels`, and
/// with `soft` the soft targets of the samples that have them (the others' labels as
/// certainties).
#[allow(
    clippy::indexing_slicing,
    reason = "`chunk` holds positions in `ds.samples` (one label grid each in `labels`); `k < n` indexes the `n` crops of `x` and `y`"
)]
fn batch(
    ds: &Dataset,
    labels: &[LabelMap],
    opts: &TrainOptions,
    soft: bool,
    e: usize,
    chunk: &[usize],
) -> Batch {
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    let n = chunk.len();
    let classes = ds.classes.len();
    let mut x = vec![0.0f32; n * 3 * plane];
    let mut y = vec![IGNORE; n * plane];
    let mut targets = soft.then(|| vec![0.0f32; n * classes * plane]);
    // The label pixel each crop pixel took, for the soft targets only (reused crop to crop).
    let mut taken = soft.then(|| vec![0u32; plane]);
    for (k, &i) in chunk.iter().enumerate() {
        let mut rng = stream(opts.seed, &[2, e as u64, i as u64]);
        let sample = &ds.samples[i];
        data::augmented(
            &sample.image,
            &labels[i],
            &spec,
            &opts.augment,
            &mut rng,
            data::Crop {
                x: &mut x[k * 3 * plane..(k + 1) * 3 * plane],
                y: &mut y[k * plane..(k + 1) * plane],
                taken: taken.as_deref_mut(),
            },
        );
        if let (Some(t), Some(taken)) = (targets.as_mut(), taken.as_deref()) {
            let out = &mut t[k * classes * plane..(k + 1) * classes * plane];
            soft_targets(
                sample.soft.as_ref(),
                taken,
                &y[k * plane..(k + 1) * plane],
                classes,
                out,
            );
        }
    }
    Batch {
        x,
        labels: y,
        soft: targets,
        n,
        h,
        w,
    }
}

/// One crop's soft targets `[classes, pixels]`: the distribution at the pixel each output pixel
/// `taken` from the label, renormalised to sum 1, or where the sample has none (a hand label)
/// its label's class with certainty; 0 where unlabelled.
#[allow(
    clippy::indexing_slicing,
    reason = "`taken` and `labels` have the crop's pixels, `out` `classes` planes of them, and the taken pixels lie in the label grid the soft targets share (checked when the run starts)"
)]
fn soft_targets(
    soft: Option<&ghlog_labels::SoftTargets>,
    taken: &[u32],
    labels: &[u8],
    classes: usize,
    out: &mut [f32],
) {
    let pixels = labels.len();
    for (p, (&at, &label)) in taken.iter().zip(labels).enumerate() {
        if label == IGNORE {
            continue;
        }
        match soft {
            Some(s) => {
                let q = &s.values[at as usize * classes..(at as usize + 1) * classes];
                let total: f32 = q.iter().map(|&v| f32::from(v)).sum();
                if total > 0.0 {
                    for (c, &v) in q.iter().enumerate() {
                        out[c * pixels + p] = f32::from(v) / total;
                    }
                }
            }
            None if usize::from(label) < classes => out[usize::from(label) * pixels + p] = 1.0,
            None => {}
        }
    }
}

/// Batches prepared ahead of the step on a thread of their own.
const BATCHES_AHEAD: usize = 2;

/// Runs epoch `e` (counted over all rounds, from 0) on `engine` with the current `labels` (and
/// with `soft` the samples' soft targets),
/// reporting each step to `progress`; the record's `seconds` and `checkpoint_seconds` are the
/// caller's to fill (they include the checkpoint).
pub(crate) fn run_epoch(
    engine: &mut dyn Engine,
    ds: &Dataset,
    labels: &[LabelMap],
    opts: &TrainOptions,
    soft: bool,
    e: usize,
    progress: &mut dyn FnMut(&Progress),
) -> Result<EpochRecord, TrainError> {
    let (round, epoch) = (e / opts.epochs, e % opts.epochs);
    let started = Instant::now();
    let mut order: Vec<usize> = (0..ds.samples.len()).collect();
    stream(opts.seed, &[1, e as u64]).shuffle(&mut order);
    let chunks: Vec<&[usize]> = order.chunks(opts.batch).collect();
    let (mut loss_sum, mut steps, mut images) = (0.0f64, 0usize, 0usize);
    let mut times = [Duration::ZERO; 6]; // waiting for data, forward, loss, backward, step, loader
    let (ds_ref, labels_ref) = (ds, labels);
    std::thread::scope(|scope| -> Result<(), TrainError> {
        let (tx, rx) = mpsc::sync_channel::<(Batch, Duration)>(BATCHES_AHEAD);
        let chunks_ref = &chunks;
        scope.spawn(move || {
            for chunk in chunks_ref {
                let t = Instant::now();
                let b = batch(ds_ref, labels_ref, opts, soft, e, chunk);
                if tx.send((b, t.elapsed())).is_err() {
                    return;
                }
            }
        });
        let steps_per_epoch = chunks.len();
        let run_steps = opts.rounds * opts.epochs * steps_per_epoch;
        for (k, _) in chunks.iter().enumerate() {
            engine.set_lr(
                opts.lr_schedule
                    .rate(opts.lr, e * steps_per_epoch + k, run_steps),
            );
            let t0 = Instant::now();
            let Ok((b, made)) = rx.recv() else {
                return Err(TrainError::Loader);
            };
            times[0] += t0.elapsed();
            times[5] += made;
            let f = engine.step(&b, opts.loss_weighting)?;
            for (acc, d) in times[1..5]
                .iter_mut()
                .zip([f.forward, f.loss_time, f.backward, f.step])
            {
                *acc += d;
            }
            if !f.loss.is_finite() {
                return Err(TrainError::Diverged {
                    value: f.loss,
                    round: round + 1,
                    epoch: epoch + 1,
                });
            }
            loss_sum += f64::from(f.loss);
            steps += 1;
            images += b.n;
            progress(&Progress::Step {
                round: round + 1,
                epoch: epoch + 1,
                step: k + 1,
                steps: chunks.len(),
                images,
                seconds: started.elapsed().as_secs_f64(),
                loss: loss_sum / steps as f64,
            });
        }
        Ok(())
    })?;
    Ok(EpochRecord {
        round: round + 1,
        epoch: epoch + 1,
        loss: loss_sum / steps.max(1) as f64,
        images,
        seconds: 0.0,
        forward_seconds: times[1].as_secs_f64(),
        loss_seconds: times[2].as_secs_f64(),
        backward_seconds: times[3].as_secs_f64(),
        step_seconds: times[4].as_secs_f64(),
        data_seconds: times[0].as_secs_f64(),
        loader_seconds: times[5].as_secs_f64(),
        checkpoint_seconds: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn soft_targets_are_renormalised_where_taken_and_hand_labels_are_certain() {
        // A 3x1 label grid with 2 classes: pixel 0 (51, 204), pixel 1 (100, 100), pixel 2
        // unlabelled. The crop takes pixels 1, 0, 2.
        let soft = ghlog_labels::SoftTargets {
            width: 3,
            height: 1,
            classes: 2,
            values: vec![51, 204, 100, 100, 0, 0],
        };
        let taken = [1, 0, 2];
        let labels = [0, 1, IGNORE];
        let mut out = [0.0f32; 6];
        soft_targets(Some(&soft), &taken, &labels, 2, &mut out);
        assert_eq!(out, [0.5, 0.2, 0.0, 0.5, 0.8, 0.0]);
        // Without soft targets (a hand label): the label's class, certain.
        let mut out = [0.0f32; 6];
        soft_targets(None, &taken, &labels, 2, &mut out);
        assert_eq!(out, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    }
}
