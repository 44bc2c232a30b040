//! What FFmpeg does not say about an H.265 stream: that a reference picture is missing. Every
//! picture's slice header lists the pictures it is predicted from (its reference picture set,
//! H.265 7.4.8 and 8.3.2, as picture order count differences); when a P-frame was lost, a later
//! picture names a picture that was never decoded, and FFmpeg 5.1 makes one up and decodes on
//! without a word, so the frames after the loss would be labelled from a wrong picture. This
//! reads the few header fields that tell (of the SPS, the PPS and the first slice segment of
//! each picture) and follows the picture order counts of the decoded pictures, nothing else.

use std::collections::{BTreeSet, HashMap};

use crate::annexb::nal_units;
use crate::bits::{rbsp, Bits};

/// A short-term reference picture set: picture order count differences before (`s0`, nearest
/// first) and after (`s1`) the picture, each with whether the picture itself uses it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
struct Rps {
    s0: Vec<(i32, bool)>,
    s1: Vec<(i32, bool)>,
}

impl Rps {
    fn len(&self) -> usize {
        self.s0.len() + self.s1.len()
    }
}

/// A picture order count difference of a set, coded less one (`delta_poc_s0_minus1`,
/// `delta_poc_s1_minus1`, `abs_delta_rps_minus1`): at most 2^15 (7.4.8), so the sums of a set
/// and of the sets predicted from it stay far inside `i32`.
fn poc_delta(r: &mut Bits<'_>) -> Option<i32> {
    let minus1 = r.ue()?;
    (minus1 < 1 << 15).then(|| i32::try_from(minus1 + 1).ok())?
}

/// `st_ref_pic_set(idx)` (7.3.7), predicted from an earlier set of `sets` when it says so
/// (7.4.8). `idx == sets.len()` is the set of a slice header.
fn parse_rps(r: &mut Bits<'_>, idx: usize, sets: &[Rps]) -> Option<Rps> {
    let predicted = idx != 0 && r.bit()? == 1;
    if !predicted {
        let (negative, positive) = (r.ue()?, r.ue()?);
        if negative > 16 || positive > 16 {
            return None;
        }
        let mut rps = Rps::default();
        let mut poc = 0i32;
        for _ in 0..negative {
            poc -= poc_delta(r)?;
            rps.s0.push((poc, r.bit()? == 1));
        }
        poc = 0;
        for _ in 0..positive {
            poc += poc_delta(r)?;
            rps.s1.push((poc, r.bit()? == 1));
        }
        return Some(rps);
    }
    let delta_idx = if idx == sets.len() {
        usize::try_from(r.ue()?).ok()? + 1
    } else {
        1
    };
    let reference = sets.get(idx.checked_sub(delta_idx)?)?;
    let sign = r.bit()?;
    let abs = poc_delta(r)?;
    let delta_rps = if sign == 1 { -abs } else { abs };
    // Per picture of the reference set (s0, then s1, then the reference picture itself).
    let mut used = Vec::with_capacity(reference.len() + 1);
    let mut use_delta = Vec::with_capacity(reference.len() + 1);
    for _ in 0..=reference.len() {
        let u = r.bit()? == 1;
        used.push(u);
        use_delta.push(u || r.bit()? == 1);
    }
    let (nn, np) = (reference.s0.len(), reference.s1.len());
    let mut rps = Rps::default();
    // (7-61) and (7-62), in the order the standard gives.
    for j in (0..np).rev() {
        let d = reference.s1.get(j)?.0 + delta_rps;
        if d < 0 && *use_delta.get(nn + j)? {
            rps.s0.push((d, *used.get(nn + j)?));
        }
    }
    if delta_rps < 0 && *use_delta.get(nn + np)? {
        rps.s0.push((delta_rps, *used.get(nn + np)?));
    }
    for j in 0..nn {
        let d = reference.s0.get(j)?.0 + delta_rps;
        if d < 0 && *use_delta.get(j)? {
            rps.s0.push((d, *used.get(j)?));
        }
    }
    for j in (0..nn).rev() {
        let d = reference.s0.get(j)?.0 + delta_rps;
        if d > 0 && *use_delta.get(j)? {
            rps.s1.push((d, *used.get(j)?));
        }
    }
    if delta_rps > 0 && *use_delta.get(nn + np)? {
        rps.s1.push((delta_rps, *used.get(nn + np)?));
    }
    for j in 0..np {
        let d = reference.s1.get(j)?.0 + delta_rps;
        if d > 0 && *use_delta.get(nn + j)? {
            rps.s1.push((d, *used.get(nn + j)?));
        }
    }
    Some(rps)
}

