//! A lost AV1 temporal unit, noticed from the order hints of the frames shown: every temporal
//! unit shows exactly one frame, so in a stream whose sequence header enables order hints, the
//! frame a unit shows has the order hint after the one shown before it (modulo
//! `2^OrderHintBits`). A frame shown anew carries its order hint; a hidden frame shown again
//! (`show_existing_frame`) has the order hint of what its reference slot holds, which the
//! tracker follows through every frame's `refresh_frame_flags`, so a slot the lost unit should
//! have filled shows up too. FFmpeg decodes the units after a lost one against whatever
//! references it holds, without a word.

use crate::bits::Bits;
use crate::obu::obus;

/// What a frame header's fields up to `refresh_frame_flags` depend on, from the sequence header.
#[derive(Debug)]
struct Sequence {
    reduced_still_picture_header: bool,
    /// `decoder_model_info_present_flag && !equal_picture_interval`: a shown frame carries its
    /// presentation time, of this many bits.
    presentation_time_bits: Option<u32>,
    /// `idLen`, where frame ids are present.
    frame_id_bits: Option<u32>,
    /// 0, 1 or 2 (select per frame).
    force_screen_content_tools: u32,
    /// 0, 1 or 2 (select per frame).
    force_integer_mv: u32,
    /// `OrderHintBits`; 0 without order hints.
    order_hint_bits: u32,
    /// Each operating point's `operating_point_idc` where its decoder model is present, with
    /// the bits of a `buffer_removal_time`, as a frame header reads them.
    removal_times: Option<(Vec<Option<u32>>, u32)>,
}

/// `uvlc()`.
fn uvlc(r: &mut Bits<'_>) -> Option<u32> {
    let mut zeros = 0u32;
    while r.bit()? == 0 {
        zeros += 1;
        if zeros >= 32 {
            return Some(u32::MAX);
        }
    }
    Some(r.bits(zeros)?.saturating_add((1u32 << zeros) - 1))
}

/// A sequence header OBU's payload (AV1 specification 5.5).
fn parse_sequence(payload: &[u8]) -> Option<Sequence> {
    let mut r = Bits::new(payload);
    let _profile = r.bits(3)?;
    let _still_picture = r.bit()?;
    let reduced = r.bit()? == 1;
    let mut presentation_time_bits = None;
    let mut removal_times = None;
    if reduced {
        let _level = r.bits(5)?;
    } else {
        let mut decoder_model = false;
        let mut buffer_delay_bits = 0;
        let mut removal_time_bits = 0;
        if r.bit()? == 1 {
            // timing_info
            let _units_in_tick = r.bits(32)?;
            let _time_scale = r.bits(32)?;
            let equal_picture_interval = r.bit()? == 1;
            if equal_picture_interval {
                uvlc(&mut r)?;
            }
            decoder_model = r.bit()? == 1;
            if decoder_model {
                buffer_delay_bits = r.bits(5)? + 1;
                let _units_in_decoding_tick = r.bits(32)?;
                removal_time_bits = r.bits(5)? + 1;
                let time_bits = r.bits(5)? + 1;
                if !equal_picture_interval {
                    presentation_time_bits = Some(time_bits);
                }
            }
        }
        let initial_display_delay = r.bit()? == 1;
        let operating_points = r.bits(5)? + 1;
        let mut ops = Vec::new();
        for _ in 0..operating_points {
            let idc = r.bits(12)?;
            if r.bits(5)? > 7 {
                let _tier = r.bit()?;
            }
            let mut model = None;
            if decoder_model && r.bit()? == 1 {
                let _decoder_buffer_delay = r.bits(buffer_delay_bits)?;
                let _encoder_buffer_delay = r.bits(buffer_delay_bits)?;
                let _low_delay = r.bit()?;
                model = Some(idc);
            }
            ops.push(model);
            if initial_display_delay && r.bit()? == 1 {
                let _delay = r.bits(4)?;
            }
        }
        if decoder_model {
            removal_times = Some((ops, removal_time_bits));
        }
    }
    let width_bits = r.bits(4)? + 1;
    let height_bits = r.bits(4)? + 1;
    let _max_width = r.bits(width_bits)?;
    let _max_height = r.bits(height_bits)?;
    let mut frame_id_bits = None;
    if !reduced && r.bit()? == 1 {
        let delta = r.bits(4)? + 2;
        let additional = r.bits(3)? + 1;
        frame_id_bits = Some(delta + additional);
    }
    let _sb128 = r.bit()?;
    let _filter_intra = r.bit()?;
    let _intra_edge = r.bit()?;
    let (mut force_screen_content_tools, mut force_integer_mv, mut order_hint_bits) = (2, 2, 0);
    if !reduced {
        let _interintra = r.bit()?;
        let _masked = r.bit()?;
        let _warped = r.bit()?;
        let _dual_filter = r.bit()?;
        let order_hint = r.bit()? == 1;
        if order_hint {
            let _jnt_comp = r.bit()?;
            let _ref_frame_mvs = r.bit()?;
        }
        force_screen_content_tools = if r.bit()? == 1 { 2 } else { r.bit()? };
        force_integer_mv = if force_screen_content_tools > 0 {
            if r.bit()? == 1 {
                2
            } else {
                r.bit()?
            }
        } else {
            2
        };
        if order_hint {
            order_hint_bits = r.bits(3)? + 1;
        }
    }
    Some(Sequence {
        reduced_still_picture_header: reduced,
        presentation_time_bits,
        frame_id_bits,
        force_screen_content_tools,
        force_integer_mv,
        order_hint_bits,
        removal_times,
    })
}

