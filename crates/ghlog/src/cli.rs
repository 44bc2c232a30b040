//! Command-line types (clap derive), kept apart from the validated settings the jobs run on.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use ghlog_mcap::time::TimeBound;

/// Turn recorded robot logs (MCAP) into segmentation training data without hand labelling.
#[derive(Parser)]
#[command(name = "ghlog", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Largest frame or label image to decode, in pixels (checked from its header before
    /// decoding; a larger frame is skipped with a warning). Default 64 million.
    #[arg(long, global = true, value_name = "N", default_value_t = ghlog_mcap::limits::DEFAULT_MAX_PIXELS)]
    pub max_pixels: u64,
    /// No progress display (errors and warnings still print).
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// More detail on stderr: the settings before a run, its counts and timings after
    /// (docs/commands.md says what each command adds).
    #[arg(short, long, global = true, conflicts_with = "quiet")]
    pub verbose: bool,
}

#[derive(Subcommand)]
pub enum Command {
    /// Show channels, schemas, counts, time range and the image topics of logs.
    #[command(
        after_help = "Examples:\n  ghlog info run.mcap\n  ghlog info run.pseudo.mcap --metadata ghlog.pseudolabel"
    )]
    Info(InfoArgs),
    /// Print a shell completion script (`ghlog completions bash > ~/.local/share/bash-completion/completions/ghlog`).
    #[command(
        after_help = "Example:\n  ghlog completions bash > ~/.local/share/bash-completion/completions/ghlog"
    )]
    Completions(CompletionsArgs),
    /// Write the camera frames of logs to files, with a manifest.
    #[command(
        after_help = "Examples:\n  ghlog extract run.mcap -o frames/ --format png\n  ghlog extract logs/ -o frames/ --topic '/camera/*' --start 10s --end -5s --hz 2"
    )]
    Extract(ExtractArgs),
    /// Score predictions against coarse hand labels: per-class IoU, mIoU, coverage.
    #[command(
        after_help = "Examples:\n  ghlog score --gt labels/ --pred fused=run.pseudo.mcap:/camera/image_raw/pseudolabel\n  ghlog score --gt labels/ --pred a=preds/ --pred b=run.segment.mcap:/camera/image_raw/segmentation --plot score.png --json"
    )]
    Score(ScoreArgs),
    /// Label every camera frame with several source models, fuse, and write the labels into a
    /// new MCAP beside the original records.
    #[command(
        after_help = "Examples:\n  ghlog pseudolabel run.mcap --models models.json\n  ghlog pseudolabel run.mcap --models models.json --fusion majority --keep-sources --maps --export dataset/"
    )]
    Pseudolabel(PseudolabelArgs),
    /// Source and target networks: import pretrained PyTorch weights to ONNX.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Train the target model (ESPNetv2 with the auxiliary branch) on pseudo-labels: rounds of
    /// epochs, uncertainty-weighted loss, prototype-based label updates, checkpoints, ONNX.
    #[command(
        after_help = "Examples:\n  ghlog train dataset/ -o run/ --val labels/\n  ghlog train run.pseudo.mcap -o run/ --labels hand-labels/ --rounds 2 --epochs 5"
    )]
    Train(TrainArgs),
    /// Run one trained model over a log and write `T/segmentation` (+ colorized) into a new
    /// MCAP, as `ghlog pseudolabel` writes its labels.
    #[command(
        after_help = "Example:\n  ghlog segment run.mcap --model run/target.onnx -o run.segment.mcap --maps"
    )]
    Segment(SegmentArgs),
    /// Write a manifest of input logs (path, size, SHA-256, output directory), one line per
    /// log, for sharded runs (`--manifest M --shard-index I --shard-count N`).
    #[command(
        after_help = "Examples:\n  ghlog plan logs/ -o manifest.jsonl --out-dir out/\n  ghlog pseudolabel --manifest manifest.jsonl --shard-index 0 --shard-count 4 --models models.json"
    )]
    Plan(PlanArgs),
    /// Pick the frames of pseudo-label MCAPs most worth hand-labelling next (source
    /// disagreement, low confidence, flicker, rare classes; spread over time and logs) and write
    /// them with their pseudo-labels.
    #[command(
        after_help = "Example:\n  ghlog pseudolabel run.mcap --models models.json --keep-sources --maps -o run.pseudo.mcap\n  ghlog select run.pseudo.mcap --count 20 --min-gap 2 -o to-label/"
    )]
    Select(SelectArgs),
    /// Write frames and their pseudo-labels (a `select` or `pseudolabel --export` directory) as
    /// pre-annotations for CVAT ("Segmentation mask 1.1") or Label Studio (tasks + config).
    #[command(
        after_help = "Examples:\n  ghlog export-labels to-label/ --format cvat -o to-label.cvat/\n  ghlog export-labels to-label/ --format label-studio -o to-label.ls/"
    )]
    ExportLabels(ExportLabelsArgs),
    /// Turn a corrected CVAT or Label Studio export back into `<log_time_ns>.png` class-id
    /// labels for `score --gt`, `train --val` and `train --labels`.
    #[command(
        after_help = "Examples:\n  ghlog import-labels corrected.cvat/ --format cvat -o hand-labels/\n  ghlog import-labels project-export.json --format label-studio -o hand-labels/"
    )]
    ImportLabels(ImportLabelsArgs),
    /// Run one of the paper's studies (or a spec of your own) on your logs: every cell
    /// pseudo-labels the training logs, trains, segments the held-out test logs and scores them
    /// against their hand labels; the table, CSV, results and a chart go to `-o`.
    #[command(
        after_help = "Studies (the paper's tables): sources (2), fusion (5), update (6), ablation (7), alpha (8).\n\nExamples:\n  ghlog experiment sources --models models.json --train run1.mcap run2.mcap --test run3.mcap --gt labels/ -o study-sources/ --quick\n  ghlog experiment fusion --models models.json --train run.mcap --train-end 40s --test run.mcap --test-start 40s --gt labels/ -o study-fusion/\n  ghlog experiment --spec my-grid.json --models models.json --train a.mcap --test b.mcap --gt labels/ -o study/ --cells-shard 0 --cell-count 4\n  ghlog experiment merge study-0/ study-1/ study-2/ study-3/ -o study/"
    )]
    Experiment(ExperimentArgs),
    /// Write a Foxglove layout for the topics a log has: each camera with the label views ghlog
    /// wrote beside it (overlay, labels, agreement, confidence, segmentation, sources).
    #[command(
        after_help = "Example:\n  ghlog layout run.pseudo.mcap -o layout.json   # then import layout.json in Foxglove"
    )]
    Layout(LayoutArgs),
}

