//! Target-model training (paper stage 3, Algorithm 1): ESPNetv2 with the auxiliary branch,
//! trained on frames and pseudo-labels for rounds of epochs with the paper's loss (the engine's),
//! the pseudo-labels updated by [`crate::proto`] between rounds, a checkpoint after every
//! epoch, validation IoU per round through `ghlog-score`, and an ONNX export at the end.
//!
//! Layout of the output directory:
//!
//! - `checkpoint.json`: the job, the epochs done, the current label set and the history; the
//!   file a resumed run starts from. It is replaced (temp file and rename) only after the
//!   files it names are complete, so a run killed at any moment resumes from the last epoch.
//! - `checkpoints/epoch-NNNN.{model,optim}.safetensors`: weights (under EdgeNets' key names)
//!   and Adam state.
//! - `labels/round-RR/<sample>.png`: updated pseudo-labels (at the input size).
//! - `val/round-RR/<log_time_ns>.png`: validation predictions, scored by `ghlog-score`.
//! - `target.onnx` (with ghlog's models config in its metadata), `target.models.json`,
//!   `target.safetensors` (the `state_dict` under EdgeNets' key names, which PyTorch's
//!   `load_state_dict` and `ghlog model import` read) and `train.json` (the report) when
//!   training ends.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ghlog_infer::config::{InputSpec, ModelsConfig, SourceConfig};
use ghlog_nets::espnetv2;
use ghlog_nets::weights::{safetensors_bytes, LoadReport, Weights};
use ghlog_nets::{Arch, Network};

use crate::data;
use crate::engine::{MakeEngine, Start};
use crate::write_atomic;
use ghlog_labels::LabelMap;

pub use crate::device::TrainDevice;
pub use crate::error::TrainError;
pub use crate::options::{Keep, LrSchedule, Targets, TrainJob, TrainOptions, UpdateStrategy};
pub use crate::report::{EpochRecord, KeptRound, Progress, RoundRecord, TrainReport};
pub use crate::schedule::{Schedule, ScheduleSettings};

use crate::checkpoint::{
    load_labels, round_dir, save_png_atomic, write_json_atomic, BestRound, Checkpoint,
};
use crate::epoch::run_epoch;
use crate::error::{ck_err, ck_file};
use crate::relabel::{coverage, relabel};
use crate::validation::{validate, validation};

/// The `checkpoint.json` layout this version writes and resumes (2: rounds and epochs numbered
/// from 1, validation IoU as fractions by class name).
const CHECKPOINT_VERSION: u64 = 2;

/// Which round to export: the last, or with `keep: best` the best one (`best`), saying why.
fn kept_round(keep: Keep, rounds: &[RoundRecord], best: Option<&BestRound>) -> KeptRound {
    let last = rounds.last();
    let last_round = last.map_or(0, |r| r.round);
    let last_miou = last.and_then(|r| r.val_miou);
    match (keep, best) {
        (Keep::Best, Some(b)) if b.round != last_round => KeptRound {
            round: b.round,
            val_miou: Some(b.miou),
            reason: format!(
                "best validation mIoU ({:.1}% in round {}; the last round, {last_round}, scored {})",
                100.0 * b.miou,
                b.round,
                last_miou.map_or_else(|| "nothing".into(), |m| format!("{:.1}%", 100.0 * m))
            ),
        },
        (Keep::Best, Some(b)) => KeptRound {
            round: b.round,
            val_miou: Some(b.miou),
            reason: format!(
                "best validation mIoU ({:.1}%), which the last round scored",
                100.0 * b.miou
            ),
        },
        (Keep::Best, None) => KeptRound {
            round: last_round,
            val_miou: last_miou,
            reason: "last round: no round had a validation mIoU to compare".into(),
        },
        (Keep::Last, _) => KeptRound {
            round: last_round,
            val_miou: last_miou,
            reason: "last round (`--keep last`, the paper's)".into(),
        },
    }
}

pub use ghlog_infer::embedded::MODELS_CONFIG_KEY;

/// The fresh layers when starting from pretrained weights: the two classifiers.
pub const CLASSIFIER_PREFIXES: [&str; 2] =
    ["bu_dec_l4.merge_layer.3.", "aux_decoder.merge_layer.3."];

/// The key prefix of the encoder's tensors, which `--init` must fill.
const ENCODER_PREFIX: &str = "base_net.";

