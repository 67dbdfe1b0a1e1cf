//! P3's adaptive-gain nonlinear disturbance observer (ANDO) and, for comparison, Chen's NDO
//! (P3 eqs. (8), (22), (45), rebuilt in docs/maths.md §3.2, §3.4, §3.7, §3.8).
//!
//! For `M(θ)θ̈ + C(θ,θ̇)θ̇ + G(θ) = τ + JᵀΔ` (eq. 1) with `f = τ − Cθ̇ − G`:
//!
//! ```text
//! (8)   ż = −l·Jᵀ·z − l·(Jᵀ·l·M·θ̇ + f) − (p·M + l·Ṁ)·θ̇,     Δ̂ = z + l·M·θ̇
//!       ⇒ dΔ̂/dt = l·Jᵀ·(Δ − Δ̂)                                 (docs/maths.md §3.2, derivation check)
//! (22)  l̇ = p,   p = [μ(ηI − l·Jᵀ) − l·J̇ᵀ]·(Jᵀ)⁻¹
//!       ⇔ d(l·Jᵀ)/dt = −μ(l·Jᵀ − ηI)  ⇒  ‖l·Jᵀ − ηI‖_F = e^{−μt}‖l(0)Jᵀ(0) − ηI‖_F   (eq. 30)
//! (45)  ż = −L·z − L·(L·θ̇ + M⁻¹f),   d̂ = z + L·θ̇   (Chen's NDO for θ̈ = M⁻¹f + d)
//! ```
//!
//! Both are stepped with explicit Euler at the sample period. `J̇ᵀ` is given by the caller or,
//! as docs/maths.md §3.8.1 proposes for simulation, taken as the backward difference of the `Jᵀ` of
//! consecutive steps.
//!
//! **Singular `Jᵀ`** (docs/maths.md §3.8.2–3): `(Jᵀ)⁻¹` in (22) blows up where `det Jᵀ = 0` (the
//! payload is then unobservable). The guard replaces it by the damped inverse
//! `J(JᵀJ + ρ²I)⁻¹` and freezes `l` (`p = 0`) while `|det Jᵀ| < ε`. Where `Jᵀ` changes sign
//! through the singularity (the single link at θ = 0), a frozen `l` leaves the window with
//! `l·Jᵀ ≈ −ηI`, an unstable error dynamics that (22) repairs only at rate μ. So by default
//! the guard, on leaving the window, restarts `l` at its target `η(Jᵀ)⁺` with `z` shifted
//! so that `Δ̂` stays continuous ([`SingularGuard::reseed_on_exit`]; our addition, not P3's
//! nor docs/maths.md's).
//!
//! Pure: no I/O, no clock, no allocation (fixed-size nalgebra types).

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

type Vector<const N: usize> = SVector<f64, N>;
type Matrix<const N: usize> = SMatrix<f64, N, N>;

/// The guard of the adaptive gain where `Jᵀ` is singular (docs/maths.md §3.8.2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SingularGuard {
    /// `ρ` of the damped inverse `J(JᵀJ + ρ²I)⁻¹`, in the unit of `Jᵀ`'s entries (docs/maths.md §3.8.2:
    /// 0.05; default 0.01). 0 = the plain inverse. Outside the frozen window it biases (22)
    /// by the factor `JᵀJ/(JᵀJ + ρ²)`, so keep `ρ` well below the smallest regular `|Jᵀ|`.
    pub damping: f64,
    /// `l` is frozen (`p = 0`) while `|det Jᵀ|` is below this, in the unit of `det Jᵀ`.
    /// 0 = never frozen.
    pub det_min: f64,
    /// On leaving the frozen window, restart `l = η(Jᵀ)⁻¹` (keeping `Δ̂` continuous).
    pub reseed_on_exit: bool,
}

impl Default for SingularGuard {
    fn default() -> Self {
        Self {
            damping: 0.01,
            det_min: 0.1,
            reseed_on_exit: true,
        }
    }
}

