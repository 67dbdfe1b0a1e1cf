//! P2's nonlinear disturbance observer and its reference filter (`seeds/001_…` eqs. (20)–(29),
//! rebuilt in `spec/math.md` §2.7; Chen et al. 2000 with `p(x) = L·x₃`).
//!
//! For the third-order model `ẋ₃ = f̂(x) + ĝ(x)·u + D` (eq. 21):
//!
//! ```text
//! (25)  ż = −L·z − L·(L·x₃ + f̂ + ĝ·u),      D̂ = z + L·x₃      ⇒  D̂ = L/(s+L) · D
//! (26)  D_f = s/(τs+1)·x₃ − G_f(s)·(f̂ + ĝ·u),  G_f = 1/(τs+1)   ⇒  D_f = G_f · D
//!       ẽ_D = D_f − D̂   (the measurable proxy of e_D = D − D̂, spec §2.7 [A])
//! ```
//!
//! Both are stepped with explicit Euler at the sample period (spec §5: stable since
//! `L·T_s ≪ 2` and `T_s/τ ≪ 1`), always with the command that was really applied, after
//! saturation (anti-windup, spec §4.1 step 5). Pure: no I/O, no allocation.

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
    /// Time constant `τ` [s].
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
