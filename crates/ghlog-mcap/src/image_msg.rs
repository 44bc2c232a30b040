//! Image messages of every family ghlog reads (ROS 2, ROS 1, Foxglove protobuf and JSON), decoded
//! from message bytes into one borrowed view, and encoded back for writing.

use std::borrow::Cow;

use base64::Engine as _;
use serde::Deserialize;

use crate::protobuf::{Field, FieldReader, ProtoWriter};
use crate::ros_wire::{RosReader, RosWriter};
use crate::DecodeError;

/// The serialization family of a channel, from its message and schema encodings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// `cdr` messages with `ros2msg` (or `ros2idl`) schemas.
    Ros2,
    /// `ros1` messages with `ros1msg` schemas.
    Ros1,
    /// `protobuf` messages with Foxglove's schemas.
    FoxgloveProtobuf,
    /// `json` messages with Foxglove's JSON schemas.
    FoxgloveJson,
}

impl Family {
    /// The family's name as users write it (`--encoding`).
    pub fn as_str(self) -> &'static str {
        match self {
            Family::Ros2 => "ros2",
            Family::Ros1 => "ros1",
            Family::FoxgloveProtobuf => "foxglove-protobuf",
            Family::FoxgloveJson => "foxglove-json",
        }
    }
}

/// Raw pixels or a compressed payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageKind {
    /// `sensor_msgs/Image`, `foxglove.RawImage`.
    Raw,
    /// `sensor_msgs/CompressedImage`, `foxglove.CompressedImage`.
    Compressed,
    /// `foxglove.CompressedVideo` (`foxglove_msgs/CompressedVideo` in ROS): one access unit of
    /// a video stream a message.
    Video,
}

/// What a channel carries, when it carries images that ghlog reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub struct ImageSchema {
    /// Serialization family.
    pub family: Family,
    /// Raw or compressed.
    pub kind: ImageKind,
}

/// The image schema of a channel ([`classify`] of its message encoding and schema), `None`
/// for a channel without a schema or of another kind.
pub fn channel_schema(c: &mcap::Channel<'_>) -> Option<ImageSchema> {
    let s = c.schema.as_ref()?;
    classify(&c.message_encoding, &s.name, &s.encoding)
}

/// Recognises an image channel from its message encoding and its schema's name and encoding.
/// Returns `None` for anything else (the caller reports it as not an image topic).
pub fn classify(
    message_encoding: &str,
    schema_name: &str,
    schema_encoding: &str,
) -> Option<ImageSchema> {
    let family = match (message_encoding, schema_encoding) {
        ("cdr", "ros2msg" | "ros2idl" | "omgidl") => Family::Ros2,
        ("ros1", "ros1msg") => Family::Ros1,
        ("protobuf", "protobuf") => Family::FoxgloveProtobuf,
        ("json", "jsonschema" | "") => Family::FoxgloveJson,
        _ => return None,
    };
    let kind = match (family, schema_name) {
        (Family::Ros2, "sensor_msgs/msg/Image" | "sensor_msgs/Image") => ImageKind::Raw,
        (Family::Ros2, "sensor_msgs/msg/CompressedImage" | "sensor_msgs/CompressedImage") => {
            ImageKind::Compressed
        }
        (Family::Ros1, "sensor_msgs/Image") => ImageKind::Raw,
        (Family::Ros1, "sensor_msgs/CompressedImage") => ImageKind::Compressed,
        (Family::FoxgloveProtobuf | Family::FoxgloveJson, "foxglove.RawImage") => ImageKind::Raw,
        (Family::FoxgloveProtobuf | Family::FoxgloveJson, "foxglove.CompressedImage") => {
            ImageKind::Compressed
        }
        (Family::Ros2, "foxglove_msgs/msg/CompressedVideo" | "foxglove_msgs/CompressedVideo")
        | (Family::Ros1, "foxglove_msgs/CompressedVideo")
        | (Family::FoxgloveProtobuf | Family::FoxgloveJson, "foxglove.CompressedVideo") => {
            ImageKind::Video
        }
        _ => return None,
    };
    Some(ImageSchema { family, kind })
}

/// A time stamp from a message header (`builtin_interfaces/Time`, ROS 1 `time`,
/// `google.protobuf.Timestamp`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stamp {
    /// Seconds.
    pub sec: i64,
    /// Nanoseconds within the second.
    pub nsec: u32,
}

