//! A small seeded generator (SplitMix64), so that a training run is a function of its seed:
//! the shuffle of epoch `e` and the augmentation of sample `i` in it each come from their own
//! stream, whatever ran before (a resumed run draws what an uninterrupted one draws).

/// SplitMix64.
#[derive(Debug, Clone)]
pub struct Rng(u64);

/// Mixes a seed with stream coordinates.
pub fn stream(seed: u64, parts: &[u64]) -> Rng {
    let mut s = seed ^ 0x6a09_e667_f3bc_c909;
    for p in parts {
        s = Rng(s ^ p.wrapping_mul(0x9e37_79b9_7f4a_7c15)).next_u64();
    }
    Rng(s)
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// Fisher-Yates shuffle.
    pub fn shuffle<T>(&mut self, items: &mut [T]) {
        for i in (1..items.len()).rev() {
            let j = self.below(i + 1);
            items.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| stream(7, &[1, 2]).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(stream(7, &[1, 2]).next_u64(), stream(7, &[2, 1]).next_u64());
        assert_ne!(stream(7, &[1]).next_u64(), stream(8, &[1]).next_u64());
        let mut v: Vec<usize> = (0..10).collect();
        stream(3, &[0]).shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
        assert_ne!(v, sorted);
        let u = Rng::new(5).uniform();
        assert!((0.0..1.0).contains(&u));
    }
}
