//! Logs as a user names them: MCAP files, rosbag2 bag directories (one recording split into
//! files, in the order of its `metadata.yaml`) and folders of logs (each `.mcap` file in it,
//! by name). Files that ghlog wrote (known by their `ghlog.<job>` metadata record, not by
//! their name) are left out of a directory that holds other logs, so a run's output is never
//! read as its input; a file named on its own, and a folder of ghlog's outputs alone (an
//! output bag), are read.

use std::path::{Path, PathBuf};

use crate::read::{LogFile, LogSet};
use crate::ReadError;

/// One recording: a file, or a bag directory's files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recording {
    /// What the user named: the file, or the bag directory.
    pub path: PathBuf,
    /// Its files, in order.
    pub files: Vec<PathBuf>,
    /// Whether `path` is a rosbag2 bag directory.
    pub bag: bool,
}

/// A file of a directory that was not read, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeftOut {
    /// The file.
    pub path: PathBuf,
    /// The ghlog job that wrote it (`pseudolabel`, `segmentation`).
    pub job: String,
}

impl LeftOut {
    /// The note a command prints for it.
    pub fn note(&self) -> String {
        format!(
            "note: `{}` left out: it is an output of `ghlog {}` (name it on its own to read it)",
            self.path.display(),
            if self.job == "segmentation" {
                "segment"
            } else {
                &self.job
            }
        )
    }
}

/// What [`expand`] found.
#[derive(Debug, Clone, Default)]
pub struct Inputs {
    /// The recordings, in the order given.
    pub recordings: Vec<Recording>,
    /// ghlog's outputs found in the directories, not read.
    pub left_out: Vec<LeftOut>,
}

impl Inputs {
    /// Every file of every recording, in order.
    pub fn files(&self) -> Vec<PathBuf> {
        self.recordings
            .iter()
            .flat_map(|r| r.files.iter().cloned())
            .collect()
    }
}

/// The ghlog job that wrote a log (`pseudolabel`, `segmentation`), from its `ghlog.<job>`
/// metadata record; `None` for any other log. Only a log with a summary is looked at (ghlog
/// always writes one), so a log without one costs no scan.
pub fn written_by_ghlog(path: &Path) -> Option<String> {
    let log = LogFile::open(path).ok()?;
    log.summary()?;
    let records = log.metadata_records().ok()?;
    records.into_iter().find_map(|(name, _)| {
        name.strip_prefix("ghlog.")
            .filter(|job| matches!(*job, "pseudolabel" | "segmentation"))
            .map(str::to_string)
    })
}

/// Expands what a user named into recordings: a file is one; a bag directory is one, its
/// files in `metadata.yaml`'s order (any other `.mcap` file in it after them, by name); any
/// other directory holds one recording per `.mcap` file, by name. ghlog's outputs in a
/// directory that holds other logs are left out.
pub fn expand(inputs: &[PathBuf]) -> Result<Inputs, ReadError> {
    expand_with(inputs, true)
}

/// [`expand`], keeping ghlog's outputs: what reads them (`ghlog train` on a folder of
/// pseudo-label logs) uses this.
pub fn expand_all(inputs: &[PathBuf]) -> Result<Inputs, ReadError> {
    expand_with(inputs, false)
}

fn expand_with(inputs: &[PathBuf], leave_out_outputs: bool) -> Result<Inputs, ReadError> {
    let mut out = Inputs::default();
    for input in inputs {
        if !input.is_dir() {
            out.recordings.push(Recording {
                path: input.clone(),
                files: vec![input.clone()],
                bag: false,
            });
            continue;
        }
        let mut found: Vec<PathBuf> = fs_err::read_dir(input)
            .map_err(|e| ReadError::Open {
                path: input.clone(),
                source: e,
            })?
            .filter_map(|entry| entry.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
            .collect();
        found.sort_by_key(|p| crate::read::natural_key(p));
        let mut files = Vec::with_capacity(found.len());
        for f in found {
            let output = if leave_out_outputs {
                written_by_ghlog(&f)
            } else {
                None
            };
            match output {
                Some(job) => out.left_out.push(LeftOut { path: f, job }),
                None => files.push(f),
            }
        }
        if files.is_empty() {
            // A folder of ghlog's outputs alone (an output bag): those are what was named.
            let (here, elsewhere): (Vec<LeftOut>, Vec<LeftOut>) = std::mem::take(&mut out.left_out)
                .into_iter()
                .partition(|l| l.path.parent() == Some(input.as_path()));
            out.left_out = elsewhere;
            files = here.into_iter().map(|l| l.path).collect();
        }
        if files.is_empty() {
            return Err(ReadError::EmptyDirectory {
                path: input.clone(),
            });
        }
        if crate::bag::is_bag(input) {
            let listed = crate::bag::listed_files(input);
            let mut ordered: Vec<PathBuf> =
                listed.into_iter().filter(|f| files.contains(f)).collect();
            let rest: Vec<PathBuf> = files.into_iter().filter(|f| !ordered.contains(f)).collect();
            ordered.extend(rest);
            out.recordings.push(Recording {
                path: input.clone(),
                files: ordered,
                bag: true,
            });
        } else {
            out.recordings.extend(files.into_iter().map(|f| Recording {
                path: f.clone(),
                files: vec![f],
                bag: false,
            }));
        }
    }
    Ok(out)
}

impl LogSet {
    /// Opens files and directories as [`expand`] finds them: a bag directory's
    /// files in its `metadata.yaml`'s order, another directory's `*.mcap` files by name
    /// (ghlog's outputs left out).
    pub fn open(inputs: &[PathBuf]) -> Result<Self, ReadError> {
        let paths = expand(inputs)?.files();
        let files = paths
            .iter()
            .map(|p| LogFile::open(p))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { files })
    }
}