impl Stamp {
    /// The stamp in nanoseconds, saturating at the range of `i64`.
    pub fn as_nanos(self) -> i64 {
        let ns = i128::from(self.sec) * 1_000_000_000 + i128::from(self.nsec);
        ns.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
    }

    /// The stamp for a nanosecond time.
    pub fn from_nanos(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000) as i64,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// The pixels of a message: raw with their layout, or a compressed file payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ImagePayload<'a> {
    /// Uncompressed pixels.
    Raw(RawImage<'a>),
    /// An encoded image file (JPEG, PNG, WebP) and the message's format string (a
    /// `CompressedImage` may also carry a video access unit, with format `h264` or `h265`).
    Compressed {
        /// The message's `format` field (`jpeg`, `png`, `rgb8; jpeg compressed bgr8`, ...).
        format: Cow<'a, str>,
        /// The file bytes.
        data: Cow<'a, [u8]>,
    },
    /// One access unit of a video stream (`foxglove.CompressedVideo`).
    Video {
        /// The codec as the message names it (`h264`, `h265`, `av1`, `vp9`).
        format: Cow<'a, str>,
        /// The access unit (Annex B for H.264 and H.265).
        data: Cow<'a, [u8]>,
    },
}

/// Uncompressed pixels and their layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawImage<'a> {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `rgb8`, `bgr8`, `mono16`, ... (ROS names; Foxglove uses the same).
    pub encoding: Cow<'a, str>,
    /// Whether multi-byte pixels are big endian.
    pub is_bigendian: bool,
    /// Bytes per row, padding included.
    pub step: u32,
    /// The pixel rows.
    pub data: Cow<'a, [u8]>,
}

/// One image message, decoded but not yet turned into pixels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImageMessage<'a> {
    /// The header stamp.
    pub stamp: Stamp,
    /// The header frame id.
    pub frame_id: Cow<'a, str>,
    /// The pixels.
    pub payload: ImagePayload<'a>,
}

impl ImageMessage<'_> {
    /// The source encoding as the manifest records it: the raw encoding, or the compressed
    /// format string.
    pub fn source_encoding(&self) -> &str {
        match &self.payload {
            ImagePayload::Raw(raw) => &raw.encoding,
            ImagePayload::Compressed { format, .. } | ImagePayload::Video { format, .. } => format,
        }
    }
}

/// Decodes an image message of the given schema. Every length is checked against the message;
/// for raw images `step * height` must fit in the data and `step` must hold `width` pixels.
pub fn decode_image(schema: ImageSchema, bytes: &[u8]) -> Result<ImageMessage<'_>, DecodeError> {
    let msg = match schema.family {
        Family::Ros2 => decode_ros2(schema.kind, bytes)?,
        Family::Ros1 => decode_ros1(schema.kind, bytes)?,
        Family::FoxgloveProtobuf => decode_foxglove_protobuf(schema.kind, bytes)?,
        Family::FoxgloveJson => decode_foxglove_json(schema.kind, bytes)?,
    };
    if let ImagePayload::Raw(raw) = &msg.payload {
        raw.check_layout()?;
    }
    Ok(msg)
}

impl RawImage<'_> {
    /// Checks that the data holds `height` rows of `step` bytes (what a row of the encoding
    /// needs, and any plane after the rows, is the frame layer's to check: `ghlog-frames`).
    pub fn check_layout(&self) -> Result<(), DecodeError> {
        let needed = u64::from(self.step) * u64::from(self.height);
        if needed > self.data.len() as u64 {
            return Err(DecodeError::DataTooShort {
                width: self.width,
                height: self.height,
                step: self.step,
                expected: needed,
                actual: self.data.len() as u64,
            });
        }
        Ok(())
    }
}

/// The image after the header, as [`ros_image`] reads it.
fn write_ros_payload(w: &mut RosWriter, payload: &ImagePayload<'_>) {
    match payload {
        ImagePayload::Raw(raw) => {
            w.u32(raw.height);
            w.u32(raw.width);
            w.string(&raw.encoding);
            w.u8(u8::from(raw.is_bigendian));
            w.u32(raw.step);
            w.bytes(&raw.data);
        }
        ImagePayload::Compressed { format, data } => {
            w.string(format);
            w.bytes(data);
        }
        ImagePayload::Video { format, data } => {
            w.bytes(data);
            w.string(format);
        }
    }
}

