//! Video topics (`foxglove.CompressedVideo`, a `CompressedImage` whose format is `h264` /
//! `h265`): one stateful decoder per topic, fed every message of the topic in log order, through
//! FFmpeg's libavcodec (H.264, H.265, AV1 and VP9 as the system's build has them) and
//! libswscale (to RGB, BT.601 unless the stream says otherwise, as FFmpeg converts).
//!
//! Each message is one access unit (Foxglove's rule). Each packet carries the caller's id as its
//! time stamp and each frame comes back with the id of the packet it was decoded from, so a
//! decoder that holds frames back (threads, B-frames) still gives each frame its own message's
//! log time. Until the first keyframe nothing is decoded (those messages are reported as
//! [`VideoEvent::BeforeKeyframe`]); a packet the decoder refuses, or a frame it marks corrupt,
//! is reported with the frames after it up to the next keyframe ([`VideoEvent::Damaged`]).

use image::RgbImage;

#[cfg(feature = "video")]
pub use self::ffmpeg_decoder::VideoDecoder;
#[cfg(not(feature = "video"))]
pub use self::without_video::VideoDecoder;

/// A video codec of `foxglove.CompressedVideo`'s `format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum VideoCodec {
    /// H.264 / AVC, Annex B.
    H264,
    /// H.265 / HEVC, Annex B.
    H265,
    /// AV1, low-overhead bitstream format.
    Av1,
    /// VP9.
    Vp9,
}

impl VideoCodec {
    /// The codec of a message's `format` (`h264`, `h265` or `hevc`, `av1`, `vp9`, any case).
    pub fn from_format(format: &str) -> Option<VideoCodec> {
        Some(match format.trim().to_ascii_lowercase().as_str() {
            "h264" | "avc" => VideoCodec::H264,
            "h265" | "hevc" => VideoCodec::H265,
            "av1" => VideoCodec::Av1,
            "vp9" => VideoCodec::Vp9,
            _ => return None,
        })
    }

    /// Its name as Foxglove writes it.
    pub fn as_str(self) -> &'static str {
        match self {
            VideoCodec::H264 => "h264",
            VideoCodec::H265 => "h265",
            VideoCodec::Av1 => "av1",
            VideoCodec::Vp9 => "vp9",
        }
    }

    #[cfg(feature = "video")]
    fn id(self) -> ffmpeg_next::codec::Id {
        use ffmpeg_next as ffmpeg;
        match self {
            VideoCodec::H264 => ffmpeg::codec::Id::H264,
            VideoCodec::H265 => ffmpeg::codec::Id::HEVC,
            VideoCodec::Av1 => ffmpeg::codec::Id::AV1,
            VideoCodec::Vp9 => ffmpeg::codec::Id::VP9,
        }
    }

    /// Whether an access unit starts a group of pictures: an H.264 IDR slice, an H.265 IRAP
    /// picture, an AV1 temporal unit with a sequence header, a VP9 key frame.
    pub fn is_keyframe(self, unit: &[u8]) -> bool {
        match self {
            VideoCodec::H264 => nal_types(unit).any(|h| h & 0x1f == 5),
            VideoCodec::H265 => matches!(h265_picture(unit), Some(16..=21)),
            VideoCodec::Av1 => crate::obu::obus(unit).any(|(t, _, _)| t == 1),
            VideoCodec::Vp9 => unit.first().is_some_and(|&b| {
                let profile = ((b >> 5) & 1) | (((b >> 4) & 1) << 1);
                // Profile 3 has a reserved bit before `show_existing_frame`.
                let shift = if profile == 3 { 1 } else { 0 };
                b >> 6 == 2 && (b >> (3 - shift)) & 1 == 0 && (b >> (2 - shift)) & 1 == 0
            }),
        }
    }

    /// Whether an access unit is a keyframe the pictures after it may look past: an H.265 CRA
    /// picture, whose leading pictures (RASL) refer to pictures before it (an open group of
    /// pictures, as x265 and hardware encoders make with B-frames). Decoding can start there,
    /// but without those leading pictures.
    pub fn is_open_keyframe(self, unit: &[u8]) -> bool {
        self == VideoCodec::H265 && h265_picture(unit) == Some(CRA)
    }

    /// Whether an access unit is a leading picture that refers past its CRA (an H.265 RASL
    /// picture): not decodable where decoding started at that CRA.
    pub fn is_rasl(self, unit: &[u8]) -> bool {
        self == VideoCodec::H265 && matches!(h265_picture(unit), Some(8 | 9))
    }

    /// Whether an access unit ends the leading pictures of the keyframe before it: an H.265
    /// trailing picture or the next keyframe (leading pictures come before every trailing one
    /// of their keyframe, H.265 7.4.2.2). Every unit does in the other codecs.
    pub fn ends_leading(self, unit: &[u8]) -> bool {
        self != VideoCodec::H265 || matches!(h265_picture(unit), Some(0..=5 | 16..=21))
    }
}

