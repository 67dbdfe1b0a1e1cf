//! Small scalar helpers shared by the maths modules.
//!
//! Pure functions, no allocation. The notation follows docs/maths.md §0:
//! `⌊x⌉^p = |x|^p · sign(x)`, with `sign(0) = 0` (Rust's `f64::signum(0.0)` is `1.0`,
//! which would make a sliding-mode observer chatter at rest, docs/maths.md §1.9 pitfalls).

/// `sign(x)` with `sign(0) = 0` (docs/maths.md §0, §1.9). NaN maps to 0 so a NaN never
/// becomes a full-amplitude switching term.
#[inline]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The saturation `sat(x) = x` for `|x| ≤ 1`, `sign(x)` otherwise (docs/maths.md §0).
#[inline]
pub fn sat(x: f64) -> f64 {
    x.clamp(-1.0, 1.0)
}

/// The k-th root of a non-negative number, `x^(1/k)`, by `sqrt`/`cbrt` where they exist
/// (cheaper and exact at 0) and `powf` otherwise.
#[inline]
pub fn root(x: f64, k: usize) -> f64 {
    match k {
        0 | 1 => x,
        2 => x.sqrt(),
        3 => cbrt(x),
        4 => x.sqrt().sqrt(),
        _ => x.powf(1.0 / k as f64),
    }
}

/// The cube root, correctly rounded to nearest: bit for bit `f64::cbrt` of this build (whose
/// `cbrt` is a correctly rounded one, see benches/README.md), in a third of its instructions.
///
/// Own derivation, for normal `x` (zero, subnormals, ∞ and NaN go to `f64::cbrt`):
/// 1. `|x| = X·2^(3q + r − 52)` with the 53-bit significand `X` and `r ∈ {0, 1, 2}`, so
///    `∛|x| = ∛m·2^q` with `m = X·2^(r−52) ∈ [1, 8)` and `∛m ∈ [1, 2]`.
/// 2. `y ≈ ∛m`: a cubic in `X·2^−52 ∈ [1, 2)` (the Chebyshev interpolant of `z^(1/3)`,
///    relative error < 1.1e-4) times `2^(r/3)`, then two Newton steps on `y³ = m`,
///    `y ← y + (m/y² − y)/3` (relative error ~1e-8, then rounding level: within 1 ulp).
/// 3. The exact rounding, in integers: with `Y ≈ y·2^52` and `N = X·2^(r+104)` (so
///    `∛N = ∛m·2^52`), `∛N > Y + ½ ⇔ (2Y + 1)³ < 8N` and `∛N < Y − ½ ⇔ (2Y − 1)³ > 8N`
///    (never equal: an odd cube is not `8N`). Both sides are ~2^161, but their difference
///    `≈ 3·(2∛N)²·|2∛N − (2Y ± 1)| < 2^114` is exact in wrapping 128-bit arithmetic. `Y`
///    moves by one while either holds (at most once, given step 2); `Y·2^(q−52)` is the result.
///
/// The sign is put back at the end (`∛(−x) = −∛x`, and rounding to nearest is symmetric).
/// Tested bit for bit against `f64::cbrt` over a sweep of the whole exponent range below.
/// Inlined always: a call's register saves are a seventh of its cost.
#[inline(always)]
pub fn cbrt(x: f64) -> f64 {
    const SIG_MASK: u64 = (1 << 52) - 1;
    const C: [f64; 4] = [
        0.555_790_960_269_141_3,
        0.580_826_391_138_089_9,
        -0.158_662_460_053_187_32,
        0.022_148_699_208_244_426,
    ];
    /// `2^(r/3)`.
    const SCALE: [f64; 3] = [1.0, 1.259_921_049_894_873_2, 1.587_401_051_968_199_4];
    let bits = x.to_bits();
    let biased = (bits >> 52) & 0x7ff;
    if biased == 0 || biased == 0x7ff {
        return x.cbrt();
    }
    // e = biased − 1023 = 3·(q − 342) + r, with q > 0.
    let t = biased + 3;
    let (q, r) = (t / 3, (t % 3) as usize);
    let sig = bits & SIG_MASK;
    let z = f64::from_bits((1023 << 52) | sig);
    let m = f64::from_bits(((1023 + r as u64) << 52) | sig);
    let mut y = (C[0] + z * (C[1] + z * (C[2] + z * C[3]))) * SCALE[r];
    y += (m / (y * y) - y) * (1.0 / 3.0);
    y += (m / (y * y) - y) * (1.0 / 3.0);
    // Y = y·2^52 for y in [1, 2), and within 1 of it just outside (y ∈ [1 − 2^−53, 2 + 2^−51]).
    let mut big_y = y.to_bits() - 0x3fe0_0000_0000_0000;
    // ⌊8N/2^64⌋ (8N is a multiple of 2^64).
    let n8_hi = (sig | (1 << 52)) << (43 + r);
    // (2Y ± 1)³ < 8N, i.e. ∛N above the midpoint (2Y ± 1)/2: the sign of 8N − a³, read from
    // the high words of both mod 2^128 (a³ is odd, so the low word borrows exactly 1).
    let below = |a: u64| -> bool {
        let a2 = u128::from(a) * u128::from(a);
        let cube_hi = (((a2 as u64 as u128) * u128::from(a)) >> 64) as u64;
        let cube_hi = cube_hi.wrapping_add(((a2 >> 64) as u64).wrapping_mul(a));
        (cube_hi.wrapping_sub(n8_hi) as i64) < 0
    };
    if below(2 * big_y + 1) {
        big_y += 1;
        while below(2 * big_y + 1) {
            big_y += 1;
        }
    } else {
        while !below(2 * big_y - 1) {
            big_y -= 1;
        }
    }
    // Y·2^(q−342−52): the exponent field q − 342 + 1023 − 1 plus Y (its leading bit adds the 1;
    // Y = 2^53 carries into the exponent, as it should).
    f64::from_bits((((q + 680) << 52) + big_y) | (bits & (1 << 63)))
}

