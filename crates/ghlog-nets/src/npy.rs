//! Reads float32 NumPy `.npy` arrays (little-endian, C order): the reference inputs and logits
//! of the golden tests and any tensor dumped from Python for debugging.

use std::path::Path;

use crate::ModelError;

/// A float32 array with its shape.
#[derive(Debug, Clone)]
pub struct Array {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Values in C order.
    pub data: Vec<f32>,
}

/// Reads an `.npy` file holding `<f4` values in C order.
pub fn read_f32(path: &Path) -> Result<Array, ModelError> {
    let bytes = fs_err::read(path).map_err(|e| ModelError::Read {
        path: path.to_path_buf(),
        source: e,
    })?;
    parse_f32(&bytes).map_err(|reason| ModelError::Npy {
        path: path.to_path_buf(),
        reason,
    })
}

/// Parses `.npy` bytes holding `<f4` values in C order.
pub fn parse_f32(bytes: &[u8]) -> Result<Array, String> {
    if bytes.get(..6) != Some(b"\x93NUMPY".as_slice()) {
        return Err("not an .npy file (magic)".into());
    }
    let (header_len, start) = match (bytes.get(6), bytes.get(8..10), bytes.get(8..12)) {
        (Some(1), Some(&[a, b]), _) => (usize::from(u16::from_le_bytes([a, b])), 10usize),
        (Some(2 | 3), _, Some(&[a, b, c, d])) => (u32::from_le_bytes([a, b, c, d]) as usize, 12),
        (Some(1..=3), ..) => return Err("header runs past the end".into()),
        (Some(v), ..) => return Err(format!("unsupported .npy version {v}")),
        (None, ..) => return Err("not an .npy file (magic)".into()),
    };
    let end = start.saturating_add(header_len);
    let header = bytes.get(start..end).ok_or("header runs past the end")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    if !header.contains("'descr': '<f4'") {
        return Err(format!("dtype is not little-endian float32: {header}"));
    }
    if header.contains("'fortran_order': True") {
        return Err("Fortran order is not supported".into());
    }
    let shape = header
        .split_once("'shape': (")
        .and_then(|(_, rest)| rest.split_once(')'))
        .ok_or("no shape")?
        .0;
    let shape: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| format!("bad shape entry `{s}`")))
        .collect::<Result<_, _>>()?;
    let body = bytes.get(end..).unwrap_or_default();
    let need = shape
        .iter()
        .try_fold(4usize, |n, &d| n.checked_mul(d))
        .ok_or_else(|| format!("shape {shape:?} is too large"))?;
    if body.len() != need {
        return Err(format!(
            "shape {shape:?} needs {need} bytes, the file has {}",
            body.len()
        ));
    }
    Ok(Array {
        shape,
        data: f32s_le(body),
    })
}

/// Little-endian `f32` values, one per whole 4 bytes (a trailing part is not a value).
pub(crate) fn f32s_le(bytes: &[u8]) -> Vec<f32> {
    bytes
        .as_chunks::<4>()
        .0
        .iter()
        .map(|b| f32::from_le_bytes(*b))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn npy(header: &str, values: &[f32]) -> Vec<u8> {
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for v in values {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b
    }

    #[test]
    fn reads_shape_and_values() {
        let b = npy(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }",
            &[1.0, 2.0, 3.0, 4.0, 5.0, -6.5],
        );
        let a = parse_f32(&b).expect("parses");
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, -6.5]);
    }

    #[test]
    fn rejects_other_dtypes_and_short_bodies() {
        let f8 = npy(
            "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }",
            &[1.0, 2.0],
        );
        assert!(parse_f32(&f8).unwrap_err().contains("float32"));
        let short = npy(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }",
            &[1.0],
        );
        assert!(parse_f32(&short).unwrap_err().contains("needs 12 bytes"));
        assert!(parse_f32(b"nonsense").is_err());
    }
}
