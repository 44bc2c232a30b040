//! How large a frame any decoder of this process accepts (`--max-pixels`): checked from a
//! header before anything is allocated.

use crate::DecodeError;

/// The default frame size limit: 64 million pixels (a 9248x6936 photo; the largest machine
/// vision cameras are below it).
pub const DEFAULT_MAX_PIXELS: u64 = 64_000_000;

static MAX_PIXELS: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(DEFAULT_MAX_PIXELS);

/// Sets the largest frame (in pixels) any decoder of this process accepts (`--max-pixels`).
pub fn set_max_pixels(limit: u64) {
    MAX_PIXELS.store(limit.max(1), std::sync::atomic::Ordering::Relaxed);
}

/// The largest frame any decoder accepts, in pixels.
pub fn max_pixels() -> u64 {
    MAX_PIXELS.load(std::sync::atomic::Ordering::Relaxed)
}

/// Refuses an image of no pixels, or of more than [`max_pixels`]: checked from a header before
/// anything is allocated, so a small file that claims a huge image (a decompression bomb)
/// costs nothing.
pub fn check_size(width: u32, height: u32) -> Result<(), DecodeError> {
    if width == 0 || height == 0 {
        return Err(DecodeError::Empty { width, height });
    }
    let limit = max_pixels();
    if u64::from(width) * u64::from(height) > limit {
        return Err(DecodeError::TooLarge {
            width,
            height,
            limit,
        });
    }
    Ok(())
}