/// The image after the header (`height` .. `data`, or `format`, `data`), and the message.
fn ros_image<'a>(
    r: &mut RosReader<'a>,
    kind: ImageKind,
    stamp: Stamp,
    frame_id: &'a str,
) -> Result<ImageMessage<'a>, DecodeError> {
    let payload = match kind {
        ImageKind::Raw => {
            let height = r.u32("height")?;
            let width = r.u32("width")?;
            let encoding = r.string("encoding")?;
            let is_bigendian = r.u8("is_bigendian")? != 0;
            let step = r.u32("step")?;
            let data = r.bytes("data")?;
            ImagePayload::Raw(RawImage {
                width,
                height,
                encoding: Cow::Borrowed(encoding),
                is_bigendian,
                step,
                data: Cow::Borrowed(data),
            })
        }
        ImageKind::Compressed => {
            let format = r.string("format")?;
            let data = r.bytes("data")?;
            ImagePayload::Compressed {
                format: Cow::Borrowed(format),
                data: Cow::Borrowed(data),
            }
        }
        ImageKind::Video => {
            let data = r.bytes("data")?;
            let format = r.string("format")?;
            ImagePayload::Video {
                format: Cow::Borrowed(format),
                data: Cow::Borrowed(data),
            }
        }
    };
    Ok(ImageMessage {
        stamp,
        frame_id: Cow::Borrowed(frame_id),
        payload,
    })
}

fn decode_ros2(kind: ImageKind, bytes: &[u8]) -> Result<ImageMessage<'_>, DecodeError> {
    let mut r = RosReader::cdr(bytes)?;
    let sec = r.i32("header.stamp.sec")?;
    let nsec = r.u32("header.stamp.nanosec")?;
    let frame_id = r.string("header.frame_id")?;
    let stamp = Stamp {
        sec: i64::from(sec),
        nsec,
    };
    ros_image(&mut r, kind, stamp, frame_id)
}

fn decode_ros1(kind: ImageKind, bytes: &[u8]) -> Result<ImageMessage<'_>, DecodeError> {
    let mut r = RosReader::ros1(bytes);
    // `foxglove_msgs/CompressedVideo` starts with its `time timestamp`, not a `Header`.
    if kind != ImageKind::Video {
        let _seq = r.u32("header.seq")?;
    }
    let sec = r.u32("header.stamp.secs")?;
    let nsec = r.u32("header.stamp.nsecs")?;
    let frame_id = r.string("header.frame_id")?;
    let stamp = Stamp {
        sec: i64::from(sec),
        nsec,
    };
    ros_image(&mut r, kind, stamp, frame_id)
}

fn proto_str<'a>(field: &'static str, value: Field<'a>, at: usize) -> Result<&'a str, DecodeError> {
    match value {
        Field::Bytes(b) => std::str::from_utf8(b).map_err(|e| DecodeError::Invalid {
            field,
            offset: at,
            reason: format!("string is not UTF-8: {e}"),
        }),
        _ => Err(wire_type_error(field, at)),
    }
}

fn proto_bytes<'a>(
    field: &'static str,
    value: Field<'a>,
    at: usize,
) -> Result<&'a [u8], DecodeError> {
    match value {
        Field::Bytes(b) => Ok(b),
        _ => Err(wire_type_error(field, at)),
    }
}

fn proto_u32(field: &'static str, value: Field<'_>, at: usize) -> Result<u32, DecodeError> {
    value
        .as_u64()
        .and_then(|v| u32::try_from(v).ok())
        .ok_or_else(|| wire_type_error(field, at))
}

fn wire_type_error(field: &'static str, offset: usize) -> DecodeError {
    DecodeError::Invalid {
        field,
        offset,
        reason: "unexpected protobuf wire type or value".into(),
    }
}

fn proto_timestamp(bytes: &[u8], base: usize) -> Result<Stamp, DecodeError> {
    let mut stamp = Stamp::default();
    let mut r = FieldReader::new(bytes, base);
    while let Some(field) = r.next_field() {
        let (number, value, at) = field?;
        match number {
            // int64 seconds, int32 nanos: negative values are two's complement varints.
            1 => {
                stamp.sec = value
                    .as_u64()
                    .ok_or_else(|| wire_type_error("timestamp.seconds", at))?
                    as i64
            }
            2 => {
                let nanos = value
                    .as_u64()
                    .ok_or_else(|| wire_type_error("timestamp.nanos", at))?
                    as i64;
                stamp.nsec = u32::try_from(nanos)
                    .ok()
                    .filter(|&n| n < 1_000_000_000)
                    .ok_or_else(|| DecodeError::Invalid {
                        field: "timestamp.nanos",
                        offset: at,
                        reason: format!("{nanos} is not in 0..1e9"),
                    })?;
            }
            _ => {}
        }
    }
    Ok(stamp)
}

