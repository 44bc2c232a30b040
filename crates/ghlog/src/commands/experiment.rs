//! `ghlog experiment`: a study's cells run through ghlog's own commands. Each step is the
//! command line a user would type (`pseudolabel`, `train`, `segment`), parsed by the same
//! parser and run by the same code as that command; `ghlog-experiment` plans, caches and
//! tabulates.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::{CommandFactory, Parser};
use ghlog_experiment::error::StepError;
use ghlog_experiment::results::{Results, RoundValidation};
use ghlog_experiment::run::{Pass, Request, Steps, Trained};
use ghlog_experiment::spec::{self, Options};
use ghlog_experiment::ExperimentError;

use crate::cli::{Cli, Command, ExperimentArgs, ExperimentCommand};
use crate::{Hinted, Outcome};

/// The commands, in this process.
struct InProcess {
    /// `--max-pixels`, for every command the study runs.
    limits: ghlog_mcap::limits::Limits,
}

/// `ghlog COMMAND ARGS` parsed by the command line's own parser (clap's message, without its
/// trailing blank lines, when a cell's arguments are refused).
fn parse(command: &str, args: &[String]) -> Result<Command, StepError> {
    let argv = ["ghlog", command]
        .into_iter()
        .map(String::from)
        .chain(args.iter().cloned());
    Cli::try_parse_from(argv).map(|c| c.command).map_err(|e| {
        let mut text = e.to_string().trim_end().to_string();
        if e.kind() == clap::error::ErrorKind::UnknownArgument {
            text.push_str(&format!(
                "\n`ghlog {command}` takes: {}",
                known_options(command).join(", ")
            ));
        }
        text.into()
    })
}

/// The long options of `ghlog COMMAND` that a study's cell may set (those `ghlog experiment`
/// sets itself left out).
fn known_options(command: &str) -> Vec<String> {
    let own = spec::own_options(command);
    Cli::command()
        .find_subcommand(command)
        .map(|c| {
            c.get_arguments()
                .filter_map(|a| a.get_long())
                .filter(|l| !own.contains(l) && !["help", "keep"].contains(l))
                .map(|l| format!("`{l}`"))
                .collect()
        })
        .unwrap_or_default()
}

/// The command's error with its causes (its hint is for a user typing the command, not for a
/// study's cell).
fn failed(e: Hinted) -> StepError {
    e.error.into()
}

impl Steps for InProcess {
    fn pseudolabel(&mut self, args: &[String]) -> Result<Pass, StepError> {
        let Command::Pseudolabel(a) = parse("pseudolabel", args)? else {
            return Err("not a pseudolabel command".into());
        };
        let outputs = crate::commands::outputs::plan(
            &a.logs,
            a.out.as_deref(),
            a.export.as_deref(),
            "pseudo",
        )
        .map_err(failed)?;
        let (_, reports) = crate::commands::pseudolabel::run_all(&outputs, false, |r| {
            let mut s = crate::commands::pseudolabel::settings(
                &a,
                r.input.clone(),
                r.output.clone(),
                self.limits,
            )?;
            s.export = r.export.clone();
            Ok(s)
        })
        .map_err(failed)?;
        let mut frames = std::collections::BTreeMap::new();
        for r in reports {
            for (topic, n) in r.frames {
                *frames.entry(topic).or_insert(0) += n;
            }
        }
        Ok(Pass {
            frames,
            seconds: 0.0,
        })
    }

    fn segment(&mut self, args: &[String]) -> Result<Pass, StepError> {
        let Command::Segment(a) = parse("segment", args)? else {
            return Err("not a segment command".into());
        };
        let (_, report) = crate::commands::segment::execute_args(a, self.limits).map_err(failed)?;
        Ok(Pass {
            frames: report.map(|r| r.frames).unwrap_or_default(),
            seconds: 0.0,
        })
    }

    fn train(&mut self, args: &[String]) -> Result<Trained, StepError> {
        let Command::Train(a) = parse("train", args)? else {
            return Err("not a train command".into());
        };
        let (_, report) = crate::commands::train::execute(a, self.limits).map_err(failed)?;
        Ok(Trained {
            onnx: report.onnx,
            validation: report
                .rounds
                .iter()
                .filter(|r| r.val_miou.is_some())
                .map(|r| RoundValidation {
                    round: r.round,
                    miou: r.val_miou,
                    iou: r.val_iou.clone(),
                })
                .collect(),
        })
    }

    fn check(&mut self, command: &str, args: &[String]) -> Result<(), StepError> {
        match parse(command, args) {
            Ok(Command::Train(a)) => crate::commands::train::options(&a)
                .map(drop)
                .map_err(|e| e.error.to_string().into()),
            Ok(Command::Pseudolabel(a)) => crate::commands::pseudolabel::settings(
                &a,
                "LOG.mcap".into(),
                "OUT.mcap".into(),
                self.limits,
            )
            .map(drop)
            .map_err(|e| e.error.to_string().into()),
            Ok(_) => Ok(()),
            Err(e) => Err(e),
        }
    }

    fn note(&mut self, line: &str) {
        errln!("experiment: {line}");
    }
}

