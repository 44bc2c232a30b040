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

/// Builds a batch: the augmented crops of `chunk` for epoch `e`, labels from `labels`.
#[allow(
    clippy::indexing_slicing,
    reason = "`chunk` holds positions in `ds.samples` (one label grid each in `labels`); `k < n` indexes the `n` crops of `x` and `y`"
)]
fn batch(
    ds: &Dataset,
    labels: &[LabelMap],
    opts: &TrainOptions,
    e: usize,
    chunk: &[usize],
) -> Batch {
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    let n = chunk.len();
    let mut x = vec![0.0f32; n * 3 * plane];
    let mut y = vec![IGNORE; n * plane];
    for (k, &i) in chunk.iter().enumerate() {
        let mut rng = stream(opts.seed, &[2, e as u64, i as u64]);
        data::augmented(
            &ds.samples[i].image,
            &labels[i],
            &spec,
            &opts.augment,
            &mut rng,
            &mut x[k * 3 * plane..(k + 1) * 3 * plane],
            &mut y[k * plane..(k + 1) * plane],
        );
    }
    Batch {
        x,
        labels: y,
        n,
        h,
        w,
    }
}

/// Batches prepared ahead of the step on a thread of their own.
const BATCHES_AHEAD: usize = 2;

/// Runs epoch `e` (counted over all rounds, from 0) on `engine` with the current `labels`,
/// reporting each step to `progress`; the record's `seconds` and `checkpoint_seconds` are the
/// caller's to fill (they include the checkpoint).
pub(crate) fn run_epoch(
    engine: &mut dyn Engine,
    ds: &Dataset,
    labels: &[LabelMap],
    opts: &TrainOptions,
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
                let b = batch(ds_ref, labels_ref, opts, e, chunk);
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
