//! `ghlog train`: the target model, through the companion crate's training loop.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use ghlog_train::data::Augment;
use ghlog_train::proto::UpdateRule;
use ghlog_train::remote::{ErrorKind, Message, Request, TRAINER_EXE};
use ghlog_train::train::{
    Keep, LrSchedule, Progress, Schedule, Targets, TrainJob, TrainOptions, TrainReport,
    UpdateStrategy,
};

use crate::cli::{KeepArg, LrScheduleArg, ScheduleArg, TargetsArg, TrainArgs, UpdateArg};
use crate::{Hinted, Outcome};

/// The job's options from the command line, checked by [`TrainOptions::validate`].
pub(crate) fn options(args: &TrainArgs) -> Result<TrainOptions, Hinted> {
    let (width, height) = (args.input.width, args.input.height);
    let three = |name: &str, v: &Option<Vec<f32>>, default: [f32; 3]| -> Result<[f32; 3], Hinted> {
        match v.as_deref() {
            None => Ok(default),
            Some([a, b, c]) => Ok([*a, *b, *c]),
            Some(other) => Err(Hinted::usage(anyhow!(
                "`--{name}` needs three numbers R,G,B, got {other:?}"
            ))),
        }
    };
    if args.keep == KeepArg::Best && args.val.is_none() {
        return Err(Hinted::usage(anyhow!(
            "`--keep best` compares the rounds by their validation mIoU: give the hand labels with `--val`"
        )));
    }
    let schedule = match args.schedule {
        ScheduleArg::Recipe => Schedule::Recipe,
        ScheduleArg::Paper => Schedule::Paper,
    }
    .settings();
    let defaults = TrainOptions::default();
    let mean = three("mean", &args.mean, defaults.mean)?;
    let std = three("std", &args.std, defaults.std)?;
    let options = TrainOptions {
        scale: args.scale,
        width,
        height,
        init: args.init.clone(),
        rounds: args.rounds.unwrap_or(schedule.rounds),
        epochs: args.epochs.unwrap_or(schedule.epochs),
        batch: args.batch,
        lr: args.lr,
        lr_schedule: match args.lr_schedule {
            None => schedule.lr_schedule,
            Some(LrScheduleArg::Fixed) => LrSchedule::Fixed,
            Some(LrScheduleArg::Cosine) => LrSchedule::Cosine,
        },
        seed: args.seed,
        update: match args.update {
            // `--update-after N` alone asks for the update after round N.
            None if args.update_after.is_some() => UpdateStrategy::Once,
            None => schedule.update,
            Some(UpdateArg::Initial) => UpdateStrategy::Initial,
            Some(UpdateArg::Once) => UpdateStrategy::Once,
            Some(UpdateArg::EveryRound) => UpdateStrategy::EveryRound,
        },
        update_after: args.update_after.unwrap_or(schedule.update_after),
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
        keep: match args.keep {
            KeepArg::Last => Keep::Last,
            KeepArg::Best => Keep::Best,
        },
        targets: match args.targets {
            TargetsArg::Hard => Targets::Hard,
            TargetsArg::Soft => Targets::Soft,
        },
    };
    options.validate().map_err(Hinted::usage)?;
    Ok(options)
}

/// What `ghlog train` notes when it starts from random weights (a choice, not a fault: a note
/// once the inputs are read, not a warning).
const RANDOM_INIT_NOTE: &str = "training from random weights: the paper starts the target \
     model from a pretrained segmentation model, and from random weights a short run stays far \
     below its pseudo-labels; pass `--init WEIGHTS.safetensors`, an ESPNetv2 of the same `--scale` \
     (for instance the Cityscapes ESPNetv2 s=2.0 of README.md's source models), to start from it";

/// A fraction as a percentage with one decimal (`-` when there is none).
fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{:.1}%", 100.0 * x))
}

fn duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// Runs the job in the libtorch trainer process, passing its progress to `on_progress`.
fn train_in_trainer(
    job: &TrainJob,
    args: &TrainArgs,
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport, Hinted> {
    let exe = std::env::current_exe()
        .map_err(|e| anyhow!("cannot find ghlog's own executable: {e}"))?
        .with_file_name(TRAINER_EXE);
    if !exe.is_file() {
        return Err(Hinted::with_hint(
            anyhow!(
                "the libtorch trainer `{}` is not installed beside ghlog",
                exe.display()
            ),
            "`bash scripts/setup.sh` installs libtorch and builds it",
        ));
    }
    let request = Request {
        job: job.clone(),
        resume: args.resume,
        device: args.device,
        threads: args.threads,
    };
    let mut child = Command::new(&exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| anyhow!("cannot start `{}`: {e}", exe.display()))?;
    // The request line; stdin then stays open until the trainer is done (its end stops it).
    let mut stdin = child.stdin.take();
    if let Some(pipe) = stdin.as_mut() {
        let text = serde_json::to_string(&request)? + "\n";
        pipe.write_all(text.as_bytes())
            .and_then(|()| pipe.flush())
            .map_err(|e| anyhow!("`{}`: cannot send the job: {e}", exe.display()))?;
    }
    let mut outcome: Option<Result<TrainReport, Hinted>> = None;
    if let Some(stdout) = child.stdout.take() {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            match serde_json::from_str::<Message>(&line) {
                Ok(Message::Progress(p)) => on_progress(&p),
                Ok(Message::Done(report)) => outcome = Some(Ok(report)),
                Ok(Message::Error { message, kind }) => {
                    let e = anyhow!("{message}");
                    outcome = Some(Err(match kind {
                        ErrorKind::RunExists | ErrorKind::ResumeMismatch => {
                            Hinted::with_hint(e, RESUME_HINT)
                        }
                        ErrorKind::Request | ErrorKind::Other => e.into(),
                    }));
                }
                Err(e) => {
                    errln!("warning: unreadable line from the trainer ({e}): {line}");
                }
            }
        }
    }
    let status = child.wait();
    drop(stdin);
    let status = status.map_err(|e| anyhow!("`{}`: {e}", exe.display()))?;
    outcome.unwrap_or_else(|| {
        Err(anyhow!(
            "the libtorch trainer `{}` stopped without a result ({status})",
            exe.display()
        )
        .into())
    })
}

