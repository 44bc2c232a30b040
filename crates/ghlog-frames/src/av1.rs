//! A lost AV1 temporal unit, noticed from the order hints of the frames shown: every temporal
//! unit shows exactly one frame, so in a stream whose sequence header enables order hints, the
//! frame a unit shows anew has the order hint after the one shown before it (modulo
//! `2^OrderHintBits`). FFmpeg decodes the units after a lost one against whatever references
//! it holds, without a word. A unit that shows an earlier hidden frame again
//! (`show_existing_frame`) carries no order hint: it counts, unchecked.

use crate::bits::Bits;

/// What a frame header's fields up to `order_hint` depend on, from the sequence header.
#[derive(Debug, Clone, Copy)]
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
    if reduced {
        let _level = r.bits(5)?;
    } else {
        let mut decoder_model = false;
        let mut buffer_delay_bits = 0;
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
                let _removal_time_bits = r.bits(5)?;
                let time_bits = r.bits(5)? + 1;
                if !equal_picture_interval {
                    presentation_time_bits = Some(time_bits);
                }
            }
        }
        let initial_display_delay = r.bit()? == 1;
        let operating_points = r.bits(5)? + 1;
        for _ in 0..operating_points {
            let _idc = r.bits(12)?;
            if r.bits(5)? > 7 {
                let _tier = r.bit()?;
            }
            if decoder_model && r.bit()? == 1 {
                let _decoder_buffer_delay = r.bits(buffer_delay_bits)?;
                let _encoder_buffer_delay = r.bits(buffer_delay_bits)?;
                let _low_delay = r.bit()?;
            }
            if initial_display_delay && r.bit()? == 1 {
                let _delay = r.bits(4)?;
            }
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
    })
}

/// What a frame header says of the frame shown.
enum Shown {
    /// An earlier frame shown again: no order hint.
    Existing,
    /// A new frame shown, with its order hint, and whether it is a key frame.
    New { order_hint: u32, key: bool },
    /// A frame decoded but not shown (a hidden reference).
    Hidden,
}

/// A frame header's fields up to `order_hint` (AV1 specification 5.9.2).
fn parse_frame_header(seq: &Sequence, payload: &[u8]) -> Option<Shown> {
    let mut r = Bits::new(payload);
    let (frame_type, show_frame) = if seq.reduced_still_picture_header {
        (0, true)
    } else {
        if r.bit()? == 1 {
            return Some(Shown::Existing);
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
        if !(frame_type == 3 || (frame_type == 0 && show_frame)) {
            let _error_resilient = r.bit()?;
        }
        (frame_type, show_frame)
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
    Some(if show_frame {
        Shown::New {
            order_hint,
            key: frame_type == 0,
        }
    } else {
        Shown::Hidden
    })
}

/// The OBUs of a temporal unit: type and payload (stops at damage or an OBU without a size,
/// which runs to the end).
fn obus(unit: &[u8]) -> impl Iterator<Item = (u8, &[u8])> + '_ {
    let mut at = 0usize;
    std::iter::from_fn(move || {
        let header = *unit.get(at)?;
        let kind = (header >> 3) & 0x0f;
        let has_extension = header & 0x04 != 0;
        let has_size = header & 0x02 != 0;
        at += 1 + usize::from(has_extension);
        if !has_size {
            let payload = unit.get(at..)?;
            at = unit.len();
            return Some((kind, payload));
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
        Some((kind, payload))
    })
}

/// Follows the order hints of the frames an AV1 stream shows, temporal unit by unit.
#[derive(Debug, Default)]
pub struct OrderHintTracker {
    sequence: Option<Sequence>,
    /// The order hint the next frame shown must have, where it is known.
    next: Option<u32>,
}

impl OrderHintTracker {
    /// Reads a temporal unit's sequence header and frame headers; `Err` with the expected and
    /// found order hint when the unit shows a frame that is not the one after the last shown.
    pub fn check(&mut self, unit: &[u8]) -> Result<(), (u32, u32)> {
        let mut shown = None;
        for (kind, payload) in obus(unit) {
            match kind {
                // OBU_SEQUENCE_HEADER
                1 => self.sequence = parse_sequence(payload),
                // OBU_FRAME_HEADER, OBU_FRAME (a frame header, then its tiles)
                3 | 6 => {
                    let Some(seq) = self.sequence else { continue };
                    match parse_frame_header(&seq, payload) {
                        Some(Shown::Hidden) => {}
                        Some(s) => {
                            shown = Some((s, seq.order_hint_bits));
                            break;
                        }
                        // Unreadable: FFmpeg's to judge, and the count starts anew.
                        None => {
                            self.next = None;
                            return Ok(());
                        }
                    }
                }
                _ => {}
            }
        }
        let Some((shown, bits)) = shown else {
            return Ok(());
        };
        if bits == 0 {
            self.next = None;
            return Ok(());
        }
        let wrap = |h: u32| (h + 1) & ((1u32 << bits) - 1);
        match shown {
            Shown::New { order_hint, key } => {
                let expected = self.next;
                self.next = Some(wrap(order_hint));
                match expected {
                    Some(e) if !key && e != order_hint => {
                        self.next = None;
                        Err((e, order_hint))
                    }
                    _ => Ok(()),
                }
            }
            Shown::Existing => {
                self.next = self.next.map(wrap);
                Ok(())
            }
            Shown::Hidden => Ok(()),
        }
    }

    /// Forgets the stream (after damage: the next keyframe starts anew).
    pub fn reset(&mut self) {
        self.next = None;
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

    #[test]
    fn obus_split_a_temporal_unit_and_stop_at_a_short_one() {
        // A temporal delimiter (type 2, size 0), then a padding OBU (type 15) of 2 bytes.
        let unit = [0x12, 0x00, 0x7a, 0x02, 0xaa, 0xbb];
        let got: Vec<(u8, Vec<u8>)> = obus(&unit).map(|(k, p)| (k, p.to_vec())).collect();
        assert_eq!(got, vec![(2, vec![]), (15, vec![0xaa, 0xbb])]);
        // A size past the end: no OBU.
        assert_eq!(obus(&[0x7a, 0x05, 0xaa]).count(), 0);
    }
}
