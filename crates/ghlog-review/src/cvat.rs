//! CVAT's "Segmentation mask 1.1" layout (PASCAL VOC segmentation, as CVAT imports and exports
//! it, and datumaro reads as `voc_segmentation`):
//!
//! ```text
//! labelmap.txt                      # label:color_rgb:parts:actions, `background` first
//! ImageSets/Segmentation/default.txt
//! JPEGImages/<name>.png             # the frames (lossless)
//! SegmentationClass/<name>.png      # RGB: each pixel its class's colour, background black
//! ```
//!
//! Unlabelled pixels (255) are `background`, never an undeclared id; a class's colour is
//! ghlog's palette colour (`ghlog_labels::palette`).

use std::collections::HashMap;
use std::path::Path;

use crate::error::ReviewError;

/// The label map's first entry: unlabelled pixels.
pub const BACKGROUND: &str = "background";

/// `labelmap.txt` for the classes.
pub fn labelmap(classes: &[String]) -> String {
    let mut s = String::from("# label:color_rgb:parts:actions\nbackground:0,0,0::\n");
    for (i, c) in classes.iter().enumerate() {
        let [r, g, b] = class_colour(i);
        s.push_str(&format!("{c}:{r},{g},{b}::\n"));
    }
    s
}

/// The colour of class `i` (ghlog's palette).
pub fn class_colour(i: usize) -> [u8; 3] {
    ghlog_labels::palette::colour(i.min(254) as u8).unwrap_or([0, 0, 0])
}

/// A class-id label as its RGB class mask.
pub fn class_mask(ids: &[u8], classes: usize) -> Vec<u8> {
    ids.iter()
        .flat_map(|&l| {
            if usize::from(l) < classes {
                class_colour(usize::from(l))
            } else {
                [0, 0, 0]
            }
        })
        .collect()
}

/// Reads a `labelmap.txt`: colour to class id (`None` for background), every label checked
/// against the target classes.
pub fn read_labelmap(
    path: &Path,
    classes: &[String],
) -> Result<HashMap<[u8; 3], Option<u8>>, ReviewError> {
    let bad = |reason: String| ReviewError::Annotation {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| ReviewError::io(path, e))?;
    let mut out = HashMap::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split(':');
        let name = parts.next().unwrap_or_default().trim();
        let colour = parts.next().unwrap_or_default();
        let rgb: Vec<u8> = colour
            .split(',')
            .map(|v| v.trim().parse::<u8>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                bad(format!(
                    "line {}: `{colour}` is not a colour `r,g,b`",
                    n + 1
                ))
            })?;
        let [r, g, b] = rgb[..] else {
            return Err(bad(format!(
                "line {}: `{colour}` is not a colour `r,g,b`",
                n + 1
            )));
        };
        let id = if name == BACKGROUND {
            None
        } else {
            let i = classes.iter().position(|c| c == name).ok_or_else(|| {
                bad(format!(
                    "label `{name}` is not a target class ({})",
                    classes.join(", ")
                ))
            })?;
            Some(i as u8)
        };
        if let Some(prev) = out.insert([r, g, b], id) {
            if prev != id {
                return Err(bad(format!("colour {r},{g},{b} is given to two labels")));
            }
        }
    }
    Ok(out)
}

/// The class ids of an RGB class mask (background: 255); an unknown colour is an error naming
/// the file, the colour and a pixel of it.
pub fn read_class_mask(
    path: &Path,
    colours: &HashMap<[u8; 3], Option<u8>>,
) -> Result<(u32, u32, Vec<u8>), ReviewError> {
    let img = image::open(path)
        .map_err(|e| ReviewError::image(path, e))?
        .to_rgb8();
    let (w, h) = img.dimensions();
    let mut ids = Vec::with_capacity(w as usize * h as usize);
    for (i, p) in img.pixels().enumerate() {
        let c = [p[0], p[1], p[2]];
        match colours.get(&c) {
            Some(id) => ids.push(id.unwrap_or(255)),
            None => {
                return Err(ReviewError::Annotation {
                    path: path.to_path_buf(),
                    reason: format!(
                        "colour {},{},{} at pixel ({}, {}) is no label of labelmap.txt",
                        c[0],
                        c[1],
                        c[2],
                        i % w as usize,
                        i / w as usize
                    ),
                })
            }
        }
    }
    Ok((w, h, ids))
}
