//! P2's nonlinear disturbance observer and its reference filter (P2 eqs. (20)–(29),
//! rebuilt in docs/maths.md §2.7; Chen et al. 2000 with `p(x) = L·x₃`).
//!
//! For the third-order model `ẋ₃ = f̂(x) + ĝ(x)·u + D` (eq. 21):
//!
//! ```text
//! (25)  ż = −L·z − L·(L·x₃ + f̂ + ĝ·u),      D̂ = z + L·x₃      ⇒  D̂ = L/(s+L) · D
//! (26)  D_f = s/(τs+1)·x₃ − G_f(s)·(f̂ + ĝ·u),  G_f = 1/(τs+1)   ⇒  D_f = G_f · D
//!       ẽ_D = D_f − D̂   (the measurable proxy of e_D = D − D̂, docs/maths.md §2.7 [A])
//! ```
//!
//! Both are stepped with explicit Euler at the sample period (docs/maths.md §5: stable since
//! `L·T_s ≪ 2` and `T_s/τ ≪ 1`), always with the command that was really applied, after
//! saturation (anti-windup, docs/maths.md §4.1 step 5). Pure: no I/O, no allocation.
//!
//! [`EhaNdo`] lets the controller run either this fixed-gain NDO or P3's adaptive-gain ANDO
//! (P3 eqs. 8, 22; [`crate::observer::ando`]) in its scalar form for the same
//! model: `M = 1`, `θ̇ ↔ x₃`, `f ↔ f̂ + ĝu`, `Jᵀ = 1` (D enters `ẋ₃` directly), so
//! `l̇ = μ(η − l)` from `l(0) = L`, and (8) becomes
//! `ż = −l·z − l·(l·x₃ + f̂ + ĝu) − l̇·x₃`, `D̂ = z + l·x₃`. Once `l = η` it *is* the NDO
//! with `L = η` (docs/maths.md §3.8.4).

use serde::{Deserialize, Serialize};

use crate::observer::ando::{Ando, AndoInput, AndoParams, SingularGuard};

/// The gain law of the controller's disturbance observer (`[controller.ndo]`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "gain", rename_all = "snake_case", deny_unknown_fields)]
pub enum NdoGain {
    /// P2 eq. (25): the constant `L = ndo_gain_per_s`.
    #[default]
    Fixed,
    /// P3 eq. (22), scalar with `Jᵀ = 1`: `l(0) = ndo_gain_per_s`, then `l̇ = μ(η − l)`.
    Adaptive {
        /// `η` [1/s]: the gain `l` converges to.
        eta_per_s: f64,
        /// `μ` [1/s]: the rate it converges at (P3 eq. 30).
        mu_per_s: f64,
    },
}

impl NdoGain {
    /// The largest gain the observer can reach from `l(0) = l0` [1/s].
    pub fn max_gain_per_s(&self, l0_per_s: f64) -> f64 {
        match *self {
            NdoGain::Fixed => l0_per_s,
            NdoGain::Adaptive { eta_per_s, .. } => l0_per_s.max(eta_per_s),
        }
    }
}

/// The controller's disturbance observer: P2's fixed-gain NDO or P3's scalar ANDO.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EhaNdo {
    /// P2 eq. (25).
    Fixed(Ndo),
    /// P3 eqs. (8), (22) with `M = 1`, `Jᵀ = 1`; `l0` is the gain it restarts from.
    Adaptive {
        /// The observer.
        ando: Ando<1>,
        /// `l(0)` [1/s].
        l0_per_s: f64,
    },
}

type One = nalgebra::SMatrix<f64, 1, 1>;
type OneV = nalgebra::SVector<f64, 1>;

impl EhaNdo {
    /// The observer for the gain law `gain` starting from (or fixed at) `L = l_per_s`.
    pub fn new(l_per_s: f64, gain: NdoGain) -> Self {
        match gain {
            NdoGain::Fixed => EhaNdo::Fixed(Ndo::new(l_per_s)),
            NdoGain::Adaptive {
                eta_per_s,
                mu_per_s,
            } => EhaNdo::Adaptive {
                ando: Ando::new(
                    AndoParams {
                        eta_per_s,
                        mu_per_s,
                        // Jᵀ = 1 is never singular.
                        guard: SingularGuard {
                            damping: 0.0,
                            det_min: 0.0,
                            reseed_on_exit: false,
                        },
                    },
                    One::new(l_per_s),
                ),
                l0_per_s: l_per_s,
            },
        }
    }

    /// The current gain `L` or `l(t)` [1/s].
    pub fn gain_per_s(&self) -> f64 {
        match self {
            EhaNdo::Fixed(n) => n.l_per_s,
            EhaNdo::Adaptive { ando, .. } => ando.gain()[0],
        }
    }

