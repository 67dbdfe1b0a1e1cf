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
        3 => x.cbrt(),
        4 => x.sqrt().sqrt(),
        _ => x.powf(1.0 / k as f64),
    }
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

    #[test]
    fn sqrt_pos_clamps() {
        assert_eq!(sqrt_pos(-1.0), 0.0);
        assert_eq!(sqrt_pos(4.0), 2.0);
    }
}