#[derive(Subcommand)]
pub enum ExperimentCommand {
    /// Assemble a study from the directories of its shards (`--cells-shard I --cell-count N`).
    #[command(after_help = "Example:\n  ghlog experiment merge study-0/ study-1/ -o study/")]
    Merge(ExperimentMergeArgs),
}

#[derive(Args)]
pub struct ExperimentMergeArgs {
    /// The shards' study directories.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Where the whole study's table and results go (new, empty, or a study's directory).
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// The results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct ExperimentArgs {
    #[command(subcommand)]
    pub command: Option<ExperimentCommand>,
    /// The study: `sources`, `fusion`, `update`, `ablation` or `alpha` (or `--spec FILE`).
    #[arg(required_unless_present = "spec", conflicts_with = "spec")]
    pub study: Option<String>,
    /// A study of your own: a JSON spec of cells (`schemas/experiment-spec.schema.json`).
    #[arg(long, value_name = "FILE.json")]
    pub spec: Option<PathBuf>,
    /// The source models config (as for `ghlog pseudolabel --models`).
    #[arg(long, required = true)]
    pub models: Option<PathBuf>,
    /// Training logs (pseudo-labelled, never scored).
    #[arg(long, num_args = 1.., required = true, value_name = "LOG")]
    pub train: Vec<PathBuf>,
    /// Test logs (held out: segmented and scored against `--gt`, never trained on).
    #[arg(long, num_args = 1.., required = true, value_name = "LOG")]
    pub test: Vec<PathBuf>,
    /// The test logs' hand labels: a directory of `<log_time_ns>.png` class ids, or a manifest.
    #[arg(long, required = true, value_name = "LABELS")]
    pub gt: Option<PathBuf>,
    /// The study's directory: its table, results and every cell's files (a rerun with the same
    /// directory skips finished cells and resumes a killed training).
    #[arg(short, long = "output", visible_alias = "out", required = true)]
    pub out: Option<PathBuf>,
    /// A short training (ESPNetv2 s=0.5, 256x128 input, 3 rounds of 2 epochs, label update
    /// after round 1, batch 4) so a study finishes in minutes on a laptop CPU; the table says so.
    /// With `--init` the network keeps the weights' scale (`ghlog train`'s 2.0 unless
    /// `--train-opt scale=S`).
    #[arg(long)]
    pub quick: bool,
    /// Pretrained weights every trained cell starts from (as `ghlog train --init`: an ESPNetv2
    /// safetensors, the classifiers fresh); their digest keys the cells and the table names them.
    #[arg(long, value_name = "WEIGHTS")]
    pub init: Option<PathBuf>,
    /// Hand labels of the training logs (`<log_time_ns>.png`, as `--gt`): adds the reference row
    /// of the target trained on them in place of pseudo-labels (the supervised upper bound).
    #[arg(long, value_name = "LABELS")]
    pub train_gt: Option<PathBuf>,
    /// A `ghlog train` option for every cell, `KEY=VALUE` or `KEY` for a flag (e.g.
    /// `epochs=1`, `device=cuda`); a cell's own settings win. Repeatable.
    #[arg(long = "train-opt", value_name = "KEY[=VALUE]")]
    pub train_opts: Vec<String>,
    /// Camera topics, glob patterns (repeatable); default every image topic.
    #[arg(long = "topic", value_name = "GLOB")]
    pub topics: Vec<String>,
    /// First frame of the training logs (as `--start` of `extract`).
    #[arg(long, allow_hyphen_values = true, value_name = "T", value_parser = parse_time_text)]
    pub train_start: Option<String>,
    /// Last frame of the training logs (inclusive).
    #[arg(long, allow_hyphen_values = true, value_name = "T", value_parser = parse_time_text)]
    pub train_end: Option<String>,
    /// First frame of the test logs.
    #[arg(long, allow_hyphen_values = true, value_name = "T", value_parser = parse_time_text)]
    pub test_start: Option<String>,
    /// Last frame of the test logs (inclusive).
    #[arg(long, allow_hyphen_values = true, value_name = "T", value_parser = parse_time_text)]
    pub test_end: Option<String>,
    /// Run even when hand-labelled test frames are training frames too (the table says how
    /// many; the figures are then not held-out).
    #[arg(long)]
    pub allow_overlap: bool,
    /// This shard's cells: those `k` with `k % N == I` (default: `JOB_COMPLETION_INDEX`,
    /// `SLURM_ARRAY_TASK_ID` or `AWS_BATCH_JOB_ARRAY_INDEX` when `--shard-count` is given).
    #[arg(long = "shard-index", visible_alias = "cells-shard", value_name = "I")]
    pub cells_shard: Option<usize>,
    /// Shards the cells are spread over.
    #[arg(long = "shard-count", visible_alias = "cell-count", value_name = "N")]
    pub cell_count: Option<usize>,
    /// CPU threads of every command (0: one per core; `GHLOG_THREADS` sets the default, as on a shared machine).
    #[arg(long, default_value_t = 0, env = "GHLOG_THREADS")]
    pub threads: usize,
    /// The ONNX Runtime library (default: `ORT_DYLIB_PATH`, else the wheel in `.ort/`).
    #[arg(long, value_name = "PATH")]
    pub ort_lib: Option<PathBuf>,
    /// The results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct LayoutArgs {
    /// The log (typically `ghlog pseudolabel` or `ghlog segment` output).
    pub log: PathBuf,
    /// The layout file to write.
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// Target classes, for the colour map's range over the raw label ids.
    #[arg(long, default_value_t = 3)]
    pub classes: usize,
    /// Replace an existing layout file.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum AnnotationFormat {
    /// CVAT "Segmentation mask 1.1" (PASCAL VOC segmentation with `labelmap.txt`).
    Cvat,
    /// Label Studio brush labels (tasks JSON with predictions, labelling config XML).
    LabelStudio,
}