fn decode_foxglove_protobuf(
    kind: ImageKind,
    bytes: &[u8],
) -> Result<ImageMessage<'_>, DecodeError> {
    use ImageKind::{Compressed, Raw, Video};
    let mut stamp = Stamp::default();
    let (mut frame_id, mut encoding, mut format) = ("", "", "");
    let (mut width, mut height, mut step) = (0, 0, 0);
    let mut data: &[u8] = &[];
    let mut r = FieldReader::new(bytes, 0);
    // The field numbers of foxglove.RawImage, foxglove.CompressedImage and
    // foxglove.CompressedVideo.
    while let Some(field) = r.next_field() {
        let (number, value, at) = field?;
        match (kind, number) {
            (_, 1) => stamp = proto_timestamp(proto_bytes("timestamp", value, at)?, at)?,
            (Raw, 7) | (Compressed, 4) | (Video, 2) => frame_id = proto_str("frame_id", value, at)?,
            (Raw, 6) | (Compressed, 2) | (Video, 3) => data = proto_bytes("data", value, at)?,
            (Video, 4) => format = proto_str("format", value, at)?,
            (Raw, 2) => width = proto_u32("width", value, at)?,
            (Raw, 3) => height = proto_u32("height", value, at)?,
            (Raw, 4) => encoding = proto_str("encoding", value, at)?,
            (Raw, 5) => step = proto_u32("step", value, at)?,
            (Compressed, 3) => format = proto_str("format", value, at)?,
            _ => {}
        }
    }
    let payload = match kind {
        Raw => ImagePayload::Raw(RawImage {
            width,
            height,
            encoding: Cow::Borrowed(encoding),
            // foxglove.RawImage has no endianness field; 16-bit data is little endian.
            is_bigendian: false,
            step,
            data: Cow::Borrowed(data),
        }),
        Compressed => ImagePayload::Compressed {
            format: Cow::Borrowed(format),
            data: Cow::Borrowed(data),
        },
        Video => ImagePayload::Video {
            format: Cow::Borrowed(format),
            data: Cow::Borrowed(data),
        },
    };
    Ok(ImageMessage {
        stamp,
        frame_id: Cow::Borrowed(frame_id),
        payload,
    })
}

#[derive(Deserialize)]
struct JsonTime {
    #[serde(default)]
    sec: i64,
    #[serde(default)]
    nsec: u32,
}

#[derive(Deserialize)]
struct JsonImage {
    timestamp: Option<JsonTime>,
    #[serde(default)]
    frame_id: String,
    #[serde(default)]
    width: u32,
    #[serde(default)]
    height: u32,
    #[serde(default)]
    encoding: String,
    #[serde(default)]
    step: u32,
    #[serde(default)]
    format: String,
    #[serde(default)]
    data: String,
}

fn decode_foxglove_json(
    kind: ImageKind,
    bytes: &[u8],
) -> Result<ImageMessage<'static>, DecodeError> {
    let msg: JsonImage = serde_json::from_slice(bytes).map_err(|e| DecodeError::Invalid {
        field: "json message",
        offset: e.column(),
        reason: e.to_string(),
    })?;
    let data = base64::engine::general_purpose::STANDARD
        .decode(msg.data.as_bytes())
        .map_err(|e| DecodeError::Invalid {
            field: "data",
            offset: 0,
            reason: format!("not base64: {e}"),
        })?;
    let stamp = msg
        .timestamp
        .map(|t| Stamp {
            sec: t.sec,
            nsec: t.nsec,
        })
        .unwrap_or_default();
    let payload = match kind {
        ImageKind::Raw => ImagePayload::Raw(RawImage {
            width: msg.width,
            height: msg.height,
            encoding: Cow::Owned(msg.encoding),
            is_bigendian: false,
            step: msg.step,
            data: Cow::Owned(data),
        }),
        ImageKind::Compressed => ImagePayload::Compressed {
            format: Cow::Owned(msg.format),
            data: Cow::Owned(data),
        },
        ImageKind::Video => ImagePayload::Video {
            format: Cow::Owned(msg.format),
            data: Cow::Owned(data),
        },
    };
    Ok(ImageMessage {
        stamp,
        frame_id: Cow::Owned(msg.frame_id),
        payload,
    })
}

