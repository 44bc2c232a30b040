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
    let bytes = fs_err::read(path).map_err(|e| ModelError::Io(e.to_string()))?;
    parse_f32(&bytes).map_err(|reason| ModelError::Npy {
        path: path.to_path_buf(),
        reason,
    })
}

/// Parses `.npy` bytes holding `<f4` values in C order.
pub fn parse_f32(bytes: &[u8]) -> Result<Array, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not an .npy file (magic)".into());
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + header_len)
        .ok_or("header runs past the end")?;
    let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
    if !header.contains("'descr': '<f4'") {
        return Err(format!("dtype is not little-endian float32: {header}"));
    }
    if header.contains("'fortran_order': True") {
        return Err("Fortran order is not supported".into());
    }
    let open = header.find("'shape': (").ok_or("no shape")? + "'shape': (".len();
    let close = header[open..].find(')').ok_or("no shape")? + open;
    let shape: Vec<usize> = header[open..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| format!("bad shape entry `{s}`")))
        .collect::<Result<_, _>>()?;
    let body = &bytes[start + header_len..];
    let n: usize = shape.iter().product();
    if body.len() != n * 4 {
        return Err(format!(
            "shape {shape:?} needs {} bytes, the file has {}",
            n * 4,
            body.len()
        ));
    }
    let data = body
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Array { shape, data })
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