#[derive(Args)]
pub struct ExportLabelsArgs {
    /// A `ghlog select -o` or `ghlog pseudolabel --export` directory.
    pub dir: PathBuf,
    /// The annotation tool.
    #[arg(long, value_enum)]
    pub format: AnnotationFormat,
    /// Output directory (new or empty).
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// Class names, ids 0, 1, 2, ... (default: those the directory records).
    #[arg(long, value_delimiter = ',')]
    pub classes: Option<Vec<String>>,
    /// Label Studio: URL prefix of the images in the tasks (default
    /// `/data/local-files/?d=<OUT's name>/`, for Label Studio's local file serving with
    /// OUT's parent as its document root).
    #[arg(long, value_name = "URL")]
    pub image_url: Option<String>,
    /// Write into a directory that holds files.
    #[arg(long)]
    pub overwrite: bool,
    /// The report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct ImportLabelsArgs {
    /// A CVAT "Segmentation mask 1.1" export (unzipped directory) or a Label Studio JSON
    /// export (file).
    pub input: PathBuf,
    /// The annotation tool.
    #[arg(long, value_enum)]
    pub format: AnnotationFormat,
    /// Output directory of `<log_time_ns>.png` labels and a manifest (new or empty); frames of
    /// several recordings go to a folder each, `OUT/<recording>/`.
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// Target class names, ids 0, 1, 2, ... in order.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "plant,artificial_object,ground"
    )]
    pub classes: Vec<String>,
    /// Label Studio: take a task's prediction (the pre-annotation) where nobody annotated it.
    #[arg(long)]
    pub predictions: bool,
    /// Write into a directory that holds files.
    #[arg(long)]
    pub overwrite: bool,
    /// The report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct SelectArgs {
    /// Pseudo-label MCAPs (`ghlog pseudolabel` output; `--keep-sources` and `--maps` give the
    /// disagreement and confidence criteria). Never modified.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// How many frames to choose.
    #[arg(long, short = 'n', default_value_t = 20)]
    pub count: usize,
    /// Output directory (new or empty): `images/`, `labels/`, `manifest.jsonl`, `report.json`.
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// No two chosen frames of one camera of one log closer than this many seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    pub min_gap: f64,
    /// Criteria weights, `criterion=w,...` (disagreement, confidence, flicker, rarity; each 1
    /// unless given; 0 turns one off).
    #[arg(long, value_name = "NAME=W,..")]
    pub weights: Option<ghlog_review::criteria::Weights>,
    /// Read `T/segmentation` labels (`ghlog segment` output) instead of `T/pseudolabel`.
    #[arg(long)]
    pub segmentation: bool,
    /// The logs are camera logs: pseudo-label them first with this models config (with
    /// `--keep-sources --maps`, into `OUT/pseudolabel/<stem>.pseudo.mcap`), then choose.
    #[arg(long, value_name = "FILE", conflicts_with = "segmentation")]
    pub models: Option<PathBuf>,
    /// With `--models`: the fusion of that run.
    #[arg(long, value_enum, default_value_t = FusionArg::Unanimity, requires = "models")]
    pub fusion: FusionArg,
    /// Choose at random (this seed) under the same gap and spread rules: a baseline to compare
    /// the criteria's choice against.
    #[arg(long, value_name = "SEED", conflicts_with = "weights")]
    pub random: Option<u64>,
    /// Write into a directory that holds files.
    #[arg(long)]
    pub overwrite: bool,
    /// The report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct PlanArgs {
    /// Log files (MCAP, ROS 2 `.db3`, ROS 1 `.bag`), or directories searched for them.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// The manifest to write (JSON lines).
    #[arg(short, long, visible_alias = "out")]
    pub output: PathBuf,
    /// Where each log's outputs go (`DIR/<stem>-<sha256 prefix>/`; default `./ghlog-out`).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Replace an existing manifest (never one of the logs).
    #[arg(long)]
    pub overwrite: bool,
    /// The plan as JSON on stdout (logs, bytes, manifest, output directory).
    #[arg(long)]
    pub json: bool,
}

