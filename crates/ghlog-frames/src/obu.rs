//! AV1's temporal units split into their OBUs (open bitstream units), as `annexb` splits
//! H.264 and H.265 access units into NAL units.

/// One OBU of an AV1 temporal unit: its type, (temporal id, spatial id), and payload.
pub(crate) type Obu<'a> = (u8, (u32, u32), &'a [u8]);

/// The OBUs of an AV1 temporal unit (stops at damage; an OBU without a size runs to the end).
pub(crate) fn obus(unit: &[u8]) -> impl Iterator<Item = Obu<'_>> + '_ {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        let header = *unit.get(at)?;
        let kind = (header >> 3) & 0x0f;
        let has_extension = header & 0x04 != 0;
        let has_size = header & 0x02 != 0;
        let layers = if has_extension {
            let e = *unit.get(at + 1)?;
            (u32::from(e >> 5), u32::from((e >> 3) & 3))
        } else {
            (0, 0)
        };
        at += 1 + usize::from(has_extension);
        if !has_size {
            let payload = unit.get(at..)?;
            at = unit.len();
            return Some((kind, layers, payload));
        }
        let (mut size, mut shift) = (0u64, 0u32);
        loop {
            let b = *unit.get(at)?;
            at += 1;
            size |= u64::from(b & 0x7f) << shift;
            shift += 7;
            if b & 0x80 == 0 {
                break;
            }
            if shift > 56 {
                return None;
            }
        }
        let end = at.checked_add(usize::try_from(size).ok()?)?;
        let payload = unit.get(at..end)?;
        at = end;
        Some((kind, layers, payload))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obus_split_a_temporal_unit_and_stop_at_a_short_one() {
        // A temporal delimiter (type 2, size 0), then a padding OBU (type 15) of 2 bytes.
        let unit = [0x12, 0x00, 0x7a, 0x02, 0xaa, 0xbb];
        let got: Vec<(u8, Vec<u8>)> = obus(&unit).map(|(k, _, p)| (k, p.to_vec())).collect();
        assert_eq!(got, vec![(2, vec![]), (15, vec![0xaa, 0xbb])]);
        // A size past the end: no OBU.
        assert_eq!(obus(&[0x7a, 0x05, 0xaa]).count(), 0);
    }
}
