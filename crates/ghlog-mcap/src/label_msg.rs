//! Label maps from image messages of a log: raw mono8 / 8UC1 messages, or a label PNG payload
//! (`ghlog_labels::png::decode`), at most `--max-pixels` pixels.

use crate::image_msg::{ImageMessage, ImagePayload, RawImage};
use ghlog_labels::png::LabelError;
use ghlog_labels::{LabelMap, SoftTargets};

/// Why a label message cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MessageLabelError {
    /// A raw message that is not 8-bit single channel.
    #[error("label message encoding `{0}` is not mono8 / 8UC1")]
    Encoding(String),
    /// A soft-target message that is not raw `8UC<classes>`.
    #[error("soft-target message encoding `{0}` is not raw `8UC<classes>` (one 8-bit channel a target class)")]
    SoftEncoding(String),
    /// A raw message whose size or rows are wrong.
    #[error(transparent)]
    Raw(#[from] crate::DecodeError),
    /// A PNG payload that is not a label image.
    #[error(transparent)]
    Png(#[from] LabelError),
}

/// A label map from an image message of a log (raw mono8 / 8UC1, or a PNG payload whose colour
/// pixels, having no colour table, are refused).
pub fn decode_label_message(
    msg: &ImageMessage<'_>,
    limits: crate::limits::Limits,
) -> Result<LabelMap, MessageLabelError> {
    match &msg.payload {
        ImagePayload::Raw(raw) => {
            if raw.encoding != "mono8" && raw.encoding != "8UC1" {
                return Err(MessageLabelError::Encoding(raw.encoding.to_string()));
            }
            Ok(LabelMap {
                width: raw.width,
                height: raw.height,
                ids: packed_rows(raw, 1, limits)?,
            })
        }
        ImagePayload::Video { format, .. } => Err(MessageLabelError::Encoding(format.to_string())),
        ImagePayload::Compressed { data, .. } => {
            Ok(ghlog_labels::png::decode_ids(data, limits.max_pixels)?)
        }
    }
}

/// The rows of a raw image of `channels` bytes a pixel, without their padding, at most
/// `limits` pixels.
fn packed_rows(
    raw: &RawImage<'_>,
    channels: usize,
    limits: crate::limits::Limits,
) -> Result<Vec<u8>, MessageLabelError> {
    limits.check_size(raw.width, raw.height)?;
    raw.check_layout()?;
    let (h, step) = (raw.height as usize, raw.step as usize);
    let row = raw.width as usize * channels;
    let mut out = Vec::with_capacity(row * h);
    for y in 0..h {
        out.extend_from_slice(ghlog_labels::png::bytes_at(&raw.data, y * step, row)?);
    }
    Ok(out)
}

/// Soft targets from a raw `8UC<classes>` image message (`<camera>/pseudolabel/distribution`).
pub fn decode_soft_targets(
    msg: &ImageMessage<'_>,
    limits: crate::limits::Limits,
) -> Result<SoftTargets, MessageLabelError> {
    let wrong = |found: &str| MessageLabelError::SoftEncoding(found.to_string());
    let (raw, classes) = match &msg.payload {
        ImagePayload::Raw(raw) => {
            let classes = raw
                .encoding
                .strip_prefix("8UC")
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|&n| (1..=usize::from(u8::MAX)).contains(&n))
                .ok_or_else(|| wrong(&raw.encoding))?;
            (raw, classes)
        }
        ImagePayload::Video { format, .. } | ImagePayload::Compressed { format, .. } => {
            return Err(wrong(format))
        }
    };
    Ok(SoftTargets {
        width: raw.width,
        height: raw.height,
        classes,
        values: packed_rows(raw, classes, limits)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image_msg::{RawImage, Stamp};
    use crate::limits::Limits;
    use std::borrow::Cow;

    fn raw(
        encoding: &'static str,
        width: u32,
        step: u32,
        data: &'static [u8],
    ) -> ImageMessage<'static> {
        ImageMessage {
            stamp: Stamp { sec: 0, nsec: 0 },
            frame_id: Cow::Borrowed(""),
            payload: ImagePayload::Raw(RawImage {
                width,
                height: 2,
                encoding: Cow::Borrowed(encoding),
                is_bigendian: false,
                step,
                data: Cow::Borrowed(data),
            }),
        }
    }

    #[test]
    fn raw_mono8_rows_skip_their_padding_and_other_encodings_are_named() {
        let any = Limits::default();
        let m = decode_label_message(&raw("mono8", 2, 3, &[1, 2, 9, 3, 4, 9]), any).unwrap();
        assert_eq!((m.width, m.height, m.ids), (2, 2, vec![1, 2, 3, 4]));
        let err = decode_label_message(&raw("rgb8", 2, 6, &[0; 12]), any).unwrap_err();
        assert!(err.to_string().contains("`rgb8`"), "{err}");
        assert!(matches!(
            decode_label_message(&raw("8UC1", 2, 2, &[1, 2]), any),
            Err(MessageLabelError::Raw(_))
        ));
    }

    #[test]
    fn soft_targets_are_8uc_classes_rows_without_padding() {
        let any = Limits::default();
        let msg = raw("8UC2", 1, 3, &[10, 245, 9, 255, 0, 9]);
        let s = decode_soft_targets(&msg, any).unwrap();
        assert_eq!((s.width, s.height, s.classes), (1, 2, 2));
        assert_eq!(s.values, vec![10, 245, 255, 0]);
        for bad in ["mono8", "8UC0", "8UCx", "16UC2"] {
            let err = decode_soft_targets(&raw(bad, 1, 3, &[0; 6]), any).unwrap_err();
            assert!(
                err.to_string().contains(&format!("`{bad}` is not raw")),
                "{err}"
            );
        }
        // A row shorter than its classes need.
        assert!(decode_soft_targets(&raw("8UC2", 2, 2, &[1, 2, 3, 4]), any).is_err());
    }

    #[test]
    fn the_limit_passed_is_the_one_checked() {
        let msg = raw("mono8", 2, 2, &[1, 2, 3, 4]);
        assert!(decode_label_message(&msg, Limits::new(4)).is_ok());
        let err = decode_label_message(&msg, Limits::new(3)).unwrap_err();
        assert!(
            matches!(
                err,
                MessageLabelError::Raw(crate::DecodeError::TooLarge { limit: 3, .. })
            ),
            "{err}"
        );
    }
}