/// Sharded runs over a manifest (`ghlog plan`).
#[derive(Args, Clone, Default)]
pub struct ShardArgs {
    /// Run over the logs of a manifest written by `ghlog plan` instead of one log; outputs go
    /// to each line's `output` directory, with a result record per log.
    #[arg(long, value_name = "M")]
    pub manifest: Option<PathBuf>,
    /// This shard: manifest lines `k` with `k % N == I` (default: `JOB_COMPLETION_INDEX`,
    /// `SLURM_ARRAY_TASK_ID` or `AWS_BATCH_JOB_ARRAY_INDEX`).
    #[arg(long, value_name = "I")]
    pub shard_index: Option<usize>,
    /// Shards in all (default 1).
    #[arg(long, value_name = "N")]
    pub shard_count: Option<usize>,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum UpdateArg {
    /// The initial pseudo-labels throughout.
    Initial,
    /// Once, before round `--update-after` (the paper's choice).
    Once,
    /// Before every round from `--update-after` on.
    EveryRound,
}

/// `ghlog train --schedule`.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ScheduleArg {
    /// The recipe measured on the CamVid split (docs/experiments.md).
    Recipe,
    /// The paper's schedule.
    Paper,
}

/// `ghlog train --lr-schedule`.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum LrScheduleArg {
    /// The same rate throughout (the paper's).
    Fixed,
    /// Half a cosine from `--lr` to zero over the run's steps.
    Cosine,
}

/// `ghlog train --targets`.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum TargetsArg {
    /// The pseudo-label's class at each pixel (the paper's).
    Hard,
    /// The fused class distribution (MS2PL), which `ghlog pseudolabel --fusion soft` writes.
    Soft,
}

/// `ghlog train --keep`.
#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum KeepArg {
    /// The last round's weights.
    Last,
    /// The round with the best validation mIoU (the last of equals).
    Best,
}

