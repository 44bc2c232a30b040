//! Writing outputs so that nothing is lost: every file is written under a temporary name beside
//! its destination (locked while it is written, removed if the writer fails), then published
//! under its final name. Without `overwrite` publishing never replaces a file that is there, even
//! one another process published a moment earlier (a hard link, which the kernel refuses to make
//! over an existing name); with it, a rename. An output is never one of the command's inputs.
//!
//! Temporary names are `.<name>.<tag>.<pid>.tmp` (`tag` may be empty, then `.<name>.<pid>-<n>.tmp`)
//! so that a later run can find and remove what a killed one left ([`remove_stale`]): a
//! temporary file whose lock nobody holds belongs to a dead writer.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why an output could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The destination exists and `overwrite` was not given.
    #[error("`{0}` exists (pass `--overwrite` to replace it)")]
    Exists(PathBuf),
    /// The destination is one of the inputs.
    #[error("the output `{0}` is one of the inputs: ghlog never writes over an input")]
    IsInput(PathBuf),
    /// The file system refused.
    #[error("cannot write `{path}`: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

impl OutputError {
    fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

fn file_name(dest: &Path) -> String {
    dest.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn parent_dir(dest: &Path) -> PathBuf {
    match dest.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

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
        // resumed run finds it ([`crate::write::partials_of`]).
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
        locked.map_err(|e| OutputError::io(dest, std::io::Error::other(e.to_string())))?;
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
    if !overwrite && dest.exists() {
        return Err(OutputError::Exists(dest.to_path_buf()));
    }
    let mut t = TempFile::create(dest, "")?;
    t.file()
        .write_all(bytes)
        .map_err(|e| OutputError::io(dest, e))?;
    t.publish(overwrite).map(|_| ())
}

/// `img` as PNG bytes (the `image` crate's encoder, its default compression).
pub fn png_bytes(img: &image::DynamicImage) -> Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    Ok(bytes)
}

/// Writes `img` as a PNG file atomically, as [`write_file`] does, creating its directory: the
/// one way ghlog writes mask, frame and chart images.
pub fn write_png(
    dest: &Path,
    img: &image::DynamicImage,
    overwrite: bool,
) -> Result<(), OutputError> {
    let bytes = png_bytes(img).map_err(|e| OutputError::io(dest, std::io::Error::other(e)))?;
    write_file_in_dir(dest, &bytes, overwrite)
}

/// 8-bit pixels, `channels` of them a pixel (1 grey, 3 RGB), as PNG bytes with fast
/// compression: how ghlog writes label images and colour views into logs. `None` when `data`
/// does not hold `width * height * channels` values.
pub fn pixels_png_bytes(width: u32, height: u32, channels: u8, data: &[u8]) -> Option<Vec<u8>> {
    let color = match channels {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        _ => return None,
    };
    if data.len() as u64 != u64::from(width) * u64::from(height) * u64::from(channels) {
        return None;
    }
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().ok()?;
    w.write_image_data(data).ok()?;
    w.finish().ok()?;
    Some(bytes)
}

/// RGB pixels as JPEG bytes at `quality` (1-100). `None` when `rgb` does not hold
/// `width * height * 3` values.
pub fn rgb_jpeg_bytes(width: u32, height: u32, rgb: &[u8], quality: u8) -> Option<Vec<u8>> {
    if rgb.len() as u64 != u64::from(width) * u64::from(height) * 3 {
        return None;
    }
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(rgb, width, height, image::ExtendedColorType::Rgb8)
        .ok()?;
    Some(bytes)
}

/// Writes class ids as a label PNG (`ghlog_labels::png::encode`) atomically, as [`write_png`]
/// does: the one way ghlog writes label image files.
pub fn write_label_png(
    dest: &Path,
    (width, height): (u32, u32),
    ids: &[u8],
    overwrite: bool,
) -> Result<(), OutputError> {
    let bytes = ghlog_labels::png::encode(width, height, ids).ok_or_else(|| {
        OutputError::io(
            dest,
            std::io::Error::other(format!(
                "{} class ids for a {width}x{height} label",
                ids.len()
            )),
        )
    })?;
    write_file_in_dir(dest, &bytes, overwrite)
}

/// [`write_file`], creating the destination's directory first.
fn write_file_in_dir(dest: &Path, bytes: &[u8], overwrite: bool) -> Result<(), OutputError> {
    if let Some(dir) = dest.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| OutputError::io(dir, e))?;
    }
    write_file(dest, bytes, overwrite)
}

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

fn is_stale(path: &Path) -> bool {
    std::fs::File::open(path).is_ok_and(|f| f.try_lock().is_ok())
}

/// Whether two paths name the same file (same device and inode).
pub fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// Refuses an output that is one of the inputs (or a file inside an input directory that is
/// itself an input file), whatever `--overwrite` says.
pub fn refuse_input(output: &Path, inputs: &[PathBuf]) -> Result<(), OutputError> {
    if inputs.iter().any(|i| same_file(output, i)) {
        return Err(OutputError::IsInput(output.to_path_buf()));
    }
    Ok(())
}

/// Checks a destination before any work: not an input, not there unless `overwrite`.
pub fn check_dest(output: &Path, inputs: &[PathBuf], overwrite: bool) -> Result<(), OutputError> {
    refuse_input(output, inputs)?;
    if !overwrite && output.exists() {
        return Err(OutputError::Exists(output.to_path_buf()));
    }
    Ok(())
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

    #[test]
    fn an_input_is_refused_as_output_even_with_overwrite() {
        let d = tempfile::tempdir().unwrap();
        let input = d.path().join("a.mcap");
        std::fs::write(&input, b"log").unwrap();
        let alias = d.path().join("./a.mcap");
        let err = check_dest(&alias, std::slice::from_ref(&input), true).unwrap_err();
        assert!(matches!(err, OutputError::IsInput(_)), "{err}");
        assert!(check_dest(&d.path().join("b"), &[input], false).is_ok());
    }
}