/// H.265's `CRA_NUT`.
const CRA: u8 = 21;

/// The NAL unit type of an H.265 access unit's first picture (VCL) NAL unit.
fn h265_picture(unit: &[u8]) -> Option<u8> {
    nal_types(unit).map(|h| (h >> 1) & 0x3f).find(|&t| t < 32)
}

/// The first byte of each NAL unit of an Annex B stream.
fn nal_types(unit: &[u8]) -> impl Iterator<Item = u8> + '_ {
    crate::annexb::nal_units(unit).filter_map(|nal| nal.first().copied())
}

/// Why a video decoder could not be made.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The FFmpeg libraries at hand have no decoder for the codec.
    #[error("this build of FFmpeg has no {} decoder", .0.as_str())]
    NoDecoder(VideoCodec),
    /// FFmpeg refused to open the decoder.
    #[cfg(feature = "video")]
    #[error("cannot open FFmpeg's {} decoder: {source}", .codec.as_str())]
    Open {
        /// The codec.
        codec: VideoCodec,
        /// FFmpeg's error.
        #[source]
        source: ffmpeg_next::Error,
    },
    /// This ghlog was built without FFmpeg (the `video` feature).
    #[error("this ghlog was built without video decoding (cargo feature `video`); {} is not decoded", .0.as_str())]
    NotBuilt(VideoCodec),
}

/// What the decoder made of the messages fed to it.
#[derive(Debug)]
pub enum VideoEvent {
    /// A decoded frame, with the id of its message.
    Frame {
        /// The message's id.
        id: i64,
        /// Its pixels.
        image: RgbImage,
    },
    /// A message before the topic's first keyframe: nothing to decode it against.
    BeforeKeyframe {
        /// The message's id.
        id: i64,
    },
    /// A message that was damaged, or that depends on one that was.
    Damaged {
        /// The message's id.
        id: i64,
        /// What went wrong.
        reason: String,
    },
}

#[cfg(feature = "video")]
mod ffmpeg_decoder {
    use std::collections::VecDeque;

    use ffmpeg_next as ffmpeg;
    use image::RgbImage;

    use super::{VideoCodec, VideoError, VideoEvent};
    use crate::Limits;