/// What a slice header needs of its SPS.
#[derive(Debug, Clone)]
struct Sps {
    separate_colour_plane: bool,
    log2_max_poc_lsb: u32,
    sets: Vec<Rps>,
    long_term: Option<Vec<(u32, bool)>>,
}

/// `profile_tier_level(1, max_sub_layers_minus1)` (7.3.3), skipped.
fn skip_profile_tier_level(r: &mut Bits<'_>, max_sub_layers_minus1: u32) -> Option<()> {
    r.bits(32)?;
    r.bits(32)?;
    r.bits(32)?;
    let mut profile = Vec::new();
    let mut level = Vec::new();
    for _ in 0..max_sub_layers_minus1 {
        profile.push(r.bit()? == 1);
        level.push(r.bit()? == 1);
    }
    if max_sub_layers_minus1 > 0 {
        for _ in max_sub_layers_minus1..8 {
            r.bits(2)?;
        }
    }
    for (p, l) in profile.into_iter().zip(level) {
        if p {
            r.bits(32)?;
            r.bits(32)?;
            r.bits(24)?;
        }
        if l {
            r.bits(8)?;
        }
    }
    Some(())
}

/// `scaling_list_data()` (7.3.4), skipped.
fn skip_scaling_list(r: &mut Bits<'_>) -> Option<()> {
    for size in 0..4u32 {
        let step = if size == 3 { 3 } else { 1 };
        for _ in (0..6).step_by(step) {
            if r.bit()? == 0 {
                r.ue()?;
            } else {
                let coefs = 64.min(1u32 << (4 + (size << 1)));
                if size > 1 {
                    r.se()?;
                }
                for _ in 0..coefs {
                    r.se()?;
                }
            }
        }
    }
    Some(())
}

fn parse_sps(r: &mut Bits<'_>) -> Option<(u32, Sps)> {
    r.bits(4)?;
    let max_sub_layers_minus1 = r.bits(3)?;
    r.bit()?;
    skip_profile_tier_level(r, max_sub_layers_minus1)?;
    let id = r.ue()?;
    let chroma = r.ue()?;
    let separate_colour_plane = chroma == 3 && r.bit()? == 1;
    r.ue()?;
    r.ue()?;
    if r.bit()? == 1 {
        for _ in 0..4 {
            r.ue()?;
        }
    }
    r.ue()?;
    r.ue()?;
    let log2_max_poc_lsb = r.ue()?.checked_add(4)?;
    if log2_max_poc_lsb > 16 {
        return None;
    }
    let all_sub_layers = r.bit()? == 1;
    let first = if all_sub_layers {
        0
    } else {
        max_sub_layers_minus1
    };
    for _ in first..=max_sub_layers_minus1 {
        r.ue()?;
        r.ue()?;
        r.ue()?;
    }
    for _ in 0..6 {
        r.ue()?;
    }
    if r.bit()? == 1 && r.bit()? == 1 {
        skip_scaling_list(r)?;
    }
    r.bit()?;
    r.bit()?;
    if r.bit()? == 1 {
        r.bits(8)?;
        r.ue()?;
        r.ue()?;
        r.bit()?;
    }
    let count = r.ue()?;
    if count > 64 {
        return None;
    }
    let mut sets = Vec::new();
    for i in 0..count as usize {
        let rps = parse_rps(r, i, &sets)?;
        sets.push(rps);
    }
    let long_term = if r.bit()? == 1 {
        let n = r.ue()?;
        if n > 32 {
            return None;
        }
        let mut lt = Vec::new();
        for _ in 0..n {
            lt.push((r.bits(log2_max_poc_lsb)?, r.bit()? == 1));
        }
        Some(lt)
    } else {
        None
    };
    Some((
        id,
        Sps {
            separate_colour_plane,
            log2_max_poc_lsb,
            sets,
            long_term,
        },
    ))
}

/// What a slice header needs of its PPS.
#[derive(Debug, Clone, Copy)]
struct Pps {
    sps: u32,
    output_flag_present: bool,
    extra_slice_header_bits: u32,
}

