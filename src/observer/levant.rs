//! Levant's recursive differentiator of order `r` (P1 eq. 11, Levant 2003), explicit Euler
//! (docs/maths.md §1.3 "discrete form").
//!
//! `N = r + 1` integrator states `σ_0 … σ_r`, with `σ_j ≈ z^{(j)}`:
//!
//! ```text
//! v_{-1} = z,  e_j = σ_j − v_{j−1},
//! v_j = −ν_j · M^{1/(r−j+1)} · ⌊e_j⌉^{(r−j)/(r−j+1)} + σ_{j+1}     (j < r)
//! v_r = −ν_r · M · sign(e_r),     σ_j ← σ_j + T_s · v_j
//! ```
//!
//! A model term can be injected into the second-highest integrator (docs/maths.md §1.3 reading B).
//!
//! Two discretisations ([`Discretisation`]): P1's explicit Euler as written (docs/maths.md §1.3), and
//! Livne & Levant (2014)'s, which adds the Taylor terms `Σ_{l≥2} T_s^l/l!·σ_{j+l}` to each
//! update. Euler leaves an O(T_s) lead in the derivatives (σ_1 settles near `ż + T_s/2·z̈`,
//! tested below); the Taylor terms restore the homogeneous accuracy `O(M·T_s^{r+1−j})`.
//!
//! Time alignment (Levant 2003, discrete differentiator): the states *before* the update with
//! the sample `z(t_k)` estimate the derivatives at `t_k`, with the accuracy
//! `|σ_j − z^{(j)}(t_k)| ≤ μ_j·M·T_s^{r+1−j}`; after the update they estimate them at `t_{k+1}`.
//! Reading the updated states as values at `t_k` adds a lag error of `T_s·z^{(j+1)}`.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::math::{root, sign, signed_pow_km1_over_k};

/// How the continuous differentiator is stepped at the sample period.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Discretisation {
    /// `σ_j ← σ_j + T_s·v_j` (P1, docs/maths.md §1.3 discrete form).
    #[default]
    Euler,
    /// `σ_j ← σ_j + T_s·v_j + Σ_{l=2}^{r−j} T_s^l/l!·σ_{j+l}` (Livne & Levant 2014; docs/maths.md §5).
    Taylor,
}

/// Levant's differentiator with `N = r + 1` states (order `r = N − 1 ≥ 1`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Levant<const N: usize> {
    /// The integrator states `σ_0 … σ_r`; `σ_j` estimates the j-th derivative of the input.
    pub sigma: SVector<f64, N>,
    nu: SVector<f64, N>,
    /// `ν_j·M^{1/(r−j+1)}` for the `M` in `gain_for`: the roots are recomputed only when `M`
    /// changes, which for an adaptive gain is rare once it has settled.
    nu_m_roots: SVector<f64, N>,
    gain_for: f64,
    discretisation: Discretisation,
}

impl<const N: usize> Levant<N> {
    /// The differentiator's order `r`.
    pub const ORDER: usize = {
        assert!(
            N >= 2,
            "Levant's differentiator needs order r >= 1 (N >= 2 states)"
        );
        N - 1
    };

    /// A differentiator with coefficients `ν_0 … ν_r` (P1 eq. 12: `[3, 1.5, 1.1]` for r = 2,
    /// `[1.5, 1.1]` for r = 1), all states zero.
    pub fn new(nu: [f64; N]) -> Self {
        Self::with_discretisation(nu, Discretisation::Euler)
    }

    /// As [`Levant::new`], stepped with `discretisation`.
    pub fn with_discretisation(nu: [f64; N], discretisation: Discretisation) -> Self {
        let _ = Self::ORDER;
        Self {
            sigma: SVector::zeros(),
            nu: SVector::from(nu),
            nu_m_roots: SVector::from([f64::NAN; N]),
            gain_for: f64::NAN,
            discretisation,
        }
    }

    /// The coefficients `ν`.
    pub fn nu(&self) -> &SVector<f64, N> {
        &self.nu
    }

    /// Initialise on a measurement: `σ_0 = z`, every higher state 0 (docs/maths.md §1.3 \[A\]).
    pub fn reset(&mut self, z: f64) {
        self.sigma = SVector::zeros();
        self.sigma[0] = z;
    }