/// The ANDO's design parameters (P3 Theorem 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AndoParams {
    /// `η` [1/s]: `l·Jᵀ → ηI`, the estimation-error bandwidth. P3: 10 (two-link), 6 (single).
    pub eta_per_s: f64,
    /// `μ` [1/s]: the rate at which `l·Jᵀ` converges to `ηI` (eq. 30). P3: 5, 2.
    pub mu_per_s: f64,
    /// The guard where `Jᵀ` is singular.
    #[serde(default)]
    pub guard: SingularGuard,
}

/// What the ANDO needs to advance one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AndoInput<const N: usize> {
    /// `M(θ)` [kg·m²].
    pub m: Matrix<N>,
    /// `Ṁ(θ, θ̇)` [kg·m²/s].
    pub m_dot: Matrix<N>,
    /// `θ̇` [rad/s].
    pub theta_dot: Vector<N>,
    /// `f = τ − Cθ̇ − G` with the torque applied over the period [N·m].
    pub f: Vector<N>,
    /// `Jᵀ` over the period.
    pub jt: Matrix<N>,
    /// `J̇ᵀ`; `None` = the backward difference of `jt` (0 on the first step).
    pub jt_dot: Option<Matrix<N>>,
}

/// The ANDO's intermediates of one update (telemetry).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AndoStep<const N: usize> {
    /// `p = l̇` used over the period.
    pub p: Matrix<N>,
    /// `l·Jᵀ` at the start of the period [1/s].
    pub l_jt: Matrix<N>,
    /// `det Jᵀ`.
    pub det_jt: f64,
    /// True when the gain was frozen (`|det Jᵀ| < det_min`).
    pub frozen: bool,
    /// True when the gain was restarted at `η(Jᵀ)⁻¹` on leaving the frozen window.
    pub reseeded: bool,
}

/// `A⁺ = Aᵀ(AAᵀ + ρ²I)⁻¹` (docs/maths.md §3.8.2: `J(JᵀJ + ρ²I)⁻¹` for `A = Jᵀ`); the plain inverse
/// for `ρ = 0`. `None` when the regularised matrix is singular.
#[inline]
pub fn damped_inverse<const N: usize>(a: &Matrix<N>, rho: f64) -> Option<Matrix<N>> {
    if rho == 0.0 {
        return a.try_inverse();
    }
    let g = a * a.transpose() + Matrix::<N>::identity() * (rho * rho);
    g.try_inverse().map(|gi| a.transpose() * gi)
}

/// `det A` by Gaussian elimination with partial pivoting (any `N`, allocation-free).
#[inline]
pub fn determinant<const N: usize>(a: &Matrix<N>) -> f64 {
    match N {
        1 => return a[(0, 0)],
        2 => return a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)],
        _ => {}
    }
    let mut m = *a;
    let mut det = 1.0;
    for c in 0..N {
        let mut piv = c;
        for r in c + 1..N {
            if m[(r, c)].abs() > m[(piv, c)].abs() {
                piv = r;
            }
        }
        if m[(piv, c)] == 0.0 {
            return 0.0;
        }
        if piv != c {
            m.swap_rows(piv, c);
            det = -det;
        }
        let d = m[(c, c)];
        det *= d;
        for r in c + 1..N {
            let k = m[(r, c)] / d;
            for j in c..N {
                m[(r, j)] -= k * m[(c, j)];
            }
        }
    }
    det
}

/// P3's ANDO, eqs. (8) and (22), with the guard of docs/maths.md §3.8.2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ando<const N: usize> {
    params: AndoParams,
    l: Matrix<N>,
    z: Vector<N>,
    jt_prev: Matrix<N>,
    have_jt_prev: bool,
    frozen: bool,
    started: bool,
}

