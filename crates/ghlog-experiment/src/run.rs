//! Running a study: one inference pass of every source over every log (predictions kept),
//! then per cell its pseudo-labels (fused again from the kept predictions, or a pseudolabel
//! run where the cell's setting needs the models' probabilities), training, segmenting the test
//! logs and scoring against their hand labels. The commands are ghlog's own, run through
//! [`Steps`] (the binary runs them as `ghlog pseudolabel`, `ghlog train` and `ghlog segment`
//! would); each step is keyed by the digest of what it depends on, so a rerun skips what is
//! done, resumes a killed training, and reruns only what a changed setting touches.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use ghlog_fuse::Fusion;
use ghlog_infer::config::ModelsConfig;
use ghlog_labels::topic::label_base;
use ghlog_output::digest::{sha256_file, sha256_hex};
use ghlog_score::confusion::ConfusionMatrix;
use ghlog_score::job::{FrameSource, ScoreSettings};
use serde::{Deserialize, Serialize};

use crate::error::{ExperimentError, StepError};
use crate::labels::{
    read_samples, reusable, write_dataset, write_samples, write_scored, TrainPass,
};
use crate::results::{
    CellResult, InputFile, Inputs, PlannedCell, Results, RoundValidation, Score, Timings,
    RESULTS_FILE,
};
use crate::spec::{argv, expand, quick_train, Cell, CellKind, Options, Spec, SUPERVISED_ROW};

/// The file that marks a directory as a study's.
pub const MARKER: &str = ".ghlog-experiment";

/// What a pseudolabel or segment run labelled: frames per camera topic.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Pass {
    /// Frames labelled per camera topic.
    pub frames: BTreeMap<String, u64>,
    /// Seconds it took (recorded with the pass, so a rerun that reuses it still reports it).
    #[serde(default)]
    pub seconds: f64,
}

/// What a training run gave.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The ONNX model.
    pub onnx: PathBuf,
    /// Validation after each round.
    pub validation: Vec<RoundValidation>,
}

/// ghlog's commands, as a study runs them: each gets the arguments after its name, exactly as
/// on the command line.
pub trait Steps {
    /// `ghlog pseudolabel ARGS`.
    fn pseudolabel(&mut self, args: &[String]) -> Result<Pass, StepError>;
    /// `ghlog segment ARGS`.
    fn segment(&mut self, args: &[String]) -> Result<Pass, StepError>;
    /// `ghlog train ARGS`.
    fn train(&mut self, args: &[String]) -> Result<Trained, StepError>;
    /// Checks the arguments of `ghlog COMMAND ARGS` as that command would before it runs
    /// (its parser and its settings' checks), reading nothing: a study's plan asks it of
    /// every cell before the first pass.
    fn check(&mut self, command: &str, args: &[String]) -> Result<(), StepError>;
    /// A line of progress.
    fn note(&mut self, line: &str);
}

/// A study to run.
#[derive(Debug, Clone)]
pub struct Request {
    /// The spec.
    pub spec: Spec,
    /// Where it came from (a named study or a file), for errors.
    pub origin: String,
    /// The models config.
    pub models: PathBuf,
    /// Training logs.
    pub train: Vec<PathBuf>,
    /// Test logs.
    pub test: Vec<PathBuf>,
    /// The test logs' hand labels (a directory of `<log_time_ns>.png` or a manifest).
    pub gt: PathBuf,
    /// The study's directory.
    pub out: PathBuf,
    /// Camera topic globs (`--topic`).
    pub topics: Vec<String>,
    /// Frame selection of the training logs (`--start`/`--end`/... arguments).
    pub train_selection: Vec<String>,
    /// Frame selection of the test logs.
    pub test_selection: Vec<String>,
    /// Short training.
    pub quick: bool,
    /// `ghlog train` options of every cell (`--train-opt`).
    pub train_opts: Options,
    /// Pretrained weights every trained cell starts from (`--init`).
    pub init: Option<PathBuf>,
    /// Hand labels of the training logs (`--train-gt`): adds the supervised reference row.
    pub train_gt: Option<PathBuf>,
    /// Arguments of every pseudolabel and segment run that do not change labels
    /// (`--threads`, `--ort-lib`).
    pub infer_args: Vec<String>,
    /// Arguments of every training run that do not change the model's meaning (`--threads`).
    pub train_args: Vec<String>,
    /// Let test frames be training frames.
    pub allow_overlap: bool,
    /// Run the cells `k % count == index` only.
    pub shard: Option<(usize, usize)>,
    /// The largest frame or label image read (`--max-pixels`), by the study and its commands.
    pub limits: ghlog_mcap::limits::Limits,
}

fn digest_of(value: &impl Serialize) -> String {
    sha256_hex(serde_json::to_string(value).unwrap_or_default().as_bytes())
}

fn short(key: &str) -> &str {
    &key[..key.len().min(16)]
}

fn display(p: &Path) -> String {
    p.display().to_string()
}