/// What a frame header says.
enum Header {
    /// An earlier frame shown again, from this reference slot.
    Existing { slot: usize },
    /// A new frame: its order hint, the slots it fills, whether it is shown, and whether it is
    /// a key frame (shown, it starts the count anew; hidden and shown again later, it refills
    /// every slot).
    New {
        order_hint: u32,
        refresh: u8,
        shown: bool,
        key: bool,
    },
}

/// A frame header's fields up to `refresh_frame_flags` (AV1 specification 5.9.2), of an OBU
/// whose extension gives `layers` (temporal id, spatial id).
fn parse_frame_header(seq: &Sequence, layers: (u32, u32), payload: &[u8]) -> Option<Header> {
    let mut r = Bits::new(payload);
    let (frame_type, show_frame, error_resilient) = if seq.reduced_still_picture_header {
        (0, true, true)
    } else {
        if r.bit()? == 1 {
            return Some(Header::Existing {
                slot: r.bits(3)? as usize,
            });
        }
        let frame_type = r.bits(2)?;
        let show_frame = r.bit()? == 1;
        if show_frame {
            if let Some(n) = seq.presentation_time_bits {
                let _presentation_time = r.bits(n)?;
            }
        } else {
            let _showable = r.bit()?;
        }
        // SWITCH_FRAME (3), or a shown KEY_FRAME (0), is error resilient without a flag.
        let error_resilient = if frame_type == 3 || (frame_type == 0 && show_frame) {
            true
        } else {
            r.bit()? == 1
        };
        (frame_type, show_frame, error_resilient)
    };
    let _disable_cdf_update = r.bit()?;
    let screen_content_tools = match seq.force_screen_content_tools {
        2 => r.bit()?,
        v => v,
    };
    if screen_content_tools == 1 && seq.force_integer_mv == 2 {
        let _force_integer_mv = r.bit()?;
    }
    if let Some(n) = seq.frame_id_bits {
        let _frame_id = r.bits(n)?;
    }
    if frame_type != 3 && !seq.reduced_still_picture_header {
        let _size_override = r.bit()?;
    }
    let order_hint = r.bits(seq.order_hint_bits)?;
    // KEY_FRAME (0) and INTRA_ONLY_FRAME (2) are intra.
    let intra = frame_type == 0 || frame_type == 2;
    if !(intra || error_resilient) {
        let _primary_ref_frame = r.bits(3)?;
    }
    if let Some((ops, bits)) = &seq.removal_times {
        if r.bit()? == 1 {
            let (temporal, spatial) = layers;
            for idc in ops.iter().flatten() {
                let in_temporal = (idc >> temporal) & 1 == 1;
                let in_spatial = (idc >> (spatial + 8)) & 1 == 1;
                if *idc == 0 || (in_temporal && in_spatial) {
                    let _removal_time = r.bits(*bits)?;
                }
            }
        }
    }
    let key = frame_type == 0;
    let refresh = if frame_type == 3 || (key && show_frame) {
        0xff
    } else {
        r.bits(8)? as u8
    };
    Some(Header::New {
        order_hint,
        refresh,
        shown: show_frame,
        key,
    })
}

