//! A bounds-checked reader and a writer for OMG CDR (XCDR1), the wire format of ROS 2 messages.
//!
//! Alignment is relative to the first byte after the 4-byte encapsulation header, as ROS 2's
//! Fast-CDR and the `mcap-ros2-support` / `rosbags` serializers do.

use crate::DecodeError;

/// Reads CDR primitives from a message body, never past its end.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Parses the encapsulation header and positions the reader on the first field.
    pub fn new(bytes: &'a [u8]) -> Result<Self, DecodeError> {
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
            little_endian,
        })
    }

    /// Byte offset in the whole message (header included), for error messages.
    pub fn offset(&self) -> usize {
        self.pos + 4
    }

    fn align(&mut self, n: usize) {
        let rem = self.pos % n;
        if rem != 0 {
            self.pos += n - rem;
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

    /// A `uint32` (also used for `int32` fields by reinterpretation).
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

    /// A `string`: length including the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, DecodeError> {
        let len = self.u32(field)? as usize;
        let offset = self.offset();
        let raw = self.take(len, field)?;
        let text = match raw.split_last() {
            Some((0, text)) => text,
            // An empty string is sometimes written with length 0 by hand-rolled writers.
            None => raw,
            Some(_) => {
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

    /// A `sequence<uint8>`: a `uint32` count and the bytes.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let len = self.u32(field)? as usize;
        self.take(len, field)
    }
}

/// Writes little-endian CDR with the `0x0001` encapsulation header.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding only the encapsulation header.
    pub fn new() -> Self {
        Self {
            buf: vec![0, 1, 0, 0],
        }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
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

    /// A `string`, NUL-terminated.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A `sequence<uint8>`.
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
    fn reads_aligned_fields_after_odd_offsets() {
        // header, u8 7, pad to 4, u32 0x01020304, string "ab"
        let bytes = [
            0, 1, 0, 0, 7, 0, 0, 0, 4, 3, 2, 1, 3, 0, 0, 0, b'a', b'b', 0,
        ];
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.u32("b").unwrap(), 0x0102_0304);
        assert_eq!(r.string("c").unwrap(), "ab");
    }

    #[test]
    fn big_endian_header_is_honoured() {
        let bytes = [0, 0, 0, 0, 1, 2, 3, 4];
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u32("x").unwrap(), 0x0102_0304);
    }

    #[test]
    fn sequence_longer_than_message_is_truncation_not_panic() {
        let bytes = [0, 1, 0, 0, 0xff, 0xff, 0xff, 0xff, 1, 2];
        let mut r = CdrReader::new(&bytes).unwrap();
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
    fn unknown_representation_is_refused() {
        let err = CdrReader::new(&[0, 7, 0, 0]).err().unwrap();
        assert!(err.to_string().contains("0x0007"), "{err}");
    }

    #[test]
    fn writer_output_reads_back() {
        let mut w = CdrWriter::new();
        w.u8(1);
        w.string("camera");
        w.u32(640);
        w.bytes(&[9, 8, 7]);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8("a").unwrap(), 1);
        assert_eq!(r.string("b").unwrap(), "camera");
        assert_eq!(r.u32("c").unwrap(), 640);
        assert_eq!(r.bytes("d").unwrap(), &[9, 8, 7]);
    }
}
