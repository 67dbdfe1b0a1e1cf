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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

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
