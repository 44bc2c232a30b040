//! `ghlog train`: the target model, through the companion crate's training loop.

use anyhow::anyhow;
use ghlog_train::data::Augment;
use ghlog_train::proto::UpdateRule;
use ghlog_train::train::{
    train, Progress, TrainDevice, TrainError, TrainJob, TrainOptions, UpdateStrategy,
};

use crate::cli::{TrainArgs, UpdateArg};
use crate::commands::model::parse_size;
use crate::{Hinted, Outcome};

fn options(args: &TrainArgs) -> Result<TrainOptions, Hinted> {
    let (width, height) = parse_size(&args.input).ok_or_else(|| {
        Hinted::usage(anyhow!(
            "`--input {}` is not a size `WxH` (e.g. `480x256`)",
            args.input
        ))
    })?;
    for (name, v) in [("--confidence", args.confidence), ("--alpha", args.alpha)] {
        if !(0.0..1.0).contains(&v) {
            return Err(Hinted::usage(anyhow!("`{name} {v}` must be within 0..1")));
        }
    }
    if args.tau <= 0.0 || !args.tau.is_finite() {
        return Err(Hinted::usage(anyhow!(
            "`--tau {}` must be positive",
            args.tau
        )));
    }
    if args.zoom_max < 1.0 {
        return Err(Hinted::usage(anyhow!(
            "`--zoom-max {}` must be at least 1",
            args.zoom_max
        )));
    }
    let three = |name: &str, v: &Option<Vec<f32>>, default: [f32; 3]| -> Result<[f32; 3], Hinted> {
        match v.as_deref() {
            None => Ok(default),
            Some([a, b, c]) if [a, b, c].iter().all(|x| x.is_finite()) => Ok([*a, *b, *c]),
            Some(other) => Err(Hinted::usage(anyhow!(
                "`--{name}` needs three numbers R,G,B, got {other:?}"
            ))),
        }
    };
    let defaults = TrainOptions::default();
    let mean = three("mean", &args.mean, defaults.mean)?;
    let std = three("std", &args.std, defaults.std)?;
    if std.iter().any(|x| *x <= 0.0) {
        return Err(Hinted::usage(anyhow!("`--std` values must be positive")));
    }
    if !(args.lr > 0.0 && args.lr.is_finite()) {
        return Err(Hinted::usage(anyhow!(
            "`--lr {}` must be positive",
            args.lr
        )));
    }
    Ok(TrainOptions {
        scale: args.scale,
        width: width as u32,
        height: height as u32,
        init: args.init.clone(),
        rounds: args.rounds,
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        seed: args.seed,
        update: match args.update {
            UpdateArg::Initial => UpdateStrategy::Initial,
            UpdateArg::Once => UpdateStrategy::Once,
            UpdateArg::EveryRound => UpdateStrategy::EveryRound,
        },
        update_after: args.update_after,
        loss_weighting: !args.no_loss_weighting,
        rule: UpdateRule {
            denoise: !args.no_denoising,
            tau: args.tau,
            alpha: args.alpha,
            confidence: (!args.no_confidence).then_some(args.confidence),
        },
        augment: Augment {
            flip: !args.no_flip,
            zoom_max: args.zoom_max,
        },
        mean,
        std,
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.1}"))
}

fn device(s: &str) -> Result<TrainDevice, Hinted> {
    match s {
        "cpu" => Ok(TrainDevice::Cpu),
        "wgpu" => Ok(TrainDevice::Wgpu),
        other => Err(Hinted::usage(anyhow!(
            "`--device {other}`: expected `cpu` or `wgpu`"
        ))),
    }
}

pub fn run(args: TrainArgs) -> Result<Outcome, Hinted> {
    let options = options(&args)?;
    let on = device(&args.device)?;
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global()
            .map_err(|e| anyhow!("--threads {}: {e}", args.threads))?;
    }
    let job = TrainJob {
        data: args.data.clone(),
        classes: args.classes.clone(),
        val: args.val.clone(),
        val_frames: args.val_frames.clone(),
        out: args.out.clone(),
        options,
    };
    let total = job.options.rounds * job.options.epochs;
    let mut on_progress = |p: &Progress| match p {
        Progress::Built {
            init,
            parameters,
            samples,
        } => {
            errln!(
                "ESPNetv2 s={} with the auxiliary branch: {parameters} parameters; {samples} training frames at {}x{}",
                job.options.scale, job.options.width, job.options.height
            );
            if let Some(r) = init {
                errln!(
                    "  from `{}`: {} tensors loaded, {} fresh (classifiers and layers of another shape), {} unused",
                    job.options.init.as_ref().map(|p| p.display().to_string()).unwrap_or_default(),
                    r.loaded,
                    r.fresh.len(),
                    r.unused.len()
                );
            }
        }
        Progress::Resumed { epochs_done } => {
            errln!("resuming after epoch {epochs_done} of {total}");
        }
        Progress::LabelsUpdated {
            round,
            coverage,
            before,
        } => errln!(
            "round {}: pseudo-labels updated, coverage {:.1}% -> {:.1}%",
            round + 1,
            before * 100.0,
            coverage * 100.0
        ),
        Progress::Epoch(e) => errln!(
            "round {}/{} epoch {}/{}: loss {:.4}, {:.2} images/s ({:.0}% in forward/backward)",
            e.round + 1,
            job.options.rounds,
            e.epoch + 1,
            job.options.epochs,
            e.loss,
            e.images as f64 / e.seconds.max(1e-9),
            100.0 * (e.forward_seconds + e.backward_seconds) / e.seconds.max(1e-9)
        ),
        Progress::Round(r) => {
            if r.val_miou.is_some() {
                errln!(
                    "round {}: validation mIoU {} (per class {})",
                    r.round + 1,
                    pct(r.val_miou),
                    r.val_iou
                        .iter()
                        .map(|v| pct(*v))
                        .collect::<Vec<_>>()
                        .join(" / ")
                );
            }
        }
    };
    let report = train(&job, args.resume, on, &mut on_progress).map_err(|e| match e {
        TrainError::RunExists(_) | TrainError::ResumeMismatch { .. } => Hinted::with_hint(
            e,
            "`ghlog train ... --resume` continues after the last complete epoch",
        ),
        other => other.into(),
    })?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    }
    errln!(
        "wrote `{}` (models config `{}`); run it with `ghlog segment LOG --model {}`",
        report.onnx.display(),
        report.models_config.display(),
        report.onnx.display()
    );
    for w in &report.warnings {
        errln!("warning: {w}");
    }
    Ok(if report.warnings.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    })
}
