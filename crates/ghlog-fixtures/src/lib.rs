//! Synthetic greenhouse logs for ghlog's tests, demo and benchmarks, deterministic from a seed.
//!
//! Every supported message family and pixel encoding can be written, plus the frames' hand
//! labels as class-id PNGs named `<log_time_ns>.png` (0 plant, 1 artificial object, 2 ground,
//! 255 other). Nothing here reads a file: tests regenerate what they need.
//!
//! ```
//! use ghlog_fixtures::{LogSpec, FrameEncoding, write_log};
//! use ghlog_mcap::image_msg::Family;
//!
//! let dir = std::env::temp_dir().join(format!("ghlog-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let spec = LogSpec::new(Family::Ros2, FrameEncoding::Jpeg).frames(2).size(32, 24);
//! write_log(&dir.join("tiny.mcap"), &spec).unwrap();
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```
#![deny(missing_docs)]
// Every index or slice that can panic is a checked `get` or carries a reasoned `#[allow]`
// (docs/reliability.md); tests may index.
#![cfg_attr(not(test), warn(clippy::indexing_slicing))]

pub mod layout;
pub mod models;
pub mod scene;

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::Path;

use anyhow::Context as _;
use ghlog_mcap::image_msg::{
    encode_image, Family, ImageKind, ImageMessage, ImagePayload, RawImage, Stamp,
};
use ghlog_mcap::schemas::image_schema;
use image::{DynamicImage, GrayImage, RgbImage};
use rayon::prelude::*;

/// Log time of the first frame: the same origin as the shared CamVid logs.
pub const START_NS: u64 = 1_700_000_000_000_000_000;

/// How frames are stored in the messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameEncoding {
    /// Raw pixels with a ROS encoding name (`rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `8UC1`,
    /// `8UC3`, `mono16`, `16UC1`).
    Raw(&'static str),
    /// JPEG (quality 90).
    Jpeg,
    /// PNG.
    Png,
    /// Lossless WebP.
    Webp,
}

impl FrameEncoding {
    /// Every encoding the fixtures write.
    pub const ALL: [FrameEncoding; 12] = [
        FrameEncoding::Raw("rgb8"),
        FrameEncoding::Raw("bgr8"),
        FrameEncoding::Raw("rgba8"),
        FrameEncoding::Raw("bgra8"),
        FrameEncoding::Raw("mono8"),
        FrameEncoding::Raw("8UC1"),
        FrameEncoding::Raw("8UC3"),
        FrameEncoding::Raw("mono16"),
        FrameEncoding::Raw("16UC1"),
        FrameEncoding::Jpeg,
        FrameEncoding::Png,
        FrameEncoding::Webp,
    ];

    /// A short name for file names.
    pub fn name(self) -> &'static str {
        match self {
            FrameEncoding::Raw(e) => e,
            FrameEncoding::Jpeg => "jpeg",
            FrameEncoding::Png => "png",
            FrameEncoding::Webp => "webp",
        }
    }

    /// Raw or compressed messages.
    pub fn kind(self) -> ImageKind {
        match self {
            FrameEncoding::Raw(_) => ImageKind::Raw,
            _ => ImageKind::Compressed,
        }
    }
}

/// What log to write.
#[derive(Debug, Clone)]
pub struct LogSpec {
    /// Message family.
    pub family: Family,
    /// Pixel encoding.
    pub encoding: FrameEncoding,
    /// Number of camera frames.
    pub frames: u32,
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// Scene seed.
    pub seed: u64,
    /// Camera rate.
    pub hz: f64,
    /// Camera topic.
    pub topic: String,
    /// Chunk compression (`None` writes uncompressed chunks).
    pub compression: Option<mcap::Compression>,
    /// Write chunks and a summary (a `false` writes an unchunked, unindexed file).
    pub chunked: bool,
    /// Also write a non-image status topic at 2 Hz.
    pub status_topic: bool,
    /// Log time of the first frame.
    pub start_ns: u64,
    /// Chunk size in bytes (the writer closes a chunk once it holds this much).
    pub chunk_size: u64,
}

