//! Decodes every video message of a log with the frame layer and prints frames/s, without
//! writing anything: the decoder's own speed, for `bench/video_bench.py`.
//!
//! usage: decode_video LOG [THREADS]
#![allow(clippy::unwrap_used)]

use ghlog_frames::stream::{FrameEvent, FrameStream};
use ghlog_mcap::image_msg::{channel_schema, decode_image};
use ghlog_mcap::read::{LogSet, ReadEvent, ReadFilter};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let log = std::path::PathBuf::from(&args[1]);
    let threads: usize = args.get(2).map_or(0, |t| t.parse().unwrap());
    let set = LogSet::open(&[log]).unwrap();
    let mut stream: FrameStream<u64> =
        FrameStream::new(threads, ghlog_frames::Limits::new(u64::MAX));
    let start = std::time::Instant::now();
    let mut frames = 0u64;
    let mut count = |events: Vec<FrameEvent<u64>>| {
        frames += events
            .iter()
            .filter(|e| matches!(e, FrameEvent::Frame { .. }))
            .count() as u64
    };
    for ev in set.read(&ReadFilter::images()).unwrap() {
        let ReadEvent::Message(m) = ev.unwrap() else {
            continue;
        };
        let Some(schema) = channel_schema(&m.channel) else {
            continue;
        };
        let msg = decode_image(schema, &m.data).unwrap();
        count(stream.push(&m.channel.topic, m.log_time, &msg.payload));
    }
    count(stream.finish());
    let s = start.elapsed().as_secs_f64();
    println!(
        "{{\"frames\": {frames}, \"seconds\": {s:.3}, \"frames_per_s\": {:.1}}}",
        frames as f64 / s
    );
}