impl<const N: usize> Ando<N> {
    /// An ANDO with gain `l(0) = l0`; its first [`Ando::estimate`] starts it at `Δ̂ = 0`.
    pub fn new(params: AndoParams, l0: Matrix<N>) -> Self {
        Self {
            params,
            l: l0,
            z: Vector::<N>::zeros(),
            jt_prev: Matrix::<N>::zeros(),
            have_jt_prev: false,
            frozen: false,
            started: false,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &AndoParams {
        &self.params
    }

    /// New `η` and `μ` (P3 eqs. 22, 30) while running; the gain `l(t)` and the state are
    /// kept. Real-time path.
    #[inline]
    pub fn set_rates(&mut self, eta_per_s: f64, mu_per_s: f64) {
        self.params.eta_per_s = eta_per_s;
        self.params.mu_per_s = mu_per_s;
    }

    /// The gain `l(t)`.
    pub fn gain(&self) -> &Matrix<N> {
        &self.l
    }

    /// True while the gain is frozen by the guard.
    pub fn frozen(&self) -> bool {
        self.frozen
    }

    /// `‖l·Jᵀ − ηI‖_F`, the quantity of eq. (30).
    pub fn gain_error(&self, jt: &Matrix<N>) -> f64 {
        (self.l * jt - Matrix::<N>::identity() * self.params.eta_per_s).norm()
    }

    /// Restart at `Δ̂ = d0` for the current `M(θ)θ̇`, keeping the gain.
    pub fn reset(&mut self, m: &Matrix<N>, theta_dot: &Vector<N>, d0: &Vector<N>) {
        self.z = d0 - self.l * (m * theta_dot);
        self.started = true;
    }

    /// `Δ̂ = z + l·M(θ)·θ̇` (eq. 8).
    #[inline]
    pub fn estimate(&mut self, m: &Matrix<N>, theta_dot: &Vector<N>) -> Vector<N> {
        let m_w = m * theta_dot;
        if !self.started {
            self.z = -(self.l * m_w);
            self.started = true;
        }
        self.z + self.l * m_w
    }

    /// Advance `z` (eq. 8) and `l` (eq. 22) over one period `dt`, explicit Euler.
    #[inline]
    pub fn update(&mut self, i: &AndoInput<N>, dt: f64) -> AndoStep<N> {
        let AndoParams {
            eta_per_s: eta,
            mu_per_s: mu,
            guard,
        } = self.params;
        let eye = Matrix::<N>::identity();
        let jt_dot = match i.jt_dot {
            Some(d) => d,
            None if self.have_jt_prev => (i.jt - self.jt_prev) / dt,
            None => Matrix::<N>::zeros(),
        };
        self.jt_prev = i.jt;
        self.have_jt_prev = true;
        let m_w = i.m * i.theta_dot;
        if !self.started {
            self.z = -(self.l * m_w);
            self.started = true;
        }
        let det = determinant(&i.jt);
        // NaN counts as singular.
        let frozen = det.is_nan() || det.abs() < guard.det_min;
        let inv = if frozen {
            None
        } else {
            damped_inverse(&i.jt, guard.damping)
        };
        let mut reseeded = false;
        if inv.is_some()
            && self.frozen
            && guard.reseed_on_exit
            && let Some(exact) = i.jt.try_inverse()
        {
            // Leave the frozen window at the target gain l·Jᵀ = ηI, Δ̂ unchanged.
            let d_hat = self.z + self.l * m_w;
            self.l = exact * eta;
            self.z = d_hat - self.l * m_w;
            reseeded = true;
        }
        self.frozen = inv.is_none();
        let l_jt = self.l * i.jt;
        // Eq. (22); p = 0 while frozen.
        let p = match inv {
            Some(inv) => ((eye * eta - l_jt) * mu - self.l * jt_dot) * inv,
            None => Matrix::<N>::zeros(),
        };
        // Eq. (8): −lJᵀz − l(JᵀlMθ̇ + f) − (pM + lṀ)θ̇.
        let z_dot = -(l_jt * self.z)
            - self.l * (i.jt * (self.l * m_w) + i.f)
            - (p * i.m + self.l * i.m_dot) * i.theta_dot;
        self.z += z_dot * dt;
        self.l += p * dt;
        AndoStep {
            p,
            l_jt,
            det_jt: det,
            frozen: self.frozen,
            reseeded,
        }
    }
}

/// Chen's NDO (P3 eq. 45; Chen et al. 2000 with `p(θ̇) = L·θ̇`) for `θ̈ = M⁻¹f + d`, with a
/// constant gain `L` on every joint: `d̂ = L/(s+L)·d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChenNdo<const N: usize> {
    /// The gain `L` [1/s].
    pub l_per_s: f64,
    z: Vector<N>,
    started: bool,
}

impl<const N: usize> ChenNdo<N> {
    /// An NDO with gain `L`; its first [`ChenNdo::estimate`] starts it at `d̂ = 0`.
    pub fn new(l_per_s: f64) -> Self {
        Self {
            l_per_s,
            z: Vector::<N>::zeros(),
            started: false,
        }
    }