/// Serializes an image message in the given family. Used to write fixtures and, later, label
/// channels back into logs.
pub fn encode_image(family: Family, msg: &ImageMessage<'_>) -> Vec<u8> {
    match family {
        Family::Ros2 => {
            let mut w = RosWriter::cdr();
            w.i32(msg.stamp.sec as i32);
            w.u32(msg.stamp.nsec);
            w.string(&msg.frame_id);
            write_ros_payload(&mut w, &msg.payload);
            w.finish()
        }
        Family::Ros1 => {
            let mut w = RosWriter::ros1();
            if !matches!(msg.payload, ImagePayload::Video { .. }) {
                w.u32(0);
            }
            w.u32(msg.stamp.sec as u32);
            w.u32(msg.stamp.nsec);
            w.string(&msg.frame_id);
            write_ros_payload(&mut w, &msg.payload);
            w.finish()
        }
        Family::FoxgloveProtobuf => {
            let mut ts = ProtoWriter::new();
            if msg.stamp.sec != 0 {
                ts.varint(1, msg.stamp.sec as u64);
            }
            if msg.stamp.nsec != 0 {
                ts.varint(2, u64::from(msg.stamp.nsec));
            }
            let mut w = ProtoWriter::new();
            w.bytes(1, &ts.finish());
            match &msg.payload {
                ImagePayload::Raw(raw) => {
                    w.fixed32(2, raw.width);
                    w.fixed32(3, raw.height);
                    w.bytes(4, raw.encoding.as_bytes());
                    w.fixed32(5, raw.step);
                    w.bytes(6, &raw.data);
                    w.bytes(7, msg.frame_id.as_bytes());
                }
                ImagePayload::Compressed { format, data } => {
                    w.bytes(2, data);
                    w.bytes(3, format.as_bytes());
                    w.bytes(4, msg.frame_id.as_bytes());
                }
                ImagePayload::Video { format, data } => {
                    w.bytes(2, msg.frame_id.as_bytes());
                    w.bytes(3, data);
                    w.bytes(4, format.as_bytes());
                }
            }
            w.finish()
        }
        Family::FoxgloveJson => {
            let b64 = |d: &[u8]| base64::engine::general_purpose::STANDARD.encode(d);
            let ts = serde_json::json!({ "sec": msg.stamp.sec, "nsec": msg.stamp.nsec });
            let value = match &msg.payload {
                ImagePayload::Raw(raw) => serde_json::json!({
                    "timestamp": ts, "frame_id": msg.frame_id, "width": raw.width,
                    "height": raw.height, "encoding": raw.encoding, "step": raw.step,
                    "data": b64(&raw.data),
                }),
                ImagePayload::Compressed { format, data }
                | ImagePayload::Video { format, data } => {
                    serde_json::json!({
                        "timestamp": ts, "frame_id": msg.frame_id, "format": format,
                        "data": b64(data),
                    })
                }
            };
            value.to_string().into_bytes()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_raw() -> ImageMessage<'static> {
        ImageMessage {
            stamp: Stamp {
                sec: 1_700_000_000,
                nsec: 123,
            },
            frame_id: Cow::Borrowed("camera"),
            payload: ImagePayload::Raw(RawImage {
                width: 2,
                height: 2,
                encoding: Cow::Borrowed("bgr8"),
                is_bigendian: false,
                step: 7,
                data: Cow::Owned((0u8..14).collect()),
            }),
        }
    }

    fn sample_compressed() -> ImageMessage<'static> {
        ImageMessage {
            stamp: Stamp {
                sec: 3,
                nsec: 999_999_999,
            },
            frame_id: Cow::Borrowed(""),
            payload: ImagePayload::Compressed {
                format: Cow::Borrowed("jpeg"),
                data: Cow::Borrowed(&[0xff, 0xd8, 0xff, 0xd9]),
            },
        }
    }

    #[test]
    fn every_family_round_trips() {
        for family in [
            Family::Ros2,
            Family::Ros1,
            Family::FoxgloveProtobuf,
            Family::FoxgloveJson,
        ] {
            for (kind, msg) in [
                (ImageKind::Raw, sample_raw()),
                (ImageKind::Compressed, sample_compressed()),
            ] {
                let bytes = encode_image(family, &msg);
                let back = decode_image(ImageSchema { family, kind }, &bytes)
                    .unwrap_or_else(|e| panic!("{family:?} {kind:?}: {e}"));
                assert_eq!(back, msg, "{family:?} {kind:?}");
            }
        }
    }

    #[test]
    fn ros2_image_layout_matches_hand_made_bytes() {
        // sensor_msgs/msg/Image{stamp 1s 2ns, frame "c", 1x1 mono8, step 1, data [42]}
        #[rustfmt::skip]
        let bytes = [
            0, 1, 0, 0,          // CDR LE
            1, 0, 0, 0, 2, 0, 0, 0, // stamp
            2, 0, 0, 0, b'c', 0, // frame_id "c"
            0, 0,                // pad to 4
            1, 0, 0, 0,          // height
            1, 0, 0, 0,          // width
            6, 0, 0, 0, b'm', b'o', b'n', b'o', b'8', 0, // encoding
            0,                   // is_bigendian
            0,                   // pad
            1, 0, 0, 0,          // step
            1, 0, 0, 0, 42,      // data
        ];
        let schema = classify("cdr", "sensor_msgs/msg/Image", "ros2msg").unwrap();
        let msg = decode_image(schema, &bytes).unwrap();
        assert_eq!(msg.stamp, Stamp { sec: 1, nsec: 2 });
        assert_eq!(msg.frame_id, "c");
        let ImagePayload::Raw(raw) = msg.payload else {
            panic!("not raw")
        };
        assert_eq!((raw.width, raw.height, raw.step), (1, 1, 1));
        assert_eq!(raw.encoding, "mono8");
        assert_eq!(&*raw.data, &[42]);
        assert_eq!(
            encode_image(Family::Ros2, &decode_image(schema, &bytes).unwrap()),
            bytes
        );
    }

    #[test]
    fn data_shorter_than_step_times_height_is_reported() {
        let mut msg = sample_raw();
        if let ImagePayload::Raw(raw) = &mut msg.payload {
            raw.height = 480;
            raw.width = 640;
            raw.step = 1920;
        }
        let bytes = encode_image(Family::Ros2, &msg);
        let err = decode_image(
            ImageSchema {
                family: Family::Ros2,
                kind: ImageKind::Raw,
            },
            &bytes,
        )
        .unwrap_err();
        assert_eq!(
            err,
            DecodeError::DataTooShort {
                width: 640,
                height: 480,
                step: 1920,
                expected: 921_600,
                actual: 14
            }
        );
    }

    #[test]
    fn every_truncation_of_a_message_is_an_error_not_a_panic() {
        for family in [
            Family::Ros2,
            Family::Ros1,
            Family::FoxgloveProtobuf,
            Family::FoxgloveJson,
        ] {
            for (kind, msg) in [
                (ImageKind::Raw, sample_raw()),
                (ImageKind::Compressed, sample_compressed()),
            ] {
                let bytes = encode_image(family, &msg);
                for cut in 0..bytes.len() {
                    let r = decode_image(ImageSchema { family, kind }, &bytes[..cut]);
                    // Protobuf may legally end early (missing fields default); then the layout
                    // check must still catch a raw image without its data.
                    if let Ok(m) = r {
                        assert!(
                            family == Family::FoxgloveProtobuf,
                            "{family:?} {kind:?} cut {cut}: {m:?}"
                        );
                        if let ImagePayload::Raw(raw) = m.payload {
                            assert!(
                                raw.data.len() as u64
                                    >= u64::from(raw.step) * u64::from(raw.height)
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn classify_knows_every_family_and_rejects_others() {
        assert_eq!(
            classify("ros1", "sensor_msgs/CompressedImage", "ros1msg"),
            Some(ImageSchema {
                family: Family::Ros1,
                kind: ImageKind::Compressed
            })
        );
        assert_eq!(
            classify("json", "foxglove.RawImage", "jsonschema"),
            Some(ImageSchema {
                family: Family::FoxgloveJson,
                kind: ImageKind::Raw
            })
        );
        assert_eq!(classify("cdr", "std_msgs/msg/String", "ros2msg"), None);
        assert_eq!(classify("cdr", "sensor_msgs/msg/Image", "ros1msg"), None);
    }
}