fn parse_pps(r: &mut Bits<'_>) -> Option<(u32, Pps)> {
    let id = r.ue()?;
    let sps = r.ue()?;
    let _dependent_slice_segments = r.bit()?;
    let output_flag_present = r.bit()? == 1;
    let extra_slice_header_bits = r.bits(3)?;
    Some((
        id,
        Pps {
            sps,
            output_flag_present,
            extra_slice_header_bits,
        },
    ))
}

/// Bits needed to index `n` things (`Ceil(Log2(n))`).
fn index_bits(n: usize) -> u32 {
    usize::BITS - n.saturating_sub(1).leading_zeros()
}

/// A picture's references, from its first slice segment header: its picture order count LSBs
/// and the references it uses (short-term as differences, long-term as an LSB or a whole
/// picture order count difference in units of `MaxPicOrderCntLsb` cycles).
struct Slice {
    poc_lsb: u32,
    rps: Rps,
    /// (LSBs, MSB cycles back when sent), used by the picture.
    long_term: Vec<(u32, Option<u32>)>,
    log2_max_poc_lsb: u32,
}

fn parse_slice(
    r: &mut Bits<'_>,
    kind: u8,
    pps: &HashMap<u32, Pps>,
    sps: &HashMap<u32, Sps>,
) -> Option<Slice> {
    if r.bit()? == 0 {
        // Not the first slice segment of its picture.
        return None;
    }
    if (16..=23).contains(&kind) {
        r.bit()?;
    }
    let pps = *pps.get(&r.ue()?)?;
    let sps = sps.get(&pps.sps)?;
    r.bits(pps.extra_slice_header_bits)?;
    r.ue()?;
    if pps.output_flag_present {
        r.bit()?;
    }
    if sps.separate_colour_plane {
        r.bits(2)?;
    }
    let poc_lsb = r.bits(sps.log2_max_poc_lsb)?;
    let rps = if r.bit()? == 0 {
        parse_rps(r, sps.sets.len(), &sps.sets)?
    } else {
        let idx = r.bits(index_bits(sps.sets.len()))? as usize;
        sps.sets.get(idx)?.clone()
    };
    let mut long_term = Vec::new();
    if let Some(lt_sps) = &sps.long_term {
        let from_sps = if lt_sps.is_empty() { 0 } else { r.ue()? };
        let own = r.ue()?;
        if from_sps + own > 32 {
            return None;
        }
        let mut cycle = 0u32;
        for i in 0..from_sps + own {
            let (lsb, used) = if i < from_sps {
                let idx = if lt_sps.len() > 1 {
                    r.bits(index_bits(lt_sps.len()))? as usize
                } else {
                    0
                };
                *lt_sps.get(idx)?
            } else {
                (r.bits(sps.log2_max_poc_lsb)?, r.bit()? == 1)
            };
            let msb = if r.bit()? == 1 {
                let delta = r.ue()?;
                // Differences accumulate within each of the two lists (7-52).
                cycle = if i == 0 || i == from_sps {
                    delta
                } else {
                    cycle.checked_add(delta)?
                };
                Some(cycle)
            } else {
                None
            };
            if used {
                long_term.push((lsb, msb));
            }
        }
    }
    Some(Slice {
        poc_lsb,
        rps,
        long_term,
        log2_max_poc_lsb: sps.log2_max_poc_lsb,
    })
}

/// A picture the tracker reports missing: the picture order count a picture uses and that was
/// never decoded, and that picture's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MissingReference {
    /// The picture order count of the missing reference.
    pub missing: i64,
    /// The picture order count of the picture that uses it.
    pub picture: i64,
}

/// Follows the picture order counts of an H.265 stream, access unit by access unit.
#[derive(Debug, Default)]
pub struct ReferenceTracker {
    sps: HashMap<u32, Sps>,
    pps: HashMap<u32, Pps>,
    /// The previous `TemporalId` 0 picture's (LSBs, MSBs) (8.3.1), once an IRAP started the
    /// stream.
    prev_tid0: Option<(u32, i64)>,
    /// The decoded pictures a later one may still refer to.
    decoded: BTreeSet<i64>,
}