    /// The right-hand side `v = σ̇` of eq. (11) for input `z` and gain `M`, and `e_0 = σ_0 − z`.
    /// (`&mut` only for the cache of `M`'s roots; the integrator states are not changed.)
    #[inline]
    pub fn rates(&mut self, z: f64, m: f64) -> (SVector<f64, N>, f64) {
        let r = N - 1;
        if m.to_bits() != self.gain_for.to_bits() {
            for j in 0..=r {
                self.nu_m_roots[j] = self.nu[j] * root(m, r - j + 1);
            }
            self.gain_for = m;
        }
        let mut v = SVector::<f64, N>::zeros();
        let mut prev = z;
        let mut e0 = 0.0;
        for j in 0..r {
            let k = r - j + 1;
            let e = self.sigma[j] - prev;
            if j == 0 {
                e0 = e;
            }
            v[j] = -self.nu_m_roots[j] * signed_pow_km1_over_k(e, k) + self.sigma[j + 1];
            prev = v[j];
        }
        v[r] = -self.nu_m_roots[r] * sign(self.sigma[r] - prev);
        (v, e0)
    }

    /// One step of length `dt` with gain `M`; `injection` is added to the rate of `σ_{r−1}`
    /// (0 for the pure differentiator, the known model part for reading B).
    /// Returns `e_0 = σ_0 − z` before the step, the error the gain laws use (P1 eqs. 14–15).
    #[inline]
    pub fn step(&mut self, z: f64, m: f64, dt: f64, injection: f64) -> f64 {
        let (mut v, e0) = self.rates(z, m);
        v[N - 2] += injection;
        let old = self.sigma;
        self.sigma += v * dt;
        if self.discretisation == Discretisation::Taylor {
            // Σ_{l=2}^{r−j} dt^l/l!·σ_{j+l}, from the states before the step.
            for j in 0..N {
                let mut c = dt;
                for l in 2..N - j {
                    c *= dt / l as f64;
                    self.sigma[j] += c * old[j + l];
                }
            }
        }
        e0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn second_order() -> Levant<3> {
        Levant::with_discretisation([3.0, 1.5, 1.1], Discretisation::Taylor)
    }

    /// Finite-time convergence on a polynomial of degree ≤ r: the (r+1)-th derivative is 0,
    /// so with any M the errors fall, in finite time, to the discretisation floor
    /// `|σ_j − z^{(j)}| = O(M·T_s^{r+1−j})` (Levant 2003) and stay there.
    #[test]
    fn converges_in_finite_time_on_a_quadratic() {
        let m = 10.0;
        let (a, b, c) = (0.3, -0.8, 1.5); // z = a + b t + c t² / 2
        let mut d = second_order();
        d.reset(0.0); // initial errors: 0.3, 0.8, 1.5
        let mut first_inside = None;
        for k in 0..=20_000 {
            let t = k as f64 * DT;
            let z = a + b * t + 0.5 * c * t * t;
            let e = [
                (d.sigma[0] - z).abs() / (m * DT.powi(3)),
                (d.sigma[1] - (b + c * t)).abs() / (m * DT.powi(2)),
                (d.sigma[2] - c).abs() / (m * DT),
            ];
            let inside = e.iter().all(|&x| x < 10.0);
            match (inside, first_inside) {
                (true, None) => first_inside = Some(t),
                (false, Some(t0)) => {
                    panic!("left the floor at t={t} after entering at {t0}: {e:?}")
                }
                _ => {}
            }
            d.step(z, m, DT, 0.0);
        }
        let t0 = first_inside.unwrap_or_else(|| panic!("never converged: σ = {:?}", d.sigma));
        assert!(t0 < 5.0, "converged only at {t0} s");
    }

    /// The same on a first-order differentiator and a ramp.
    #[test]
    fn first_order_converges_on_a_ramp() {
        let m = 4.0;
        let mut d = Levant::<2>::new([1.5, 1.1]);
        d.reset(1.0);
        let mut last_outside = 0.0;
        for k in 0..=10_000 {
            let t = k as f64 * DT;
            let z = 2.0 - 0.7 * t;
            if (d.sigma[0] - z).abs() > 10.0 * m * DT * DT
                || (d.sigma[1] + 0.7).abs() > 10.0 * m * DT
            {
                last_outside = t;
            }
            d.step(z, m, DT, 0.0);
        }
        assert!(
            last_outside < 3.0,
            "still outside the floor at {last_outside} s"
        );
    }

    /// Tracking sin(t) with M = 1 ≥ |z'''|: the steady error of σ_j scales as
    /// `M·T_s^{r+1−j}` — halving T_s divides it by 8, 4 and 2 for j = 0, 1, 2 (Levant 2003).
    #[test]
    fn sine_tracking_error_scales_with_the_sample_period_as_theory_says() {
        let worst = |dt: f64| {
            let mut d = second_order();
            d.reset(0.0);
            d.sigma[1] = 1.0;
            let mut w = [0.0f64; 3];
            let n = (20.0 / dt) as usize;
            for k in 0..=n {
                let t = k as f64 * dt;
                if t > 10.0 {
                    w[0] = w[0].max((d.sigma[0] - t.sin()).abs());
                    w[1] = w[1].max((d.sigma[1] - t.cos()).abs());
                    w[2] = w[2].max((d.sigma[2] + t.sin()).abs());
                }
                d.step(t.sin(), 1.0, dt, 0.0);
            }
            w
        };
        let coarse = worst(4e-3);
        let fine = worst(2e-3);
        let expect = [8.0, 4.0, 2.0];
        for j in 0..3 {
            let ratio = coarse[j] / fine[j];
            assert!(
                ratio > 0.6 * expect[j] && ratio < 1.6 * expect[j],
                "σ_{j}: error ratio {ratio} (coarse {:e}, fine {:e}), theory {}",
                coarse[j],
                fine[j],
                expect[j]
            );
            // And the absolute bound: |σ_j − z^(j)| ≤ μ_j M T_s^(3−j) with modest μ_j.
            assert!(
                fine[j] < 20.0 * 2e-3f64.powi(3 - j as i32),
                "σ_{j}: {:e}",
                fine[j]
            );
        }
    }

    /// P1's plain Euler step leaves σ_1 leading by half a step: it settles near
    /// `ż + T_s/2·z̈`, an O(T_s) error that the Taylor terms remove.
    #[test]
    fn euler_leaves_a_half_step_lead_in_the_first_derivative() {
        let dt = 4e-3;
        let run = |disc| {
            let mut d = Levant::<3>::with_discretisation([3.0, 1.5, 1.1], disc);
            d.reset(0.0);
            d.sigma[1] = 1.0;
            let (mut worst, mut lead) = (0.0f64, 0.0f64);
            for k in 0..=(20.0 / dt) as usize {
                let t = k as f64 * dt;
                if t > 10.0 {
                    worst = worst.max((d.sigma[1] - t.cos()).abs());
                    lead = lead.max((d.sigma[1] - (t.cos() - 0.5 * dt * t.sin())).abs());
                }
                d.step(t.sin(), 1.0, dt, 0.0);
            }
            (worst, lead)
        };
        let (euler, euler_vs_lead) = run(Discretisation::Euler);
        let (taylor, _) = run(Discretisation::Taylor);
        assert!(
            (0.4 * dt..0.6 * dt).contains(&euler),
            "Euler σ_1 error {euler:e}"
        );
        assert!(
            euler_vs_lead < 0.1 * dt,
            "Euler σ_1 is not ż + T_s/2·z̈: {euler_vs_lead:e}"
        );
        assert!(taylor < 0.05 * euler, "Taylor σ_1 error {taylor:e}");
    }

    #[test]
    fn injection_enters_the_second_highest_rate() {
        let mut d = Levant::<3>::new([3.0, 1.5, 1.1]);
        d.reset(0.0);
        d.step(0.0, 1.0, 0.1, 2.0);
        assert_eq!(d.sigma[1], 0.2);
        assert_eq!(d.sigma[0], 0.0);
        assert_eq!(d.sigma[2], 0.0);
    }
}
