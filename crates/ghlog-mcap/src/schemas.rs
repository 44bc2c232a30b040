//! Schema records for the image messages ghlog writes: ROS 2 and ROS 1 message definitions in
//! the concatenated form rosbag2 and `rosbag` use, a protobuf `FileDescriptorSet` for Foxglove's
//! messages (built here from the published field numbers, no protoc needed) and JSON schemas.

use crate::image_msg::{Family, ImageKind};
use crate::protobuf::ProtoWriter;

/// A schema record to write: name, encoding, data; and the channels' message encoding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaRecord {
    /// Schema name (`sensor_msgs/msg/Image`, `foxglove.RawImage`, ...).
    pub name: &'static str,
    /// Schema encoding (`ros2msg`, `ros1msg`, `protobuf`, `jsonschema`).
    pub encoding: &'static str,
    /// The schema's bytes.
    pub data: Vec<u8>,
    /// The message encoding of channels using it (`cdr`, `ros1`, `protobuf`, `json`).
    pub message_encoding: &'static str,
}

const SEP: &str =
    "================================================================================\n";

/// The schema record for an image message of a family.
pub fn image_schema(family: Family, kind: ImageKind) -> SchemaRecord {
    match (family, kind) {
        (Family::Ros2, ImageKind::Raw) => SchemaRecord {
            name: "sensor_msgs/msg/Image",
            encoding: "ros2msg",
            data: format!(
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
            )
            .into_bytes(),
            message_encoding: "cdr",
        },
        (Family::Ros2, ImageKind::Compressed) => SchemaRecord {
            name: "sensor_msgs/msg/CompressedImage",
            encoding: "ros2msg",
            data: format!(
                "std_msgs/Header header\nstring format\nuint8[] data\n{SEP}MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
            )
            .into_bytes(),
            message_encoding: "cdr",
        },
        (Family::Ros1, ImageKind::Raw) => SchemaRecord {
            name: "sensor_msgs/Image",
            encoding: "ros1msg",
            data: format!(
                "Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n{SEP}MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
            )
            .into_bytes(),
            message_encoding: "ros1",
        },
        (Family::Ros1, ImageKind::Compressed) => SchemaRecord {
            name: "sensor_msgs/CompressedImage",
            encoding: "ros1msg",
            data: format!(
                "Header header\nstring format\nuint8[] data\n{SEP}MSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n"
            )
            .into_bytes(),
            message_encoding: "ros1",
        },
        (Family::Ros2, ImageKind::Video) => SchemaRecord {
            name: "foxglove_msgs/msg/CompressedVideo",
            encoding: "ros2msg",
            data: format!(
                "builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format\n{SEP}MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
            )
            .into_bytes(),
            message_encoding: "cdr",
        },
        (Family::Ros1, ImageKind::Video) => SchemaRecord {
            name: "foxglove_msgs/CompressedVideo",
            encoding: "ros1msg",
            data: b"time timestamp\nstring frame_id\nuint8[] data\nstring format\n".to_vec(),
            message_encoding: "ros1",
        },
        (Family::FoxgloveProtobuf, kind) => SchemaRecord {
            name: foxglove_name(kind),
            encoding: "protobuf",
            data: foxglove_descriptor_set(kind),
            message_encoding: "protobuf",
        },
        (Family::FoxgloveJson, kind) => SchemaRecord {
            name: foxglove_name(kind),
            encoding: "jsonschema",
            data: foxglove_json_schema(kind).into_bytes(),
            message_encoding: "json",
        },
    }
}

fn foxglove_name(kind: ImageKind) -> &'static str {
    match kind {
        ImageKind::Raw => "foxglove.RawImage",
        ImageKind::Compressed => "foxglove.CompressedImage",
        ImageKind::Video => "foxglove.CompressedVideo",
    }
}

// FieldDescriptorProto.Type values.
const TYPE_INT64: u64 = 3;
const TYPE_INT32: u64 = 5;
const TYPE_FIXED32: u64 = 7;
const TYPE_STRING: u64 = 9;
const TYPE_MESSAGE: u64 = 11;
const TYPE_BYTES: u64 = 12;

fn field(name: &str, number: u64, ty: u64, type_name: Option<&str>) -> Vec<u8> {
    let mut w = ProtoWriter::new();
    w.bytes(1, name.as_bytes());
    w.varint(3, number);
    w.varint(4, 1); // LABEL_OPTIONAL
    w.varint(5, ty);
    if let Some(t) = type_name {
        w.bytes(6, t.as_bytes());
    }
    w.finish()
}