impl ReferenceTracker {
    /// Reads an access unit's parameter sets and its first slice segment; `Err` when the
    /// picture uses a reference that was not decoded.
    pub fn check(&mut self, unit: &[u8]) -> Result<(), MissingReference> {
        for nal in nal_units(unit) {
            let (Some(&h0), Some(&h1)) = (nal.first(), nal.get(1)) else {
                continue;
            };
            let kind = (h0 >> 1) & 0x3f;
            let temporal_id = (h1 & 7).saturating_sub(1);
            let data = rbsp(nal.get(2..).unwrap_or_default());
            let mut r = Bits::new(&data);
            match kind {
                33 => {
                    if let Some((id, sps)) = parse_sps(&mut r) {
                        self.sps.insert(id, sps);
                    }
                }
                34 => {
                    if let Some((id, pps)) = parse_pps(&mut r) {
                        self.pps.insert(id, pps);
                    }
                }
                0..=21 => return self.picture(kind, temporal_id, &mut r),
                _ => {}
            }
        }
        Ok(())
    }

    fn picture(
        &mut self,
        kind: u8,
        temporal_id: u8,
        r: &mut Bits<'_>,
    ) -> Result<(), MissingReference> {
        let irap = (16..=21).contains(&kind);
        // RASL pictures (8, 9) refer across their IRAP; FFmpeg drops them where that IRAP
        // starts the decoding.
        if kind == 8 || kind == 9 {
            return Ok(());
        }
        if kind == 19 || kind == 20 {
            // IDR: picture order count 0, nothing before it is referred to.
            self.decoded.clear();
            self.decoded.insert(0);
            if temporal_id == 0 {
                self.prev_tid0 = Some((0, 0));
            }
            return Ok(());
        }
        // An unreadable header is FFmpeg's to judge.
        let Some(slice) = parse_slice(r, kind, &self.pps, &self.sps) else {
            return Ok(());
        };
        let max_lsb = 1i64 << slice.log2_max_poc_lsb;
        let lsb = i64::from(slice.poc_lsb);
        // A BLA, or a CRA where the stream (or the decoding after damage) starts, begins anew
        // (NoRaslOutputFlag); other pictures follow the last TemporalId 0 picture (8-1).
        let msb = match self.prev_tid0 {
            Some((prev_lsb, prev_msb)) if !(16..=18).contains(&kind) => {
                let prev_lsb = i64::from(prev_lsb);
                if lsb < prev_lsb && prev_lsb - lsb >= max_lsb / 2 {
                    prev_msb + max_lsb
                } else if lsb > prev_lsb && lsb - prev_lsb > max_lsb / 2 {
                    prev_msb - max_lsb
                } else {
                    prev_msb
                }
            }
            _ if irap => 0,
            // A picture before any IRAP: nothing to follow yet.
            _ => return Ok(()),
        };
        let poc = msb + lsb;
        if irap && (self.prev_tid0.is_none() || (16..=18).contains(&kind)) {
            self.decoded.clear();
        }
        let short: Vec<(i64, bool)> = slice
            .rps
            .s0
            .iter()
            .chain(&slice.rps.s1)
            .map(|&(d, used)| (poc + i64::from(d), used))
            .collect();
        if !irap {
            for &(p, used) in &short {
                if used && !self.decoded.contains(&p) {
                    self.reset();
                    return Err(MissingReference {
                        missing: p,
                        picture: poc,
                    });
                }
            }
            for &(lt_lsb, cycles) in &slice.long_term {
                let lt_lsb = i64::from(lt_lsb);
                let found = match cycles {
                    Some(c) => self
                        .decoded
                        .contains(&(poc - i64::from(c) * max_lsb - (lsb - lt_lsb))),
                    None => self.decoded.iter().any(|d| d.rem_euclid(max_lsb) == lt_lsb),
                };
                if !found {
                    self.reset();
                    return Err(MissingReference {
                        missing: lt_lsb,
                        picture: poc,
                    });
                }
            }
        }
        // What the picture keeps for later ones: its set (the long-term pictures kept as they
        // are), and itself.
        let keep: BTreeSet<i64> = short.iter().map(|&(p, _)| p).collect();
        if slice.long_term.is_empty() {
            self.decoded.retain(|p| keep.contains(p));
        }
        self.decoded.insert(poc);
        // Sub-layer non-reference pictures (even types up to 14) and RADL pictures (6, 7) are
        // no TemporalId 0 reference for the count.
        let sub_layer_non_reference = kind <= 14 && kind.is_multiple_of(2);
        if temporal_id == 0 && !sub_layer_non_reference && kind != 6 && kind != 7 {
            self.prev_tid0 = Some((slice.poc_lsb, msb));
        }
        Ok(())
    }

