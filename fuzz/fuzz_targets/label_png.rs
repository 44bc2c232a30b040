//! Label PNG decoding (`ghlog score`'s ground truth and predictions, `ghlog train`'s labels) on
//! arbitrary bytes, with and without a colour table: class ids or an error, never a panic.
#![no_main]

use ghlog_score::labels::{decode_label_png, ColorTable};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = decode_label_png(data, None, 255);
    let table = ColorTable::from([([0, 158, 115], 0), ([230, 159, 0], 1)]);
    let _ = decode_label_png(data, Some(&table), 255);
});
