//! A synthetic greenhouse seen from a robot driving down a row: a ground path between two plant
//! rows, heating-pipe rails along the path, posts and a roof truss as artificial objects, and
//! sky above. Every frame is a pure function of `(seed, index, width, height)`.

use image::{GrayImage, Luma, Rgb, RgbImage};

/// Target class id of plants.
pub const PLANT: u8 = 0;
/// Target class id of artificial objects.
pub const ARTIFICIAL: u8 = 1;
/// Target class id of ground.
pub const GROUND: u8 = 2;
/// Label id of pixels outside the target classes (not scored, not trained on).
pub const OTHER: u8 = ghlog_labels::IGNORE;

/// SplitMix64: a tiny, well-mixed hash so that the scene needs no RNG crate and is identical on
/// every platform.
pub fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

fn noise(seed: u64, a: u64, b: u64, c: u64) -> u64 {
    splitmix(seed ^ splitmix(a ^ splitmix(b ^ splitmix(c))))
}

/// Base colours per class; the classifying test models of the pseudolabel stage rely on plants
/// being green-dominant, ground brown, artificial objects grey and sky blue.
fn class_colour(class: u8, n: u64) -> Rgb<u8> {
    let j = |range: u64, shift: u32| ((n >> shift) % range) as i32;
    let (r, g, b) = match class {
        PLANT => (40 + j(40, 0), 120 + j(60, 8), 30 + j(40, 16)),
        GROUND => (115 + j(30, 0), 90 + j(20, 8), 60 + j(20, 16)),
        ARTIFICIAL => {
            let v = 180 + j(30, 0);
            (v, v, v + 5)
        }
        _ => (140 + j(20, 0), 185 + j(20, 8), 230 + j(20, 16)),
    };
    Rgb([
        r.clamp(0, 255) as u8,
        g.clamp(0, 255) as u8,
        b.clamp(0, 255) as u8,
    ])
}

/// The class of one pixel.
fn class_at(seed: u64, index: u32, x: f32, y: f32, w: f32, h: f32) -> u8 {
    let phase = (seed % 1000) as f32 * 0.01;
    let t = index as f32;
    let vx = w * (0.5 + 0.06 * (t * 0.21 + phase).sin());
    let horizon = h * 0.38;
    // Roof truss: a horizontal pipe near the top.
    if (y - h * 0.07).abs() < (h * 0.012).max(1.0) {
        return ARTIFICIAL;
    }
    // Posts: vertical poles that move outward as the robot drives forward.
    let travel = (t * 0.08 + phase).fract();
    for k in 0..3 {
        let depth = (k as f32 + travel) / 3.0; // 0 = far, 1 = near
        let off = w * (0.12 + 0.5 * depth * depth);
        let half = (1.0 + 4.0 * depth).max(1.0);
        let bottom = horizon + (h - horizon) * depth * 0.9;
        if y <= bottom && ((x - (vx - off)).abs() < half || (x - (vx + off)).abs() < half) {
            return ARTIFICIAL;
        }
    }
    if y > horizon {
        let depth = (y - horizon) / (h - horizon);
        let half_path = depth * 0.33 * w + 1.0;
        let dx = (x - vx).abs();
        let rail = 1.0 + 2.5 * depth;
        if (dx - half_path).abs() < rail {
            return ARTIFICIAL;
        }
        if dx < half_path {
            return GROUND;
        }
        return PLANT;
    }
    // Above the horizon the plant rows rise as walls on both sides.
    let dx = (x - vx).abs() / (w * 0.5);
    let top = horizon - dx * h * 0.34;
    if dx > 0.05 && y > top {
        return PLANT;
    }
    OTHER
}

/// Renders frame `index`: the camera image and its hand label (class ids, 255 = other).
pub fn render(seed: u64, index: u32, width: u32, height: u32) -> (RgbImage, GrayImage) {
    let mut rgb = RgbImage::new(width, height);
    let mut label = GrayImage::new(width, height);
    let (w, h) = (width as f32, height as f32);
    for y in 0..height {
        for x in 0..width {
            let class = class_at(seed, index, x as f32 + 0.5, y as f32 + 0.5, w, h);
            // Leaves and soil have texture at 4-pixel blocks; per-pixel noise on top.
            let block = noise(seed, u64::from(x / 4), u64::from(y / 4), u64::from(index));
            let fine = noise(seed ^ 0x55, u64::from(x), u64::from(y), u64::from(index)) % 9;
            let mut c = class_colour(class, block);
            for ch in &mut c.0 {
                *ch = ch.saturating_add(fine as u8).saturating_sub(4);
            }
            rgb.put_pixel(x, y, c);
            label.put_pixel(x, y, Luma([class]));
        }
    }
    (rgb, label)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_deterministic_and_change_over_time() {
        let (a, la) = render(7, 3, 64, 48);
        let (b, lb) = render(7, 3, 64, 48);
        assert_eq!(a, b);
        assert_eq!(la, lb);
        let (c, _) = render(7, 4, 64, 48);
        assert_ne!(a, c);
        let (d, _) = render(8, 3, 64, 48);
        assert_ne!(a, d);
    }

    #[test]
    fn every_class_is_present_in_a_frame() {
        let (_, label) = render(1, 0, 160, 120);
        let mut counts = [0usize; 256];
        for p in label.pixels() {
            counts[p.0[0] as usize] += 1;
        }
        for class in [PLANT, ARTIFICIAL, GROUND, OTHER] {
            assert!(
                counts[class as usize] > 100,
                "class {class}: {}",
                counts[class as usize]
            );
        }
        // Bottom centre is the path, bottom corners are plants.
        assert_eq!(label.get_pixel(80, 119).0[0], GROUND);
        assert_eq!(label.get_pixel(1, 119).0[0], PLANT);
    }

    #[test]
    fn colours_separate_the_classes() {
        let (rgb, label) = render(3, 5, 96, 72);
        for (p, l) in rgb.pixels().zip(label.pixels()) {
            let [r, g, b] = p.0.map(i32::from);
            match l.0[0] {
                PLANT => assert!(g > r + 30 && g > b + 30, "{:?}", p),
                GROUND => assert!(r > g && g > b, "{:?}", p),
                ARTIFICIAL => assert!((r - g).abs() < 12 && r > 160, "{:?}", p),
                _ => assert!(b > r + 50, "{:?}", p),
            }
        }
    }
}