    /// The decoder of one video topic.
    pub struct VideoDecoder {
        codec: VideoCodec,
        decoder: ffmpeg::decoder::Video,
        scaler: Option<(
            ffmpeg::format::Pixel,
            u32,
            u32,
            ffmpeg::software::scaling::Context,
        )>,
        /// The converted frame, kept: its buffer is reused from frame to frame.
        rgb: ffmpeg::frame::Video,
        /// A keyframe was fed since the start or since the last damage.
        synced: bool,
        /// H.264's `frame_num`, to notice a lost reference picture.
        frame_num: crate::h264::FrameNumTracker,
        /// H.265's reference picture sets, to notice a lost reference picture.
        references: crate::h265::ReferenceTracker,
        /// AV1's order hints of the frames shown, to notice a lost temporal unit.
        order_hints: crate::av1::OrderHintTracker,
        /// Inside `lose_sync`'s drain (a corrupt frame there does not drain again).
        draining: bool,
        /// Ids sent and not yet given back, in the order sent, each with whether its frame is
        /// wanted (converted and given back) or only decoded for the frames after it.
        in_flight: VecDeque<(i64, bool)>,
        /// Why decoding stopped at the last damage, for the messages until the next keyframe.
        damage: Option<String>,
        /// Decoding (re)started at an open keyframe (an H.265 CRA), whose RASL pictures refer
        /// to pictures it never had: they are not decoded, as the frames before a keyframe
        /// (with the damage that stopped decoding before, if that was why).
        leading: Option<Option<String>>,
        limits: Limits,
    }

