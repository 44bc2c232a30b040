//! What FFmpeg does not say about an H.264 stream: that a reference picture is missing. A lost
//! P-frame leaves a gap in `frame_num` (H.264 7.4.3: each reference picture's `frame_num` is
//! one more than the last one's, modulo `MaxFrameNum`, unless the stream allows gaps); FFmpeg
//! conceals it silently, so the frames after it would be labelled from a wrong picture. This
//! reads the few header fields that tell (exp-Golomb codes of the SPS, the PPS and the first
//! slice header of each picture), nothing else.

use std::collections::HashMap;

use crate::annexb::nal_units;
use crate::bits::{rbsp, Bits};

#[derive(Debug, Clone, Copy)]
struct Sps {
    log2_max_frame_num: u32,
    separate_colour_plane: bool,
    gaps_allowed: bool,
}

fn parse_sps(r: &mut Bits<'_>) -> Option<(u32, Sps)> {
    let profile = r.bits(8)?;
    let _constraints_and_level = r.bits(16)?;
    let id = r.ue()?;
    let mut separate_colour_plane = false;
    if matches!(
        profile,
        100 | 110 | 122 | 244 | 44 | 83 | 86 | 118 | 128 | 138 | 139 | 134 | 135
    ) {
        let chroma = r.ue()?;
        if chroma == 3 {
            separate_colour_plane = r.bit()? == 1;
        }
        let _bit_depth_luma = r.ue()?;
        let _bit_depth_chroma = r.ue()?;
        let _qpprime = r.bit()?;
        if r.bit()? == 1 {
            for i in 0..if chroma == 3 { 12 } else { 8 } {
                if r.bit()? == 1 {
                    let size = if i < 6 { 16 } else { 64 };
                    let (mut last, mut next) = (8i64, 8i64);
                    for _ in 0..size {
                        if next != 0 {
                            next = (last + r.se()? + 256) % 256;
                        }
                        if next != 0 {
                            last = next;
                        }
                    }
                }
            }
        }
    }
    let log2_max_frame_num = r.ue()?.checked_add(4)?;
    match r.ue()? {
        0 => {
            r.ue()?;
        }
        1 => {
            r.bit()?;
            r.se()?;
            r.se()?;
            for _ in 0..r.ue()?.min(255) {
                r.se()?;
            }
        }
        _ => {}
    }
    let _max_num_ref_frames = r.ue()?;
    let gaps_allowed = r.bit()? == 1;
    (log2_max_frame_num <= 16).then_some((
        id,
        Sps {
            log2_max_frame_num,
            separate_colour_plane,
            gaps_allowed,
        },
    ))
}

/// Follows `frame_num` through an H.264 stream, access unit by access unit.
#[derive(Debug, Default)]
pub struct FrameNumTracker {
    sps: HashMap<u32, Sps>,
    pps: HashMap<u32, u32>,
    /// `frame_num` of the last reference picture, and its stream's `MaxFrameNum`.
    prev_ref: Option<(u32, u32)>,
}

impl FrameNumTracker {
    /// Reads an access unit's parameter sets and its first slice; `Err` with the expected and
    /// found `frame_num` when a reference picture before it is missing.
    pub fn check(&mut self, unit: &[u8]) -> Result<(), (u32, u32)> {
        for nal in nal_units(unit) {
            let Some((&header, payload)) = nal.split_first() else {
                continue;
            };
            let (ref_idc, kind) = ((header >> 5) & 3, header & 0x1f);
            let data = rbsp(payload);
            let mut r = Bits::new(&data);
            match kind {
                7 => {
                    if let Some((id, sps)) = parse_sps(&mut r) {
                        self.sps.insert(id, sps);
                    }
                }
                8 => {
                    if let (Some(pps), Some(sps)) = (r.ue(), r.ue()) {
                        self.pps.insert(pps, sps);
                    }
                }
                1 | 5 => {
                    let header = (|| {
                        let first_mb = r.ue()?;
                        let _slice_type = r.ue()?;
                        let sps = *self.sps.get(self.pps.get(&r.ue()?)?)?;
                        if sps.separate_colour_plane {
                            r.bits(2)?;
                        }
                        Some((first_mb, sps, r.bits(sps.log2_max_frame_num)?))
                    })();
                    // Only the first slice of a picture; an unreadable header is FFmpeg's to judge.
                    let Some((0, sps, frame_num)) = header else {
                        continue;
                    };
                    let max = 1u32 << sps.log2_max_frame_num;
                    if kind == 5 {
                        self.prev_ref = None;
                    } else if let Some((prev, prev_max)) = self.prev_ref {
                        let next = (prev + 1) % prev_max;
                        if !sps.gaps_allowed && frame_num != prev && frame_num != next {
                            self.prev_ref = None;
                            return Err((next, frame_num));
                        }
                    }
                    if ref_idc != 0 {
                        self.prev_ref = Some((frame_num, max));
                    }
                    return Ok(());
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Forgets the stream (after damage: the next keyframe starts anew).
    pub fn reset(&mut self) {
        self.prev_ref = None;
    }
}
