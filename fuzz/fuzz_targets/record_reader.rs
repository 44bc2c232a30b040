//! The pseudolabel reader (`RecordReader`: every record of the input in file order, for the
//! copy) on arbitrary file contents: it ends with records, an error or the end, never a panic.
#![no_main]

use ghlog_mcap::read::RecordReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("ghlog-fuzz-rr-{}.mcap", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(mut reader) = RecordReader::open(&path) {
        // Bounded: a record is at least a byte of the input.
        for _ in 0..=data.len() {
            match reader.next_record() {
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => break,
            }
        }
    }
    // Nothing left in the temporary folder when the run ends (a crash's input is in
    // fuzz/artifacts/).
    let _ = std::fs::remove_file(&path);
});