    impl std::fmt::Debug for VideoDecoder {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("VideoDecoder")
                .field("codec", &self.codec)
                .field("synced", &self.synced)
                .finish_non_exhaustive()
        }
    }

    impl VideoDecoder {
        /// A decoder for `codec`, using up to `threads` threads (0: FFmpeg chooses), refusing
        /// frames larger than `limits` allow.
        pub fn new(codec: VideoCodec, threads: usize, limits: Limits) -> Result<Self, VideoError> {
            static INIT: std::sync::Once = std::sync::Once::new();
            INIT.call_once(|| {
                let _ = ffmpeg::init();
                // Damage is reported by ghlog with the file, topic and log time, not on stderr.
                ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
            });
            // FFmpeg's own AV1 decoder needs a hardware decoder: dav1d's is the software one.
            let found = match codec {
                VideoCodec::Av1 => ffmpeg::decoder::find_by_name("libdav1d"),
                _ => None,
            }
            .or_else(|| ffmpeg::decoder::find(codec.id()))
            .ok_or(VideoError::NoDecoder(codec))?;
            let mut context = ffmpeg::codec::Context::new_with_codec(found);
            context.set_threading(ffmpeg::threading::Config {
                kind: ffmpeg::threading::Type::Frame,
                count: threads,
                ..Default::default()
            });
            let mut decoder = context.decoder();
            // Damage is an error, not a concealed frame: the frames up to the next keyframe are
            // then skipped, never labelled as if they were right.
            decoder.check(ffmpeg::codec::decoder::Check::EXPLODE);
            let decoder = decoder
                .open_as(found)
                .and_then(|d| d.video())
                .map_err(|source| VideoError::Open { codec, source })?;
            Ok(VideoDecoder {
                codec,
                decoder,
                scaler: None,
                rgb: ffmpeg::frame::Video::empty(),
                synced: false,
                frame_num: Default::default(),
                references: Default::default(),
                order_hints: Default::default(),
                draining: false,
                in_flight: VecDeque::new(),
                damage: None,
                leading: None,
                limits,
            })
        }

        /// The codec.
        pub fn codec(&self) -> VideoCodec {
            self.codec
        }

        /// The stream's profile as FFmpeg names it (`High`, `ConstrainedBaseline`, `Main`), once
        /// a keyframe was decoded.
        pub fn profile(&self) -> Option<String> {
            use ffmpeg::codec::Profile;
            let name = match self.decoder.profile() {
                Profile::Unknown | Profile::Reserved => return None,
                Profile::H264(p) => format!("{p:?}"),
                Profile::HEVC(p) => format!("{p:?}"),
                Profile::VP9(p) => format!("{p:?}"),
                other => format!("{other:?}"),
            };
            Some(name)
        }

        /// Feeds the next access unit of the topic; returns what became of it and of earlier ones.
        /// `wanted`: its frame is converted and given back; otherwise it is only decoded, as a
        /// reference of the frames after it, and no event names it.
        pub fn push(&mut self, id: i64, unit: &[u8], wanted: bool) -> Vec<VideoEvent> {
            let mut events = Vec::new();
            if !self.synced {
                if !self.codec.is_keyframe(unit) {
                    events.push(match &self.damage {
                        Some(reason) => VideoEvent::Damaged {
                            id,
                            reason: reason.clone(),
                        },
                        None => VideoEvent::BeforeKeyframe { id },
                    });
                    return events;
                }
                self.synced = true;
                self.leading = self
                    .codec
                    .is_open_keyframe(unit)
                    .then(|| self.damage.take());
                self.damage = None;
            } else if let Some(damage) = &self.leading {
                if self.codec.is_rasl(unit) {
                    events.push(match damage {
                        Some(reason) => VideoEvent::Damaged {
                            id,
                            reason: reason.clone(),
                        },
                        None => VideoEvent::BeforeKeyframe { id },
                    });
                    return events;
                }
                if self.codec.ends_leading(unit) {
                    self.leading = None;
                }
            }
            // A lost reference picture, which FFmpeg would conceal without a word.
            let missing = match self.codec {
                VideoCodec::H264 => self.frame_num.check(unit).err().map(|(expected, found)| {
                    format!(
                        "a reference picture before it is missing (its frame_num is {found}, the next would be {expected})"
                    )
                }),
                VideoCodec::H265 => self.references.check(unit).err().map(|m| {
                    format!(
                        "a reference picture before it is missing (picture order count {} refers to {}, which was not in the stream)",
                        m.picture, m.missing
                    )
                }),
                VideoCodec::Av1 => self.order_hints.check(unit).err().map(|(expected, found)| {
                    let shows = match found {
                        Some(h) => format!("order hint {h}"),
                        None => "a reference slot no frame of the stream filled".into(),
                    };
                    format!(
                        "a frame before it is missing (it shows {shows}, the next would be order hint {expected})"
                    )
                }),
                _ => None,
            };
            if let Some(reason) = missing {
                self.lose_sync(reason.clone(), true, &mut events);
                events.push(VideoEvent::Damaged { id, reason });
                return events;
            }
            let mut packet = ffmpeg::Packet::copy(unit);
            packet.set_pts(Some(id));
            packet.set_dts(None);
            self.in_flight.push_back((id, wanted));
            if let Err(e) = self.decoder.send_packet(&packet) {
                self.lose_sync(
                    format!("the decoder refused the packet: {e}"),
                    false,
                    &mut events,
                );
                return events;
            }
            self.receive(&mut events);
            events
        }

        /// Drains the frames the decoder still holds, at the end of the topic.
        pub fn finish(&mut self) -> Vec<VideoEvent> {
            let mut events = Vec::new();
            if self.decoder.send_eof().is_ok() {
                self.receive(&mut events);
            }
            for (id, _) in self.in_flight.drain(..) {
                events.push(VideoEvent::Damaged {
                    id,
                    reason: "the decoder gave no frame for it".into(),
                });
            }
            events
        }

        fn receive(&mut self, events: &mut Vec<VideoEvent>) {
            let mut frame = ffmpeg::frame::Video::empty();
            while self.decoder.receive_frame(&mut frame).is_ok() {
                let Some(id) = frame.pts() else { continue };
                // Frames come in presentation order (B-frames), each with its own packet's id.
                let Some(at) = self.in_flight.iter().position(|&(i, _)| i == id) else {
                    continue;
                };
                let wanted = self.in_flight.remove(at).is_some_and(|(_, w)| w);
                if frame.is_corrupt() {
                    events.push(VideoEvent::Damaged {
                        id,
                        reason: "the decoder marked the frame corrupt".into(),
                    });
                    self.lose_sync("a frame before it was corrupt".into(), false, events);
                    return;
                }
                if !wanted {
                    continue;
                }
                match self.convert_to_rgb(&frame) {
                    Ok(image) => events.push(VideoEvent::Frame { id, image }),
                    Err(reason) => events.push(VideoEvent::Damaged { id, reason }),
                }
            }
        }

        /// Starts the stream anew at the next keyframe, as a start in the middle of a log
        /// would: the frames in flight are given out first. For the caller that dropped the
        /// messages before that keyframe (an open keyframe then begins without the pictures
        /// it followed, and no picture order count is carried across the gap).
        pub fn restart(&mut self) -> Vec<VideoEvent> {
            let mut events = Vec::new();
            self.lose_sync("the decoder gave no frame for it".into(), true, &mut events);
            self.damage = None;
            events
        }

        /// Resets the decoder after damage: what is in flight is lost, and so is every message
        /// until the next keyframe.
        /// `drain`: the damage is known to come after every packet sent (a gap seen before
        /// sending), so the frames the decoder still holds are whole and are drained first. A
        /// decoder error may surface a few packets after the damaged one (frame threads): then
        /// every frame in flight is lost with it.
        fn lose_sync(&mut self, reason: String, drain: bool, events: &mut Vec<VideoEvent>) {
            if drain && !self.draining && self.decoder.send_eof().is_ok() {
                self.draining = true;
                self.receive(events);
                self.draining = false;
            }
            self.decoder.flush();
            self.frame_num.reset();
            self.references.reset();
            self.order_hints.reset();
            for (id, _) in self.in_flight.drain(..) {
                events.push(VideoEvent::Damaged {
                    id,
                    reason: reason.clone(),
                });
            }
            self.synced = false;
            self.leading = None;
            self.damage = Some(format!("{reason}; skipped until the next keyframe"));
        }

        fn convert_to_rgb(&mut self, frame: &ffmpeg::frame::Video) -> Result<RgbImage, String> {
            let (w, h, format) = (frame.width(), frame.height(), frame.format());
            self.limits.check_size(w, h).map_err(|e| e.to_string())?;
            let stale = !matches!(&self.scaler, Some((f, sw, sh, _)) if *f == format && *sw == w && *sh == h);
            if stale {
                let scaler = ffmpeg::software::scaling::Context::get(
                    format,
                    w,
                    h,
                    ffmpeg::format::Pixel::RGB24,
                    w,
                    h,
                    ffmpeg::software::scaling::Flags::BILINEAR,
                )
                .map_err(|e| format!("no conversion from {format:?} to RGB: {e}"))?;
                self.scaler = Some((format, w, h, scaler));
            }
            let Some((_, _, _, scaler)) = self.scaler.as_mut() else {
                return Err("no colour conversion".into());
            };
            if stale {
                self.rgb = ffmpeg::frame::Video::empty();
            }
            let rgb = &mut self.rgb;
            scaler
                .run(frame, rgb)
                .map_err(|e| format!("colour conversion failed: {e}"))?;
            let stride = rgb.stride(0);
            let row = w as usize * 3;
            let data = rgb.data(0);
            let mut pixels = Vec::with_capacity(row * h as usize);
            for y in 0..h as usize {
                let line = data
                    .get(y * stride..y * stride + row)
                    .ok_or("the converted frame is shorter than its size")?;
                pixels.extend_from_slice(line);
            }
            RgbImage::from_raw(w, h, pixels).ok_or_else(|| "frame size overflow".into())
        }
    }
}

