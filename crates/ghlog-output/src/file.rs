//! Atomic files: a temporary file beside the destination, locked while written, published
//! under the final name whole or not at all.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::stale::is_stale;
use crate::{file_name, OutputError};

/// A fresh temporary name beside `dest`.
pub fn temp_name(dest: &Path, tag: &str) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = file_name(dest);
    let pid = std::process::id();
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    if tag.is_empty() {
        dest.with_file_name(format!(".{name}.{pid}-{n}.tmp"))
    } else {
        // The tagged name stays `.<name>.<tag>.<pid>.tmp`: one per job and process, so a
        // resumed run finds it ([`crate::stale::partials_of`]).
        dest.with_file_name(format!(".{name}.{tag}.{pid}.tmp"))
    }
}

/// A file being written under a temporary name; removed when dropped unless published.
pub struct TempFile {
    file: Option<std::fs::File>,
    tmp: PathBuf,
    dest: PathBuf,
}

impl TempFile {
    /// Creates (exclusively) and locks a temporary file for `dest`.
    pub fn create(dest: &Path, tag: &str) -> Result<Self, OutputError> {
        let tmp = temp_name(dest, tag);
        let open = || {
            std::fs::OpenOptions::new()
                .write(true)
                .read(true)
                .create_new(true)
                .open(&tmp)
        };
        let file = match open() {
            // A dead process of the same id left this name (ids are reused): its file is stale.
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && is_stale(&tmp) => {
                let _ = std::fs::remove_file(&tmp);
                open()
            }
            other => other,
        }
        .map_err(|e| OutputError::io(dest, e))?;
        // Held until the file is closed or the process dies: a later run removes only temporary
        // files nobody holds.
        let locked = file.try_lock();
        let guard = Self {
            file: Some(file),
            tmp,
            dest: dest.to_path_buf(),
        };
        locked.map_err(|e| OutputError::io(dest, std::io::Error::from(e)))?;
        Ok(guard)
    }

    /// The open file.
    pub fn file(&mut self) -> &mut std::fs::File {
        // Present until `publish` consumes the guard.
        self.file
            .as_mut()
            .unwrap_or_else(|| unreachable!("TempFile used after publish"))
    }

    /// Takes the open file out (the guard still removes the temporary name when dropped).
    pub fn take_file(&mut self) -> Option<std::fs::File> {
        self.file.take()
    }

    /// The temporary path.
    pub fn path(&self) -> &Path {
        &self.tmp
    }

    /// The destination.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Flushes the file's content to the disk (before publishing an output whose loss on a
    /// power cut would cost a long run; small per-frame files skip it, as before).
    pub fn sync(&mut self) -> Result<(), OutputError> {
        if let Some(f) = self.file.as_mut() {
            f.flush().map_err(|e| OutputError::io(&self.dest, e))?;
            f.sync_all().map_err(|e| OutputError::io(&self.dest, e))?;
        }
        Ok(())
    }

    /// Publishes the file under its final name.
    pub fn publish(mut self, overwrite: bool) -> Result<PathBuf, OutputError> {
        if let Some(f) = self.file.as_mut() {
            f.flush().map_err(|e| OutputError::io(&self.dest, e))?;
        }
        publish(&self.tmp, &self.dest, overwrite)?;
        // Published: nothing left to remove (the lock goes with the file handle).
        self.tmp = PathBuf::new();
        Ok(self.dest.clone())
    }
}

impl Drop for TempFile {
    /// An unpublished file (an error, a panic) leaves nothing behind.
    fn drop(&mut self) {
        if !self.tmp.as_os_str().is_empty() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Gives a complete temporary file its final name: a rename with `overwrite`; otherwise a hard
/// link, which fails if the name exists (so two runs never silently replace each other's
/// output), then the temporary name is removed. On a file system without hard links the
/// existence check and the rename are two steps.
pub fn publish(tmp: &Path, dest: &Path, overwrite: bool) -> Result<(), OutputError> {
    if overwrite {
        return std::fs::rename(tmp, dest).map_err(|e| OutputError::io(dest, e));
    }
    match std::fs::hard_link(tmp, dest) {
        Ok(()) => {
            let _ = std::fs::remove_file(tmp);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            Err(OutputError::Exists(dest.to_path_buf()))
        }
        Err(_) if dest.exists() => Err(OutputError::Exists(dest.to_path_buf())),
        Err(_) => std::fs::rename(tmp, dest).map_err(|e| OutputError::io(dest, e)),
    }
}

/// Writes a whole file atomically: complete under its name, or not there at all.
pub fn write_file(dest: &Path, bytes: &[u8], overwrite: bool) -> Result<(), OutputError> {
    write_file_parts(dest, &[bytes], overwrite)
}

/// [`write_file`] of the concatenation of `parts` (a header and a buffer it would otherwise
/// be copied beside).
pub fn write_file_parts(dest: &Path, parts: &[&[u8]], overwrite: bool) -> Result<(), OutputError> {
    if !overwrite && dest.exists() {
        return Err(OutputError::Exists(dest.to_path_buf()));
    }
    let mut t = TempFile::create(dest, "")?;
    for part in parts {
        t.file()
            .write_all(part)
            .map_err(|e| OutputError::io(dest, e))?;
    }
    t.publish(overwrite).map(|_| ())
}

/// [`write_file`], creating the destination's directory first.
pub fn write_file_in_dir(dest: &Path, bytes: &[u8], overwrite: bool) -> Result<(), OutputError> {
    if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| OutputError::io(dir, e))?;
    }
    write_file(dest, bytes, overwrite)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn publish_without_overwrite_never_replaces_an_existing_file() {
        let d = tempfile::tempdir().unwrap();
        let dest = d.path().join("out.txt");
        write_file(&dest, b"first", false).unwrap();
        let err = write_file(&dest, b"second", false).unwrap_err();
        assert!(matches!(err, OutputError::Exists(_)), "{err}");
        assert_eq!(std::fs::read(&dest).unwrap(), b"first");
        write_file(&dest, b"third", true).unwrap();
        assert_eq!(std::fs::read(&dest).unwrap(), b"third");
        // Nothing temporary is left either way.
        let left: Vec<_> = std::fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(left.len(), 1);
    }

    #[test]
    fn a_temp_file_that_is_not_published_is_removed() {
        let d = tempfile::tempdir().unwrap();
        let dest = d.path().join("out.bin");
        let mut t = TempFile::create(&dest, "").unwrap();
        t.file().write_all(b"partial").unwrap();
        let tmp = t.path().to_path_buf();
        assert!(tmp.exists());
        drop(t);
        assert!(!tmp.exists());
        assert!(!dest.exists());
    }

    #[test]
    fn a_name_a_dead_process_of_the_same_id_left_is_taken_over() {
        let d = tempfile::tempdir().unwrap();
        let dest = d.path().join("out.mcap");
        let left = d
            .path()
            .join(format!(".out.mcap.feedface.{}.tmp", std::process::id()));
        std::fs::write(&left, b"stale").unwrap();
        let t = TempFile::create(&dest, "feedface").unwrap();
        assert_eq!(t.path(), left);
        assert_eq!(std::fs::metadata(&left).unwrap().len(), 0, "a fresh file");
        // A name a live writer holds is not taken over.
        assert!(TempFile::create(&dest, "feedface").is_err());
    }
}