fn hint(e: ExperimentError) -> Hinted {
    match e {
        ExperimentError::Overlap(_) => Hinted::usage(e),
        ExperimentError::Spec { .. } | ExperimentError::SpecJson { .. } => Hinted::with_hint(
            e,
            "the spec's fields are in `schemas/experiment-spec.schema.json`; `ghlog experiment --help` lists the named studies",
        ),
        ExperimentError::NotAnExperiment(_) => Hinted::usage(e),
        ExperimentError::Merge(_) => Hinted::with_hint(
            e,
            "merge the directories of one study's shards (the same spec, logs, models and options)",
        ),
        other => other.into(),
    }
}

fn selection(start: &Option<String>, end: &Option<String>) -> Vec<String> {
    let mut v = Vec::new();
    if let Some(s) = start {
        v.extend(["--start".to_string(), s.clone()]);
    }
    if let Some(e) = end {
        v.extend(["--end".to_string(), e.clone()]);
    }
    v
}

fn print(results: &Results, json: bool) -> Result<(), Hinted> {
    if json {
        outln!("{}", serde_json::to_string_pretty(results)?);
    } else {
        outln!("{}", ghlog_experiment::table::markdown(results));
    }
    Ok(())
}

pub fn run(args: ExperimentArgs, limits: ghlog_mcap::limits::Limits) -> Result<Outcome, Hinted> {
    if let Some(ExperimentCommand::Merge(m)) = args.command {
        let results = ghlog_experiment::run::merge_dirs(&m.dirs, &m.out).map_err(hint)?;
        print(&results, m.json)?;
        errln!(
            "merged {} cells of study `{}` into `{}` (table.md, table.csv, results.json, chart.png)",
            results.cells.len(),
            results.study,
            m.out.display()
        );
        return Ok(Outcome::Ok);
    }
    let (spec, origin) = match (&args.study, &args.spec) {
        (_, Some(path)) => {
            let text = fs_err::read_to_string(path)?;
            (
                spec::parse(&text, &format!("`{}`", path.display())).map_err(hint)?,
                format!("`{}`", path.display()),
            )
        }
        (Some(name), None) => {
            let text = spec::builtin(name).ok_or_else(|| {
                Hinted::usage(anyhow!(
                    "no study `{name}`: the named studies are {}; or pass `--spec FILE.json`",
                    spec::STUDIES.join(", ")
                ))
            })?;
            (spec::parse(text, name).map_err(hint)?, format!("`{name}`"))
        }
        (None, None) => {
            return Err(Hinted::usage(anyhow!(
                "name a study ({}) or pass `--spec FILE.json`",
                spec::STUDIES.join(", ")
            )))
        }
    };
    let mut train_opts = Options::new();
    for o in &args.train_opts {
        let (k, v) =
            spec::parse_opt(o).map_err(|e| Hinted::usage(anyhow!("`--train-opt {o}`: {e}")))?;
        train_opts.insert(k, v);
    }
    let shard = match (args.cells_shard, args.cell_count) {
        (None, None) => None,
        (i, n) => Some(ghlog_fleet::shard::shard_of(i, n).map_err(|e| {
            Hinted::usage(anyhow!(
                "{}",
                e.to_string()
                    .replace("--shard-count", "--cell-count")
                    .replace("--shard-index", "--cells-shard")
            ))
        })?),
    };
    let random_weights = args.init.is_none() && !train_opts.contains_key("init");
    let mut infer_args = vec!["--threads".to_string(), args.threads.to_string()];
    if let Some(lib) = &args.ort_lib {
        infer_args.extend(["--ort-lib".to_string(), lib.display().to_string()]);
    }
    let req = Request {
        spec,
        origin,
        models: args.models.clone().unwrap_or_default(),
        train: args.train.clone(),
        test: args.test.clone(),
        gt: args.gt.clone().unwrap_or_default(),
        out: args.out.clone().unwrap_or_else(|| PathBuf::from("study")),
        topics: args.topics.clone(),
        train_selection: selection(&args.train_start, &args.train_end),
        test_selection: selection(&args.test_start, &args.test_end),
        quick: args.quick,
        train_opts,
        init: args.init.clone(),
        train_gt: args.train_gt.clone(),
        infer_args,
        train_args: vec!["--threads".to_string(), args.threads.to_string()],
        allow_overlap: args.allow_overlap,
        shard,
        limits,
    };
    // The inputs first: a study that cannot run says so before any note.
    ghlog_experiment::run::check_inputs(&req).map_err(hint)?;
    if random_weights {
        errln!(
            "note: every trained cell starts from random weights: the paper starts the target \
             model from a pretrained segmentation model; `--init WEIGHTS.safetensors` (an \
             ESPNetv2, e.g. the Cityscapes s=2.0 of README.md's source models) starts every cell from it"
        );
    }
    let results = ghlog_experiment::run::run(&req, &mut InProcess { limits }).map_err(hint)?;
    print(&results, args.json)?;
    errln!(
        "study `{}`: {} cells ({} from earlier runs) in {:.0} s; table in `{}`",
        results.study,
        results.cells.len(),
        results.cached.len(),
        results.wall_s,
        req.out.join("table.md").display()
    );
    Ok(if results.allow_overlap && results.overlap_frames > 0 {
        Outcome::Warnings
    } else {
        Outcome::Ok
    })
}
