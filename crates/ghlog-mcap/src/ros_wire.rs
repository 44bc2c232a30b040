//! Bounds-checked reading and writing of the fields of ROS messages, one reader and one writer
//! for both serializations:
//!
//! - ROS 2's OMG CDR (XCDR1): a 4-byte encapsulation header, then each field aligned to its size
//!   relative to the first byte after the header (as Fast-CDR and the `mcap-ros2-support` /
//!   `rosbags` serializers do), strings NUL-terminated, little or big endian;
//! - ROS 1's: little endian, packed (no alignment), strings without a terminator.
//!
//! Both prefix strings and arrays with a `uint32` length.

use crate::DecodeError;

/// Which serialization.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// ROS 2: CDR with its encapsulation header.
    Cdr,
    /// ROS 1.
    Ros1,
}

impl Wire {
    /// Bytes before the first field.
    fn header_len(self) -> usize {
        match self {
            Wire::Cdr => 4,
            Wire::Ros1 => 0,
        }
    }
}

/// Reads the fields of one message, never past its end.
pub struct RosReader<'a> {
    /// The message after its header.
    body: &'a [u8],
    pos: usize,
    wire: Wire,
    little_endian: bool,
}

impl<'a> RosReader<'a> {
    /// A CDR message: parses the encapsulation header and stands on the first field.
    pub fn cdr(bytes: &'a [u8]) -> Result<Self, DecodeError> {
        let header = bytes.get(..4).ok_or(DecodeError::Truncated {
            field: "CDR encapsulation header",
            offset: 0,
        })?;
        // Byte 0 is 0; byte 1 selects the representation: 0 = CDR big endian, 1 = CDR little
        // endian. Parameter-list and XCDR2 representations are not produced by ROS 2 for these
        // plain structs, so they are refused instead of misread.
        let little_endian = match (header.first(), header.get(1)) {
            (Some(0), Some(0)) => false,
            (Some(0), Some(1)) => true,
            (a, b) => {
                let (a, b) = (a.copied().unwrap_or(0), b.copied().unwrap_or(0));
                return Err(DecodeError::Invalid {
                    field: "CDR encapsulation header",
                    offset: 0,
                    reason: format!(
                        "representation id 0x{a:02x}{b:02x} is not plain CDR (0x0000 or 0x0001)"
                    ),
                });
            }
        };
        Ok(Self {
            body: bytes.get(4..).unwrap_or_default(),
            pos: 0,
            wire: Wire::Cdr,
            little_endian,
        })
    }

    /// A ROS 1 message, standing on its first byte.
    pub fn ros1(bytes: &'a [u8]) -> Self {
        Self {
            body: bytes,
            pos: 0,
            wire: Wire::Ros1,
            little_endian: true,
        }
    }

    /// Byte offset in the whole message (header included), for error messages.
    pub fn offset(&self) -> usize {
        self.pos + self.wire.header_len()
    }

    fn align(&mut self, n: usize) {
        if self.wire == Wire::Cdr {
            self.pos = self.pos.next_multiple_of(n);
        }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&end| end <= self.body.len())
            .ok_or(DecodeError::Truncated {
                field,
                offset: self.offset(),
            })?;
        let out = self.body.get(self.pos..end).unwrap_or_default();
        self.pos = end;
        Ok(out)
    }

    /// The next `N` bytes as an array.
    fn take_array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        let offset = self.offset();
        self.take(N, field)?
            .try_into()
            .map_err(|_| DecodeError::Truncated { field, offset })
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        self.align(4);
        let arr = self.take_array::<4>(field)?;
        Ok(if self.little_endian {
            u32::from_le_bytes(arr)
        } else {
            u32::from_be_bytes(arr)
        })
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, DecodeError> {
        Ok(self.u32(field)? as i32)
    }

    /// A `uint8`.
    pub fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        let [b] = self.take_array::<1>(field)?;
        Ok(b)
    }

    /// A `string`: its length, its bytes and, in CDR, the terminating NUL the length counts.
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, DecodeError> {
        let len = self.u32(field)? as usize;
        let offset = self.offset();
        let raw = self.take(len, field)?;
        let text = match (self.wire, raw.split_last()) {
            (Wire::Ros1, _) => raw,
            (Wire::Cdr, Some((0, text))) => text,
            // An empty string is sometimes written with length 0 by hand-rolled writers.
            (Wire::Cdr, None) => raw,
            (Wire::Cdr, Some(_)) => {
                return Err(DecodeError::Invalid {
                    field,
                    offset,
                    reason: "string is not NUL-terminated".into(),
                })
            }
        };
        std::str::from_utf8(text).map_err(|e| DecodeError::Invalid {
            field,
            offset,
            reason: format!("string is not UTF-8: {e}"),
        })
    }

    /// A `uint8[]` (`sequence<uint8>`): a `uint32` count and the bytes.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let len = self.u32(field)? as usize;
        self.take(len, field)
    }
}

/// Writes the fields of one message: CDR little endian with the `0x0001` encapsulation header,
/// or ROS 1.
pub struct RosWriter {
    buf: Vec<u8>,
    wire: Wire,
}

