//! Destinations checked before any work: never an input, never there unless `--overwrite`.

use std::path::{Path, PathBuf};

use crate::OutputError;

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