#[derive(Args)]
pub struct TrainArgs {
    /// Training data, trained on as one set: `ghlog pseudolabel --export` directories,
    /// pseudo-label MCAPs, or folders of them (a pseudo-labelled bag directory).
    #[arg(required = true, value_name = "DATA")]
    pub data: Vec<PathBuf>,
    /// Output directory (checkpoints, updated labels, validation, `target.onnx`).
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: PathBuf,
    /// Validation hand labels, as `ghlog score --gt` reads them (directory of
    /// `<log_time_ns>.png` or a manifest); scored after every round.
    #[arg(long, value_name = "LABELS")]
    pub val: Option<PathBuf>,
    /// Frames of the validation labels (an export directory or pseudo-label MCAP; default: the
    /// training data's frames with the same log times).
    #[arg(long, value_name = "DATA")]
    pub val_frames: Option<PathBuf>,
    /// Hand labels (`ghlog import-labels` output: `<log_time_ns>.png` or a manifest, or a
    /// folder per recording, `LABELS/<recording>/`, matched to the recording of its name) that
    /// replace the pseudo-labels of their frames and are kept through the label updates; a frame
    /// also in `--val` is refused.
    #[arg(long, value_name = "LABELS")]
    pub labels: Option<PathBuf>,
    /// Class names, ids 0, 1, ... (default: the dataset's).
    #[arg(long, value_delimiter = ',')]
    pub classes: Option<Vec<String>>,
    /// Pretrained weights to start from (safetensors or a PyTorch `.pth`, with EdgeNets / MS2PL key names, e.g. an
    /// ESPNetv2 of `ghlog model import`'s sources); the classifiers start fresh.
    #[arg(long, value_name = "WEIGHTS")]
    pub init: Option<PathBuf>,
    /// ESPNetv2 scale `s` (0.5, 1.0, 1.25, 1.5, 2.0).
    #[arg(long, default_value_t = 2.0)]
    pub scale: f32,
    /// Training input size `WxH` (multiples of 32).
    #[arg(long, value_name = "WxH", default_value = "480x256", value_parser = parse_size)]
    pub input: Size,
    /// Input normalisation mean of `pixel / 255`, RGB (default ImageNet's, as the ESPNetv2
    /// checkpoints of EdgeNets and MS2PL were trained with).
    #[arg(long, value_name = "R,G,B", value_delimiter = ',')]
    pub mean: Option<Vec<f32>>,
    /// Input normalisation std, RGB (default ImageNet's).
    #[arg(long, value_name = "R,G,B", value_delimiter = ',')]
    pub std: Option<Vec<f32>>,
    /// The schedule: `recipe` (the best measured on the CamVid split, docs/experiments.md:
    /// 10 rounds of 1 epoch, no label update, a fixed rate) or `paper` (10 rounds of 5 epochs,
    /// the update after round 3, a fixed rate). `--rounds`, `--epochs`, `--update`,
    /// `--update-after` and `--lr-schedule` override it.
    #[arg(long, value_enum, default_value_t = ScheduleArg::Recipe)]
    pub schedule: ScheduleArg,
    /// Rounds (default: the schedule's).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// Epochs per round (default: the schedule's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Images per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Adam learning rate (at the start, with `--lr-schedule cosine`).
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// How the learning rate moves: `fixed` (the paper's), or `cosine` from `--lr` to zero
    /// over the run's steps (default: the schedule's).
    #[arg(long, value_enum)]
    pub lr_schedule: Option<LrScheduleArg>,
    /// Seed of the initialisation, shuffles and augmentation (a run is a function of it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pseudo-label update strategy (default: the schedule's).
    #[arg(long, value_enum)]
    pub update: Option<UpdateArg>,
    /// Rounds trained before the label update (`--update once`: the update comes before round
    /// N + 1; default: the schedule's). Given without `--update`, it asks for `--update once`.
    #[arg(long)]
    pub update_after: Option<usize>,
    /// What the loss compares the network with: `hard`, the pseudo-label's class (the paper's),
    /// or `soft`, the fused class distribution (MS2PL's soft targets: a pseudo-label log of
    /// `ghlog pseudolabel --fusion soft`; the uncertainty weighting applies as to hard labels;
    /// hand labels and updated labels stay hard).
    #[arg(long, value_enum, default_value_t = TargetsArg::Hard)]
    pub targets: TargetsArg,
    /// Plain cross entropy instead of the uncertainty-weighted loss (eq. 7).
    #[arg(long)]
    pub no_loss_weighting: bool,
    /// Update labels by the model's argmax, without prototype-based denoising (eq. 8-10).
    #[arg(long)]
    pub no_denoising: bool,
    /// Confidence thresholding in label updates: keep a label where the model's max
    /// probability exceeds this.
    #[arg(long, default_value_t = 0.9)]
    pub confidence: f32,
    /// No confidence thresholding.
    #[arg(long)]
    pub no_confidence: bool,
    /// Threshold alpha of the denoised update (eq. 9).
    #[arg(long, default_value_t = 0.9)]
    pub alpha: f32,
    /// Temperature tau of the prototype weights (eq. 10).
    #[arg(long, default_value_t = 1.0)]
    pub tau: f32,
    /// No horizontal flips.
    #[arg(long)]
    pub no_flip: bool,
    /// Largest zoom of the random scale crop (1: no cropping).
    #[arg(long, default_value_t = 1.5)]
    pub zoom_max: f32,
    /// Which round becomes the model: `last` (the paper's), or `best` by the validation mIoU
    /// (needs `--val`; the report says which round and why).
    #[arg(long, value_enum, default_value_t = KeepArg::Last)]
    pub keep: KeepArg,
    /// Continue the run in `--out` after its last complete epoch.
    #[arg(long)]
    pub resume: bool,
    /// Which labelled frames of a pseudo-label MCAP to train on.
    #[command(flatten)]
    pub select: SelectionArgs,
    /// CPU threads (0: one per core; `GHLOG_THREADS` sets the default, as on a shared machine).
    #[arg(long, default_value_t = 0, env = "GHLOG_THREADS")]
    pub threads: usize,
    /// Where to train: `cpu`, or `cuda` / `cuda:N` (an NVIDIA GPU), on libtorch in the
    /// `ghlog-torch-train` process beside `ghlog`.
    #[arg(long, default_value = "cpu")]
    pub device: ghlog_train::train::TrainDevice,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

/// A network input size, `WxH` (`--input` of `train` and `model import`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Size {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

/// A time option a study passes on to its cells' commands as typed, checked here (a bad time
/// is a usage error before anything runs).
fn parse_time_text(s: &str) -> Result<String, String> {
    TimeBound::parse(s).map(|_| s.to_string())
}

/// A positive, finite rate in hertz.
fn parse_rate(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(hz) if hz.is_finite() && hz > 0.0 => Ok(hz),
        _ => Err("expected a positive rate in frames per second, such as `2` or `0.5`".into()),
    }
}

/// `WxH` as a [`Size`].
fn parse_size(s: &str) -> Result<Size, String> {
    let parsed = s
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)));
    match parsed {
        Some((width, height)) => Ok(Size { width, height }),
        None => Err("expected a size `WxH`, such as `480x256`".into()),
    }
}

