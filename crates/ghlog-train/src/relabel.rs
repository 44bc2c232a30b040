//! The label update between rounds (eq. 8-10): the model's eval-mode probabilities and decoder
//! features over the training set, the class prototypes, and the rectified labels.

use ghlog_labels::IGNORE;

use crate::data::Dataset;
use crate::engine::{Engine, Images};
use crate::error::TrainError;
use crate::options::TrainOptions;
use crate::proto::{update_labels, PrototypeSum};
use ghlog_labels::LabelMap;

pub(crate) fn coverage(labels: &[LabelMap]) -> f64 {
    let total: usize = labels.iter().map(|l| l.ids.len()).sum();
    let labelled: usize = labels
        .iter()
        .map(|l| l.ids.iter().filter(|&&c| c != IGNORE).count())
        .sum();
    if total == 0 {
        0.0
    } else {
        labelled as f64 / total as f64
    }
}

#[allow(
    clippy::indexing_slicing,
    reason = "`start + n <= ds.samples.len()` (one current label grid per sample), and the engine's `eval` gives the network's outputs at the input size: `n` images of `classes * plane` probabilities and `dim * plane` features"
)]
pub(crate) fn relabel(
    engine: &dyn Engine,
    ds: &Dataset,
    labels: &[LabelMap],
    opts: &TrainOptions,
) -> Result<Vec<LabelMap>, TrainError> {
    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let plane = w * h;
    let classes = ds.classes.len();
    let batch = opts.batch.max(1);
    let current: Vec<Vec<u8>> = labels
        .iter()
        .map(|l| l.resize_nearest(opts.width, opts.height).ids)
        .collect();
    // Pass 1: prototypes under the current labels. Pass 2: the update. The outputs are
    // recomputed rather than kept (a dataset's worth of features does not fit in memory).
    let mut sums: Option<PrototypeSum> = None;
    let run = |start: usize, n: usize| -> Result<(Vec<f32>, Vec<f32>, usize), TrainError> {
        let frames: Vec<_> = ds.samples[start..start + n]
            .iter()
            .map(|s| &s.image)
            .collect();
        let o = engine.eval(Images::whole(&frames, &spec), true)?;
        Ok((o.probs, o.feat.unwrap_or_default(), o.dim))
    };
    for start in (0..ds.samples.len()).step_by(batch) {
        let n = batch.min(ds.samples.len() - start);
        let (_, feat, dim) = run(start, n)?;
        let acc = sums.get_or_insert_with(|| PrototypeSum::new(dim, classes));
        for k in 0..n {
            acc.add(
                &feat[k * dim * plane..(k + 1) * dim * plane],
                &current[start + k],
            );
        }
    }
    let protos = sums.map(|s| s.finish()).ok_or(TrainError::NoSamples)?;
    let mut out = Vec::with_capacity(ds.samples.len());
    for start in (0..ds.samples.len()).step_by(batch) {
        let n = batch.min(ds.samples.len() - start);
        let (probs, feat, dim) = run(start, n)?;
        for k in 0..n {
            let mut ids = vec![IGNORE; plane];
            update_labels(
                &probs[k * classes * plane..(k + 1) * classes * plane],
                &feat[k * dim * plane..(k + 1) * dim * plane],
                &protos,
                &opts.rule,
                &mut ids,
            );
            out.push(LabelMap {
                width: opts.width,
                height: opts.height,
                ids,
            });
        }
    }
    Ok(out)
}
