//! The colours of the target classes: one palette for every label ghlog writes, in the colour
//! topics of a pseudo-label MCAP, the overlays, the palette of the label PNGs (the pixel value
//! is the class id, the palette only shows it) and `dataset.json`'s `colors`.
//!
//! The colours are the Okabe-Ito set (Okabe and Ito, "Color Universal Design", 2008), chosen
//! so that each pair stays apart for the common colour-vision deficiencies (protanopia,
//! deuteranopia, tritanopia):
//!
//! | id | class (default targets) | colour (RGB) |
//! |---|---|---|
//! | 0 | plant | 0, 158, 115 (bluish green) |
//! | 1 | artificial object | 230, 159, 0 (orange) |
//! | 2 | ground | 0, 114, 178 (blue) |
//! | 3 | further target classes | 204, 121, 167 (reddish purple) |
//! | 4 | | 86, 180, 233 (sky blue) |
//! | 5 | | 240, 228, 66 (yellow) |
//! | 6 | | 213, 94, 0 (vermillion) |
//! | 7.. | | the list again |
//! | 255 | unlabelled / other | no colour (black in a label PNG) |

/// Class colours by id (the Okabe-Ito set, black left out: it is the unlabelled pixel's).
pub const PALETTE: [[u8; 3]; 7] = [
    [0, 158, 115],
    [230, 159, 0],
    [0, 114, 178],
    [204, 121, 167],
    [86, 180, 233],
    [240, 228, 66],
    [213, 94, 0],
];

/// The colour of a class id (`None` for unlabelled, 255).
pub fn colour(id: u8) -> Option<[u8; 3]> {
    if id == crate::IGNORE {
        None
    } else {
        PALETTE.get(usize::from(id) % PALETTE.len()).copied()
    }
}

/// The colours of the first `classes` ids, as `dataset.json` lists them.
pub fn colours(classes: usize) -> Vec<[u8; 3]> {
    (0..classes.min(usize::from(crate::IGNORE)))
        .filter_map(|i| PALETTE.get(i % PALETTE.len()).copied())
        .collect()
}

/// The 256-entry RGB palette of a label PNG (768 bytes): [`colour`] of every id below 255,
/// black for 255.
pub fn png_palette() -> Vec<u8> {
    (0..=u8::MAX)
        .flat_map(|id| colour(id).unwrap_or([0, 0, 0]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_png_palette_holds_every_id_and_unlabelled_is_black() {
        let p = png_palette();
        assert_eq!(p.len(), 768);
        assert_eq!(&p[..3], &PALETTE[0]);
        assert_eq!(&p[3 * 9..3 * 10], &PALETTE[2]);
        assert_eq!(&p[765..], &[0, 0, 0]);
        assert_eq!(colours(3), PALETTE[..3].to_vec());
    }

    /// The colours must stay apart for a viewer with protanopia or deuteranopia: simulated with
    /// the Viénot-Brettel-Mollon matrices in linear RGB, every pair of the paper's three
    /// targets differs by more than 40 in CIELAB (Delta E 1976). The earlier palette (green
    /// 0,200,0, orange 255,140,0, brown 150,75,0) fails this: green and orange come 9.9 apart
    /// for deuteranopia.
    #[test]
    fn the_target_colours_stay_apart_under_red_green_colour_blindness() {
        fn lin(c: u8) -> f64 {
            let v = f64::from(c) / 255.0;
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        }
        fn lab(l: [f64; 3]) -> [f64; 3] {
            let xyz = [
                (0.4124 * l[0] + 0.3576 * l[1] + 0.1805 * l[2]) / 0.95047,
                0.2126 * l[0] + 0.7152 * l[1] + 0.0722 * l[2],
                (0.0193 * l[0] + 0.1192 * l[1] + 0.9505 * l[2]) / 1.08883,
            ];
            let f = xyz.map(|t| {
                if t > 0.008856 {
                    t.cbrt()
                } else {
                    7.787 * t + 16.0 / 116.0
                }
            });
            [
                116.0 * f[1] - 16.0,
                500.0 * (f[0] - f[1]),
                200.0 * (f[1] - f[2]),
            ]
        }
        let sims: [[[f64; 3]; 3]; 2] = [
            // protanopia
            [
                [0.11238, 0.88762, 0.0],
                [0.11238, 0.88762, 0.0],
                [0.00401, -0.00401, 1.0],
            ],
            // deuteranopia
            [
                [0.29275, 0.70725, 0.0],
                [0.29275, 0.70725, 0.0],
                [-0.02234, 0.02234, 1.0],
            ],
        ];
        for m in &sims {
            let seen: Vec<[f64; 3]> = PALETTE[..3]
                .iter()
                .map(|c| {
                    let l = c.map(lin);
                    lab(std::array::from_fn(|r| {
                        (0..3).map(|k| m[r][k] * l[k]).sum::<f64>().clamp(0.0, 1.0)
                    }))
                })
                .collect();
            for a in 0..seen.len() {
                for b in a + 1..seen.len() {
                    let d = (0..3)
                        .map(|k| (seen[a][k] - seen[b][k]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    assert!(d > 40.0, "classes {a} and {b} are only {d:.1} apart");
                }
            }
        }
    }
}
