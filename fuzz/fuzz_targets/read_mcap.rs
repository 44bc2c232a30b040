//! The MCAP reader (summary, indexed and scanned reads) on arbitrary file contents.
#![no_main]

use ghlog_mcap::read::{LogSet, ReadFilter};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("ghlog-fuzz-{}.mcap", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(set) = LogSet::open(std::slice::from_ref(&path)) {
        if let Ok(stream) = set.read(&ReadFilter::default()) {
            for ev in stream {
                if ev.is_err() {
                    break;
                }
            }
        }
    }
    // Nothing left in the temporary folder when the run ends (a crash's input is in
    // fuzz/artifacts/).
    let _ = std::fs::remove_file(&path);
});
