//! Colour tables: the colours of an RGB colour-coded mask (hand labels of tools that write
//! colours, not ids) mapped to class ids, read from a JSON object of `#rrggbb` (or `r,g,b`) to a
//! class id.

use std::collections::BTreeMap;

/// Maps RGB colours of a colour-coded mask to class ids.
pub type ColorTable = BTreeMap<[u8; 3], u8>;

/// Why a colour table cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ColorTableError {
    /// Not a JSON object of colours to class ids (0-255).
    #[error("not a JSON object of colours to class ids: {0}")]
    Json(serde_json::Error),
    /// A key that is not a colour.
    #[error("`{0}` is not a colour (`#rrggbb` or `r,g,b`)")]
    NotAColour(String),
    /// One colour given two ids.
    #[error("colour `{key}` ({},{},{}) is mapped twice (to {before} and to {id})", .rgb[0], .rgb[1], .rgb[2])]
    Twice {
        /// The key of the second mapping.
        key: String,
        /// The colour.
        rgb: [u8; 3],
        /// The first id.
        before: u8,
        /// The second id.
        id: u8,
    },
}

/// Parses a colour table: a JSON object from `#rrggbb` (or `r,g,b`) to a class id.
pub fn parse_color_table(text: &str) -> Result<ColorTable, ColorTableError> {
    let value: Pairs = serde_json::from_str(text).map_err(ColorTableError::Json)?;
    let mut table = ColorTable::new();
    for (key, id) in value.0 {
        let rgb = if let Some(hex) = key.strip_prefix('#') {
            let v = u32::from_str_radix(hex, 16).ok().filter(|_| hex.len() == 6);
            v.map(|v| [(v >> 16) as u8, (v >> 8) as u8, v as u8])
        } else {
            let parts: Vec<Option<u8>> = key.split(',').map(|p| p.trim().parse().ok()).collect();
            match parts.as_slice() {
                [Some(r), Some(g), Some(b)] => Some([*r, *g, *b]),
                _ => None,
            }
        };
        let Some(rgb) = rgb else {
            return Err(ColorTableError::NotAColour(key));
        };
        if let Some(before) = table.insert(rgb, id) {
            return Err(ColorTableError::Twice {
                key,
                rgb,
                before,
                id,
            });
        }
    }
    Ok(table)
}

/// A JSON object's pairs in order, duplicates kept (a map would keep only the last silently).
struct Pairs(Vec<(String, u8)>);

impl<'de> serde::Deserialize<'de> for Pairs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Pairs;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an object of colours to class ids")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut m: A) -> Result<Pairs, A::Error> {
                let mut out = Vec::new();
                while let Some(pair) = m.next_entry::<String, u8>()? {
                    out.push(pair);
                }
                Ok(Pairs(out))
            }
        }
        d.deserialize_map(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_spellings_parse_and_bad_or_twice_mapped_keys_are_named() {
        let t = parse_color_table(r##"{"#00ff00": 0, "128, 128,128": 1}"##).unwrap();
        assert_eq!(t.get(&[0, 255, 0]), Some(&0));
        assert_eq!(t.get(&[128, 128, 128]), Some(&1));
        let err = parse_color_table(r#"{"green": 0}"#).unwrap_err();
        assert!(err.to_string().contains("green"), "{err}");
        let err = parse_color_table(r##"{"#00ff00": 0, "0,255,0": 2}"##).unwrap_err();
        assert!(
            err.to_string().contains("mapped twice (to 0 and to 2)"),
            "{err}"
        );
        assert!(matches!(
            parse_color_table(r##"{"#00ff00": 256}"##),
            Err(ColorTableError::Json(_))
        ));
    }
}
