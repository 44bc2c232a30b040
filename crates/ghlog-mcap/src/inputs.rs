//! Logs as a user names them: log files (MCAP, a ROS 2 bag's `.db3`, a ROS 1 `.bag`,
//! [`crate::foreign`]), rosbag2 bag directories (one recording split into files, in the order of
//! its `metadata.yaml`, in MCAP or sqlite3 storage) and folders of logs, searched recursively:
//! each log file of a folder by name, then each of its sub-folders by name (a bag directory as
//! one recording, any other folder searched in turn; folders whose name starts with `.` are
//! not). Files that ghlog wrote (known by their `ghlog.<job>` metadata record, not by their
//! name) are left out of a folder that holds other logs, so a run's output is never read as its
//! input; a file named on its own, and a folder of ghlog's outputs alone (an output bag, a
//! run's `-o` folder), are read. A bag file that rosbag2 compressed whole (`.mcap.zstd`, `.db3.zstd`) is left out with
//! a note saying how to decompress it.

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
    /// The ghlog job that wrote it (`pseudolabel`, `segmentation`), or for a log ghlog does
    /// not read, what it is (`zstd`: a bag file compressed whole).
    pub job: String,
}

/// The extensions of the log files a folder is searched for.
pub const LOG_EXTENSIONS: [&str; 3] = ["mcap", "db3", "bag"];

/// Whether a path names a log file by its extension (`.mcap`, `.db3`, `.bag`).
pub fn is_log_name(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| LOG_EXTENSIONS.contains(&e))
}

/// Whether a path is named like a bag that is not MCAP (`.db3`, `.bag`).
fn is_foreign_name(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "db3" || e == "bag")
}

/// Whether a `.db3` or `.bag` file is one, by its first bytes.
fn is_bag_file(path: &Path) -> bool {
    is_foreign_name(path)
        && path.is_file()
        && std::fs::File::open(path)
            .and_then(|mut f| crate::foreign::Kind::of(&mut f))
            .is_ok_and(|k| k.is_some())
}

/// What a log file that ghlog does not read is, from its name: a bag file that rosbag2
/// compressed whole (`compression_mode: file`).
fn other_log_kind(path: &Path) -> Option<&'static str> {
    let name = path.file_name()?.to_str()?;
    (name.ends_with(".mcap.zstd") || name.ends_with(".db3.zstd")).then_some("zstd")
}

impl LeftOut {
    /// Whether it is one of ghlog's outputs (not a log ghlog cannot read).
    pub fn is_output(&self) -> bool {
        matches!(self.job.as_str(), "pseudolabel" | "segmentation")
    }

    /// The note a command prints for it.
    pub fn note(&self) -> String {
        let path = self.path.display();
        match self.job.as_str() {
            "not-a-bag" => format!(
                "note: `{path}` left out: named like a ROS bag, but it is neither a ROS 2 sqlite3 database nor a ROS 1 bag"
            ),
            "zstd" => format!(
                "note: `{path}` left out: a bag file compressed whole with zstd; decompress it first (`zstd -d {path}`, or `ros2 bag decompress` on its bag directory)"
            ),
            job => format!(
                "note: `{path}` left out: it is an output of `ghlog {}` (name it on its own to read it)",
                if job == "segmentation" { "segment" } else { job }
            ),
        }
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
        let (before, notes) = (out.recordings.len(), out.left_out.len());
        expand_dir(input, true, leave_out_outputs, &mut out)?;
        let outputs_only = out.recordings.len() == before
            && out
                .left_out
                .get(notes..)
                .unwrap_or_default()
                .iter()
                .any(LeftOut::is_output);
        if outputs_only {
            // A folder of ghlog's outputs alone (a run's `-o` folder): those are what was
            // named.
            out.left_out.truncate(notes);
            expand_dir(input, true, false, &mut out)?;
        }
        if out.recordings.len() == before {
            let other = out
                .left_out
                .get(notes..)
                .unwrap_or_default()
                .iter()
                .find(|l| !l.is_output())
                .map(|l| {
                    l.note()
                        .trim_start_matches("note: ")
                        .replacen(" left out: ", " is ", 1)
                });
            return Err(ReadError::EmptyDirectory {
                path: input.clone(),
                other,
            });
        }
    }
    Ok(out)
}

/// The recordings of a directory (see the module's rules); `top`: the directory the user named.
fn expand_dir(
    dir: &Path,
    top: bool,
    leave_out_outputs: bool,
    out: &mut Inputs,
) -> Result<(), ReadError> {
    let mut entries: Vec<PathBuf> = fs_err::read_dir(dir)
        .map_err(|e| ReadError::Open {
            path: dir.to_path_buf(),
            source: e,
        })?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .collect();
    entries.sort_by_key(|p| crate::read::natural_key(p));
    let mut files = Vec::new();
    let mut outputs = Vec::new();
    let mut subdirs = Vec::new();
    for p in entries {
        if p.is_dir() {
            let hidden = p
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with('.'));
            if !hidden {
                subdirs.push(p);
            }
        } else if (p.extension().is_some_and(|e| e == "mcap") && p.is_file()) || is_bag_file(&p) {
            match leave_out_outputs.then(|| written_by_ghlog(&p)).flatten() {
                Some(job) => outputs.push(LeftOut { path: p, job }),
                None => files.push(p),
            }
        } else if is_foreign_name(&p) && p.is_file() {
            // Named like a bag, but its first bytes are neither SQLite's nor `#ROSBAG`.
            out.left_out.push(LeftOut {
                path: p,
                job: "not-a-bag".to_string(),
            });
        } else if let Some(kind) = other_log_kind(&p).filter(|_| p.is_file()) {
            out.left_out.push(LeftOut {
                path: p,
                job: kind.to_string(),
            });
        }
    }
    if files.is_empty() && top && (crate::bag::is_bag(dir) || subdirs.is_empty()) {
        // A folder of ghlog's outputs alone (an output bag): those are what was named.
        files = std::mem::take(&mut outputs)
            .into_iter()
            .map(|l| l.path)
            .collect();
    }
    out.left_out.extend(outputs);
    if crate::bag::is_bag(dir) {
        if files.is_empty() {
            return Ok(());
        }
        let listed = crate::bag::listed_files(dir);
        let mut ordered: Vec<PathBuf> = listed.into_iter().filter(|f| files.contains(f)).collect();
        let rest: Vec<PathBuf> = files.into_iter().filter(|f| !ordered.contains(f)).collect();
        ordered.extend(rest);
        out.recordings.push(Recording {
            path: dir.to_path_buf(),
            files: ordered,
            bag: true,
        });
        return Ok(());
    }
    out.recordings.extend(files.into_iter().map(|f| Recording {
        path: f.clone(),
        files: vec![f],
        bag: false,
    }));
    for sub in subdirs {
        expand_dir(&sub, false, leave_out_outputs, out)?;
    }
    Ok(())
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