fn file_digest(path: &Path) -> Result<String, ExperimentError> {
    sha256_file(path).map_err(|e| ExperimentError::read(path, e))
}

/// The digest of a hand-label source: of its files' names and digests.
fn labels_digest(gt: &Path) -> Result<(String, BTreeSet<u64>), ExperimentError> {
    let src = FrameSource::parse(&display(gt));
    let files = ghlog_score::job::label_files(&src).map_err(|e| ExperimentError::read(gt, e))?;
    let mut parts = Vec::new();
    for (t, f) in &files {
        parts.push((*t, file_digest(f)?));
    }
    if let FrameSource::Manifest(m) = &src {
        parts.push((u64::MAX, file_digest(m)?));
    }
    Ok((digest_of(&parts), files.keys().copied().collect()))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), ExperimentError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ExperimentError::write(path, e))?;
    ghlog_output::write_file(path, (text + "\n").as_bytes(), true)
        .map_err(|e| ExperimentError::write(path, e))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// The one export a pseudolabel run of one log wrote with `--export dir` (`dir/<log>/`).
fn the_export(dir: &Path) -> Result<PathBuf, ExperimentError> {
    match ghlog_labels::dataset::exports_in(dir).as_slice() {
        [one] => Ok(one.clone()),
        other => Err(ExperimentError::read(
            dir,
            format!("{} exports where one log's was expected", other.len()),
        )),
    }
}

/// `export` (an export under `dir`) as seen from a folder `up` levels below `dir`'s parent:
/// `../`s, `dir`'s name, then the export's path in `dir`.
fn export_from(up: usize, dir: &Path, export: &Path) -> PathBuf {
    let mut rel: PathBuf = std::iter::repeat_n("..", up).collect();
    rel.push(dir.file_name().unwrap_or_default());
    rel.push(export.strip_prefix(dir).unwrap_or(export));
    rel
}

/// The log times of an export directory's samples.
fn export_times(dir: &Path) -> Result<BTreeSet<u64>, ExperimentError> {
    Ok(read_samples(dir)?.iter().map(|s| s.log_time_ns).collect())
}

/// One log's shared pass: every source, predictions kept, frames exported.
#[derive(Debug, Clone)]
struct SourcePass {
    key: String,
    dir: PathBuf,
    mcap: PathBuf,
    export: PathBuf,
    pass: Pass,
}

/// The cells' shared state.
struct Study<'a> {
    req: &'a Request,
    steps: &'a mut dyn Steps,
    classes: Vec<String>,
    config: ModelsConfig,
    config_dir: PathBuf,
    gt_digest: String,
    gt_times: BTreeSet<u64>,
    /// SHA-256 of `--init`'s weights.
    init_digest: Option<String>,
    /// Digest of `--train-gt`'s hand labels.
    train_gt_digest: Option<String>,
    train: Vec<SourcePass>,
    test: Vec<SourcePass>,
    /// The camera topic of each test log.
    test_cameras: Vec<String>,
    /// The combined export of the test frames (validation frames).
    test_frames: PathBuf,
}

/// A cell's pseudo-labels: where the dataset is, how they score, how they were made.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct LabelSet {
    dataset: PathBuf,
    score: Score,
    from: String,
    commands: Vec<String>,
    seconds: f64,
}

/// Every cell's commands checked before anything runs, with the arguments the cell will run
/// them with (the paths standing in for the files the study makes): a misspelt or out-of-range
/// option fails the plan, naming its cell, instead of that cell after the sources' passes.
fn check_cells(
    req: &Request,
    cells: &[Cell],
    steps: &mut dyn Steps,
) -> Result<(), ExperimentError> {
    let refused = |cell: &Cell, command: &str, e: StepError| ExperimentError::Spec {
        origin: req.origin.clone(),
        reason: format!("cell `{}`: its `ghlog {command}` options: {e}", cell.name),
    };
    let models = display(&req.models);
    for cell in cells {
        if !cell.pseudolabel.is_empty() {
            let mut args = vec!["LOG.mcap".into(), "--models".into(), models.clone()];
            args.extend(["-o".into(), "OUT.mcap".into()]);
            args.extend(argv(&cell.pseudolabel));
            args.extend(req.infer_args.iter().cloned());
            steps
                .check("pseudolabel", &args)
                .map_err(|e| refused(cell, "pseudolabel", e))?;
        }
        if matches!(cell.kind, CellKind::Trained | CellKind::Supervised) {
            let mut args = vec!["DATA".into(), "-o".into(), "OUT".into()];
            args.extend(["--val".into(), display(&req.gt)]);
            args.extend(argv(&cell.train));
            args.extend(req.train_args.iter().cloned());
            steps
                .check("train", &args)
                .map_err(|e| refused(cell, "train", e))?;
        }
    }
    Ok(())
}

