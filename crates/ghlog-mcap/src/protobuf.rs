//! The protobuf wire format, as far as Foxglove's image messages need it: a field iterator that
//! never reads past the message, and a small writer.
//!
//! Decoding goes by field number, which is what the published `foxglove.*` schemas fix; the
//! schema's descriptor set is not needed to read them.

use crate::DecodeError;

/// One field of a protobuf message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field<'a> {
    /// Wire type 0.
    Varint(u64),
    /// Wire type 1.
    Fixed64(u64),
    /// Wire type 2: bytes, strings, sub-messages.
    Bytes(&'a [u8]),
    /// Wire type 5.
    Fixed32(u32),
}

impl Field<'_> {
    /// The value of a numeric field, whatever its wire type (`uint32` and `fixed32` both occur).
    pub fn as_u64(&self) -> Option<u64> {
        match *self {
            Field::Varint(v) | Field::Fixed64(v) => Some(v),
            Field::Fixed32(v) => Some(u64::from(v)),
            Field::Bytes(_) => None,
        }
    }
}

/// Iterates over `(field number, value)` pairs.
pub struct FieldReader<'a> {
    bytes: &'a [u8],
    pos: usize,
    /// Offset of `bytes` within the whole message, for error messages.
    base: usize,
}

impl<'a> FieldReader<'a> {
    /// A reader over a message (or a sub-message at `base` bytes into the outer message).
    pub fn new(bytes: &'a [u8], base: usize) -> Self {
        Self {
            bytes,
            pos: 0,
            base,
        }
    }

    /// The absolute offset of the reader.
    pub fn offset(&self) -> usize {
        self.base + self.pos
    }

    fn varint(&mut self) -> Result<u64, DecodeError> {
        let start = self.offset();
        let mut value: u64 = 0;
        for i in 0..10 {
            let byte = *self.bytes.get(self.pos).ok_or(DecodeError::Truncated {
                field: "protobuf varint",
                offset: start,
            })?;
            self.pos += 1;
            value |= u64::from(byte & 0x7f) << (7 * i);
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(DecodeError::Invalid {
            field: "protobuf varint",
            offset: start,
            reason: "varint longer than 10 bytes".into(),
        })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or(DecodeError::Truncated {
                field: "protobuf field",
                offset: self.offset(),
            })?;
        let out = self.bytes.get(self.pos..end).unwrap_or_default();
        self.pos = end;
        Ok(out)
    }

    /// The next field, `None` at the end of the message.
    pub fn next_field(&mut self) -> Option<Result<(u32, Field<'a>, usize), DecodeError>> {
        if self.pos >= self.bytes.len() {
            return None;
        }
        Some(self.read_field())
    }

    fn read_field(&mut self) -> Result<(u32, Field<'a>, usize), DecodeError> {
        let at = self.offset();
        let key = self.varint()?;
        let number = u32::try_from(key >> 3).map_err(|_| DecodeError::Invalid {
            field: "protobuf key",
            offset: at,
            reason: format!("field number {} out of range", key >> 3),
        })?;
        let field = match key & 7 {
            0 => Field::Varint(self.varint()?),
            1 => {
                let b = self.take(8)?;
                let mut arr = [0u8; 8];
                arr.copy_from_slice(b);
                Field::Fixed64(u64::from_le_bytes(arr))
            }
            2 => {
                let len = usize::try_from(self.varint()?).unwrap_or(usize::MAX);
                let value_offset = self.offset();
                let data = self.take(len)?;
                return Ok((number, Field::Bytes(data), value_offset));
            }
            5 => {
                // `take` gave exactly 4 bytes.
                let b = self.take(4)?;
                Field::Fixed32(u32::from_le_bytes(b.try_into().unwrap_or_default()))
            }
            other => {
                return Err(DecodeError::Invalid {
                    field: "protobuf key",
                    offset: at,
                    reason: format!("unsupported wire type {other}"),
                })
            }
        };
        Ok((number, field, at))
    }
}

/// Writes protobuf fields.
#[derive(Default)]
pub struct ProtoWriter {
    buf: Vec<u8>,
}

impl ProtoWriter {
    /// An empty message.
    pub fn new() -> Self {
        Self::default()
    }

    fn raw_varint(&mut self, mut v: u64) {
        loop {
            let byte = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                self.buf.push(byte);
                return;
            }
            self.buf.push(byte | 0x80);
        }
    }

    /// A varint field (`int32`, `uint32`, `int64`, `enum`, `bool`).
    pub fn varint(&mut self, number: u32, v: u64) {
        self.raw_varint(u64::from(number) << 3);
        self.raw_varint(v);
    }

    /// A `fixed32` field.
    pub fn fixed32(&mut self, number: u32, v: u32) {
        self.raw_varint((u64::from(number) << 3) | 5);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A length-delimited field.
    pub fn bytes(&mut self, number: u32, b: &[u8]) {
        self.raw_varint((u64::from(number) << 3) | 2);
        self.raw_varint(b.len() as u64);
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
    fn reads_what_foxglove_sdk_writes() {
        // foxglove.CompressedImage{timestamp{5s,7ns}, data=ff d8 'abc', format="jpeg",
        // frame_id="cam"}, bytes as written by foxglove-sdk 0.30.3.
        let bytes = [
            0x0a, 0x04, 0x08, 0x05, 0x10, 0x07, 0x12, 0x05, 0xff, 0xd8, 0x61, 0x62, 0x63, 0x1a,
            0x04, 0x6a, 0x70, 0x65, 0x67, 0x22, 0x03, 0x63, 0x61, 0x6d,
        ];
        let mut r = FieldReader::new(&bytes, 0);
        let mut fields = Vec::new();
        while let Some(f) = r.next_field() {
            let (n, v, _) = f.unwrap();
            fields.push((n, v));
        }
        assert_eq!(fields[0], (1, Field::Bytes(&[0x08, 0x05, 0x10, 0x07])));
        assert_eq!(
            fields[1],
            (2, Field::Bytes(&[0xff, 0xd8, b'a', b'b', b'c']))
        );
        assert_eq!(fields[2], (3, Field::Bytes(b"jpeg")));
        assert_eq!(fields[3], (4, Field::Bytes(b"cam")));
    }

    #[test]
    fn writer_round_trips_multi_byte_varints() {
        let mut w = ProtoWriter::new();
        w.varint(1, 300);
        w.fixed32(2, 640);
        w.bytes(16, b"xy");
        let bytes = w.finish();
        assert_eq!(&bytes[..3], &[0x08, 0xac, 0x02]);
        let mut r = FieldReader::new(&bytes, 0);
        assert_eq!(r.next_field().unwrap().unwrap().1, Field::Varint(300));
        assert_eq!(r.next_field().unwrap().unwrap().1, Field::Fixed32(640));
        let (n, f, _) = r.next_field().unwrap().unwrap();
        assert_eq!((n, f), (16, Field::Bytes(b"xy")));
        assert!(r.next_field().is_none());
    }

    #[test]
    fn length_past_end_is_truncation() {
        let bytes = [0x32, 0x7f, 1, 2];
        let err = FieldReader::new(&bytes, 0)
            .next_field()
            .unwrap()
            .unwrap_err();
        assert!(matches!(err, DecodeError::Truncated { .. }));
    }

    #[test]
    fn endless_varint_is_refused() {
        let bytes = [
            0x08, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01,
        ];
        let err = FieldReader::new(&bytes, 0)
            .next_field()
            .unwrap()
            .unwrap_err();
        assert!(err.to_string().contains("longer than 10"), "{err}");
    }
}
