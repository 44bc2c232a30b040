//! Label Studio's brush masks: the bit-packed run-length code of thi-ng's `rle-pack` that Label
//! Studio stores in `value.rle`, over the mask as RGBA bytes (each pixel's value four times).
//!
//! The stream, most significant bit first: the number of values (32 bits), the word size less
//! one (5 bits), four run-length field sizes less one (4 bits each); then blocks until every
//! value is read: a flag bit (1: a run of one value, 0: literal values), a 2-bit index into the
//! field sizes, the block's length less one in that many bits, then the run's value or the
//! literal values, each a word. Encoded here with word size 8 and field sizes 3, 4, 8, 16.

/// Why a stream is not a brush mask.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RleError {
    /// The stream ends before its values do.
    #[error("the RLE stream ends after {0} of its values")]
    Short(usize),
    /// The word size is not 8 bits.
    #[error("the RLE stream has {0}-bit words, not 8")]
    WordSize(u32),
    /// The stream promises more values than a mask may have.
    #[error("the RLE stream holds {0} values, more than a mask of this size")]
    TooLong(u64),
}

const SIZES: [u32; 4] = [3, 4, 8, 16];

struct Bits {
    out: Vec<u8>,
    used: u32,
}

impl Bits {
    fn push(&mut self, value: u32, bits: u32) {
        for k in (0..bits).rev() {
            if self.used.is_multiple_of(8) {
                self.out.push(0);
            }
            let bit = ((value >> k) & 1) as u8;
            if let Some(last) = self.out.last_mut() {
                *last |= bit << (7 - self.used % 8);
            }
            self.used += 1;
        }
    }
}

/// Encodes `values` (a mask's RGBA bytes).
#[allow(
    clippy::indexing_slicing,
    reason = "ghlog's own values: `i < values.len()` is the loop's condition, a literal block \
              ends at `i + n <= values.len()`, and `idx` is a position in `SIZES` or 3"
)]
pub fn encode(values: &[u8]) -> Vec<u8> {
    let mut b = Bits {
        out: Vec::with_capacity(values.len() / 16 + 8),
        used: 0,
    };
    b.push(values.len() as u32, 32);
    b.push(7, 5);
    for s in SIZES {
        b.push(s - 1, 4);
    }
    let mut i = 0;
    while i < values.len() {
        let v = values[i];
        let run = values[i..]
            .iter()
            .take(1 << 16)
            .take_while(|&&x| x == v)
            .count();
        if run >= 2 {
            let idx = SIZES.iter().position(|&s| run <= 1 << s).unwrap_or(3);
            b.push(1, 1);
            b.push(idx as u32, 2);
            b.push(run as u32 - 1, SIZES[idx]);
            b.push(u32::from(v), 8);
            i += run;
        } else {
            // Literal values up to the next run of two, at most 8 in a block.
            let mut n = 1;
            while n < 8
                && i + n < values.len()
                && !(i + n + 1 < values.len() && values[i + n] == values[i + n + 1])
            {
                n += 1;
            }
            b.push(0, 1);
            b.push(0, 2);
            b.push(n as u32 - 1, SIZES[0]);
            for &x in &values[i..i + n] {
                b.push(u32::from(x), 8);
            }
            i += n;
        }
    }
    b.out
}

struct Reader<'a> {
    data: &'a [u8],
    pos: u64,
}

impl Reader<'_> {
    fn read(&mut self, bits: u32, decoded: usize) -> Result<u32, RleError> {
        let mut v = 0u32;
        for _ in 0..bits {
            let byte = self
                .data
                .get((self.pos / 8) as usize)
                .ok_or(RleError::Short(decoded))?;
            v = (v << 1) | u32::from((byte >> (7 - self.pos % 8)) & 1);
            self.pos += 1;
        }
        Ok(v)
    }
}

