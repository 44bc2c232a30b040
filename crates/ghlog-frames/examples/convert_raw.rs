//! Converts a raw frame of each encoding `bench/raw_bench.py` names to pixels with the frame
//! layer, many times, and prints one JSON line per encoding with the median milliseconds a
//! frame: the conversion's own speed, without reading or writing anything.
//!
//! usage: convert_raw WIDTH HEIGHT REPEAT ENCODING...
#![allow(clippy::unwrap_used)]

use std::borrow::Cow;

use ghlog_frames::encoding::Encoding;
use ghlog_frames::raw::decode_raw;
use ghlog_frames::Limits;
use ghlog_mcap::image_msg::RawImage;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (w, h, repeat): (u32, u32, usize) = (
        args[1].parse().unwrap(),
        args[2].parse().unwrap(),
        args[3].parse().unwrap(),
    );
    for name in &args[4..] {
        let enc = Encoding::parse(name).unwrap();
        let step = u32::try_from(enc.row_bytes(w)).unwrap();
        let len = usize::try_from(enc.image_bytes(step, h)).unwrap();
        // A fixed pseudo-random frame: the same bytes as the Python side's.
        let mut state = 1u32;
        let data: Vec<u8> = (0..len)
            .map(|_| {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                (state >> 16) as u8
            })
            .collect();
        let raw = RawImage {
            width: w,
            height: h,
            encoding: Cow::Borrowed(name),
            is_bigendian: false,
            step,
            data: Cow::Borrowed(&data),
        };
        let mut ms = Vec::with_capacity(repeat);
        for _ in 0..repeat {
            let t = std::time::Instant::now();
            let img = decode_raw(&raw, Limits::default()).unwrap();
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(img);
        }
        ms.sort_by(f64::total_cmp);
        println!(
            "{{\"encoding\": \"{name}\", \"ms\": {:.3}}}",
            ms[ms.len() / 2]
        );
    }
}
