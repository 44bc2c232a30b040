//! What killed runs left: temporary files whose lock nobody holds, removed ([`remove_stale`],
//! [`remove_stale_in`]) or found to resume from ([`partials_of`]).

use std::path::{Path, PathBuf};

use crate::{file_name, parent_dir};

/// Removes the temporary files that dead writers left for `dest` (their lock is free; never
/// one a live process holds). Returns how many.
pub fn remove_stale(dest: &Path) -> usize {
    let prefix = format!(".{}.", file_name(dest));
    let Ok(rd) = std::fs::read_dir(parent_dir(dest)) else {
        return 0;
    };
    let mut removed = 0;
    for e in rd.filter_map(|e| e.ok()) {
        let n = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = n.strip_prefix(&prefix).and_then(|r| r.strip_suffix(".tmp")) else {
            continue;
        };
        if rest.is_empty() {
            continue;
        }
        // A live writer (this process included: flock locks of two opens conflict) holds it.
        if is_stale(&e.path()) && std::fs::remove_file(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Removes every stale temporary file under `dir` (recursively): what killed runs of a command
/// that writes many files into a directory left. Returns how many.
pub fn remove_stale_in(dir: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in rd.filter_map(|e| e.ok()) {
        let p = e.path();
        let Ok(ft) = e.file_type() else { continue };
        if ft.is_dir() {
            removed += remove_stale_in(&p);
            continue;
        }
        let n = e.file_name().to_string_lossy().into_owned();
        if n.starts_with('.')
            && n.ends_with(".tmp")
            && is_stale(&p)
            && std::fs::remove_file(&p).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// Whether nobody holds the lock of the temporary file `path` (its writer is gone).
pub(crate) fn is_stale(path: &Path) -> bool {
    std::fs::File::open(path).is_ok_and(|f| f.try_lock().is_ok())
}

/// Temporary files that runs of the job `tag` left for `dest` (killed before their rename),
/// largest first: those whose writer is gone (their lock is free), never a file another run is
/// still writing.
pub fn partials_of(dest: &Path, tag: &str) -> Vec<PathBuf> {
    partials_tagged(dest, &format!("{tag}."))
}

/// [`partials_of`] for every job whose tag starts with `tag_prefix` (the same job with other
/// options, when a tag is made of parts).
pub fn partials_tagged(dest: &Path, tag_prefix: &str) -> Vec<PathBuf> {
    let prefix = format!(".{}.{tag_prefix}", file_name(dest));
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(parent_dir(dest))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    let rest = n.strip_prefix(&prefix)?.strip_suffix(".tmp")?;
                    let pid = rest.rsplit('.').next()?.to_string();
                    if pid.parse::<u32>().ok()? == std::process::id() {
                        return None;
                    }
                    if !is_stale(&e.path()) {
                        return None;
                    }
                    Some((e.metadata().map(|m| m.len()).unwrap_or(0), e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    found.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    found.into_iter().map(|(_, p)| p).collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn stale_temp_files_are_removed_but_held_ones_are_not() {
        let d = tempfile::tempdir().unwrap();
        let dest = d.path().join("out.mcap");
        // A dead writer's file: nobody holds its lock.
        let dead = d.path().join(".out.mcap.abcdef.999999999.tmp");
        std::fs::write(&dead, b"x").unwrap();
        // A live writer's file (another handle holds the lock).
        let live = d.path().join(".out.mcap.4242424242-0.tmp");
        std::fs::write(&live, b"y").unwrap();
        let holder = std::fs::File::open(&live).unwrap();
        holder.lock().unwrap();
        assert_eq!(remove_stale(&dest), 1);
        assert!(!dead.exists());
        assert!(live.exists());
        drop(holder);
        assert_eq!(remove_stale_in(d.path()), 1);
        assert!(!live.exists());
    }
}