    /// `d̂ = z + L·θ̇` (eq. 45).
    #[inline]
    pub fn estimate(&mut self, theta_dot: &Vector<N>) -> Vector<N> {
        if !self.started {
            self.z = -(theta_dot * self.l_per_s);
            self.started = true;
        }
        self.z + theta_dot * self.l_per_s
    }

    /// Advance over one period with the model acceleration `M⁻¹f` (eq. 45, explicit Euler).
    #[inline]
    pub fn update(&mut self, theta_dot: &Vector<N>, model_accel: &Vector<N>, dt: f64) {
        let l = self.l_per_s;
        if !self.started {
            self.z = -(theta_dot * l);
            self.started = true;
        }
        self.z += (-(self.z * l) - (theta_dot * l + model_accel) * l) * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_damped_inverse_is_the_inverse_away_from_singular_and_finite_at_it() {
        let a = SMatrix::<f64, 2, 2>::new(2.0, 0.3, -0.1, 1.5);
        let exact = a.try_inverse().unwrap();
        let damped = damped_inverse(&a, 1e-4).unwrap();
        assert!((damped - exact).norm() < 1e-7 * exact.norm());
        let singular = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 2.0, 4.0);
        let d = damped_inverse(&singular, 0.05).unwrap();
        assert!(d.iter().all(|x| x.is_finite()));
        assert!(damped_inverse(&singular, 0.0).is_none());
    }

    #[test]
    fn the_determinant_matches_the_closed_forms() {
        let a = SMatrix::<f64, 3, 3>::new(2.0, -1.0, 0.5, 0.3, 4.0, 1.0, -2.0, 0.7, 3.0);
        let want = 2.0 * (4.0 * 3.0 - 1.0 * 0.7)
            + (0.3 * 3.0 - 1.0 * (-2.0))
            + 0.5 * (0.3 * 0.7 - 4.0 * (-2.0));
        assert!((determinant(&a) - want).abs() < 1e-12);
        let b = SMatrix::<f64, 2, 2>::new(1.0, 2.0, 3.0, 4.0);
        assert_eq!(determinant(&b), -2.0);
    }

    /// Scalar, constant Jᵀ = 1, M = 1, θ̈ = f + Δ: the estimate of a constant Δ converges and
    /// l → η.
    #[test]
    fn a_scalar_ando_finds_a_constant_disturbance() {
        let p = AndoParams {
            eta_per_s: 10.0,
            mu_per_s: 5.0,
            guard: SingularGuard::default(),
        };
        let one = SMatrix::<f64, 1, 1>::new(1.0);
        let mut o = Ando::<1>::new(p, SMatrix::<f64, 1, 1>::new(0.0));
        let (dt, delta) = (1e-4, 2.5);
        let mut w = 0.3;
        let mut d_hat = 0.0;
        for k in 0..50_000 {
            let f = (k as f64 * dt * 3.0).sin();
            d_hat = o.estimate(&one, &SVector::<f64, 1>::new(w))[0];
            o.update(
                &AndoInput {
                    m: one,
                    m_dot: SMatrix::<f64, 1, 1>::zeros(),
                    theta_dot: SVector::<f64, 1>::new(w),
                    f: SVector::<f64, 1>::new(f),
                    jt: one,
                    jt_dot: Some(SMatrix::<f64, 1, 1>::zeros()),
                },
                dt,
            );
            w += dt * (f + delta);
        }
        assert!((d_hat - delta).abs() < 1e-3, "Δ̂ = {d_hat}");
        assert!((o.gain()[0] - 10.0).abs() < 1e-6, "l = {}", o.gain()[0]);
    }
}