impl RosWriter {
    /// A CDR message holding only the encapsulation header.
    pub fn cdr() -> Self {
        Self {
            buf: vec![0, 1, 0, 0],
            wire: Wire::Cdr,
        }
    }

    /// An empty ROS 1 message.
    pub fn ros1() -> Self {
        Self {
            buf: Vec::new(),
            wire: Wire::Ros1,
        }
    }

    fn align(&mut self, n: usize) {
        if self.wire == Wire::Cdr {
            let body = self.buf.len() - 4;
            self.buf.resize(4 + body.next_multiple_of(n), 0);
        }
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }

    /// A `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A `string` (NUL-terminated in CDR).
    pub fn string(&mut self, s: &str) {
        match self.wire {
            Wire::Cdr => {
                self.u32(s.len() as u32 + 1);
                self.buf.extend_from_slice(s.as_bytes());
                self.buf.push(0);
            }
            Wire::Ros1 => self.bytes(s.as_bytes()),
        }
    }

    /// A `uint8[]` (`sequence<uint8>`).
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }

    /// The finished message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_reads_aligned_fields_after_odd_offsets() {
        // header, u8 7, pad to 4, u32 0x01020304, string "ab"
        let bytes = [
            0, 1, 0, 0, 7, 0, 0, 0, 4, 3, 2, 1, 3, 0, 0, 0, b'a', b'b', 0,
        ];
        let mut r = RosReader::cdr(&bytes).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 0x0102_0304);
        assert_eq!(r.string("c").unwrap(), "ab");
    }

    #[test]
    fn cdr_big_endian_header_is_honoured() {
        let bytes = [0, 0, 0, 0, 1, 2, 3, 4];
        let mut r = RosReader::cdr(&bytes).unwrap();
        assert_eq!(r.u32("x").unwrap(), 0x0102_0304);
    }

    #[test]
    fn cdr_sequence_longer_than_message_is_truncation_not_panic() {
        let bytes = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 1, 2];
        let mut r = RosReader::cdr(&bytes).unwrap();
        let err = r.bytes("data").unwrap_err();
        assert_eq!(
            err,
            DecodeError::Truncated {
                field: "data",
                offset: 8
            }
        );
    }

    #[test]
    fn cdr_unknown_representation_is_refused() {
        let err = RosReader::cdr(&[0, 7, 0, 0]).err().unwrap();
        assert!(err.to_string().contains("0x0007"), "{err}");
    }

    #[test]
    fn cdr_string_without_its_nul_is_refused() {
        let bytes = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        let err = RosReader::cdr(&bytes).unwrap().string("s").unwrap_err();
        assert!(err.to_string().contains("NUL"), "{err}");
    }

    #[test]
    fn ros1_fields_are_packed() {
        let bytes = [5, 2, 0, 0, 0, b'h', b'i', 1, 0, 0, 0];
        let mut r = RosReader::ros1(&bytes);
        assert_eq!(r.u8("a").unwrap(), 5);
        assert_eq!(r.string("b").unwrap(), "hi");
        assert_eq!(r.u32("c").unwrap(), 1);
    }

    #[test]
    fn ros1_overlong_string_is_truncation() {
        let bytes = [9, 0, 0, 0, b'h'];
        let err = RosReader::ros1(&bytes).string("frame_id").unwrap_err();
        assert_eq!(
            err,
            DecodeError::Truncated {
                field: "frame_id",
                offset: 4
            }
        );
    }

    #[test]
    fn writer_output_reads_back_in_both_serializations() {
        for (writer, wire) in [
            (RosWriter::cdr(), Wire::Cdr),
            (RosWriter::ros1(), Wire::Ros1),
        ] {
            let mut w = writer;
            w.u8(1);
            w.string("camera");
            w.u32(640);
            w.i32(-3);
            w.bytes(&[9, 8, 7]);
            let bytes = w.finish();
            let expected_len = match wire {
                // 4 header, 1 + pad 3, 4 + 7 ("camera" and NUL), pad 1, 4, 4, 4 + 3.
                Wire::Cdr => 4 + 4 + 11 + 1 + 4 + 4 + 7,
                // 1, 4 + 6, 4, 4, 4 + 3: no padding, no NUL.
                Wire::Ros1 => 1 + 10 + 4 + 4 + 7,
            };
            assert_eq!(bytes.len(), expected_len, "{wire:?}");
            let mut r = match wire {
                Wire::Cdr => RosReader::cdr(&bytes).unwrap(),
                Wire::Ros1 => RosReader::ros1(&bytes),
            };
            assert_eq!(r.u8("a").unwrap(), 1);
            assert_eq!(r.string("b").unwrap(), "camera");
            assert_eq!(r.u32("c").unwrap(), 640);
            assert_eq!(r.i32("d").unwrap(), -3);
            assert_eq!(r.bytes("e").unwrap(), &[9, 8, 7]);
            assert!(r.u8("past the end").is_err(), "{wire:?}");
        }
    }
}