/// `⌊x⌉^((k−1)/k) = |x|^((k−1)/k) · sign(x)`, the exponent of Levant's differentiator
/// (P1 eq. 11 with `k = r − j + 1`), computed as `x / |x|^(1/k)` so that only one root
/// is taken and `0` maps to `0`.
#[inline]
pub fn signed_pow_km1_over_k(x: f64, k: usize) -> f64 {
    let a = x.abs();
    if a == 0.0 { 0.0 } else { x / root(a, k) }
}

/// `√max(x, 0)`: the orifice law's square root, clamped so a pressure beyond supply
/// gives zero flow instead of NaN (docs/maths.md §1.9, §5).
#[inline]
pub fn sqrt_pos(x: f64) -> f64 {
    if x > 0.0 { x.sqrt() } else { 0.0 }
}

/// The largest sample count [`samples`] returns: 2^53, below which every integer is exact in
/// an `f64`.
pub const MAX_SAMPLES: u64 = 1 << 53;

/// The whole number of samples a duration of `duration_s` lasts at sample period `period_s`:
/// `round(duration_s / period_s)`, ties away from zero (`f64::round`). Every timer, dwell,
/// ramp, blend, watchdog and timeout derived from a duration counts this many samples, so a
/// duration of `N` periods lasts exactly `N` samples at any rate (the quotient of two
/// rounded decimals, e.g. `0.02 / 1e-4 = 200.00000000000003`, is within far less than half a
/// sample of `N`), and one that is not a whole number of periods lasts the nearest whole
/// number of them (at most half a period off). A negative, NaN or zero quotient gives 0, an
/// infinite or larger one [`MAX_SAMPLES`] — never a wrapped integer. A division and a
/// rounding: cheap enough for the real-time path, no allocation.
#[inline]
pub fn samples(duration_s: f64, period_s: f64) -> u64 {
    let r = (duration_s / period_s).round();
    if r >= 1.0 {
        // In [1, 2^53] after the `min`: the conversion is exact (∞ saturates to the cap).
        r.min(MAX_SAMPLES as f64) as u64
    } else {
        0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_of_zero_is_zero() {
        assert_eq!(sign(0.0), 0.0);
        assert_eq!(sign(-0.0), 0.0);
        assert_eq!(sign(f64::NAN), 0.0);
        assert_eq!(sign(3.0), 1.0);
        assert_eq!(sign(-1e-300), -1.0);
    }

    #[test]
    fn fractional_powers_match_powf() {
        for &x in &[1e-9f64, 0.3, 1.0, 7.5, 1e8] {
            for k in 1..=5 {
                let want = x.powf((k as f64 - 1.0) / k as f64);
                let got = signed_pow_km1_over_k(x, k);
                assert!((got - want).abs() <= 1e-12 * want.max(1.0), "x={x} k={k}");
                assert!((signed_pow_km1_over_k(-x, k) + want).abs() <= 1e-12 * want.max(1.0));
                assert!((root(x, k) - x.powf(1.0 / k as f64)).abs() <= 1e-12 * x.max(1.0));
            }
        }
        assert_eq!(signed_pow_km1_over_k(0.0, 3), 0.0);
    }

    /// Bit for bit `f64::cbrt`: every binade of the normal range, each with evenly spread and
    /// pseudo-random significands, both signs; the binade edges; the cold inputs.
    #[test]
    fn cbrt_is_bit_identical_to_the_library() {
        let check = |x: f64| {
            let (got, want) = (cbrt(x), x.cbrt());
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "cbrt({x:e} = {:#018x}): {got:e} ({:#018x}), library {want:e} ({:#018x})",
                x.to_bits(),
                got.to_bits(),
                want.to_bits()
            );
        };
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            // xorshift64*: a fixed pseudo-random sequence.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            state.wrapping_mul(0x2545_f491_4f6c_dd1d)
        };
        for biased in 1..0x7ffu64 {
            for i in 0..256u64 {
                let spread = (i << 44) | ((i * 0x1_0000_0001) & ((1 << 44) - 1));
                for sig in [spread, next() & ((1 << 52) - 1)] {
                    let x = f64::from_bits((biased << 52) | sig);
                    check(x);
                    check(-x);
                }
            }
            for sig in [0, 1, 2, (1 << 52) - 1, (1 << 52) - 2] {
                check(f64::from_bits((biased << 52) | sig));
            }
        }
        for x in [
            0.0,
            -0.0,
            5e-324,
            -1e-310,
            2.2e-308,
            f64::INFINITY,
            -f64::INFINITY,
            f64::NAN,
        ] {
            check(x);
        }
        for k in -340..=340 {
            check(2f64.powi(3 * k));
            check(27.0 * 2f64.powi(3 * k));
        }
    }

    /// The observer's inputs in its working range, densely: errors of 1e-12 … 1e3.
    #[test]
    fn cbrt_matches_the_library_densely_in_the_observer_range() {
        let mut x = 1e-12f64;
        while x < 1e3 {
            assert_eq!(cbrt(x).to_bits(), x.cbrt().to_bits(), "cbrt({x:e})");
            x *= 1.000_01;
        }
    }

    #[test]
    fn sqrt_pos_clamps() {
        assert_eq!(sqrt_pos(-1.0), 0.0);
        assert_eq!(sqrt_pos(4.0), 2.0);
    }
}