#[derive(Args)]
pub struct SegmentArgs {
    /// Input logs, never modified: MCAP, ROS 2 `.db3` and ROS 1 `.bag` files, bag directories,
    /// folders of logs.
    #[arg(required_unless_present = "manifest", value_name = "LOG")]
    pub logs: Vec<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
    /// A model trained by `ghlog train` (`target.onnx`; its preprocessing and classes are in
    /// its metadata).
    #[arg(long)]
    pub model: PathBuf,
    /// Output: a file for one input file, else a directory (as `pseudolabel -o`). Default:
    /// beside each input, `<stem>.segment.mcap` (a bag: `<bag>.segment/`).
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: Option<PathBuf>,
    /// Camera topics, glob patterns (repeatable); default every colour camera (as
    /// `pseudolabel`).
    #[arg(long = "topic", value_name = "GLOB")]
    pub topics: Vec<String>,
    /// Also write the frames and label PNGs of each input file to `DIR/<file stem>/` (as
    /// `ghlog pseudolabel --export`).
    #[arg(long, value_name = "DIR")]
    pub export: Option<PathBuf>,
    /// Also write `T/segmentation/confidence` (mono8, the model's max softmax probability x
    /// 255) and the agreement maps (as `ghlog pseudolabel --maps`; one source, so 1 or 0).
    #[arg(long)]
    pub maps: bool,
    #[command(flatten)]
    pub run: PipelineArgs,
}

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Build a network from a PyTorch checkpoint (safetensors, original key names, loaded
    /// strictly) and export it to ONNX (opset 18, dynamic batch) for `ghlog pseudolabel`.
    #[command(
        after_help = "Example:\n  ghlog model import espnetv2_s_2.0_city_512x256.pth --arch espnetv2 --classes 20 --input 512x256 -o city.onnx"
    )]
    Import(ImportArgs),
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ArchArg {
    /// ESPNetv2 (sacmehta/EdgeNets; `--aux` for MS2PL's variant with the auxiliary decoder).
    Espnetv2,
    /// ESPNet v1 (sacmehta/ESPNet train/Model.py).
    Espnet,
}

