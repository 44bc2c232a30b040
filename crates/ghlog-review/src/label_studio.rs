//! Label Studio: the labelling config of a brush segmentation project, tasks with the
//! pseudo-labels as `predictions` (one `brushlabels` result per class, its mask in Label
//! Studio's RLE, [`crate::rle`]), and the masks read back from an export (JSON, "Label Studio
//! JSON" format: tasks with `annotations`).

use crate::error::ReviewError;

/// The control tag's name (`from_name`).
pub const FROM_NAME: &str = "tag";
/// The image tag's name (`to_name`).
pub const TO_NAME: &str = "image";

fn hex([r, g, b]: [u8; 3]) -> String {
    format!("#{r:02x}{g:02x}{b:02x}")
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The project's labelling config (XML).
pub fn config(classes: &[String]) -> String {
    let mut s = format!(
        "<View>\n  <Image name=\"{TO_NAME}\" value=\"$image\" zoom=\"true\"/>\n  <BrushLabels name=\"{FROM_NAME}\" toName=\"{TO_NAME}\">\n"
    );
    for (i, c) in classes.iter().enumerate() {
        s.push_str(&format!(
            "    <Label value=\"{}\" background=\"{}\"/>\n",
            xml_escape(c),
            hex(crate::cvat::class_colour(i))
        ));
    }
    s.push_str("  </BrushLabels>\n</View>\n");
    s
}

/// The `brushlabels` results of a class-id label: one per class present.
pub fn results(ids: &[u8], width: u32, height: u32, classes: &[String]) -> Vec<serde_json::Value> {
    let mut out = Vec::new();
    for (c, name) in classes.iter().enumerate() {
        let mask: Vec<bool> = ids.iter().map(|&l| usize::from(l) == c).collect();
        if !mask.iter().any(|&m| m) {
            continue;
        }
        out.push(serde_json::json!({
            "id": format!("ghlog-{c}"),
            "from_name": FROM_NAME,
            "to_name": TO_NAME,
            "type": "brushlabels",
            "original_width": width,
            "original_height": height,
            "image_rotation": 0,
            "value": {
                "format": "rle",
                "rle": crate::rle::encode_mask(&mask),
                "brushlabels": [name],
            },
        }));
    }
    out
}

/// A task's class ids from its `brushlabels` results (pixels no brush covers: 255; where
/// brushes overlap the later wins). Errors name the label or what is wrong; the caller adds
/// the file and the task.
pub fn read_results(
    results: &[serde_json::Value],
    classes: &[String],
) -> Result<Option<(u32, u32, Vec<u8>)>, String> {
    let mut out: Option<(u32, u32, Vec<u8>)> = None;
    for r in results {
        let field = |pointer: &str| r.pointer(pointer).unwrap_or(&serde_json::Value::Null);
        if field("/type").as_str() != Some("brushlabels") {
            continue;
        }
        let (w, h) = (
            field("/original_width").as_u64().unwrap_or(0),
            field("/original_height").as_u64().unwrap_or(0),
        );
        if w == 0 || h == 0 || w.checked_mul(h).is_none_or(|n| n > 1 << 28) {
            return Err(format!("a brush result of size {w}x{h}"));
        }
        let (w, h) = (w as u32, h as u32);
        let names = field("/value/brushlabels")
            .as_array()
            .cloned()
            .unwrap_or_default();
        let [name] = names.as_slice() else {
            return Err(format!(
                "a brush result with {} labels, not one",
                names.len()
            ));
        };
        let name = name.as_str().unwrap_or_default();
        let id = classes.iter().position(|c| c == name).ok_or_else(|| {
            format!(
                "label `{name}` is not a target class ({})",
                classes.join(", ")
            )
        })?;
        if field("/value/format").as_str() != Some("rle") {
            return Err(format!(
                "label `{name}`: a brush result not in `rle` format"
            ));
        }
        let rle: Vec<u8> = field("/value/rle")
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|v| v.as_u64().and_then(|x| u8::try_from(x).ok()))
                    .collect::<Option<Vec<u8>>>()
            })
            .unwrap_or_default()
            .ok_or_else(|| format!("label `{name}`: `rle` is not a list of bytes"))?;
        let pixels = w as usize * h as usize;
        let mask =
            crate::rle::decode_mask(&rle, pixels).map_err(|e| format!("label `{name}`: {e}"))?;
        let (_, _, ids) = match &mut out {
            Some(o) if (o.0, o.1) != (w, h) => {
                return Err(format!(
                    "label `{name}`: a mask of {w}x{h} beside one of {}x{}",
                    o.0, o.1
                ))
            }
            Some(o) => o,
            None => out.insert((w, h, vec![255; pixels])),
        };
        for (l, m) in ids.iter_mut().zip(mask) {
            if m {
                *l = id as u8;
            }
        }
    }
    Ok(out)
}

/// A task's result to import: its last annotation that was not cancelled, else (with
/// `predictions`) its last prediction.
pub fn chosen_results(
    task: &serde_json::Value,
    predictions: bool,
) -> Option<&Vec<serde_json::Value>> {
    let last = |key: &str| {
        task[key]
            .as_array()?
            .iter()
            .filter(|a| !a["was_cancelled"].as_bool().unwrap_or(false))
            .filter_map(|a| a["result"].as_array())
            .next_back()
    };
    last("annotations").or_else(|| {
        if predictions {
            last("predictions")
        } else {
            None
        }
    })
}

/// Bad Label Studio input, as the job's error.
pub fn error(path: &std::path::Path, what: String) -> ReviewError {
    ReviewError::Annotation {
        path: path.to_path_buf(),
        reason: what,
    }
}