/// The ESPNetv2 scale whose encoder `w` fills, if one does.
fn fitting_scale(w: &Weights, classes: usize) -> Option<f32> {
    espnetv2::SCALES.into_iter().find(|&scale| {
        Arch::EspNetV2 { scale, aux: true }
            .params(classes)
            .is_ok_and(|params| w.mismatched(&params, ENCODER_PREFIX) == 0)
    })
}

/// The network's starting `state_dict`: EdgeNets' fresh draws under the seed, with the
/// pretrained tensors of `init` (all but the classifiers) over them.
pub fn initial_state(
    opts: &TrainOptions,
    classes: usize,
) -> Result<(Start, Option<LoadReport>), TrainError> {
    let arch = Arch::EspNetV2 {
        scale: opts.scale,
        aux: true,
    };
    let params = arch.params(classes)?;
    let (weights, report) = match &opts.init {
        Some(p) => {
            let w = Weights::open(p)?;
            let (t, r) = w.partial(&params, &CLASSIFIER_PREFIXES, opts.seed);
            let encoder_fresh: Vec<&(String, String)> = r
                .fresh
                .iter()
                .filter(|(k, _)| k.starts_with(ENCODER_PREFIX))
                .collect();
            if let Some((key, why)) = encoder_fresh.first() {
                return Err(TrainError::InitMismatch {
                    path: p.to_path_buf(),
                    scale: opts.scale,
                    missing: encoder_fresh.len(),
                    first_key: key.clone(),
                    first_why: why.clone(),
                    fits: fitting_scale(&w, classes),
                });
            }
            (t, Some(r))
        }
        None => (
            Network::fresh(arch, classes, opts.seed)?.into_tensors(),
            None,
        ),
    };
    let start = Start {
        config: espnetv2::Config::new(opts.scale, true, classes),
        weights,
        lr: opts.lr,
    };
    Ok((start, report))
}

/// The models config of a trained model: one source whose classes are the target classes.
pub fn models_config(classes: &[String], model_file: &str, input: InputSpec) -> ModelsConfig {
    ModelsConfig {
        target_classes: classes.to_vec(),
        sources: vec![SourceConfig {
            name: "target".into(),
            model: PathBuf::from(model_file),
            preset: None,
            input,
            classes: classes.to_vec(),
            to_target: classes.iter().map(|c| (c.clone(), c.clone())).collect(),
            output: Some("logits".into()),
            aux_output: Some("aux".into()),
        }],
    }
}

/// Refuses `--targets soft` where a frame not hand-labelled has no soft targets for the
/// dataset's classes at its label's size.
fn check_soft_targets(
    ds: &data::Dataset,
    hand: &[usize],
    data: &[PathBuf],
) -> Result<(), TrainError> {
    let classes = ds.classes.len();
    let fits = |s: &crate::data::Sample| {
        s.soft.as_ref().is_some_and(|t| {
            t.classes == classes && (t.width, t.height) == (s.label.width, s.label.height)
        })
    };
    let missing = ds
        .samples
        .iter()
        .enumerate()
        .find(|(i, s)| !hand.contains(i) && !fits(s));
    match missing {
        Some((_, s)) => Err(TrainError::NoSoftTargets {
            data: data.to_vec(),
            log_time_ns: s.log_time_ns,
            classes,
        }),
        None => Ok(()),
    }
}

