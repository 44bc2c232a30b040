//! Label maps from image messages of a log: raw mono8 / 8UC1 messages, or a label PNG payload
//! (`ghlog_labels::png::decode`), at most `--max-pixels` pixels.

use crate::image_msg::{ImageMessage, ImagePayload};
use ghlog_labels::png::LabelError;
use ghlog_labels::LabelMap;

/// Why a label message cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MessageLabelError {
    /// A raw message that is not 8-bit single channel.
    #[error("label message encoding `{0}` is not mono8 / 8UC1")]
    Encoding(String),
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
            limits.check_size(raw.width, raw.height)?;
            raw.check_layout()?;
            let (w, h, step) = (raw.width as usize, raw.height as usize, raw.step as usize);
            let mut ids = Vec::with_capacity(w * h);
            for y in 0..h {
                ids.extend_from_slice(ghlog_labels::png::bytes_at(&raw.data, y * step, w)?);
            }
            Ok(LabelMap {
                width: raw.width,
                height: raw.height,
                ids,
            })
        }
        ImagePayload::Video { format, .. } => Err(MessageLabelError::Encoding(format.to_string())),
        ImagePayload::Compressed { data, .. } => {
            Ok(ghlog_labels::png::decode_ids(data, limits.max_pixels)?)
        }
    }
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
