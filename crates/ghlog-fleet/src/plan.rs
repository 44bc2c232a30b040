//! `ghlog plan`: a manifest of input logs, one JSON line each (`schemas/plan-line.schema.json`).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::FleetError;

/// One line of a manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Entry {
    /// Position in the manifest (shard `k % N`).
    pub index: usize,
    /// The input log (absolute).
    pub path: PathBuf,
    /// Its size in bytes.
    pub size: u64,
    /// SHA-256 of its content (hex).
    pub sha256: String,
    /// The directory its outputs go to.
    pub output: PathBuf,
}

fn mcap_files(p: &Path, out: &mut Vec<PathBuf>) -> Result<(), FleetError> {
    if p.is_dir() {
        let mut children: Vec<PathBuf> = fs_err::read_dir(p)
            .map_err(|e| FleetError::io(p, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        children.sort();
        for c in children {
            if c.is_dir() {
                mcap_files(&c, out)?;
            } else if ghlog_mcap::inputs::is_log_name(&c) {
                // ghlog's outputs found in a folder are never planned as inputs.
                match ghlog_mcap::inputs::written_by_ghlog(&c) {
                    Some(job) => {
                        eprintln!("{}", ghlog_mcap::inputs::LeftOut { path: c, job }.note())
                    }
                    None => out.push(c),
                }
            }
        }
    } else {
        out.push(p.to_path_buf());
    }
    Ok(())
}

/// The file stem of a log (`log` for a path without one).
pub fn file_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into())
}

/// Plans logs (files, and directories searched for `.mcap` files): canonical, sorted,
/// deduplicated, each with its size, SHA-256 and output directory
/// (`<out_dir>/<stem>-<sha256 prefix>`).
pub fn plan(logs: &[PathBuf], out_dir: &Path) -> Result<Vec<Entry>, FleetError> {
    let mut files = Vec::new();
    for p in logs {
        if !p.exists() {
            return Err(FleetError::Missing(p.clone()));
        }
        mcap_files(p, &mut files)?;
    }
    let mut files: Vec<PathBuf> = files
        .into_iter()
        .map(|f| std::fs::canonicalize(&f).map_err(|e| FleetError::io(&f, e)))
        .collect::<Result<_, _>>()?;
    files.sort();
    files.dedup();
    if files.is_empty() {
        return Err(FleetError::NoLogs(format!("{logs:?}")));
    }
    for f in &files {
        ghlog_mcap::require_file(f)?;
    }
    let digests: Vec<(u64, String)> = files
        .par_iter()
        .map(|f| -> Result<(u64, String), FleetError> {
            let size = fs_err::metadata(f).map_err(|e| FleetError::io(f, e))?.len();
            let sha = ghlog_output::digest::sha256_file(f).map_err(|e| FleetError::io(f, e))?;
            Ok((size, sha))
        })
        .collect::<Result<_, _>>()?;
    let mut used = std::collections::BTreeSet::new();
    let mut entries = Vec::with_capacity(files.len());
    for (i, (f, (size, sha))) in files.iter().zip(digests).enumerate() {
        // The same stem twice (two directories' `run.mcap`) still gets two directories.
        let mut name = format!("{}-{}", file_stem(f), &sha[..12]);
        if !used.insert(name.clone()) {
            name = format!("{name}-{i}");
            used.insert(name.clone());
        }
        entries.push(Entry {
            index: i,
            path: f.clone(),
            size,
            sha256: sha,
            output: out_dir.join(name),
        });
    }
    Ok(entries)
}

/// Whether a file starts with the MCAP magic.
fn is_mcap(path: &Path) -> bool {
    use std::io::Read as _;
    let mut head = [0u8; 8];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| head == mcap_magic())
}

fn mcap_magic() -> [u8; 8] {
    *b"\x89MCAP0\r\n"
}

/// Writes a manifest atomically: never over one of the logs (even with `overwrite`: a shell
/// glob can make a log the `-o`), never over an existing file without `overwrite`.
pub fn write_manifest(path: &Path, entries: &[Entry], overwrite: bool) -> Result<(), FleetError> {
    let logs: Vec<PathBuf> = entries.iter().map(|e| e.path.clone()).collect();
    ghlog_output::check_dest(path, &logs, overwrite)?;
    if is_mcap(path) {
        return Err(FleetError::OverLog(path.to_path_buf()));
    }
    let mut lines = String::new();
    for e in entries {
        lines.push_str(&serde_json::to_string(e).map_err(|e| FleetError::io(path, e.into()))?);
        lines.push('\n');
    }
    ghlog_output::remove_stale(path);
    ghlog_output::write_file(path, lines.as_bytes(), overwrite)?;
    Ok(())
}

/// Reads a manifest.
pub fn read_manifest(path: &Path) -> Result<Vec<Entry>, FleetError> {
    let text = fs_err::read_to_string(path).map_err(|e| FleetError::io(path, e))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str::<Entry>(l).map_err(|source| FleetError::BadManifest {
                path: path.to_path_buf(),
                line: i + 1,
                source,
            })
        })
        .collect()
}
