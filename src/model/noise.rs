//! A seeded, portable Gaussian noise source for simulated sensors.
//!
//! xoshiro256++ (Blackman & Vigna) seeded through SplitMix64, with the Box–Muller
//! transform. Hand-written so the sequence for a given seed never changes with a
//! dependency's version: the same seed gives a bit-identical trace.

/// Deterministic standard-normal generator. Allocation-free; `Copy` so a run can be replayed.
#[derive(Clone, Copy, Debug)]
pub struct GaussianNoise {
    s: [u64; 4],
    spare: Option<f64>,
}

impl GaussianNoise {
    /// A generator whose whole sequence is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut sm = seed;
        let mut next = || {
            sm = sm.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = sm;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Self {
            s: [next(), next(), next(), next()],
            spare: None,
        }
    }

    /// The next raw 64-bit value (xoshiro256++).
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in the open interval (0, 1).
    #[inline]
    fn uniform_open(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard-normal sample (mean 0, standard deviation 1).
    #[inline]
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let r = (-2.0 * self.uniform_open().ln()).sqrt();
        let theta = core::f64::consts::TAU * self.uniform_open();
        self.spare = Some(r * theta.sin());
        r * theta.cos()
    }

    /// A normal sample with standard deviation `std` (0 gives exactly 0 and draws nothing).
    #[inline]
    pub fn normal(&mut self, std: f64) -> f64 {
        if std == 0.0 {
            0.0
        } else {
            std * self.standard_normal()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_unit_variance() {
        let mut a = GaussianNoise::new(7);
        let mut b = GaussianNoise::new(7);
        let mut c = GaussianNoise::new(8);
        let n = 200_000;
        let (mut sum, mut sum2, mut differs) = (0.0, 0.0, false);
        for _ in 0..n {
            let x = a.standard_normal();
            assert_eq!(x.to_bits(), b.standard_normal().to_bits());
            differs |= x != c.standard_normal();
            sum += x;
            sum2 += x * x;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
        assert!(differs);
    }
}