    /// Take a new gain law while running (docs/parameters.md). Fixed law: `L ← l_per_s`,
    /// with `z` shifted so that `D̂ = z + L·x₃` keeps its value at the last acceleration
    /// estimate `x3` (no step in `D̂`, eq. 25). Adaptive law: the running `l` is kept, `η` and
    /// `μ` (P3 eq. 22) are the new ones, and `l_per_s` is what a re-arm restarts from. A change
    /// of law (fixed ↔ adaptive) is not live and is ignored here. No allocation. Real-time path.
    #[inline]
    pub fn retune(&mut self, l_per_s: f64, gain: NdoGain, x3: f64) {
        match (self, gain) {
            (EhaNdo::Fixed(n), NdoGain::Fixed) => n.set_gain(l_per_s, x3),
            (
                EhaNdo::Adaptive { ando, l0_per_s },
                NdoGain::Adaptive {
                    eta_per_s,
                    mu_per_s,
                },
            ) => {
                ando.set_rates(eta_per_s, mu_per_s);
                *l0_per_s = l_per_s;
            }
            _ => {}
        }
    }

    /// Restart at `D̂ = d0` for the acceleration `x₃`; the adaptive gain restarts at `l(0)`.
    pub fn reset(&mut self, x3: f64, d0: f64) {
        match self {
            EhaNdo::Fixed(n) => n.reset(x3, d0),
            EhaNdo::Adaptive { ando, l0_per_s } => {
                *ando = Ando::new(*ando.params(), One::new(*l0_per_s));
                ando.reset(&One::new(1.0), &OneV::new(x3), &OneV::new(d0));
            }
        }
    }

    /// `D̂` for the current acceleration estimate (eq. 25, or eq. 8 with `M = 1`).
    #[inline]
    pub fn estimate(&mut self, x3: f64) -> f64 {
        match self {
            EhaNdo::Fixed(n) => n.estimate(x3),
            EhaNdo::Adaptive { ando, .. } => ando.estimate(&One::new(1.0), &OneV::new(x3))[0],
        }
    }

    /// Advance over one period with the model terms and the applied command `u`.
    #[inline]
    pub fn update(&mut self, x3: f64, f_hat: f64, g_hat: f64, u_applied: f64, dt: f64) {
        match self {
            EhaNdo::Fixed(n) => n.update(x3, f_hat, g_hat, u_applied, dt),
            EhaNdo::Adaptive { ando, .. } => {
                ando.update(
                    &AndoInput {
                        m: One::new(1.0),
                        m_dot: One::zeros(),
                        theta_dot: OneV::new(x3),
                        f: OneV::new(f_hat + g_hat * u_applied),
                        jt: One::new(1.0),
                        jt_dot: Some(One::zeros()),
                    },
                    dt,
                );
            }
        }
    }
}

/// The NDO of P2 eq. (25).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ndo {
    /// The gain `L` [1/s].
    pub l_per_s: f64,
    z: f64,
    started: bool,
}

impl Ndo {
    /// An NDO with gain `L`; its first [`Ndo::estimate`] starts it at `D̂ = 0`.
    pub fn new(l_per_s: f64) -> Self {
        Self {
            l_per_s,
            z: 0.0,
            started: false,
        }
    }

    /// A new gain `L` while running: `z` shifts by `(L_old − L)·x₃` so that `D̂ = z + L·x₃`
    /// is unchanged at the acceleration `x3` (eq. 25). Before the first estimate only `L`
    /// changes. Real-time path.
    #[inline]
    pub fn set_gain(&mut self, l_per_s: f64, x3: f64) {
        if self.started {
            self.z += (self.l_per_s - l_per_s) * x3;
        }
        self.l_per_s = l_per_s;
    }

    /// Restart at `D̂ = d0` for the acceleration `x₃` (e.g. after a re-arm).
    pub fn reset(&mut self, x3: f64, d0: f64) {
        self.z = d0 - self.l_per_s * x3;
        self.started = true;
    }

    /// `D̂ = z + L·x₃` (eq. 25) for the current acceleration estimate.
    #[inline]
    pub fn estimate(&mut self, x3: f64) -> f64 {
        if !self.started {
            self.reset(x3, 0.0);
        }
        self.z + self.l_per_s * x3
    }

    /// Advance `z` over one period with the model terms and the applied command `u`
    /// (eq. 25, explicit Euler).
    #[inline]
    pub fn update(&mut self, x3: f64, f_hat: f64, g_hat: f64, u_applied: f64, dt: f64) {
        let l = self.l_per_s;
        self.z += dt * (-l * self.z - l * (l * x3 + f_hat + g_hat * u_applied));
    }
}

/// The filter `G_f = 1/(τs+1)` of P2 eq. (26), giving the realisable reference disturbance
/// `D_f = G_f·D` from the acceleration and the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceFilter {
    /// Time constant `τ` \[s\].
    pub tau_s: f64,
    x3_lp: f64,
    model_lp: f64,
    started: bool,
}

impl ReferenceFilter {
    /// A filter with time constant `τ`; it starts on its first input.
    pub fn new(tau_s: f64) -> Self {
        Self {
            tau_s,
            x3_lp: 0.0,
            model_lp: 0.0,
            started: false,
        }
    }