/// A lost unit: the order hint the frame shown should have had, and the one it has (`None`:
/// it shows a reference slot no frame of the stream filled).
pub type Missing = (u32, Option<u32>);

/// Follows the order hints of the frames an AV1 stream shows, temporal unit by unit, and
/// those its eight reference slots hold.
#[derive(Debug, Default)]
pub struct OrderHintTracker {
    sequence: Option<Sequence>,
    /// The order hint the next frame shown must have, where it is known.
    next: Option<u32>,
    /// The order hint of the frame in each reference slot, where the stream filled it, and
    /// whether it is a key frame.
    slots: [Option<(u32, bool)>; 8],
}

impl OrderHintTracker {
    /// Reads a temporal unit's sequence header and frame headers; `Err` when the frame the unit
    /// shows is not the one after the last shown.
    pub fn check(&mut self, unit: &[u8]) -> Result<(), Missing> {
        for (kind, layers, payload) in obus(unit) {
            match kind {
                // OBU_SEQUENCE_HEADER
                1 => self.sequence = parse_sequence(payload),
                // OBU_FRAME_HEADER, OBU_FRAME (a frame header, then its tiles)
                3 | 6 => {
                    let Some(seq) = &self.sequence else { continue };
                    let bits = seq.order_hint_bits;
                    if bits == 0 {
                        return Ok(());
                    }
                    let Some(header) = parse_frame_header(seq, layers, payload) else {
                        // Unreadable: FFmpeg's to judge, and the count starts anew.
                        self.reset();
                        return Ok(());
                    };
                    let wrap = |h: u32| (h + 1) & ((1u32 << bits) - 1);
                    let (shown, key) = match header {
                        Header::Existing { slot } => {
                            let held = self.slots.get(slot).copied().flatten();
                            // A hidden key frame shown again refills every slot.
                            if let Some((_, true)) = held {
                                self.slots = [held; 8];
                            }
                            (held.map(|(h, _)| h), false)
                        }
                        Header::New {
                            order_hint,
                            refresh,
                            shown,
                            key,
                        } => {
                            for (i, s) in self.slots.iter_mut().enumerate() {
                                if refresh >> i & 1 == 1 {
                                    *s = Some((order_hint, key));
                                }
                            }
                            if !shown {
                                continue;
                            }
                            (Some(order_hint), key)
                        }
                    };
                    // One frame shown a unit: the rest of the unit is not read.
                    let expected = self.next;
                    match (expected, shown) {
                        (Some(e), found) if !key && found != Some(e) => {
                            self.reset();
                            return Err((e, found));
                        }
                        _ => self.next = shown.map(wrap),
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
        self.next = None;
        self.slots = [None; 8];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uvlc_reads_its_codes() {
        // 1 -> 0; 010 -> 1; 011 -> 2; 00100 -> 3
        let data = [0b1010_0110, 0b0100_0000];
        let mut r = Bits::new(&data);
        assert_eq!(uvlc(&mut r), Some(0));
        assert_eq!(uvlc(&mut r), Some(1));
        assert_eq!(uvlc(&mut r), Some(2));
        assert_eq!(uvlc(&mut r), Some(3));
    }
}
