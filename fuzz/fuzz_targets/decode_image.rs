//! Every image decoder on arbitrary bytes: the first byte picks the family and kind.
#![no_main]

use ghlog_frames::compressed::decode_compressed;
use ghlog_frames::raw::decode_raw;
use ghlog_frames::video::{VideoCodec, VideoDecoder};
use ghlog_mcap::image_msg::{decode_image, Family, ImageKind, ImagePayload, ImageSchema};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else { return };
    let family = [Family::Ros2, Family::Ros1, Family::FoxgloveProtobuf, Family::FoxgloveJson][(pick & 3) as usize];
    let kind = match (pick >> 2) & 3 {
        0 => ImageKind::Raw,
        1 => ImageKind::Compressed,
        _ => ImageKind::Video,
    };
    if let Ok(msg) = decode_image(ImageSchema { family, kind }, bytes) {
        match &msg.payload {
            ImagePayload::Raw(raw) => {
                let _ = decode_raw(raw, ghlog_frames::Limits::default());
            }
            ImagePayload::Compressed { data, format } => {
                let _ = decode_compressed(data, format, ghlog_frames::Limits::default());
            }
            // A video access unit through the real decoder and ghlog's header checks (H.264
            // or H.265, as the first byte picks it): errors, never a crash.
            ImagePayload::Video { data, .. } => {
                let codec = if pick & 16 == 0 { VideoCodec::H264 } else { VideoCodec::H265 };
                if let Ok(mut d) = VideoDecoder::new(codec, 1, ghlog_frames::Limits::new(1 << 22)) {
                    let _ = d.push(0, data, true);
                    let _ = d.finish();
                }
            }
        }
    }
});