const RESUME_HINT: &str = "`ghlog train ... --resume` continues after the last complete epoch";

pub fn run(args: TrainArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    train(args, true, limits).map(|(o, _)| o)
}

/// [`run`], also giving the report: how `ghlog experiment` trains its cells (the study notes
/// random weights once for all of them).
pub fn execute(
    args: TrainArgs,
    limits: ghlog_mcap::limits::Limits,
) -> Result<(Outcome, TrainReport), Hinted> {
    train(args, false, limits)
}

/// The run, noting a start from random weights when `note_random` (once its inputs are read).
fn train(
    args: TrainArgs,
    note_random: bool,
    limits: ghlog_mcap::limits::Limits,
) -> Result<(Outcome, TrainReport), Hinted> {
    let options = options(&args)?;
    let job = TrainJob {
        data: args.data.clone(),
        classes: args.classes.clone(),
        val: args.val.clone(),
        val_frames: args.val_frames.clone(),
        labels: args.labels.clone(),
        out: args.out.clone(),
        options,
        selection: crate::commands::selection(&args.select),
        limits,
    };
    let total = job.options.rounds * job.options.epochs;
    const STEP_EVERY: Duration = Duration::from_secs(10);
    let mut last_step = Instant::now();
    let mut on_progress = |p: &Progress| match p {
        Progress::Built {
            init,
            parameters,
            hand_labelled,
            samples,
            engine,
        } => {
            errln!(
                "ESPNetv2 s={} with the auxiliary branch: {parameters} parameters; {samples} training frames at {}x{}; {engine} on {}",
                job.options.scale, job.options.width, job.options.height, args.device
            );
            if job.labels.is_some() {
                errln!(
                    "  {hand_labelled} of them with hand labels in place of their pseudo-labels"
                );
            }
            if note_random && init.is_none() && !args.resume {
                errln!("note: {RANDOM_INIT_NOTE}");
            }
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
            round,
            before * 100.0,
            coverage * 100.0
        ),
        Progress::Step {
            round,
            epoch,
            step,
            steps,
            images,
            seconds,
            loss,
        } => {
            // At most every 10 s (every step with --verbose), and never for the last step (the
            // epoch line follows).
            let due = crate::progress::verbose() || last_step.elapsed() >= STEP_EVERY;
            if *step < *steps && due && !crate::progress::quiet() {
                last_step = Instant::now();
                let rate = *images as f64 / seconds.max(1e-9);
                let eta = seconds / *step as f64 * (*steps - *step) as f64;
                errln!(
                    "round {}/{} epoch {}/{}: step {step}/{steps}, loss {loss:.4}, {rate:.2} images/s, epoch ends in {}",
                    round,
                    job.options.rounds,
                    epoch,
                    job.options.epochs,
                    duration(eta)
                );
            }
        }
        Progress::Epoch(e) => {
            errln!(
                "round {}/{} epoch {}/{}: loss {:.4}, {:.2} images/s ({:.0}% in forward/backward)",
                e.round,
                job.options.rounds,
                e.epoch,
                job.options.epochs,
                e.loss,
                e.images as f64 / e.seconds.max(1e-9),
                100.0 * (e.forward_seconds + e.backward_seconds) / e.seconds.max(1e-9)
            );
            if crate::progress::verbose() {
                errln!(
                    "  {:.2} s: forward {:.2}, loss {:.2}, backward {:.2}, optimizer {:.2}, waiting for batches {:.2}, checkpoint {:.2} (the loader made the batches in {:.2} s beside the step)",
                    e.seconds,
                    e.forward_seconds,
                    e.loss_seconds,
                    e.backward_seconds,
                    e.step_seconds,
                    e.data_seconds,
                    e.checkpoint_seconds,
                    e.loader_seconds
                );
            }
        }
        Progress::Round(r) => {
            if r.val_miou.is_some() {
                errln!(
                    "round {}: validation mIoU {} ({})",
                    r.round,
                    pct(r.val_miou),
                    r.val_iou
                        .iter()
                        .map(|(c, v)| format!("{c} {}", pct(*v)))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
        }
    };
    let report = train_in_trainer(&job, &args, &mut on_progress)?;
    if let Some(k) = &report.kept {
        errln!(
            "kept round {} of {}: {}",
            k.round,
            job.options.rounds,
            k.reason
        );
    }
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
    let outcome = if report.warnings.is_empty() {
        Outcome::Ok
    } else {
        Outcome::Warnings
    };
    Ok((outcome, report))
}
