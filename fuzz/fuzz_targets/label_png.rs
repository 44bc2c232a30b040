//! Label PNG decoding (`ghlog score`'s ground truth and predictions, `ghlog train`'s labels) on
//! arbitrary bytes, with and without a colour table: class ids or an error, never a panic.
#![no_main]

use ghlog_labels::colors::ColorTable;
use ghlog_labels::png::decode;
use libfuzzer_sys::fuzz_target;

/// The default `--max-pixels`.
const MAX_PIXELS: u64 = 64_000_000;

fuzz_target!(|data: &[u8]| {
    let _ = decode(data, None, 255, MAX_PIXELS);
    let table = ColorTable::from([([0, 158, 115], 0), ([230, 159, 0], 1)]);
    let _ = decode(data, Some(&table), 255, MAX_PIXELS);
});