#[cfg(not(feature = "video"))]
mod without_video {
    use super::{VideoCodec, VideoError, VideoEvent};
    use crate::Limits;

    /// The decoder of one video topic: in a build without FFmpeg, none can be made.
    #[derive(Debug)]
    pub struct VideoDecoder {
        codec: VideoCodec,
    }

    impl VideoDecoder {
        /// Always [`VideoError::NotBuilt`].
        pub fn new(
            codec: VideoCodec,
            _threads: usize,
            _limits: Limits,
        ) -> Result<Self, VideoError> {
            Err(VideoError::NotBuilt(codec))
        }

        /// The codec.
        pub fn codec(&self) -> VideoCodec {
            self.codec
        }

        /// No profile without a decoder.
        pub fn profile(&self) -> Option<String> {
            None
        }

        /// Nothing is decoded.
        pub fn push(&mut self, _id: i64, _unit: &[u8], _wanted: bool) -> Vec<VideoEvent> {
            Vec::new()
        }

        /// Nothing is held.
        pub fn finish(&mut self) -> Vec<VideoEvent> {
            Vec::new()
        }

        /// Nothing is held.
        pub fn restart(&mut self) -> Vec<VideoEvent> {
            Vec::new()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyframes_are_found_from_the_bitstream() {
        // H.264: SPS (0x67), PPS (0x68), IDR slice (0x65) against a P slice (0x41).
        let idr = [0, 0, 0, 1, 0x67, 1, 0, 0, 1, 0x68, 2, 0, 0, 1, 0x65, 3];
        let p = [0, 0, 0, 1, 0x41, 9, 9];
        assert!(VideoCodec::H264.is_keyframe(&idr));
        assert!(!VideoCodec::H264.is_keyframe(&p));
        // H.265: VPS (32 << 1 = 0x40), IDR_W_RADL (19 << 1 = 0x26) against TRAIL_R (1 << 1).
        let irap = [0, 0, 1, 0x40, 1, 0, 0, 1, 0x26, 1, 5];
        let trail = [0, 0, 1, 0x02, 1, 5];
        assert!(VideoCodec::H265.is_keyframe(&irap));
        assert!(!VideoCodec::H265.is_keyframe(&trail));
        // AV1: temporal delimiter (type 2, size 0) then a sequence header (type 1).
        let tu = [0x12, 0x00, 0x0a, 0x01, 0xff];
        assert!(VideoCodec::Av1.is_keyframe(&tu));
        assert!(!VideoCodec::Av1.is_keyframe(&[0x12, 0x00, 0x32, 0x01, 0xff]));
        // VP9 profile 0: frame marker 2, show_existing 0, frame_type 0 (key) / 1.
        assert!(VideoCodec::Vp9.is_keyframe(&[0b1000_0010]));
        assert!(!VideoCodec::Vp9.is_keyframe(&[0b1000_0110]));
        assert_eq!(VideoCodec::from_format(" HEVC"), Some(VideoCodec::H265));
        assert_eq!(VideoCodec::from_format("jpeg"), None);
    }

    #[cfg(feature = "video")]
    #[test]
    fn garbage_is_damage_not_a_panic() {
        let mut d = VideoDecoder::new(VideoCodec::H264, 1, crate::Limits::new(1 << 26)).unwrap();
        // Not a keyframe: nothing decoded yet.
        assert!(matches!(
            d.push(1, &[0, 0, 1, 0x41, 1, 2, 3], true)[..],
            [VideoEvent::BeforeKeyframe { id: 1 }]
        ));
        // An "IDR" of noise: refused or no frame, never a panic; every id comes back.
        let mut ids = Vec::new();
        for (i, unit) in [[0u8, 0, 1, 0x65, 0xde, 0xad, 0xbe, 0xef]]
            .iter()
            .enumerate()
        {
            ids.extend(
                d.push(i as i64 + 2, unit, true)
                    .into_iter()
                    .map(|e| match e {
                        VideoEvent::Frame { id, .. }
                        | VideoEvent::Damaged { id, .. }
                        | VideoEvent::BeforeKeyframe { id } => id,
                    }),
            );
        }
        ids.extend(d.finish().into_iter().map(|e| match e {
            VideoEvent::Frame { id, .. }
            | VideoEvent::Damaged { id, .. }
            | VideoEvent::BeforeKeyframe { id } => id,
        }));
        assert_eq!(ids, vec![2]);
    }
}