impl LogSpec {
    /// 10 frames of 96x72 at 10 Hz, zstd chunks, seed 7, on the family's usual camera topic.
    pub fn new(family: Family, encoding: FrameEncoding) -> Self {
        let topic = match encoding.kind() {
            ImageKind::Raw => "/camera/image_raw",
            ImageKind::Compressed => "/camera/image_raw/compressed",
            ImageKind::Video => "/camera/video",
        };
        Self {
            family,
            encoding,
            frames: 10,
            width: 96,
            height: 72,
            seed: 7,
            hz: 10.0,
            topic: topic.to_string(),
            compression: Some(mcap::Compression::Zstd),
            chunked: true,
            status_topic: true,
            start_ns: START_NS,
            chunk_size: 1 << 20,
        }
    }

    /// Sets the frame count.
    pub fn frames(mut self, n: u32) -> Self {
        self.frames = n;
        self
    }

    /// Sets the frame size.
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// Sets the seed.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Sets the topic.
    pub fn topic(mut self, topic: &str) -> Self {
        self.topic = topic.to_string();
        self
    }

    /// Log time of frame `i`.
    pub fn log_time(&self, i: u32) -> u64 {
        self.start_ns + (f64::from(i) * 1e9 / self.hz).round() as u64
    }
}

/// Alpha channel and 16-bit values carry information of their own so that a converter that
/// dropped or truncated them would be caught.
fn alpha_at(x: u32, y: u32) -> u8 {
    (scene::splitmix(u64::from(x) << 32 | u64::from(y)) % 256) as u8
}

/// The message payload of a frame in an encoding: raw pixel bytes with their step, or file bytes.
pub enum EncodedFrame {
    /// Raw pixels.
    Raw {
        /// ROS encoding name.
        encoding: &'static str,
        /// Bytes per row (rows are padded by 2 bytes for 8-bit encodings, to exercise `step`).
        step: u32,
        /// Whether 16-bit values are big endian.
        is_bigendian: bool,
        /// The rows.
        data: Vec<u8>,
    },
    /// A compressed file.
    Compressed {
        /// The message's format string.
        format: &'static str,
        /// The file bytes.
        data: Vec<u8>,
    },
}

