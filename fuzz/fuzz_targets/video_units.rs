//! A stream of arbitrary access units through the frame layer (`FrameStream`, as every command
//! reads a video topic): the units it holds back and decodes later, the header checks that
//! follow a stream from unit to unit (H.264 `frame_num`, H.265 reference picture sets, AV1
//! order hints and reference slots) and FFmpeg behind them. The first byte picks the codec and
//! which units are wanted (every one, or every other: the others are skipped, decoded only as
//! references of a later wanted one); then each unit is a 2-byte little-endian length and its
//! bytes (seeds: `tests/interop/video_seeds.py`).
#![no_main]

use std::borrow::Cow;

use ghlog_frames::stream::FrameStream;
use ghlog_mcap::image_msg::ImagePayload;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, mut rest)) = data.split_first() else { return };
    let format = ["h264", "h265", "av1", "vp9"][(pick & 3) as usize];
    let mut stream: FrameStream<u32> = FrameStream::new(1, ghlog_frames::Limits::new(1 << 22));
    let mut k = 0u32;
    while let [a, b, tail @ ..] = rest {
        let n = usize::from(u16::from_le_bytes([*a, *b])).min(tail.len());
        let (unit, next) = tail.split_at(n);
        let payload = ImagePayload::Video { format: Cow::Borrowed(format), data: Cow::Borrowed(unit) };
        let _ = if pick & 4 == 0 || k % 2 == 0 {
            stream.push("/video", k, &payload)
        } else {
            stream.skip("/video", &payload)
        };
        rest = next;
        k += 1;
    }
    let _ = stream.finish();
});
