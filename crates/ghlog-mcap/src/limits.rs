//! How large a frame a decoder accepts (`--max-pixels`), as a value each command passes to the
//! decoders it calls: checked from a header before anything is allocated.

use crate::DecodeError;

/// The default frame size limit: 64 million pixels (a 9248x6936 photo; the largest machine
/// vision cameras are below it).
pub const DEFAULT_MAX_PIXELS: u64 = 64_000_000;

/// What a decoder accepts from outside: frames of at most `max_pixels` pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// The largest frame, in pixels (at least 1).
    pub max_pixels: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_pixels: DEFAULT_MAX_PIXELS,
        }
    }
}

impl Limits {
    /// Frames of at most `max_pixels` pixels (0 is taken as 1).
    pub fn new(max_pixels: u64) -> Self {
        Self {
            max_pixels: max_pixels.max(1),
        }
    }

    /// Refuses an image of no pixels, or of more than `max_pixels`: checked from a header
    /// before anything is allocated, so a small file that claims a huge image (a decompression
    /// bomb) costs nothing.
    pub fn check_size(self, width: u32, height: u32) -> Result<(), DecodeError> {
        if width == 0 || height == 0 {
            return Err(DecodeError::Empty { width, height });
        }
        let limit = self.max_pixels;
        if u64::from(width) * u64::from(height) > limit {
            return Err(DecodeError::TooLarge {
                width,
                height,
                limit,
            });
        }
        Ok(())
    }
}