/// Encodes a rendered frame.
pub fn encode_frame(
    rgb: &RgbImage,
    encoding: FrameEncoding,
    family: Family,
) -> anyhow::Result<EncodedFrame> {
    let (w, h) = rgb.dimensions();
    let luma = DynamicImage::ImageRgb8(rgb.clone()).to_luma8();
    let pad = 2usize;
    let rows = |bpp: usize, px: &dyn Fn(u32, u32, &mut Vec<u8>)| {
        let step = w as usize * bpp + pad;
        let mut data = Vec::with_capacity(step * h as usize);
        for y in 0..h {
            for x in 0..w {
                px(x, y, &mut data);
            }
            data.extend(std::iter::repeat_n(0xab, pad));
        }
        (step as u32, data)
    };
    Ok(match encoding {
        FrameEncoding::Raw(enc) => {
            let (step, data, is_bigendian) = match enc {
                "rgb8" | "8UC3" => {
                    let (s, d) = rows(3, &|x, y, out| {
                        out.extend_from_slice(&rgb.get_pixel(x, y).0)
                    });
                    (s, d, false)
                }
                "bgr8" => {
                    let (s, d) = rows(3, &|x, y, out| {
                        let [r, g, b] = rgb.get_pixel(x, y).0;
                        out.extend_from_slice(&[b, g, r]);
                    });
                    (s, d, false)
                }
                "rgba8" => {
                    let (s, d) = rows(4, &|x, y, out| {
                        out.extend_from_slice(&rgb.get_pixel(x, y).0);
                        out.push(alpha_at(x, y));
                    });
                    (s, d, false)
                }
                "bgra8" => {
                    let (s, d) = rows(4, &|x, y, out| {
                        let [r, g, b] = rgb.get_pixel(x, y).0;
                        out.extend_from_slice(&[b, g, r, alpha_at(x, y)]);
                    });
                    (s, d, false)
                }
                "mono8" | "8UC1" => {
                    let (s, d) = rows(1, &|x, y, out| out.push(luma.get_pixel(x, y).0[0]));
                    (s, d, false)
                }
                "mono16" | "16UC1" => {
                    // ROS: mono16 little endian, 16UC1 big endian, so both byte orders get
                    // exercised. foxglove.RawImage has no endianness field: little endian.
                    let be = enc == "16UC1" && matches!(family, Family::Ros1 | Family::Ros2);
                    let (s, d) = rows(2, &|x, y, out| {
                        let v =
                            u16::from(luma.get_pixel(x, y).0[0]) * 256 + u16::from(alpha_at(x, y));
                        out.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
                    });
                    (s, d, be)
                }
                other => anyhow::bail!("fixtures do not write raw encoding `{other}`"),
            };
            EncodedFrame::Raw {
                encoding: enc,
                step,
                is_bigendian,
                data,
            }
        }
        FrameEncoding::Jpeg => {
            let mut data = Vec::new();
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut data, 90).encode_image(rgb)?;
            EncodedFrame::Compressed {
                format: "jpeg",
                data,
            }
        }
        FrameEncoding::Png => {
            let mut data = Vec::new();
            rgb.write_to(
                &mut std::io::Cursor::new(&mut data),
                image::ImageFormat::Png,
            )?;
            EncodedFrame::Compressed {
                format: "png",
                data,
            }
        }
        FrameEncoding::Webp => {
            let mut data = Vec::new();
            image::codecs::webp::WebPEncoder::new_lossless(&mut data).encode(
                rgb.as_raw(),
                w,
                h,
                image::ExtendedColorType::Rgb8,
            )?;
            EncodedFrame::Compressed {
                format: "webp",
                data,
            }
        }
    })
}

/// The image message of frame `i` of a log, and the hand label of that frame.
pub fn frame(spec: &LogSpec, i: u32) -> anyhow::Result<(Vec<u8>, GrayImage)> {
    let (rgb, label) = scene::render(spec.seed, i, spec.width, spec.height);
    let encoded = encode_frame(&rgb, spec.encoding, spec.family)?;
    let payload = match &encoded {
        EncodedFrame::Raw {
            encoding,
            step,
            is_bigendian,
            data,
        } => ImagePayload::Raw(RawImage {
            width: spec.width,
            height: spec.height,
            encoding: Cow::Borrowed(encoding),
            is_bigendian: *is_bigendian,
            step: *step,
            data: Cow::Borrowed(data),
        }),
        EncodedFrame::Compressed { format, data } => ImagePayload::Compressed {
            format: Cow::Borrowed(format),
            data: Cow::Borrowed(data),
        },
    };
    let msg = ImageMessage {
        stamp: Stamp::from_nanos(spec.log_time(i)),
        frame_id: Cow::Borrowed("camera"),
        payload,
    };
    Ok((encode_image(spec.family, &msg), label))
}