    /// Forgets the stream (after damage: the next keyframe starts anew).
    pub fn reset(&mut self) {
        self.prev_tid0 = None;
        self.decoded.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_inter_predicted_set_follows_the_standard() {
        // The reference set: two pictures before (-1 used, -3 not), one after (+2 used).
        let reference = Rps {
            s0: vec![(-1, true), (-3, false)],
            s1: vec![(2, true)],
        };
        // Predicted with deltaRps = -1: sign 1, abs_delta_rps_minus1 0 (ue "1"),
        // then (used, use_delta) for s0[0], s0[1], s1[0] and the reference itself:
        // s0[0] used; s0[1] not used, use_delta 1; s1[0] used; the reference used.
        // As a slice header's set (index 1 of one SPS set), it first says which set it is
        // predicted from: delta_idx_minus1 0 (ue "1").
        let bits = [
            1, // inter_ref_pic_set_prediction_flag
            1, // delta_idx_minus1 = 0
            1, // delta_rps_sign
            1, // abs_delta_rps_minus1 = 0
            1, // s0[0] used
            0, 1, // s0[1] not used, use_delta
            1, // s1[0] used
            1, // the reference picture, used
        ];
        let mut bytes = vec![0u8; 2];
        for (i, b) in bits.iter().enumerate() {
            bytes[i / 8] |= (*b as u8) << (7 - i % 8);
        }
        let mut r = Bits::new(&bytes);
        let rps = parse_rps(&mut r, 1, std::slice::from_ref(&reference)).expect("parses");
        // s1[0] + dRps = 1 > 0 -> s1; dRps itself -1 -> s0; s0 entries -2, -4 -> s0.
        assert_eq!(rps.s0, vec![(-1, true), (-2, true), (-4, false)]);
        assert_eq!(rps.s1, vec![(1, true)]);
    }

    /// `ue(v)` of `v`, as bits.
    fn ue_bits(v: u32) -> Vec<u8> {
        let code = u64::from(v) + 1;
        let len = 64 - code.leading_zeros();
        let mut bits = vec![0; len as usize - 1];
        bits.extend((0..len).rev().map(|i| ((code >> i) & 1) as u8));
        bits
    }

    fn packed(bits: &[u8]) -> Vec<u8> {
        let mut bytes = vec![0u8; bits.len().div_ceil(8)];
        for (i, b) in bits.iter().enumerate() {
            bytes[i / 8] |= b << (7 - i % 8);
        }
        bytes
    }

    #[test]
    fn crash_a48f2b69_a_picture_order_count_difference_past_the_standards_range_is_refused() {
        // Found by the `video_units` fuzz target: a set's delta_poc_s0_minus1 of 2^31 - 1
        // overflowed its `+ 1` (a panic under overflow checks; a wrapped count in a release
        // build). The standard bounds it, and abs_delta_rps_minus1, to 2^15 - 1.
        let set = |delta: u32| {
            let mut bits = ue_bits(1); // num_negative_pics
            bits.extend(ue_bits(0)); // num_positive_pics
            bits.extend(ue_bits(delta)); // delta_poc_s0_minus1
            bits.push(1); // used_by_curr_pic_s0_flag
            packed(&bits)
        };
        for delta in [i32::MAX as u32, u32::MAX - 1, 1 << 15] {
            assert_eq!(
                parse_rps(&mut Bits::new(&set(delta)), 0, &[]),
                None,
                "{delta}"
            );
        }
        let rps = parse_rps(&mut Bits::new(&set((1 << 15) - 1)), 0, &[]).expect("in range");
        assert_eq!(rps.s0, vec![(-(1 << 15), true)]);
        // A predicted set's deltaRps too.
        let reference = Rps {
            s0: vec![(-1, true)],
            s1: Vec::new(),
        };
        for (abs, ok) in [
            (i32::MAX as u32, false),
            (1 << 15, false),
            ((1 << 15) - 1, true),
        ] {
            let mut bits = vec![1, 1, 1]; // predicted, delta_idx_minus1 0, sign
            bits.extend(ue_bits(abs));
            bits.extend([1, 1]); // s0[0] used, the reference used
            let got = parse_rps(
                &mut Bits::new(&packed(&bits)),
                1,
                std::slice::from_ref(&reference),
            );
            assert_eq!(got.is_some(), ok, "{abs}");
        }
    }

    #[test]
    fn index_bits_is_ceil_log2() {
        assert_eq!([1, 2, 3, 4, 5, 64].map(index_bits), [0, 1, 2, 2, 3, 6]);
    }
}
