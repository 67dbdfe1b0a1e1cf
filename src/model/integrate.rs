//! Fixed-step explicit integrators for the simulated plants (docs/maths.md §5).

use nalgebra::SVector;

/// One classical fourth-order Runge–Kutta step of length `h` for `ẋ = f(τ, x)`, where
/// `τ ∈ [0, h]` is the time since the start of the step (the input is zero-order held by
/// the caller, so `f` sees time only where a model needs it, e.g. the LuGre bristle's
/// exponential update).
#[inline]
pub fn rk4_step<const N: usize, F>(x: &SVector<f64, N>, h: f64, mut f: F) -> SVector<f64, N>
where
    F: FnMut(f64, &SVector<f64, N>) -> SVector<f64, N>,
{
    let half = 0.5 * h;
    let k1 = f(0.0, x);
    let k2 = f(half, &(x + k1 * half));
    let k3 = f(half, &(x + k2 * half));
    let k4 = f(h, &(x + k3 * h));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// How many equal RK4 sub-steps a sample period of `sample_period_s` takes so that none is
/// longer than `substep_s`: `⌈T_s/h⌉`, at least one (docs/maths.md §5). A ratio within 1e-9 of a
/// whole number counts as that number, so a sub-step that divides the period (what the config
/// requires, e.g. 1e-4 of 1e-3, whose quotient is not exactly 10 in binary) gives exactly
/// `T_s/h` sub-steps; one that does not (0.1 ms of 250 µs) gives the next larger count (3 of
/// 83.3 µs), never a longer step than asked (rounding gave 2 of 125 µs). A non-finite or
/// non-positive ratio gives one.
#[inline]
pub fn substeps(sample_period_s: f64, substep_s: f64) -> usize {
    let n = sample_period_s / substep_s;
    // `as` saturates and maps NaN to 0.
    ((n * (1.0 - 1e-9)).ceil() as usize).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn substeps_never_exceed_the_asked_length_and_keep_exact_divisions() {
        assert_eq!(substeps(1e-3, 1e-4), 10);
        assert_eq!(substeps(5e-4, 1e-4), 5);
        assert_eq!(substeps(2.5e-4, 5e-5), 5);
        assert_eq!(substeps(1e-4, 1e-5), 10);
        assert_eq!(
            substeps(2.5e-4, 1e-4),
            3,
            "250 µs in sub-steps of at most 100 µs"
        );
        assert_eq!(substeps(1e-3, 3e-4), 4);
        assert_eq!(substeps(1e-3, 1e-3), 1);
        assert_eq!(substeps(1e-3, 2e-3), 1);
        assert_eq!(substeps(1e-3, f64::NAN), 1);
        assert_eq!(
            substeps(1e-3, 0.0),
            usize::MAX,
            "saturates; the config refuses 0"
        );
        for k in 1..=400u32 {
            let ts = f64::from(k) * 1e-5;
            for h in [1e-5, 2e-5, 5e-5, 1e-4, 2.5e-4] {
                let n = substeps(ts, h);
                assert!(ts / n as f64 <= h * (1.0 + 1e-9), "{ts} / {n} > {h}");
                assert!(
                    n == 1 || ts / (n - 1) as f64 > h * (1.0 - 1e-9),
                    "{ts}, {h}: {n}"
                );
            }
        }
    }

    /// The harmonic oscillator has a known solution; RK4's global error falls 16× per halving.
    #[test]
    fn rk4_is_fourth_order_on_an_oscillator() {
        let run = |n: usize| {
            let h = 1.0 / n as f64;
            let mut x = Vector2::new(1.0, 0.0);
            for _ in 0..n {
                x = rk4_step(&x, h, |_, x| Vector2::new(x[1], -x[0]));
            }
            (x[0] - 1f64.cos()).abs()
        };
        let (e1, e2, e3) = (run(10), run(20), run(40));
        let (r1, r2) = (e1 / e2, e2 / e3);
        assert!((14.0..18.0).contains(&r1), "ratio {r1}");
        assert!((14.0..18.0).contains(&r2), "ratio {r2}");
    }
}