/// A status topic's schema (name, encoding, data), message encoding and one message.
type StatusRecord = (&'static str, &'static str, Vec<u8>, &'static str, Vec<u8>);

fn status_message(family: Family, text: &str) -> Option<StatusRecord> {
    match family {
        Family::Ros2 => {
            let mut w = ghlog_mcap::ros_wire::RosWriter::cdr();
            w.string(text);
            Some((
                "std_msgs/msg/String",
                "ros2msg",
                b"string data\n".to_vec(),
                "cdr",
                w.finish(),
            ))
        }
        Family::Ros1 => {
            let mut w = ghlog_mcap::ros_wire::RosWriter::ros1();
            w.string(text);
            Some((
                "std_msgs/String",
                "ros1msg",
                b"string data\n".to_vec(),
                "ros1",
                w.finish(),
            ))
        }
        Family::FoxgloveJson => Some((
            "ghlog.Status",
            "jsonschema",
            br#"{"type":"object","properties":{"text":{"type":"string"}}}"#.to_vec(),
            "json",
            serde_json::json!({ "text": text }).to_string().into_bytes(),
        )),
        Family::FoxgloveProtobuf => None,
    }
}

/// Writes a log and returns the hand labels of its frames, by log time.
pub fn write_log(path: &Path, spec: &LogSpec) -> anyhow::Result<BTreeMap<u64, GrayImage>> {
    let file = fs_err::File::create(path)?;
    let options = mcap::WriteOptions::new()
        .compression(spec.compression)
        .chunk_size(Some(spec.chunk_size))
        .use_chunks(spec.chunked)
        .emit_summary_records(spec.chunked)
        .emit_summary_offsets(spec.chunked)
        .emit_statistics(spec.chunked)
        .emit_message_indexes(spec.chunked)
        .emit_chunk_indexes(spec.chunked)
        .library("ghlog-fixtures");
    let mut writer = options
        .create(BufWriter::new(file))
        .with_context(|| format!("cannot start an MCAP writer on `{}`", path.display()))?;
    let schema = image_schema(spec.family, spec.encoding.kind());
    let schema_id = writer.add_schema(schema.name, schema.encoding, &schema.data)?;
    let camera = writer.add_channel(
        schema_id,
        &spec.topic,
        schema.message_encoding,
        &BTreeMap::new(),
    )?;
    let status = match status_message(spec.family, "") {
        Some((name, enc, data, msg_enc, _)) if spec.status_topic => {
            let sid = writer.add_schema(name, enc, &data)?;
            Some(writer.add_channel(sid, "/robot/status", msg_enc, &BTreeMap::new())?)
        }
        _ => None,
    };
    let mut labels = BTreeMap::new();
    let mut status_seq = 0u32;
    let batch = 32u32;
    for first in (0..spec.frames).step_by(batch as usize) {
        let last = (first + batch).min(spec.frames);
        let frames: Vec<_> = (first..last)
            .into_par_iter()
            .map(|i| frame(spec, i))
            .collect();
        for (i, rendered) in (first..last).zip(frames) {
            let (bytes, label) = rendered?;
            let t = spec.log_time(i);
            writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: camera,
                    sequence: i,
                    log_time: t,
                    publish_time: t,
                },
                &bytes,
            )?;
            labels.insert(t, label);
            if let Some(ch) = status {
                if i % 5 == 0 {
                    let text = format!("driving row 3, frame {i}");
                    let (.., data) =
                        status_message(spec.family, &text).context("status message")?;
                    writer.write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: ch,
                            sequence: status_seq,
                            log_time: t + 1,
                            publish_time: t + 1,
                        },
                        &data,
                    )?;
                    status_seq += 1;
                }
            }
        }
    }
    writer.finish()?;
    let mut inner = writer.into_inner();
    inner.flush()?;
    Ok(labels)
}

/// Writes hand labels as `<dir>/<log_time_ns>.png`.
pub fn write_labels(dir: &Path, labels: &BTreeMap<u64, GrayImage>) -> anyhow::Result<()> {
    fs_err::create_dir_all(dir)?;
    for (t, label) in labels {
        let path = dir.join(format!("{t}.png"));
        label
            .save(&path)
            .with_context(|| format!("cannot write `{}`", path.display()))?;
    }
    Ok(())
}

/// The file name the generator gives a log of a family and encoding.
pub fn log_file_name(family: Family, encoding: FrameEncoding) -> String {
    format!("greenhouse_{}_{}.mcap", family.as_str(), encoding.name())
}
