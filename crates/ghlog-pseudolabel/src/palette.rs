//! The colours of the colourised labels, and the overlay drawn for Foxglove.
//!
//! | id | class | colour (RGB) |
//! |---|---|---|
//! | 0 | plant | 0, 200, 0 (green) |
//! | 1 | artificial object | 255, 140, 0 (orange) |
//! | 2 | ground | 150, 75, 0 (brown) |
//! | 3.. | further target classes | from a fixed list |
//! | 255 | unlabelled / other | the camera pixel, unchanged |
//!
//! The colourised image is the camera frame with labelled pixels blended half and half with
//! their class colour, so one Foxglove image panel shows both.

/// Class colours by id.
pub const PALETTE: [[u8; 3]; 8] = [
    [0, 200, 0],
    [255, 140, 0],
    [150, 75, 0],
    [0, 120, 255],
    [230, 0, 230],
    [0, 230, 230],
    [255, 255, 0],
    [128, 0, 0],
];

/// The colour of a class id (`None` for unlabelled).
pub fn colour(id: u8) -> Option<[u8; 3]> {
    if id == 255 {
        None
    } else {
        Some(PALETTE[usize::from(id) % PALETTE.len()])
    }
}

/// Blends labels over an RGB frame: `(camera + colour) / 2` where labelled.
pub fn overlay(rgb: &[u8], labels: &[u8]) -> Vec<u8> {
    let mut out = rgb.to_vec();
    for (px, &l) in out.chunks_exact_mut(3).zip(labels) {
        if let Some(c) = colour(l) {
            for k in 0..3 {
                px[k] = ((u16::from(px[k]) + u16::from(c[k])) / 2) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlay_blends_labelled_pixels_only() {
        let rgb = [100, 100, 100, 10, 20, 30];
        assert_eq!(overlay(&rgb, &[0, 255]), vec![50, 150, 50, 10, 20, 30]);
    }
}