/// Refuses a study whose inputs are not there, before it notes, creates or runs anything.
pub fn check_inputs(req: &Request) -> Result<(), ExperimentError> {
    let named = [("--models", Some(&req.models)), ("--gt", Some(&req.gt))]
        .into_iter()
        .chain(req.train.iter().map(|p| ("--train", Some(p))))
        .chain(req.test.iter().map(|p| ("--test", Some(p))))
        .chain([
            ("--init", req.init.as_ref()),
            ("--train-gt", req.train_gt.as_ref()),
        ]);
    for (what, path) in named {
        if let Some(path) = path.filter(|p| !p.exists()) {
            return Err(ExperimentError::Missing {
                path: path.clone(),
                what,
            });
        }
    }
    Ok(())
}

/// Runs the study (this shard's cells); returns its results, also written into the study's
/// directory with the table. A run that fails before any cell ran leaves no study directory
/// it made.
pub fn run(req: &Request, steps: &mut dyn Steps) -> Result<Results, ExperimentError> {
    check_inputs(req)?;
    let made = !req.out.exists();
    let result = run_checked(req, steps);
    if result.is_err() && made && holds_only_marker(&req.out) {
        let _ = std::fs::remove_file(req.out.join(MARKER));
        let _ = std::fs::remove_dir(&req.out);
    }
    result
}

/// Whether `dir` holds nothing but the study marker.
fn holds_only_marker(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .filter_map(Result::ok)
            .all(|e| e.file_name() == std::ffi::OsStr::new(MARKER))
    })
}

fn run_checked(req: &Request, steps: &mut dyn Steps) -> Result<Results, ExperimentError> {
    let started = Instant::now();
    let config =
        ModelsConfig::read(&req.models).map_err(|e| ExperimentError::read(&req.models, e))?;
    let config_dir = req
        .models
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let sources = config
        .validate(&config_dir)
        .map_err(|e| ExperimentError::read(&req.models, e))?;
    let names: Vec<String> = sources.iter().map(|s| s.name.clone()).collect();
    let mut base = if req.quick {
        quick_train(req.init.is_some())
    } else {
        Options::new()
    };
    base.extend(req.train_opts.clone());
    if let Some(init) = &req.init {
        base.insert("init".into(), serde_json::json!(display(init)));
    }
    let mut cells = expand(&req.spec, &req.origin, &names, &base)?;
    if req.train_gt.is_some() {
        cells.push(Cell {
            name: SUPERVISED_ROW.into(),
            kind: CellKind::Supervised,
            sources: names.clone(),
            pseudolabel: Options::new(),
            train: crate::spec::merged(&base, &req.spec.train),
            marks: vec![false; req.spec.columns.len()],
        });
    }

    check_cells(req, &cells, steps)?;
    prepare_dir(&req.out)?;

    // Digests of everything the cells depend on.
    steps.note("hashing the inputs");
    let mut model_sha256 = BTreeMap::new();
    for s in &sources {
        model_sha256.insert(s.name.clone(), file_digest(&s.model)?);
    }
    let models_file = InputFile {
        path: display(&req.models),
        sha256: file_digest(&req.models)?,
        selection: Vec::new(),
    };
    let log_inputs =
        |logs: &[PathBuf], sel: &[String]| -> Result<Vec<InputFile>, ExperimentError> {
            logs.iter()
                .map(|p| {
                    Ok(InputFile {
                        path: display(p),
                        sha256: file_digest(p)?,
                        selection: sel.to_vec(),
                    })
                })
                .collect()
        };
    let (gt_digest, gt_times) = labels_digest(&req.gt)?;
    let init = match &req.init {
        Some(p) => Some(InputFile {
            path: display(p),
            sha256: file_digest(p)?,
            selection: Vec::new(),
        }),
        None => None,
    };
    let train_gt = match &req.train_gt {
        Some(p) => Some(InputFile {
            path: display(p),
            sha256: labels_digest(p)?.0,
            selection: Vec::new(),
        }),
        None => None,
    };
    let inputs = Inputs {
        train: log_inputs(&req.train, &req.train_selection)?,
        test: log_inputs(&req.test, &req.test_selection)?,
        gt: InputFile {
            path: display(&req.gt),
            sha256: gt_digest.clone(),
            selection: Vec::new(),
        },
        models: models_file,
        model_sha256,
        topics: req.topics.clone(),
        init,
        train_gt,
    };

    let mut study = Study {
        req,
        steps,
        classes: config.target_classes.clone(),
        config,
        config_dir,
        gt_digest,
        gt_times,
        init_digest: inputs.init.as_ref().map(|f| f.sha256.clone()),
        train_gt_digest: inputs.train_gt.as_ref().map(|f| f.sha256.clone()),
        train: Vec::new(),
        test: Vec::new(),
        test_cameras: Vec::new(),
        test_frames: PathBuf::new(),
    };
    study.source_passes(&inputs)?;
    let sources_pass_s = study
        .train
        .iter()
        .chain(&study.test)
        .map(|p| p.pass.seconds)
        .sum();
    let overlap_frames = study.check_overlap(&inputs)?;

    let keys: Vec<String> = cells.iter().map(|c| study.cell_key(c)).collect();
    let plan: Vec<PlannedCell> = cells
        .iter()
        .zip(&keys)
        .map(|(c, k)| PlannedCell {
            name: c.name.clone(),
            key: k.clone(),
        })
        .collect();
    let mut results = Results {
        ghlog_version: env!("CARGO_PKG_VERSION").into(),
        study: req.spec.study.clone(),
        title: req.spec.title.clone(),
        paper: req.spec.paper.clone(),
        columns: req.spec.columns.clone(),
        classes: study.classes.clone(),
        study_digest: digest_of(&(&plan, &study.classes, req.allow_overlap)),
        quick: req.quick.then(|| quick_train(req.init.is_some())),
        allow_overlap: req.allow_overlap,
        overlap_frames,
        inputs,
        plan,
        shard: req.shard.map(|(i, n)| [i, n]),
        cells: Vec::new(),
        cached: Vec::new(),
        sources_pass_s,
        wall_s: 0.0,
    };
    let mine: Vec<(&Cell, &String)> = cells
        .iter()
        .zip(&keys)
        .enumerate()
        .filter(|(k, _)| req.shard.is_none_or(|(i, n)| k % n == i))
        .map(|(_, ck)| ck)
        .collect();
    for (done, &(cell, key)) in mine.iter().enumerate() {
        let dir = req.out.join("cells").join(short(key));
        let result_path = dir.join("result.json");
        if let Some(r) = read_json::<CellResult>(&result_path).filter(|r| r.key == *key) {
            study.steps.note(&format!(
                "cell {}/{} `{}`: done in an earlier run (cells/{})",
                done + 1,
                mine.len(),
                cell.name,
                short(key)
            ));
            results.cached.push(cell.name.clone());
            results.cells.push(r);
            continue;
        }
        study.steps.note(&format!(
            "cell {}/{} `{}` (cells/{})",
            done + 1,
            mine.len(),
            cell.name,
            short(key)
        ));
        let r = study.run_cell(cell, key, &dir)?;
        fs_err::create_dir_all(&dir).map_err(|e| ExperimentError::write(&dir, e))?;
        write_json(&result_path, &r)?;
        results.cells.push(r);
        results.wall_s = started.elapsed().as_secs_f64();
        write_outputs(&req.out, &results)?;
    }
    results.wall_s = started.elapsed().as_secs_f64();
    write_outputs(&req.out, &results)?;
    Ok(results)
}

