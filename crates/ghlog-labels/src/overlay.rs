//! The colours of the colourised labels, and the overlay drawn for Foxglove.
//!
//! The class colours are [`crate::palette`]'s (colour-blind safe, the same in the label
//! PNGs and `dataset.json`); id 255 is drawn two ways:
//!
//! | id | meaning | drawn as |
//! |---|---|---|
//! | 255 | other: every source said so | the camera pixel, unchanged |
//! | 255 | unlabelled: the sources disagree, or a vote was not confident | the camera pixel in grey at half brightness |
//!
//! The colourised image is the camera frame with labelled pixels blended half and half with
//! their class colour, so one Foxglove image panel shows both; a pixel left unlabelled although
//! some source gave it a target class is dark grey, so doubt is told apart from "other" (sky,
//! people) at a glance.
//!
//! The agreement view (`--maps`) is drawn the same way: a pixel that `k` of `m` sources gave
//! the fused class is blended with a colour on a ramp from red (`k = 1`) through yellow to
//! green (`k = m`, every source); an unlabelled pixel (`k = 0`) is the camera pixel at half
//! brightness, so doubt stands out as red and dark.

use crate::palette::colour;
use crate::IGNORE;

/// Blends labels over an RGB frame: `(camera + colour) / 2` where labelled.
pub fn overlay(rgb: &[u8], labels: &[u8]) -> Vec<u8> {
    let mut out = rgb.to_vec();
    for (px, &l) in out.as_chunks_mut::<3>().0.iter_mut().zip(labels) {
        if let Some(c) = colour(l) {
            blend(px, c);
        }
    }
    out
}

/// `(pixel + colour) / 2`, channel by channel.
fn blend(px: &mut [u8; 3], c: [u8; 3]) {
    for (v, c) in px.iter_mut().zip(c) {
        *v = ((u16::from(*v) + u16::from(c)) / 2) as u8;
    }
}

/// [`overlay`] of fused labels, with the pixels left unlabelled although some source gave them
/// a target class (in `sources`, the sources' converted predictions) in grey at half brightness.
pub fn fused_overlay(rgb: &[u8], fused: &[u8], sources: &[Vec<u8>]) -> Vec<u8> {
    let mut out = overlay(rgb, fused);
    for (i, (px, &l)) in out.as_chunks_mut::<3>().0.iter_mut().zip(fused).enumerate() {
        let doubtful = l == IGNORE
            && sources
                .iter()
                .any(|s| s.get(i).is_some_and(|&v| v != IGNORE));
        if doubtful {
            let [r, g, b] = px.map(u32::from);
            let luma = (299 * r + 587 * g + 114 * b) / 1000;
            px.fill((luma / 2) as u8);
        }
    }
    out
}

/// The agreement ramp's colour for `k` of `m` sources (`k >= 1`): red, yellow, green.
pub fn agreement_colour(k: u8, m: usize) -> [u8; 3] {
    let t = if m <= 1 {
        1.0
    } else {
        (f32::from(k.max(1)) - 1.0) / (m as f32 - 1.0)
    }
    .clamp(0.0, 1.0);
    if t < 0.5 {
        [255, (510.0 * t).round() as u8, 0]
    } else {
        [(255.0 * (2.0 - 2.0 * t)).round() as u8, 255, 0]
    }
}

/// The agreement view over an RGB frame: `(camera + ramp colour) / 2` where `k >= 1` sources
/// agree, half the camera pixel where unlabelled.
pub fn agreement_overlay(rgb: &[u8], agreement: &[u8], sources: usize) -> Vec<u8> {
    let mut out = rgb.to_vec();
    for (px, &k) in out.as_chunks_mut::<3>().0.iter_mut().zip(agreement) {
        if k == 0 {
            for v in px.iter_mut() {
                *v /= 2;
            }
        } else {
            blend(px, agreement_colour(k, sources));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doubt_is_dark_grey_and_other_keeps_the_camera_pixel() {
        let rgb = [100, 100, 100, 200, 0, 0, 10, 20, 30];
        // Pixel 0 labelled 0; pixel 1 unlabelled, one source said 1; pixel 2 all said other.
        let sources = vec![vec![0, 1, 255], vec![0, 255, 255]];
        let out = fused_overlay(&rgb, &[0, 255, 255], &sources);
        let luma = (299 * 200 / 1000 / 2) as u8;
        assert_eq!(out, vec![50, 129, 107, luma, luma, luma, 10, 20, 30]);
    }

    #[test]
    fn agreement_runs_red_to_green_and_unlabelled_is_dimmed() {
        assert_eq!(agreement_colour(1, 3), [255, 0, 0]);
        assert_eq!(agreement_colour(2, 3), [255, 255, 0]);
        assert_eq!(agreement_colour(3, 3), [0, 255, 0]);
        assert_eq!(agreement_colour(1, 1), [0, 255, 0]);
        let rgb = [100, 100, 100, 100, 100, 100];
        assert_eq!(
            agreement_overlay(&rgb, &[0, 3], 3),
            vec![50, 50, 50, 50, 177, 50]
        );
    }

    #[test]
    fn overlay_blends_labelled_pixels_only() {
        let rgb = [100, 100, 100, 10, 20, 30];
        assert_eq!(overlay(&rgb, &[0, 255]), vec![50, 129, 107, 10, 20, 30]);
    }
}