/// Decodes a stream of at most `max` values (refused beyond: the stream's header is not
/// trusted to size the allocation).
pub fn decode(data: &[u8], max: usize) -> Result<Vec<u8>, RleError> {
    let mut r = Reader { data, pos: 0 };
    let num = r.read(32, 0)? as usize;
    if num > max {
        return Err(RleError::TooLong(num as u64));
    }
    let word = r.read(5, 0)? + 1;
    if word != 8 {
        return Err(RleError::WordSize(word));
    }
    let mut sizes = [0u32; 4];
    for s in &mut sizes {
        *s = r.read(4, 0)? + 1;
    }
    let mut out = Vec::with_capacity(num);
    while out.len() < num {
        let run = r.read(1, out.len())? == 1;
        let idx = r.read(2, out.len())? as usize;
        let size = sizes.get(idx).copied().unwrap_or(SIZES[0]);
        let n = (r.read(size, out.len())? as usize + 1).min(num - out.len());
        if run {
            let v = r.read(8, out.len())? as u8;
            out.resize(out.len() + n, v);
        } else {
            for _ in 0..n {
                let v = r.read(8, out.len())? as u8;
                out.push(v);
            }
        }
    }
    Ok(out)
}

/// The RLE of a binary mask (`true`: painted) as Label Studio stores it: alpha and colour 255
/// where painted, 0 elsewhere.
pub fn encode_mask(mask: &[bool]) -> Vec<u8> {
    let rgba: Vec<u8> = mask
        .iter()
        .flat_map(|&m| [if m { 255 } else { 0 }; 4])
        .collect();
    encode(&rgba)
}

/// The painted pixels of a brush mask of `pixels` pixels (alpha above 127), or why not.
pub fn decode_mask(data: &[u8], pixels: usize) -> Result<Vec<bool>, RleError> {
    let values = pixels.saturating_mul(4);
    let rgba = decode(data, values)?;
    if rgba.len() != values {
        return Err(RleError::Short(rgba.len()));
    }
    Ok(rgba.as_chunks::<4>().0.iter().map(|p| p[3] > 127).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_runs_literals_and_long_runs() {
        let mut v = vec![0u8; 70_000];
        v.extend([1, 2, 3, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]);
        v.extend(vec![255; 300]);
        v.push(9);
        assert_eq!(decode(&encode(&v), v.len()).unwrap(), v);
        assert_eq!(decode(&encode(&[]), 0).unwrap(), Vec::<u8>::new());
        assert_eq!(decode(&encode(&[7]), 1).unwrap(), vec![7]);
    }

    #[test]
    fn a_hand_written_stream_decodes() {
        // 4 values, word 8, sizes 3 4 8 16; a run of 3 x 0xAB; a literal of 1 x 0x01.
        let bits = format!(
            "{:032b}{:05b}{:04b}{:04b}{:04b}{:04b}1{:02b}{:03b}{:08b}0{:02b}{:03b}{:08b}",
            4, 7, 2, 3, 7, 15, 0, 2, 0xAB, 0, 0, 1
        );
        let padded = format!("{bits:0<width$}", width = bits.len().div_ceil(8) * 8);
        let bytes: Vec<u8> = (0..padded.len() / 8)
            .map(|i| u8::from_str_radix(&padded[i * 8..i * 8 + 8], 2).unwrap_or(0))
            .collect();
        assert_eq!(decode(&bytes, 4).unwrap(), vec![0xAB, 0xAB, 0xAB, 1]);
        assert_eq!(decode(&bytes[..6], 4), Err(RleError::Short(0)));
        assert_eq!(decode(&bytes, 3), Err(RleError::TooLong(4)));
    }

    #[test]
    fn masks_are_four_bytes_a_pixel() {
        let m = [true, false, false, true, true];
        let rle = encode_mask(&m);
        assert_eq!(decode(&rle, 20).unwrap().len(), 20);
        assert_eq!(decode_mask(&rle, 5).unwrap(), m);
        assert!(decode_mask(&rle, 6).is_err());
    }
}