    /// `D_f = (x₃ − LPF(x₃))/τ − LPF(f̂ + ĝu)`: eq. (26), `s/(τs+1) = (1 − G_f)/τ`.
    /// On the first call the states start where a steady `ẋ₃ = model0` would have left them,
    /// so `D_f` starts at 0 instead of with a spurious step.
    #[inline]
    pub fn output(&mut self, x3: f64, model0: f64) -> f64 {
        if !self.started {
            self.model_lp = model0;
            self.x3_lp = x3 - self.tau_s * model0;
            self.started = true;
        }
        (x3 - self.x3_lp) / self.tau_s - self.model_lp
    }

    /// Advance both low-pass states over one period; `model = f̂ + ĝ·u_applied`.
    #[inline]
    pub fn update(&mut self, x3: f64, model: f64, dt: f64) {
        let a = dt / self.tau_s;
        self.x3_lp += a * (x3 - self.x3_lp);
        self.model_lp += a * (model - self.model_lp);
    }

    /// Forget the history (it restarts on the next input).
    pub fn reset(&mut self) {
        self.started = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The third-order test plant `ẋ₃ = f + g·u + D` with a constant D, integrated exactly
    /// between samples for a held input.
    struct Plant {
        x3: f64,
    }

    #[test]
    fn the_estimate_of_a_constant_disturbance_converges_with_time_constant_one_over_l() {
        let (l, dt, d) = (20.0, 1e-4, 3.5);
        let (f, g) = (-2.0, 4.0);
        let mut ndo = Ndo::new(l);
        let mut p = Plant { x3: 0.7 };
        let mut at_tau = None;
        let n = (0.5 / dt) as usize;
        let mut d_hat = 0.0;
        for k in 0..=n {
            let t = k as f64 * dt;
            d_hat = ndo.estimate(p.x3);
            if at_tau.is_none() && t >= 1.0 / l - 1e-12 {
                at_tau = Some(d_hat);
            }
            let u = (t * 7.0).sin();
            ndo.update(p.x3, f, g, u, dt);
            p.x3 += dt * (f + g * u + d);
        }
        // First order: D̂(1/L) = D·(1 − e^{−1}) from D̂(0) = 0.
        let want = d * (1.0 - (-1f64).exp());
        let got = at_tau.unwrap();
        assert!((got - want).abs() < 0.01 * d, "D̂(1/L) = {got}, want {want}");
        assert!((d_hat - d).abs() < 1e-3 * d, "D̂(∞) = {d_hat}");
    }

    /// P3's scalar ANDO in the controller: `l(t) = η + (l(0) − η)e^{−μt}` (eq. 31 with
    /// `Jᵀ = 1`), the constant disturbance found, and with `η = l(0)` the fixed NDO's estimate
    /// to rounding.
    #[test]
    fn the_adaptive_gain_moves_from_l0_to_eta_at_rate_mu() {
        let (l0, eta, mu, dt, d) = (20.0, 40.0, 2.0, 1e-4, 3.5);
        let (f, g) = (-2.0, 4.0);
        let adaptive = |eta_per_s| {
            EhaNdo::new(
                l0,
                NdoGain::Adaptive {
                    eta_per_s,
                    mu_per_s: mu,
                },
            )
        };
        let (mut a, mut same, mut fixed) =
            (adaptive(eta), adaptive(l0), EhaNdo::new(l0, NdoGain::Fixed));
        let mut p = Plant { x3: 0.7 };
        let (mut worst, mut diff): (f64, f64) = (0.0, 0.0);
        let mut d_hat = 0.0;
        for k in 0..=((3.0 / dt) as usize) {
            let t = k as f64 * dt;
            let want = eta + (l0 - eta) * (-mu * t).exp();
            worst = worst.max((a.gain_per_s() - want).abs() / want);
            d_hat = a.estimate(p.x3);
            diff = diff.max((same.estimate(p.x3) - fixed.estimate(p.x3)).abs());
            let u = (t * 7.0).sin();
            for o in [&mut a, &mut same, &mut fixed] {
                o.update(p.x3, f, g, u, dt);
            }
            p.x3 += dt * (f + g * u + d);
        }
        assert!(worst < 1e-3, "l(t) off η + (l0 − η)e^(−μt) by {worst}");
        assert!((d_hat - d).abs() < 1e-3 * d, "D̂ = {d_hat}");
        assert!(diff < 1e-9, "η = l(0) differs from the fixed NDO by {diff}");
        assert_eq!(same.gain_per_s(), l0);
        // A re-arm restarts the gain at l(0).
        a.reset(0.0, 0.0);
        assert_eq!(a.gain_per_s(), l0);
        assert_eq!(a.estimate(0.0), 0.0);
    }

    #[test]
    fn the_reference_filter_gives_the_low_passed_disturbance() {
        let (tau, dt, d) = (0.02, 1e-4, -2.0);
        let (f, g, u) = (1.0, 3.0, 0.5);
        let mut gf = ReferenceFilter::new(tau);
        let mut x3 = 0.0;
        let mut out = 0.0;
        for _ in 0..((0.3 / dt) as usize) {
            out = gf.output(x3, f + g * u);
            gf.update(x3, f + g * u, dt);
            x3 += dt * (f + g * u + d);
        }
        assert!((out - d).abs() < 1e-3, "D_f = {out}");
    }
}