#[derive(Args)]
pub struct ImportArgs {
    /// The checkpoint: a safetensors `state_dict` with PyTorch's key names.
    pub weights: PathBuf,
    /// The network.
    #[arg(long)]
    pub arch: ArchArg,
    /// Output classes (the checkpoint's classifier width).
    #[arg(long)]
    pub classes: usize,
    /// Input size `WxH` baked into the graph (ESPNetv2: multiples of 32; ESPNet: of 8).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub input: Size,
    /// ESPNetv2: MS2PL's layout with the auxiliary decoder; the model gets a second output
    /// `aux`.
    #[arg(long)]
    pub aux: bool,
    /// ESPNetv2 scale `s` (0.5, 1.0, 1.25, 1.5, 2.0).
    #[arg(long, default_value_t = 2.0)]
    pub scale: f32,
    /// ESPNet: blocks at level 2.
    #[arg(long, default_value_t = 2)]
    pub p: usize,
    /// ESPNet: blocks at level 3.
    #[arg(long, default_value_t = 8)]
    pub q: usize,
    /// The ONNX file to write (atomically).
    #[arg(short, long, visible_alias = "out")]
    pub output: PathBuf,
    /// Replace the output if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// The result as JSON on stdout (file, bytes, size, classes, outputs, multiply-adds).
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum FusionArg {
    /// A pixel is labelled only where every source agrees (paper eq. 5).
    Unanimity,
    /// More than half of the sources agree.
    Majority,
    /// Entropy-weighted soft fusion (MS2PL).
    Soft,
    /// Votes weighted by each source's measured per-class reliability (`--reliability`).
    Weighted,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum ReliabilityMetricArg {
    /// Precision per class: of the pixels a source gave the class, the share that are.
    Precision,
    /// IoU per class.
    Iou,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum EncodingArg {
    /// sensor_msgs/msg/Image (ROS 2, cdr).
    Ros2,
    /// sensor_msgs/Image (ROS 1).
    Ros1,
    /// foxglove.RawImage (protobuf).
    FoxgloveProtobuf,
    /// foxglove.RawImage (json).
    FoxgloveJson,
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum DeviceArg {
    /// ONNX Runtime's CPU execution provider.
    Cpu,
    /// The CUDA execution provider (needs a build with `--features cuda`).
    Cuda,
}

/// Which frames of the logs a command takes: the same options, with the same meaning, for
/// `extract`, `pseudolabel` and `segment`.
#[derive(Args)]
pub struct SelectionArgs {
    /// First frame time: seconds from the log start (`12.5`, `1500ms`, `2min`), back from its
    /// end (`-1s`), epoch seconds (`1700000001.5`), nanoseconds (`1700000000000000000`) or
    /// RFC 3339 (`2023-11-14T22:13:21Z`).
    #[arg(long, allow_hyphen_values = true, value_parser = TimeBound::parse)]
    pub start: Option<TimeBound>,
    /// Last frame time (inclusive), same forms as `--start`.
    #[arg(long, allow_hyphen_values = true, value_parser = TimeBound::parse)]
    pub end: Option<TimeBound>,
    /// Take every N-th frame of each topic (after `--hz`).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub every: u32,
    /// Take at most F frames per second of each topic.
    #[arg(long, value_parser = parse_rate)]
    pub hz: Option<f64>,
}

/// `--label-format`.
#[derive(Clone, Copy, ValueEnum)]
pub enum LabelFormatArg {
    /// Greyscale PNG in a `CompressedImage`.
    Png,
    /// Raw `mono8`.
    Raw,
}

/// `--view-format`.
#[derive(Clone, Copy, ValueEnum)]
pub enum ViewFormatArg {
    /// JPEG in a `CompressedImage`.
    Jpeg,
    /// PNG in a `CompressedImage`.
    Png,
    /// Raw `rgb8`.
    Raw,
    /// No colour views.
    None,
}

/// The pipeline's options, shared by `pseudolabel` and `segment`.
#[derive(Args)]
pub struct PipelineArgs {
    #[command(flatten)]
    pub select: SelectionArgs,
    /// Message family of the label channels (default: the camera's).
    #[arg(long, value_enum)]
    pub encoding: Option<EncodingArg>,
    /// Frames per inference batch.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=256))]
    pub batch: u32,
    /// ONNX Runtime threads (0: one per core; `GHLOG_THREADS` sets the default, as on a shared machine).
    #[arg(long, default_value_t = 0, env = "GHLOG_THREADS")]
    pub threads: usize,
    /// The ONNX Runtime library (default: `ORT_DYLIB_PATH`, else the wheel in `.ort/`).
    #[arg(long, value_name = "PATH")]
    pub ort_lib: Option<PathBuf>,
    /// Execution provider.
    #[arg(long, value_enum, default_value_t = DeviceArg::Cpu)]
    pub device: DeviceArg,
    /// How label images (class ids, doubt maps, sources) are written into the log: `png`
    /// (lossless, a fraction of the size) or `raw` (`mono8`).
    #[arg(long, value_enum, default_value_t = LabelFormatArg::Png)]
    pub label_format: LabelFormatArg,
    /// How the colour views (`/color` topics, for eyes) are written: `jpeg` (small), `png`,
    /// `raw` (`rgb8`) or `none` (no views).
    #[arg(long, value_enum, default_value_t = ViewFormatArg::Jpeg)]
    pub view_format: ViewFormatArg,
    /// JPEG quality of the colour views (1-100).
    #[arg(long, value_name = "Q", default_value_t = ghlog_pseudolabel::job::VIEW_JPEG_QUALITY, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub view_quality: u8,
    /// Replace an existing output file.
    #[arg(long)]
    pub overwrite: bool,
    /// Pick up after the last complete frame of a killed run of the same job (its temporary
    /// output beside `-o`) instead of starting over; always on with `--manifest`.
    #[arg(long)]
    pub resume: bool,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct PseudolabelArgs {
    /// Input logs, never modified: MCAP, ROS 2 `.db3` and ROS 1 `.bag` files, bag directories
    /// (a split bag is one recording), folders of logs.
    #[arg(required_unless_present = "manifest", value_name = "LOG")]
    pub logs: Vec<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
    /// Models config (JSON; schema in schemas/models-config.schema.json).
    #[arg(long)]
    pub models: PathBuf,
    /// Output: a file for one input file, else a directory (one output per input file, a bag
    /// directory for a bag). Default: beside each input, `<stem>.pseudo.mcap` (a bag:
    /// `<bag>.pseudo/`; a file of a bag: beside the bag).
    #[arg(short, long = "output", visible_alias = "out")]
    pub out: Option<PathBuf>,
    /// Camera topics to label, glob patterns (repeatable); default every colour camera (depth,
    /// infrared and greyscale topics are skipped, and a camera's compressed twin when its raw
    /// topic is there).
    #[arg(long = "topic", value_name = "GLOB")]
    pub topics: Vec<String>,
    /// Fusion strategy.
    #[arg(long, value_enum, default_value_t = FusionArg::Unanimity)]
    pub fusion: FusionArg,
    /// A source's vote for a class counts only where its max softmax probability is at least
    /// the threshold: one for every class (`0.8`) or per target class (`plant=0.8,ground=0.6`;
    /// classes not named: none). The report's `survival` gives, per class, what it removed.
    #[arg(long, value_name = "T|CLASS=T,..")]
    pub min_confidence: Option<ghlog_pseudolabel::job::MinConfidence>,
    /// Warn (exit 3) when the sources agree on less than this share of the pixels: they do not
    /// fit the camera (docs/commands.md has the figures the default was chosen by); 0 turns
    /// the check off.
    #[arg(long, value_name = "SHARE", default_value_t = ghlog_pseudolabel::agreement::LOW_AGREEMENT)]
    pub min_agreement: f64,
    /// Also write each source's converted prediction as `T/source/<name>`.
    #[arg(long)]
    pub keep_sources: bool,
    /// `--fusion weighted`: the sources' per-class reliability, measured on hand-labelled
    /// frames by `ghlog score --reliability-out FILE` (each source scored under its name in the
    /// models config).
    #[arg(long, value_name = "FILE")]
    pub reliability: Option<PathBuf>,
    /// `--fusion weighted`: which figure of the reliability file weighs a vote.
    #[arg(long, value_enum, default_value_t = ReliabilityMetricArg::Precision)]
    pub reliability_metric: ReliabilityMetricArg,
    /// `--fusion weighted`: the least share of a class's total reliability that must vote for
    /// it (0..1); below it the pixel stays unlabelled.
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub min_support: f32,
    /// Also write the doubt maps: `T/pseudolabel/agreement` (mono8, sources agreeing with the
    /// fused class), `T/pseudolabel/agreement/color` (red to green over the frame) and
    /// `T/pseudolabel/confidence` (mono8, the fused label's confidence x 255).
    #[arg(long)]
    pub maps: bool,
    /// Also write the training dataset (frames, pseudo-label PNGs, manifest) of each input
    /// file to `DIR/<file stem>/`; `ghlog train DIR` reads them all.
    #[arg(long, value_name = "DIR")]
    pub export: Option<PathBuf>,
    #[command(flatten)]
    pub run: PipelineArgs,
}

#[derive(Args)]
pub struct ScoreMergeArgs {
    /// Partials written by `ghlog score --partial` (or by an earlier merge).
    #[arg(required = true)]
    pub partials: Vec<PathBuf>,
    #[command(flatten)]
    pub out: ScoreOutputs,
}

#[derive(Subcommand)]
pub enum ScoreCommand {
    /// Combine score partials (confusion matrices) of shards into one report, equal to a
    /// single run over all their frames.
    #[command(after_help = "Example:\n  ghlog score merge partials/*.json --json")]
    Merge(ScoreMergeArgs),
}

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct ScoreArgs {
    #[command(subcommand)]
    pub command: Option<ScoreCommand>,
    /// Ground truth: a directory of `<log_time_ns>.png` class-id labels, or a manifest
    /// (`.jsonl` with `log_time_ns` and `file`).
    #[arg(long, required = true)]
    pub gt: Option<PathBuf>,
    /// A prediction, repeatable: `NAME=DIR`, `NAME=manifest.jsonl` or `NAME=LOG.mcap:TOPIC`.
    #[arg(long = "pred", value_name = "NAME=PATH[:TOPIC]", required = true)]
    pub preds: Vec<String>,
    /// Target class names, ids 0, 1, 2, ... in order.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "plant,artificial_object,ground"
    )]
    pub classes: Vec<String>,
    /// Label id of pixels that are not scored (ground truth) or unlabelled (prediction).
    #[arg(long, default_value_t = 255)]
    pub ignore: u8,
    /// Colour table for RGB ground-truth masks: JSON from `#rrggbb` (or `r,g,b`) to class id.
    #[arg(long, value_name = "FILE.json")]
    pub gt_colors: Option<PathBuf>,
    /// A prediction whose size differs from its label is an error (default: resized, nearest).
    #[arg(long)]
    pub strict: bool,
    /// Include per-frame figures in `--json`.
    #[arg(long)]
    pub per_frame: bool,
    #[command(flatten)]
    pub out: ScoreOutputs,
}

/// The report files of `score` and `score merge`.
#[derive(Args)]
pub struct ScoreOutputs {
    /// Write the confusion matrices (a partial for `ghlog score merge`, which is associative
    /// and commutative: a merge's partial merges again) to this file.
    #[arg(long, value_name = "FILE.json")]
    pub partial: Option<PathBuf>,
    /// Also write each prediction's per-class precision and IoU here: the reliability file
    /// of `ghlog pseudolabel --fusion weighted --reliability` (name each source's prediction as
    /// in the models config).
    #[arg(long, value_name = "FILE.json")]
    pub reliability_out: Option<PathBuf>,
    /// Draw the confusion matrices and a per-class IoU bar chart into this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write the table as CSV to this file.
    #[arg(long, value_name = "FILE.csv")]
    pub csv: Option<PathBuf>,
    /// Replace existing `--csv`, `--plot` and `--partial` files.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Args)]
pub struct InfoArgs {
    /// Log files (MCAP, ROS 2 `.db3`, ROS 1 `.bag`), bag directories, folders of logs: each
    /// recording reported, then the total.
    #[arg(required = true)]
    pub logs: Vec<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Print the metadata records (all, or those named NAME, e.g. `ghlog.pseudolabel`: the
    /// provenance of a pseudo-label log) instead of the summary.
    #[arg(long, value_name = "NAME", num_args = 0..=1, default_missing_value = "")]
    pub metadata: Option<String>,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum FormatArg {
    /// Compressed payloads byte for byte; raw frames as PNG.
    Keep,
    /// PNG for everything (lossless).
    Png,
    /// JPEG (JPEG payloads byte for byte, everything else encoded, lossy).
    Jpeg,
    /// Uncompressed Netpbm (`.ppm` colour, `.pgm` grey; lossless, the quickest to write, about
    /// 6 MB a 1080p colour frame).
    Pnm,
}

#[derive(Args)]
pub struct ExtractArgs {
    /// Log files (MCAP, ROS 2 `.db3`, ROS 1 `.bag`) or directories of them (a split bag),
    /// read as one timeline.
    #[arg(required_unless_present = "manifest")]
    pub logs: Vec<PathBuf>,
    #[command(flatten)]
    pub shard: ShardArgs,
    /// Output directory (must be empty unless `--overwrite`).
    #[arg(
        short,
        long = "output",
        visible_alias = "out",
        required_unless_present = "manifest"
    )]
    pub out: Option<PathBuf>,
    /// Topics to extract, glob patterns (repeatable); default: every image topic.
    #[arg(long = "topic", value_name = "GLOB")]
    pub topics: Vec<String>,
    #[command(flatten)]
    pub select: SelectionArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = FormatArg::Keep)]
    pub format: FormatArg,
    /// JPEG quality when frames are encoded as JPEG.
    #[arg(long, default_value_t = 95, value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
    /// Write into a non-empty output directory, replacing files of the same name.
    #[arg(long)]
    pub overwrite: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct CompletionsArgs {
    /// The shell.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}