/// Runs (or, with `resume`, continues) a training job on the engine `make` builds, reporting
/// progress to `progress`.
pub fn train_with(
    job: &TrainJob,
    resume: bool,
    make: &mut MakeEngine,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport, TrainError> {
    // A run that fails before its first checkpoint leaves no output directory it made (a
    // later command would read it as an empty run); one with a checkpoint stays for
    // `--resume`.
    let made = !job.out.exists();
    let result = run_job(job, resume, make, progress);
    if result.is_err() && made && !job.out.join("checkpoint.json").exists() {
        let _ = fs_err::remove_dir_all(&job.out);
    }
    result
}

#[allow(
    clippy::indexing_slicing,
    reason = "`hand` holds positions in `ds.samples`, and `relabel` gives one label grid per sample"
)]
fn run_job(
    job: &TrainJob,
    resume: bool,
    make: &mut MakeEngine,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport, TrainError> {
    let opts = &job.options;
    opts.validate()?;
    if opts.keep == Keep::Best && job.val.is_none() {
        return Err(TrainError::KeepBestWithoutVal);
    }
    let out = &job.out;
    let ck_path = out.join("checkpoint.json");
    let previous: Option<Checkpoint> = if ck_path.exists() {
        if !resume {
            return Err(TrainError::RunExists(out.to_path_buf()));
        }
        let text = fs_err::read_to_string(&ck_path).map_err(|e| ck_file(&ck_path, "read", e))?;
        let version = serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .and_then(|v| v.get("version")?.as_u64());
        if version != Some(CHECKPOINT_VERSION) {
            return Err(ck_err(
                &ck_path,
                format!(
                    "checkpoint version {}, but this ghlog reads version {CHECKPOINT_VERSION} (rounds numbered from 1, IoU as fractions); train into a new directory",
                    version.map_or_else(|| "unknown".to_string(), |v| v.to_string())
                ),
            ));
        }
        let ck: Checkpoint =
            serde_json::from_str(&text).map_err(|e| ck_file(&ck_path, "parse", e))?;
        if ck.job != *job {
            let was = serde_json::to_string(&ck.job).unwrap_or_default();
            let now = serde_json::to_string(job).unwrap_or_default();
            return Err(TrainError::ResumeMismatch { was, now });
        }
        Some(ck)
    } else {
        None
    };
    let mut ds = data::load_all(
        &job.data,
        job.classes.as_deref(),
        &job.selection,
        job.limits,
    )?;
    let hand = match &job.labels {
        Some(dir) => data::override_labels(&mut ds, dir, job.limits)?,
        None => Vec::new(),
    };
    let classes = ds.classes.clone();
    if opts.targets == Targets::Soft {
        check_soft_targets(&ds, &hand, &job.data)?;
    }
    let val = validation(job, &ds)?;
    if let (Some(v), Some(labels)) = (&val, &job.labels) {
        let trained: Vec<u64> = hand.iter().map(|&i| ds.samples[i].log_time_ns).collect();
        if let Some(t) = v.times().find(|t| trained.contains(t)) {
            return Err(TrainError::ValidatesOnTraining {
                labels: labels.clone(),
                log_time_ns: t,
            });
        }
    }
    for d in ["checkpoints", "labels", "val"] {
        fs_err::create_dir_all(out.join(d)).map_err(|e| ck_file(&out.join(d), "create", e))?;
    }

    let (start, init_report) = initial_state(opts, classes.len())?;
    let mut engine = make(start)?;
    let mut ck = Checkpoint {
        version: CHECKPOINT_VERSION as u32,
        job: job.clone(),
        engine: Some(engine.name().to_string()),
        epochs_done: 0,
        model: None,
        optim: None,
        labels_round: None,
        history: Vec::new(),
        rounds: Vec::new(),
        best: None,
    };
    progress(&Progress::Built {
        init: init_report,
        parameters: engine.parameters(),
        hand_labelled: hand.len(),
        samples: ds.samples.len(),
        engine: engine.name().to_string(),
    });
    let mut labels: Vec<LabelMap> = ds.samples.iter().map(|s| s.label.clone()).collect();
    if let Some(prev) = previous {
        let was = prev.engine.as_deref().unwrap_or("burn");
        if was != engine.name() {
            return Err(TrainError::OtherEngine {
                was: was.to_string(),
            });
        }
        if let (Some(m), Some(o)) = (&prev.model, &prev.optim) {
            engine.load(&out.join(m), &out.join(o))?;
        }
        if let Some(r) = prev.labels_round {
            labels = load_labels(out, r, &ds, opts)?;
        }
        ck = prev;
        ck.engine = Some(engine.name().to_string());
        progress(&Progress::Resumed {
            epochs_done: ck.epochs_done,
        });
    }

    let spec = opts.input();
    let (w, h) = (opts.width as usize, opts.height as usize);
    let total = opts.rounds * opts.epochs;
    for e in ck.epochs_done..total {
        let (round, epoch) = (e / opts.epochs, e % opts.epochs);
        if epoch == 0 && opts.updates_before(round) && ck.labels_round != Some(round) {
            let before = coverage(&labels);
            let mut updated = relabel(engine.as_ref(), &ds, &labels, opts)?;
            // Hand labels are not the model's to change.
            for &i in &hand {
                updated[i] = ds.samples[i]
                    .label
                    .resize_nearest(updated[i].width, updated[i].height);
            }
            let dir = round_dir(out, "labels", round);
            fs_err::create_dir_all(&dir).map_err(|e| ck_file(&dir, "create", e))?;
            for (s, l) in ds.samples.iter().zip(&updated) {
                save_png_atomic(&dir.join(format!("{}.png", s.name)), l)?;
            }
            labels = updated;
            ck.labels_round = Some(round);
            write_json_atomic(&ck_path, &ck)?;
            progress(&Progress::LabelsUpdated {
                round: round + 1,
                coverage: coverage(&labels),
                before,
            });
        }
        // One epoch: its record, then the validation and the checkpoint.
        let started = Instant::now();
        // Soft targets are the sources': labels the model updated are its own classes.
        let soft = opts.targets == Targets::Soft && ck.labels_round.is_none();
        let mut record = run_epoch(engine.as_mut(), &ds, &labels, opts, soft, e, progress)?;
        let trained = Instant::now();
        let round_record = if epoch + 1 == opts.epochs {
            let metrics = match &val {
                Some(v) => Some(validate(
                    engine.as_ref(),
                    v,
                    opts,
                    &classes,
                    &round_dir(out, "val", round),
                )?),
                None => None,
            };
            let r = RoundRecord {
                round: round + 1,
                label_coverage: coverage(&labels),
                val_miou: metrics.as_ref().and_then(|m| m.miou),
                val_iou: metrics
                    .map(|m| classes.iter().cloned().zip(m.iou).collect())
                    .unwrap_or_default(),
            };
            ck.rounds.push(r.clone());
            Some(r)
        } else {
            None
        };
        // The checkpoint: weights and optimizer state under new names, then the pointer.
        let stem = format!("checkpoints/epoch-{:04}", e + 1);
        let ext = "safetensors";
        let (m_rel, o_rel) = (format!("{stem}.model.{ext}"), format!("{stem}.optim.{ext}"));
        engine.save(&out.join(&m_rel), &out.join(&o_rel))?;
        let old = (ck.model.take(), ck.optim.take());
        ck.model = Some(m_rel);
        ck.optim = Some(o_rel);
        ck.epochs_done = e + 1;
        // `keep: best`: a round at least as good as the best so far saves its weights apart
        // (the epoch checkpoints are replaced), the later round winning a tie.
        let mut replaced_best = None;
        if let Some(miou) = round_record.as_ref().and_then(|r| r.val_miou) {
            let better = ck.best.as_ref().is_none_or(|b| miou >= b.miou);
            if opts.keep == Keep::Best && better {
                let stem = format!("checkpoints/best-round-{:02}", round + 1);
                let best = BestRound {
                    round: round + 1,
                    miou,
                    model: format!("{stem}.model.{ext}"),
                    optim: format!("{stem}.optim.{ext}"),
                };
                engine.save(&out.join(&best.model), &out.join(&best.optim))?;
                replaced_best = ck.best.replace(best);
            }
        }
        record.checkpoint_seconds = trained.elapsed().as_secs_f64();
        record.seconds = started.elapsed().as_secs_f64();
        ck.history.push(record.clone());
        write_json_atomic(&ck_path, &ck)?;
        let replaced = replaced_best.map(|b| (b.model, b.optim)).unzip();
        for f in [old.0, old.1, replaced.0, replaced.1].into_iter().flatten() {
            let _ = fs_err::remove_file(out.join(f));
        }
        progress(&Progress::Epoch(record));
        if let Some(r) = round_record {
            progress(&Progress::Round(r));
        }
    }
    let kept = kept_round(opts.keep, &ck.rounds, ck.best.as_ref());
    if let Some(b) = ck
        .best
        .as_ref()
        .filter(|b| Some(b.round) != ck.rounds.last().map(|r| r.round))
    {
        engine.load(&out.join(&b.model), &out.join(&b.optim))?;
    }
    // Export: the kept network (eval mode) with its models config in the metadata.
    let onnx_path = out.join("target.onnx");
    let cfg = models_config(&classes, "target.onnx", spec.clone());
    let cfg_text =
        serde_json::to_string_pretty(&cfg).map_err(|e| ck_file(&onnx_path, "write", e))?;
    // The job without its output directory: the same training gives the same bytes anywhere.
    let mut provenance = job.clone();
    provenance.out = PathBuf::new();
    let provenance =
        serde_json::to_string(&provenance).map_err(|e| ck_file(&onnx_path, "write", e))?;
    let sd = engine.state_dict()?;
    let arch = Arch::EspNetV2 {
        scale: opts.scale,
        aux: true,
    };
    let weights = Weights::from_tensors(Path::new("the trained weights"), sd);
    let net = Network::from_weights(arch, classes.len(), weights)?;
    let metadata = [
        (MODELS_CONFIG_KEY, cfg_text.as_str()),
        ("ghlog.train", provenance.as_str()),
    ];
    write_atomic(&onnx_path, &net.onnx(w, h, &metadata)?.0)?;
    write_atomic(
        &out.join("target.safetensors"),
        &safetensors_bytes(net.tensors())?,
    )?;
    let cfg_path = out.join("target.models.json");
    write_atomic(&cfg_path, (cfg_text + "\n").as_bytes())?;
    let report = TrainReport {
        onnx: onnx_path,
        models_config: cfg_path,
        history: ck.history.clone(),
        rounds: ck.rounds.clone(),
        classes,
        warnings: ds.warnings.clone(),
        kept: Some(kept),
    };
    write_json_atomic(&out.join("train.json"), &report)?;
    Ok(report)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    #[test]
    fn keep_best_picks_the_best_round_and_says_why() {
        let round = |round, m: f64| RoundRecord {
            round,
            label_coverage: 1.0,
            val_miou: Some(m),
            val_iou: BTreeMap::new(),
        };
        let rounds = [round(1, 0.5), round(2, 0.7), round(3, 0.6)];
        let best = BestRound {
            round: 2,
            miou: 0.7,
            model: String::new(),
            optim: String::new(),
        };
        let k = kept_round(Keep::Best, &rounds, Some(&best));
        assert_eq!((k.round, k.val_miou), (2, Some(0.7)));
        assert!(
            k.reason.contains("70.0% in round 2") && k.reason.contains("60.0%"),
            "{}",
            k.reason
        );
        let k = kept_round(Keep::Last, &rounds, None);
        assert_eq!((k.round, k.val_miou), (3, Some(0.6)));
        assert!(k.reason.starts_with("last round"), "{}", k.reason);
        let k = kept_round(Keep::Best, &rounds, None);
        assert_eq!(k.round, 3);
    }

    #[test]
    fn update_strategies_follow_the_paper() {
        let at = |update, after| {
            let o = TrainOptions {
                update,
                update_after: after,
                ..TrainOptions::default()
            };
            (0..10).filter(|&r| o.updates_before(r)).collect::<Vec<_>>()
        };
        // Once after three rounds (15 epochs), every round after the first three, or never.
        assert_eq!(at(UpdateStrategy::Once, 3), vec![3]);
        assert_eq!(
            at(UpdateStrategy::EveryRound, 3),
            (3..10).collect::<Vec<_>>()
        );
        assert_eq!(at(UpdateStrategy::Initial, 3), Vec::<usize>::new());
        // Round 0 always trains on the initial labels.
        assert_eq!(
            at(UpdateStrategy::EveryRound, 0),
            (1..10).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_trained_models_config_is_an_identity_mapping() {
        let classes: Vec<String> = ["plant", "artificial_object", "ground"]
            .map(String::from)
            .to_vec();
        let cfg = models_config(&classes, "target.onnx", TrainOptions::default().input());
        let dir = std::env::temp_dir();
        // validate() checks the model file; write a stub that starts like an ONNX ModelProto.
        let stub = dir.join(format!("ghlog-cfg-{}.onnx", std::process::id()));
        std::fs::write(&stub, [0x08, 0x08, 0x12, 0x00]).unwrap();
        let mut cfg2 = cfg.clone();
        cfg2.sources[0].model = stub.clone();
        let sources = cfg2.validate(&dir);
        std::fs::remove_file(&stub).unwrap();
        let sources = sources.unwrap();
        assert_eq!(sources.len(), 1);
        assert_eq!(sources[0].to_target, vec![0, 1, 2]);
        assert_eq!(sources[0].input.width, 480);
    }
}
