//! Where the outputs of `pseudolabel` and `segment` go, for the logs a user names: one file
//! and `-o FILE` as before; several logs, a folder or a bag directory into `-o DIR` (one
//! output per input file; a bag directory's outputs make a bag directory with its own
//! `metadata.yaml`). Without `-o`, each output goes beside its input, and never into a bag
//! directory: a file of a bag gets its output beside the bag. `--export DIR` writes one
//! export per input file, `DIR/<file stem>/`, whatever the inputs: one layout for a file, a
//! bag and a folder, which `train`, `score` and `export-labels` read as `DIR` or one export.

use std::path::{Path, PathBuf};

use ghlog_mcap::inputs::{expand, Recording};

use crate::Hinted;

/// One input file and its outputs.
#[derive(Debug, Clone)]
pub struct Run {
    /// The input log.
    pub input: PathBuf,
    /// The output log.
    pub output: PathBuf,
    /// The export directory, if asked for.
    pub export: Option<PathBuf>,
}

/// An output bag: the input bag, the output directory, its files in order.
#[derive(Debug, Clone)]
pub struct OutputBag {
    /// The input bag directory.
    pub input: PathBuf,
    /// The output bag directory.
    pub dir: PathBuf,
    /// Its files, in the input's order.
    pub files: Vec<PathBuf>,
}

/// Every run of a command, and the bags they make.
#[derive(Debug, Clone, Default)]
pub struct Outputs {
    /// The runs, in the order of the inputs.
    pub runs: Vec<Run>,
    /// The output bags (written once their files are).
    pub bags: Vec<OutputBag>,
}

fn stem(p: &Path) -> String {
    ghlog_fleet::plan::file_stem(p)
}

fn name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into())
}

/// The name of an output bag's file for an input bag's file: the same name, as MCAP (a `.db3`
/// bag's `x_0.db3` gives `x_0.mcap`).
fn bag_file_name(p: &Path) -> String {
    if p.extension().is_some_and(|e| e == "mcap") {
        name(p)
    } else {
        format!("{}.mcap", stem(p))
    }
}

/// The folder an input's default output goes to: beside it, or beside its bag directory.
fn default_dir(input: &Path) -> PathBuf {
    let at = ghlog_mcap::bag::bag_of(input).unwrap_or(input);
    at.parent().map(Path::to_path_buf).unwrap_or_default()
}

/// Plans the outputs of `logs` (`suffix`: `pseudo`, `segment`), printing a note for each of
/// ghlog's own outputs a folder held (never read as an input).
pub fn plan(
    logs: &[PathBuf],
    out: Option<&Path>,
    export: Option<&Path>,
    suffix: &str,
) -> Result<Outputs, Hinted> {
    let inputs = expand(logs).map_err(anyhow::Error::from)?;
    for l in &inputs.left_out {
        errln!("{}", l.note());
    }
    let mut plan = Outputs::default();
    let single = match inputs.recordings.as_slice() {
        [r] => !r.bag && logs.iter().all(|l| !l.is_dir()) && !out.is_some_and(Path::is_dir),
        _ => false,
    };
    if single {
        let input = inputs.files().into_iter().next().unwrap_or_default();
        let output = match out {
            Some(o) => o.to_path_buf(),
            None => default_dir(&input).join(format!("{}.{suffix}.mcap", stem(&input))),
        };
        // One layout for every input: the export of a log is `DIR/<log>/`.
        let export = export.map(|e| e.join(stem(&input)));
        plan.runs.push(Run {
            input,
            output,
            export,
        });
        return Ok(plan);
    }
    if let Some(o) = out.filter(|o| o.is_file()) {
        return Err(Hinted::usage(anyhow::anyhow!(
            "`-o {}` is a file, but the inputs are several logs: name a directory (one output per input file goes into it)",
            o.display()
        )));
    }
    for Recording { path, files, bag } in inputs.recordings {
        if bag {
            let parent = out
                .map(Path::to_path_buf)
                .unwrap_or_else(|| default_dir(&path));
            let dir = parent.join(format!("{}.{suffix}", name(&path)));
            let outputs: Vec<PathBuf> = files.iter().map(|f| dir.join(bag_file_name(f))).collect();
            for (f, o) in files.iter().zip(&outputs) {
                plan.runs.push(Run {
                    input: f.clone(),
                    output: o.clone(),
                    export: export.map(|e| e.join(stem(f))),
                });
            }
            plan.bags.push(OutputBag {
                input: path,
                dir,
                files: outputs,
            });
        } else {
            let dir = out
                .map(Path::to_path_buf)
                .unwrap_or_else(|| default_dir(&path));
            plan.runs.push(Run {
                output: dir.join(format!("{}.{suffix}.mcap", stem(&path))),
                export: export.map(|e| e.join(stem(&path))),
                input: path,
            });
        }
    }
    // Two inputs of one name would write one output.
    let mut seen = std::collections::BTreeSet::new();
    for r in &plan.runs {
        if !seen.insert(r.output.clone()) {
            return Err(Hinted::usage(anyhow::anyhow!(
                "two inputs would write `{}`: run them into separate `-o` directories",
                r.output.display()
            )));
        }
    }
    Ok(plan)
}

/// Creates the folders the outputs go to.
pub fn create_dirs(plan: &Outputs) -> Result<(), Hinted> {
    for r in &plan.runs {
        if let Some(d) = r.output.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs_err::create_dir_all(d).map_err(anyhow::Error::from)?;
        }
    }
    Ok(())
}

/// The folders the runs of `plan` may create that do not exist yet: each output's folder, each
/// export folder, and the missing folders above them, deepest first.
pub fn missing_dirs(plan: &Outputs) -> Vec<PathBuf> {
    let mut dirs = std::collections::BTreeSet::new();
    let wanted = plan.runs.iter().flat_map(|r| {
        r.output
            .parent()
            .map(Path::to_path_buf)
            .into_iter()
            .chain(r.export.clone())
    });
    for d in wanted {
        let mut at = Some(d.as_path());
        while let Some(p) = at.filter(|p| !p.as_os_str().is_empty() && !p.exists()) {
            dirs.insert(p.to_path_buf());
            at = p.parent();
        }
    }
    let mut dirs: Vec<PathBuf> = dirs.into_iter().collect();
    dirs.sort_by_key(|d| std::cmp::Reverse(d.components().count()));
    dirs
}

/// Removes those of `dirs` (deepest first) that hold no file, only empty folders if any: a
/// failed run leaves no folder it made and did not fill (they did not exist before it, so
/// nothing else is in them).
pub fn remove_empty(dirs: &[PathBuf]) {
    fn holds_no_file(d: &Path) -> bool {
        std::fs::read_dir(d).is_ok_and(|entries| {
            entries
                .filter_map(Result::ok)
                .all(|e| e.file_type().is_ok_and(|t| t.is_dir()) && holds_no_file(&e.path()))
        })
    }
    for d in dirs {
        if d.is_dir() && holds_no_file(d) {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}

/// Writes each output bag's `metadata.yaml`, once its files are written.
pub fn finish_bags(plan: &Outputs) -> Result<(), Hinted> {
    for b in &plan.bags {
        ghlog_mcap::bag::write_metadata(&b.input, &b.dir, &b.files).map_err(anyhow::Error::from)?;
        errln!(
            "bag `{}`: {}, `{}` written",
            b.dir.display(),
            crate::commands::count(b.files.len() as u64, "file"),
            ghlog_mcap::bag::METADATA_YAML
        );
    }
    Ok(())
}