/// `-o DIR`: new, empty, or a study's.
fn prepare_dir(dir: &Path) -> Result<(), ExperimentError> {
    let marker = dir.join(MARKER);
    if dir.exists() && !marker.exists() {
        let holds = std::fs::read_dir(dir)
            .map_err(|e| ExperimentError::read(dir, e))?
            .next()
            .is_some();
        if holds {
            return Err(ExperimentError::NotAnExperiment(dir.to_path_buf()));
        }
    }
    fs_err::create_dir_all(dir).map_err(|e| ExperimentError::write(dir, e))?;
    if !marker.exists() {
        ghlog_output::write_file(&marker, b"a ghlog experiment's directory\n", true)
            .map_err(|e| ExperimentError::write(&marker, e))?;
    }
    Ok(())
}

/// `results.json`, `table.md`, `table.csv` and `chart.png` of `results` into `dir`.
pub fn write_outputs(dir: &Path, results: &Results) -> Result<(), ExperimentError> {
    write_json(&dir.join(RESULTS_FILE), results)?;
    for (name, text) in [
        ("table.md", crate::table::markdown(results)),
        ("table.csv", crate::table::csv(results)),
    ] {
        let path = dir.join(name);
        ghlog_output::write_file(&path, text.as_bytes(), true)
            .map_err(|e| ExperimentError::write(&path, e))?;
    }
    let path = dir.join("chart.png");
    let chart = image::DynamicImage::ImageRgb8(crate::table::chart(results));
    ghlog_output::write_png(&path, &chart, true).map_err(|e| ExperimentError::write(&path, e))
}

