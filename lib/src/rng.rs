//! Seeded pseudo-random numbers: splitmix64 (Steele, Lea and Flood 2014),
//! the one generator of the crate (start vectors, HALS initialization,
//! procedural patterns), so that every seeded result is reproducible from
//! its seed alone.

/// The golden-ratio increment of splitmix64.
pub const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// splitmix64's output function: a bijective mix of `z`.
pub fn finalize(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded hash: the output of splitmix64 whose state was `z`.
pub fn mix(z: u64) -> u64 {
    finalize(z.wrapping_add(GOLDEN))
}

/// A uniform number in [0, 1) hashed from `z`.
pub fn unit(z: u64) -> f64 {
    to_unit(mix(z))
}

/// The top 53 bits of `bits` as a uniform number in [0, 1).
pub fn to_unit(bits: u64) -> f64 {
    (bits >> 11) as f64 / (1u64 << 53) as f64
}

/// A splitmix64 stream.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN);
        finalize(self.0)
    }
    /// Uniform in [0, 1).
    pub fn next_unit(&mut self) -> f64 {
        to_unit(self.next_u64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_is_splitmix64() {
        // the reference implementation's first outputs for seed 1234567
        let mut s = SplitMix64(1234567);
        let first: Vec<u64> = (0..3).map(|_| s.next_u64()).collect();
        assert_eq!(
            first,
            [
                6457827717110365317,
                3203168211198807973,
                9817491932198370423
            ]
        );
        assert_eq!(mix(1234567), 6457827717110365317);
        assert!((0..1000).all(|i| (0.0..1.0).contains(&to_unit(mix(i)))));
    }
}
