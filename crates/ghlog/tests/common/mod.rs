//! Helpers shared by the integration tests of the `ghlog` binary (`mod common;`).

// Each test binary uses its own subset.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// Whether the ONNX Runtime library is there; without it the test skips, saying so, unless
/// `GHLOG_REQUIRE_INTEROP=1` (as `scripts/test.sh` sets), where that is a failure.
pub fn runtime_available() -> bool {
    let lib = std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(ghlog_infer::runtime::WHEEL_LIB));
    if lib.is_file() {
        return true;
    }
    assert!(
        std::env::var("GHLOG_REQUIRE_INTEROP").as_deref() != Ok("1"),
        "no ONNX Runtime at {}",
        lib.display()
    );
    eprintln!(
        "SKIPPED: no ONNX Runtime at {} (run scripts/setup.sh)",
        lib.display()
    );
    false
}

/// A path as a string argument.
pub fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}