fn file(name: &str, package: &str, deps: &[&str], message: &str, fields: &[Vec<u8>]) -> Vec<u8> {
    let mut msg = ProtoWriter::new();
    msg.bytes(1, message.as_bytes());
    for f in fields {
        msg.bytes(2, f);
    }
    let mut w = ProtoWriter::new();
    w.bytes(1, name.as_bytes());
    w.bytes(2, package.as_bytes());
    for d in deps {
        w.bytes(3, d.as_bytes());
    }
    w.bytes(4, &msg.finish());
    w.bytes(12, b"proto3");
    w.finish()
}

/// A `FileDescriptorSet` holding `google/protobuf/timestamp.proto` and the Foxglove image message
/// with the field numbers and types of Foxglove's published schema.
fn foxglove_descriptor_set(kind: ImageKind) -> Vec<u8> {
    let ts = ".google.protobuf.Timestamp";
    let timestamp = file(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        &[],
        "Timestamp",
        &[
            field("seconds", 1, TYPE_INT64, None),
            field("nanos", 2, TYPE_INT32, None),
        ],
    );
    let image = match kind {
        ImageKind::Raw => file(
            "foxglove/RawImage.proto",
            "foxglove",
            &["google/protobuf/timestamp.proto"],
            "RawImage",
            &[
                field("timestamp", 1, TYPE_MESSAGE, Some(ts)),
                field("frame_id", 7, TYPE_STRING, None),
                field("width", 2, TYPE_FIXED32, None),
                field("height", 3, TYPE_FIXED32, None),
                field("encoding", 4, TYPE_STRING, None),
                field("step", 5, TYPE_FIXED32, None),
                field("data", 6, TYPE_BYTES, None),
            ],
        ),
        ImageKind::Compressed => file(
            "foxglove/CompressedImage.proto",
            "foxglove",
            &["google/protobuf/timestamp.proto"],
            "CompressedImage",
            &[
                field("timestamp", 1, TYPE_MESSAGE, Some(ts)),
                field("frame_id", 4, TYPE_STRING, None),
                field("data", 2, TYPE_BYTES, None),
                field("format", 3, TYPE_STRING, None),
            ],
        ),
        ImageKind::Video => file(
            "foxglove/CompressedVideo.proto",
            "foxglove",
            &["google/protobuf/timestamp.proto"],
            "CompressedVideo",
            &[
                field("timestamp", 1, TYPE_MESSAGE, Some(ts)),
                field("frame_id", 2, TYPE_STRING, None),
                field("data", 3, TYPE_BYTES, None),
                field("format", 4, TYPE_STRING, None),
            ],
        ),
    };
    let mut set = ProtoWriter::new();
    set.bytes(1, &timestamp);
    set.bytes(1, &image);
    set.finish()
}

fn foxglove_json_schema(kind: ImageKind) -> String {
    let time = serde_json::json!({
        "type": "object",
        "properties": { "sec": { "type": "integer", "minimum": 0 },
                        "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 } }
    });
    let data = serde_json::json!({ "type": "string", "contentEncoding": "base64" });
    let schema = match kind {
        ImageKind::Raw => serde_json::json!({
            "title": "foxglove.RawImage", "type": "object",
            "properties": {
                "timestamp": time, "frame_id": { "type": "string" },
                "width": { "type": "integer", "minimum": 0 },
                "height": { "type": "integer", "minimum": 0 },
                "encoding": { "type": "string" },
                "step": { "type": "integer", "minimum": 0 }, "data": data
            }
        }),
        ImageKind::Compressed | ImageKind::Video => serde_json::json!({
            "title": foxglove_name(kind), "type": "object",
            "properties": {
                "timestamp": time, "frame_id": { "type": "string" },
                "data": data, "format": { "type": "string" }
            }
        }),
    };
    schema.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protobuf::{Field, FieldReader};

    #[test]
    fn descriptor_set_names_both_files_and_the_message() {
        let data = image_schema(Family::FoxgloveProtobuf, ImageKind::Raw).data;
        let mut r = FieldReader::new(&data, 0);
        let mut names = Vec::new();
        while let Some(f) = r.next_field() {
            let (n, v, _) = f.unwrap();
            assert_eq!(n, 1);
            let Field::Bytes(file) = v else {
                panic!("file is not bytes")
            };
            let mut fr = FieldReader::new(file, 0);
            if let Some(Ok((1, Field::Bytes(name), _))) = fr.next_field() {
                names.push(String::from_utf8(name.to_vec()).unwrap());
            }
        }
        assert_eq!(
            names,
            ["google/protobuf/timestamp.proto", "foxglove/RawImage.proto"]
        );
    }

    #[test]
    fn ros2_definition_starts_with_the_message_fields() {
        let s = image_schema(Family::Ros2, ImageKind::Compressed);
        let text = String::from_utf8(s.data).unwrap();
        assert!(text.starts_with("std_msgs/Header header\nstring format\nuint8[] data\n"));
        assert!(text.contains("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec"));
    }
}
