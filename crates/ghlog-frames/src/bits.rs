//! The bit reader of video headers: H.264's and H.265's exp-Golomb codes of an RBSP (a NAL
//! unit's payload with its emulation prevention bytes removed), and AV1's plain bit fields.

/// Bits of an RBSP (emulation prevention bytes already removed).
pub(crate) struct Bits<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Bits<'a> {
    /// Reads `data` from its first bit.
    pub(crate) fn new(data: &'a [u8]) -> Self {
        Bits { data, at: 0 }
    }
}

impl Bits<'_> {
    pub(crate) fn bit(&mut self) -> Option<u32> {
        let byte = *self.data.get(self.at / 8)?;
        let b = (byte >> (7 - self.at % 8)) & 1;
        self.at += 1;
        Some(u32::from(b))
    }

    pub(crate) fn bits(&mut self, n: u32) -> Option<u32> {
        let mut v = 0u32;
        for _ in 0..n {
            v = (v << 1) | self.bit()?;
        }
        Some(v)
    }

    /// `ue(v)`.
    pub(crate) fn ue(&mut self) -> Option<u32> {
        let mut zeros = 0;
        while self.bit()? == 0 {
            zeros += 1;
            if zeros > 31 {
                return None;
            }
        }
        Some((1u32 << zeros) - 1 + self.bits(zeros)?)
    }

    /// `se(v)`.
    pub(crate) fn se(&mut self) -> Option<i64> {
        let k = i64::from(self.ue()?);
        Some(if k % 2 == 1 { (k + 1) / 2 } else { -(k / 2) })
    }
}

/// How much of a NAL unit's RBSP the header checks read: the parameter set fields and slice
/// headers they parse lie in its first bytes (a slice header's reference picture sets take at
/// most a few hundred), so a picture's slice data is never copied. A header cut here does not
/// parse, which the checks leave to FFmpeg.
const HEADER_BYTES: usize = 1024;

/// The first [`HEADER_BYTES`] of the RBSP of a NAL unit's payload: `00 00 03` loses its `03`.
pub(crate) fn rbsp(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len().min(HEADER_BYTES));
    let mut zeros = 0;
    for &b in payload {
        if out.len() == HEADER_BYTES {
            break;
        }
        if zeros >= 2 && b == 3 {
            zeros = 0;
            continue;
        }
        zeros = if b == 0 { zeros + 1 } else { 0 };
        out.push(b);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_golomb_codes_and_emulation_prevention() {
        // 1 -> 0, 010 -> 1, 011 -> 2, 00100 -> 3; se: 010 -> 1, 011 -> -1.
        let mut r = Bits {
            data: &[0b1010_0110, 0b0100_0000],
            at: 0,
        };
        assert_eq!(
            (r.ue(), r.ue(), r.ue(), r.ue()),
            (Some(0), Some(1), Some(2), Some(3))
        );
        let mut r = Bits {
            data: &[0b0100_1100],
            at: 0,
        };
        assert_eq!((r.se(), r.se()), (Some(1), Some(-1)));
        assert_eq!(rbsp(&[0, 0, 3, 1, 0, 0, 3, 0]), vec![0, 0, 1, 0, 0, 0]);
    }
}