impl Study<'_> {
    fn step_err(cell: &str, command: &str, args: &[String], source: StepError) -> ExperimentError {
        ExperimentError::Step {
            cell: cell.to_string(),
            command: format!("{command} {}", args.join(" ")),
            source,
        }
    }

    /// The shared pass over every training and test log.
    fn source_passes(&mut self, inputs: &Inputs) -> Result<(), ExperimentError> {
        let req = self.req;
        let sources_key = digest_of(&(&inputs.models, &inputs.model_sha256, &req.topics));
        for (role, logs, files, sel) in [
            ("train", &req.train, &inputs.train, &req.train_selection),
            ("test", &req.test, &inputs.test, &req.test_selection),
        ] {
            for (i, (log, file)) in logs.iter().zip(files).enumerate() {
                let key = digest_of(&("pass", &sources_key, &file.sha256, sel));
                let dir = req
                    .out
                    .join("sources")
                    .join(format!("{role}{i}-{}", short(&key)));
                let mcap = dir.join("pass.mcap");
                let export = dir.join("export");
                let done = dir.join("done.json");
                let pass = match read_json::<Pass>(&done) {
                    Some(p) => {
                        self.steps.note(&format!(
                            "{role} log `{}`: the sources' predictions of an earlier run (sources/{}-{})",
                            log.display(),
                            format_args!("{role}{i}"),
                            short(&key)
                        ));
                        p
                    }
                    None => {
                        self.steps.note(&format!(
                            "{role} log `{}`: every source, predictions kept (sources/{role}{i}-{})",
                            log.display(),
                            short(&key)
                        ));
                        fs_err::create_dir_all(&dir)
                            .map_err(|e| ExperimentError::write(&dir, e))?;
                        let mut args = vec![
                            display(log),
                            "--models".into(),
                            display(&req.models),
                            "-o".into(),
                            display(&mcap),
                            "--keep-sources".into(),
                            "--export".into(),
                            display(&export),
                            "--overwrite".into(),
                        ];
                        args.extend(self.topic_args());
                        args.extend(sel.iter().cloned());
                        args.extend(req.infer_args.iter().cloned());
                        let started = Instant::now();
                        let mut p = self
                            .steps
                            .pseudolabel(&args)
                            .map_err(|e| Self::step_err("sources", "pseudolabel", &args, e))?;
                        p.seconds = started.elapsed().as_secs_f64();
                        write_json(&done, &p)?;
                        p
                    }
                };
                let export = the_export(&export)?;
                let sp = SourcePass {
                    key,
                    dir,
                    mcap,
                    export,
                    pass,
                };
                if role == "train" {
                    self.train.push(sp);
                } else {
                    let cams: Vec<&String> = sp.pass.frames.keys().collect();
                    let [camera] = cams.as_slice() else {
                        return Err(ExperimentError::Spec {
                            origin: self.req.origin.clone(),
                            reason: format!(
                                "test log `{}` has {} camera topics ({}): its hand labels are matched to one; pick it with `--topic`",
                                log.display(),
                                cams.len(),
                                cams.iter().map(|c| format!("`{c}`")).collect::<Vec<_>>().join(", ")
                            ),
                        });
                    };
                    self.test_cameras.push(camera.to_string());
                    self.test.push(sp);
                }
            }
        }
        // The test frames in one export, for per-round validation.
        let dir = req.out.join("sources").join("test-frames");
        fs_err::create_dir_all(&dir).map_err(|e| ExperimentError::write(&dir, e))?;
        let mut lines = Vec::new();
        for t in &self.test {
            let rel = export_from(1, &t.dir, &t.export);
            for mut s in read_samples(&t.export)? {
                s.image = rel.join(&s.image).to_string_lossy().into_owned();
                s.label = rel.join(&s.label).to_string_lossy().into_owned();
                s.file = s.label.clone();
                lines.push(s);
            }
        }
        write_samples(&dir, &lines)?;
        if let Some(t) = self.test.first() {
            let info = t.export.join(ghlog_labels::dataset::INFO_FILE);
            let bytes = fs_err::read(&info).map_err(|e| ExperimentError::read(&info, e))?;
            let dest = dir.join(ghlog_labels::dataset::INFO_FILE);
            ghlog_output::write_file(&dest, &bytes, true)
                .map_err(|e| ExperimentError::write(&dest, e))?;
        }
        self.test_frames = dir;
        Ok(())
    }

    fn topic_args(&self) -> Vec<String> {
        self.req
            .topics
            .iter()
            .flat_map(|t| ["--topic".to_string(), t.clone()])
            .collect()
    }

    /// Test frames with hand labels that are also training frames: a log given as both (same
    /// bytes) whose selections overlap. Refused unless `--allow-overlap`.
    fn check_overlap(&self, inputs: &Inputs) -> Result<u64, ExperimentError> {
        let mut overlap = 0u64;
        let mut first: Option<(String, u64)> = None;
        for (tr, tr_file) in self.train.iter().zip(&inputs.train) {
            for (te, te_file) in self.test.iter().zip(&inputs.test) {
                if tr_file.sha256 != te_file.sha256 {
                    continue;
                }
                let trained = export_times(&tr.export)?;
                let tested = export_times(&te.export)?;
                for t in trained
                    .intersection(&tested)
                    .filter(|t| self.gt_times.contains(t))
                {
                    overlap += 1;
                    first.get_or_insert((te_file.path.clone(), *t));
                }
            }
        }
        if let Some((log, t)) = first {
            if !self.req.allow_overlap {
                return Err(ExperimentError::Overlap(format!(
                    "{overlap} hand-labelled test frame(s) of `{log}` are training frames too (the first at log time {t}): the test must be held out. Give the log to `--test` only, or split it by time (`--train-end T --test-start T`); `--allow-overlap` runs it anyway and says so in the table"
                )));
            }
        }
        Ok(overlap)
    }

    /// A cell's key: its kind, sources, settings and the keys of the passes and labels it uses.
    fn cell_key(&self, c: &Cell) -> String {
        let tests: Vec<&str> = self.test.iter().map(|p| p.key.as_str()).collect();
        // The weights' digest, for a cell that starts from them.
        let init = c
            .train
            .get("init")
            .filter(|v| !matches!(v, serde_json::Value::Bool(false) | serde_json::Value::Null))
            .and(self.init_digest.as_ref());
        match c.kind {
            CellKind::NoAdapt => digest_of(&("no_adapt", &c.sources, &tests, &self.gt_digest)),
            CellKind::Trained => digest_of(&(
                "trained",
                self.label_key(c),
                argv(&c.train),
                &tests,
                &self.gt_digest,
                init,
            )),
            CellKind::Supervised => digest_of(&(
                "supervised",
                self.label_key(c),
                argv(&c.train),
                &tests,
                &self.gt_digest,
                init,
                &self.train_gt_digest,
            )),
        }
    }

    /// The key of a cell's pseudo-labels.
    fn label_key(&self, c: &Cell) -> String {
        let passes: Vec<&str> = self
            .train
            .iter()
            .chain(&self.test)
            .map(|p| p.key.as_str())
            .collect();
        digest_of(&(
            "labels",
            &c.sources,
            &c.pseudolabel,
            &passes,
            &self.gt_digest,
        ))
    }

    fn run_cell(
        &mut self,
        cell: &Cell,
        key: &str,
        dir: &Path,
    ) -> Result<CellResult, ExperimentError> {
        let mut timings = Timings::default();
        let mut commands = Vec::new();
        let (score, pseudo_labels, validation, labels_from) = match cell.kind {
            CellKind::NoAdapt => {
                let t = Instant::now();
                let source = cell.sources.first().cloned().unwrap_or_default();
                let preds: Vec<FrameSource> = self
                    .test
                    .iter()
                    .zip(&self.test_cameras)
                    .map(|(p, cam)| FrameSource::Mcap {
                        path: p.mcap.clone(),
                        topic: format!("{}/source/{source}", label_base(cam)),
                    })
                    .collect();
                let score = self.score(&cell.name, &preds)?;
                timings.score_s = t.elapsed().as_secs_f64();
                (score, None, Vec::new(), String::new())
            }
            CellKind::Trained | CellKind::Supervised => {
                let labels = self.labels(cell)?;
                timings.labels_s = labels.seconds;
                commands.extend(labels.commands.clone());
                fs_err::create_dir_all(dir).map_err(|e| ExperimentError::write(dir, e))?;
                // Training: `--resume` picks up a killed run of this cell (its directory is
                // its key, so the job is the same), and starts afresh where there is none.
                let mut args = vec![
                    display(&labels.dataset),
                    "-o".into(),
                    display(&dir.join("train")),
                    "--resume".into(),
                    "--val".into(),
                    display(&self.req.gt),
                    "--val-frames".into(),
                    display(&self.test_frames),
                ];
                let supervised = match (&self.req.train_gt, cell.kind) {
                    (Some(gt), CellKind::Supervised) => Some(gt),
                    _ => None,
                };
                if let Some(gt) = supervised {
                    args.extend(["--labels".into(), display(gt)]);
                }
                args.extend(argv(&cell.train));
                args.extend(self.req.train_args.iter().cloned());
                let t = Instant::now();
                self.steps
                    .note(&format!("  ghlog train {}", args.join(" ")));
                let trained = self
                    .steps
                    .train(&args)
                    .map_err(|e| Self::step_err(&cell.name, "train", &args, e))?;
                timings.train_s = t.elapsed().as_secs_f64();
                commands.push(format!("train {}", args.join(" ")));
                let t = Instant::now();
                let mut preds = Vec::new();
                let tests = self.req.test.iter().zip(&self.test_cameras);
                for (j, (log, camera)) in tests.enumerate() {
                    let out = dir.join(format!("test{j}.segment.mcap"));
                    let mut args = vec![
                        display(log),
                        "--model".into(),
                        display(&trained.onnx),
                        "-o".into(),
                        display(&out),
                        "--overwrite".into(),
                    ];
                    args.extend(self.topic_args());
                    args.extend(self.req.test_selection.iter().cloned());
                    args.extend(self.req.infer_args.iter().cloned());
                    self.steps
                        .segment(&args)
                        .map_err(|e| Self::step_err(&cell.name, "segment", &args, e))?;
                    commands.push(format!("segment {}", args.join(" ")));
                    preds.push(FrameSource::Mcap {
                        path: out,
                        topic: format!("{}/segmentation", label_base(camera)),
                    });
                }
                timings.segment_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let score = self.score(&cell.name, &preds)?;
                timings.score_s = t.elapsed().as_secs_f64();
                match supervised {
                    Some(gt) => (
                        score,
                        None,
                        trained.validation,
                        format!(
                            "the hand labels `{}` (`--train-gt`) in place of the pseudo-labels",
                            display(gt)
                        ),
                    ),
                    None => (score, Some(labels.score), trained.validation, labels.from),
                }
            }
        };
        Ok(CellResult {
            name: cell.name.clone(),
            key: key.to_string(),
            kind: cell.kind,
            sources: cell.sources.clone(),
            marks: cell.marks.clone(),
            pseudolabel: cell.pseudolabel.clone(),
            labels_from,
            train: cell.train.clone(),
            commands,
            score,
            pseudo_labels,
            validation,
            timings,
        })
    }

    /// Scores predictions of every test log against the hand labels, as `ghlog score` does,
    /// summing the confusion matrices.
    fn score(&self, cell: &str, preds: &[FrameSource]) -> Result<Score, ExperimentError> {
        let mut total = ConfusionMatrix::new(self.classes.len(), ghlog_labels::IGNORE);
        let mut frames = 0;
        for p in preds {
            let settings = ScoreSettings {
                gt: FrameSource::parse(&display(&self.req.gt)),
                preds: vec![(cell.to_string(), p.clone())],
                classes: self.classes.clone(),
                ignore: ghlog_labels::IGNORE,
                gt_colors: None,
                strict: false,
                per_frame: false,
                limits: self.req.limits,
            };
            let report =
                ghlog_score::job::score(&settings).map_err(|source| ExperimentError::Score {
                    cell: cell.to_string(),
                    source,
                })?;
            for s in report.predictions {
                total.merge(&s.matrix);
                frames += s.frames;
            }
        }
        Ok(Score::of(&total, frames))
    }

    /// A cell's pseudo-labels (made once per setting; cells that differ in training share them).
    fn labels(&mut self, cell: &Cell) -> Result<LabelSet, ExperimentError> {
        let key = self.label_key(cell);
        let dir = self.req.out.join("labels").join(short(&key));
        let done = dir.join("done.json");
        if let Some(set) = read_json::<LabelSet>(&done) {
            return Ok(LabelSet {
                seconds: 0.0,
                ..set
            });
        }
        let t = Instant::now();
        if dir.exists() {
            // What a killed run left: made again.
            fs_err::remove_dir_all(&dir).map_err(|e| ExperimentError::write(&dir, e))?;
        }
        fs_err::create_dir_all(&dir).map_err(|e| ExperimentError::write(&dir, e))?;
        let fusion = fusion_of(&cell.pseudolabel);
        let only_fusion = cell
            .pseudolabel
            .keys()
            .all(|k| k.trim_start_matches('-') == "fusion");
        let mut set = match fusion.filter(|f| reusable(*f) && only_fusion) {
            Some(f) => self.fuse_kept(cell, &dir, f)?,
            None => self.pseudolabel_again(cell, &dir)?,
        };
        set.seconds = t.elapsed().as_secs_f64();
        write_json(&done, &set)?;
        Ok(set)
    }

    /// Labels fused again from the shared pass's kept predictions.
    fn fuse_kept(
        &mut self,
        cell: &Cell,
        dir: &Path,
        fusion: Fusion,
    ) -> Result<LabelSet, ExperimentError> {
        self.steps.note(&format!(
            "  pseudo-labels: {} fused by {} from the kept predictions",
            cell.sources.join("+"),
            fusion_name(fusion)
        ));
        let data = dir.join("data");
        let passes: Vec<TrainPass> = self
            .train
            .iter()
            .map(|p| TrainPass {
                mcap: p.mcap.clone(),
                // data/ is three levels below the study directory.
                images_from_labels: PathBuf::from("../../../sources")
                    .join(export_from(0, &p.dir, &p.export)),
            })
            .collect();
        write_dataset(
            &data,
            &passes,
            &cell.sources,
            fusion,
            &self.classes,
            self.req.limits,
        )?;
        let mut preds = Vec::new();
        for (j, p) in self.test.iter().enumerate() {
            let out = dir.join(format!("test{j}"));
            write_scored(
                &out,
                &p.mcap,
                &cell.sources,
                fusion,
                &self.gt_times,
                self.req.limits,
            )?;
            preds.push(FrameSource::Dir(out));
        }
        let score = self.score(&cell.name, &preds)?;
        Ok(LabelSet {
            dataset: data,
            score,
            from: format!("fused by {} from the kept predictions", fusion_name(fusion)),
            commands: Vec::new(),
            seconds: 0.0,
        })
    }

    /// Labels of a pseudolabel run with the cell's sources and options (what the kept hard
    /// predictions cannot give: soft or weighted fusion, thresholds).
    fn pseudolabel_again(&mut self, cell: &Cell, dir: &Path) -> Result<LabelSet, ExperimentError> {
        self.steps.note(&format!(
            "  pseudo-labels: `ghlog pseudolabel` with {} and {}",
            cell.sources.join("+"),
            argv(&cell.pseudolabel).join(" ")
        ));
        // The cell's sources, model paths made absolute.
        let mut config = self.config.clone();
        config.sources.retain(|s| cell.sources.contains(&s.name));
        for s in &mut config.sources {
            if s.model.is_relative() {
                s.model = std::path::absolute(self.config_dir.join(&s.model))
                    .unwrap_or_else(|_| self.config_dir.join(&s.model));
            }
        }
        let models = dir.join("models.json");
        write_json(&models, &config)?;
        let req: &Request = self.req;
        let topic_args = self.topic_args();
        let test_cameras = self.test_cameras.clone();
        let mut commands = Vec::new();
        let mut run = |steps: &mut dyn Steps,
                       log: &Path,
                       mcap: &Path,
                       export: Option<&Path>,
                       sel: &[String]|
         -> Result<(), ExperimentError> {
            let mut args = vec![
                display(log),
                "--models".into(),
                display(&models),
                "-o".into(),
                display(mcap),
                "--overwrite".into(),
            ];
            if let Some(e) = export {
                args.extend(["--export".into(), display(e)]);
            }
            args.extend(argv(&cell.pseudolabel));
            args.extend(topic_args.iter().cloned());
            args.extend(sel.iter().cloned());
            args.extend(req.infer_args.iter().cloned());
            steps
                .pseudolabel(&args)
                .map_err(|e| Self::step_err(&cell.name, "pseudolabel", &args, e))?;
            commands.push(format!("pseudolabel {}", args.join(" ")));
            Ok(())
        };
        let mut lines = Vec::new();
        for (i, log) in req.train.iter().enumerate() {
            let exports = dir.join(format!("train{i}"));
            run(
                &mut *self.steps,
                log,
                &dir.join(format!("train{i}.mcap")),
                Some(&exports),
                &req.train_selection,
            )?;
            let export = the_export(&exports)?;
            for mut s in read_samples(&export)? {
                let rel = export_from(1, &exports, &export);
                s.image = rel.join(&s.image).to_string_lossy().into_owned();
                // The log's index in the label's name keeps two logs' frames apart.
                let name = Path::new(&s.label)
                    .file_name()
                    .map(|n| format!("{i}_{}", n.to_string_lossy()))
                    .unwrap_or_default();
                let label = format!("labels/{name}");
                let (from, to) = (export.join(&s.label), dir.join("data").join(&label));
                fs_err::create_dir_all(dir.join("data/labels"))
                    .map_err(|e| ExperimentError::write(dir, e))?;
                fs_err::copy(&from, &to).map_err(|e| ExperimentError::write(&to, e))?;
                s.label = label.clone();
                s.file = label;
                lines.push(s);
            }
            if i == 0 {
                let info = export.join(ghlog_labels::dataset::INFO_FILE);
                let dest = dir.join("data").join(ghlog_labels::dataset::INFO_FILE);
                fs_err::copy(&info, &dest).map_err(|e| ExperimentError::write(&dest, e))?;
            }
        }
        write_samples(&dir.join("data"), &lines)?;
        let mut preds = Vec::new();
        for (j, (log, camera)) in req.test.iter().zip(&test_cameras).enumerate() {
            let mcap = dir.join(format!("test{j}.mcap"));
            run(&mut *self.steps, log, &mcap, None, &req.test_selection)?;
            preds.push(FrameSource::Mcap {
                path: mcap,
                topic: format!("{}/pseudolabel", label_base(camera)),
            });
        }
        let score = self.score(&cell.name, &preds)?;
        Ok(LabelSet {
            dataset: dir.join("data"),
            score,
            from: "a pseudolabel run".into(),
            commands,
            seconds: 0.0,
        })
    }
}

