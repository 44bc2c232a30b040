//! Fresh tensors drawn from a seed, the way EdgeNets' `init_weights` initialises a network
//! (convolutions Kaiming-normal over the fan-out, biases zero, batch norm at identity, PReLU
//! slopes 0.25), key by key: each tensor comes from a stream of its own key, so the values do
//! not depend on the order layers are built in, nor on the engine that trains them.

use std::collections::BTreeMap;

use crate::rng::stream;

/// A `state_dict`: key, shape, values (row-major).
pub type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// How a fresh tensor is filled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fill {
    /// Normal with standard deviation `sqrt(2 / fan_out)`, `fan_out = shape[0] * kh * kw`
    /// (PyTorch's `kaiming_normal_(mode="fan_out")`).
    KaimingFanOut,
    /// All zeros.
    Zeros,
    /// All ones.
    Ones,
    /// One value.
    Const(f32),
}

/// FNV-1a of a key: its stream coordinate.
fn key_hash(key: &str) -> u64 {
    key.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The values of the fresh tensor `key` of `shape` under `seed`.
pub fn draw(seed: u64, key: &str, shape: &[usize], fill: Fill) -> Vec<f32> {
    let len: usize = shape.iter().product();
    match fill {
        Fill::Zeros => vec![0.0; len],
        Fill::Ones => vec![1.0; len],
        Fill::Const(v) => vec![v; len],
        Fill::KaimingFanOut => {
            let fan_out = shape.first().copied().unwrap_or(1)
                * shape.iter().skip(2).product::<usize>().max(1);
            let std = (2.0 / fan_out.max(1) as f64).sqrt();
            let mut rng = stream(seed, &[3, key_hash(key)]);
            let mut out = Vec::with_capacity(len + 1);
            while out.len() < len {
                // Box-Muller: two normals from two uniforms in (0, 1].
                let u1 = 1.0 - f64::from(rng.uniform());
                let u2 = f64::from(rng.uniform());
                let r = (-2.0 * u1.ln()).sqrt();
                let t = std::f64::consts::TAU * u2;
                out.push((std * r * t.cos()) as f32);
                out.push((std * r * t.sin()) as f32);
            }
            out.truncate(len);
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kaiming_draws_have_the_fan_out_spread() {
        // 64 x 8 x 3 x 3: fan-out 576, std 0.0589.
        let v = draw(7, "level1.conv.weight", &[64, 8, 3, 3], Fill::KaimingFanOut);
        assert_eq!(v.len(), 64 * 8 * 9);
        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
        let var = v
            .iter()
            .map(|&x| (f64::from(x) - mean).powi(2))
            .sum::<f64>()
            / v.len() as f64;
        assert!(mean.abs() < 0.005, "mean {mean}");
        let std = var.sqrt();
        assert!((std - (2.0f64 / 576.0).sqrt()).abs() < 0.003, "std {std}");
    }

    #[test]
    fn each_key_has_its_own_stream() {
        let a = draw(7, "a.weight", &[4, 1, 3, 3], Fill::KaimingFanOut);
        let b = draw(7, "b.weight", &[4, 1, 3, 3], Fill::KaimingFanOut);
        assert_ne!(a, b);
        assert_eq!(a, draw(7, "a.weight", &[4, 1, 3, 3], Fill::KaimingFanOut));
        assert_ne!(a, draw(8, "a.weight", &[4, 1, 3, 3], Fill::KaimingFanOut));
        assert_eq!(draw(1, "x.bias", &[3], Fill::Const(0.25)), vec![0.25; 3]);
    }
}
