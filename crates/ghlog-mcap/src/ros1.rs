//! A bounds-checked reader and a writer for the ROS 1 serialization: little endian, packed (no
//! alignment), strings and arrays prefixed by a `uint32` length, strings without a terminator.

use crate::DecodeError;

/// Reads ROS 1 primitives, never past the end of the message.
pub struct Ros1Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Ros1Reader<'a> {
    /// A reader at the first byte of the message.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&end| end <= self.bytes.len())
            .ok_or(DecodeError::Truncated {
                field,
                offset: self.pos,
            })?;
        let out = self.bytes.get(self.pos..end).unwrap_or_default();
        self.pos = end;
        Ok(out)
    }

    /// The next `N` bytes as an array.
    fn take_array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        let offset = self.pos;
        self.take(N, field)?
            .try_into()
            .map_err(|_| DecodeError::Truncated { field, offset })
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take_array::<4>(field)?))
    }

    /// A `uint8`.
    pub fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        let [b] = self.take_array::<1>(field)?;
        Ok(b)
    }

    /// A `string`.
    pub fn string(&mut self, field: &'static str) -> Result<&'a str, DecodeError> {
        let offset = self.pos;
        let raw = self.bytes(field)?;
        std::str::from_utf8(raw).map_err(|e| DecodeError::Invalid {
            field,
            offset,
            reason: format!("string is not UTF-8: {e}"),
        })
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], DecodeError> {
        let len = self.u32(field)? as usize;
        self.take(len, field)
    }
}

/// Writes ROS 1 serialized messages.
#[derive(Default)]
pub struct Ros1Writer {
    buf: Vec<u8>,
}

impl Ros1Writer {
    /// An empty message.
    pub fn new() -> Self {
        Self::default()
    }
    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A `string`.
    pub fn string(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    /// A `uint8[]`.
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
    fn packed_fields_have_no_padding() {
        let bytes = [5, 2, 0, 0, 0, b'h', b'i', 1, 0, 0, 0];
        let mut r = Ros1Reader::new(&bytes);
        assert_eq!(r.u8("a").unwrap(), 5);
        assert_eq!(r.string("b").unwrap(), "hi");
        assert_eq!(r.u32("c").unwrap(), 1);
    }

    #[test]
    fn overlong_string_is_truncation() {
        let bytes = [9, 0, 0, 0, b'h'];
        let err = Ros1Reader::new(&bytes).string("frame_id").unwrap_err();
        assert_eq!(
            err,
            DecodeError::Truncated {
                field: "frame_id",
                offset: 4
            }
        );
    }
}