/// A cell's `fusion` option (default unanimity); `None` for one ghlog does not know (the
/// pseudolabel run then says so).
fn fusion_of(opts: &Options) -> Option<Fusion> {
    match opts.get("fusion").or_else(|| opts.get("--fusion")) {
        None => Some(Fusion::Unanimity),
        Some(serde_json::Value::String(s)) => match s.as_str() {
            "unanimity" => Some(Fusion::Unanimity),
            "majority" => Some(Fusion::Majority),
            "soft" => Some(Fusion::Soft),
            "weighted" => Some(Fusion::Weighted),
            _ => None,
        },
        Some(_) => None,
    }
}

fn fusion_name(f: Fusion) -> &'static str {
    match f {
        Fusion::Unanimity => "unanimity",
        Fusion::Majority => "majority",
        Fusion::Soft => "soft",
        Fusion::Weighted => "weighted",
    }
}

/// `ghlog experiment merge`: the study of several shards' directories, written into `out`.
pub fn merge_dirs(dirs: &[PathBuf], out: &Path) -> Result<Results, ExperimentError> {
    let parts = dirs
        .iter()
        .map(|d| Results::read(d))
        .collect::<Result<Vec<_>, _>>()?;
    let merged = crate::results::merge(parts)?;
    prepare_dir(out)?;
    write_outputs(out, &merged)?;
    Ok(merged)
}
