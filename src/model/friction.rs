//! Friction models for the piston (docs/maths.md §1.8, §2.3, §5).
//!
//! P1 leaves its friction `F_f(ẏ)` to its ref. \[32\], which was not found, so both options
//! here are docs/maths.md's \[A\] proposals: a static Stribeck curve smoothed by `tanh`, and the
//! LuGre bristle model of Canudas-de-Wit et al. (1995). The viscous part `b·ẏ` is *not*
//! included here: it belongs to the nominal model ([`crate::model::EhaParams`]).

use serde::{Deserialize, Serialize};

/// Which friction law the simulated rig uses.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Friction {
    /// No friction beyond the viscous `b·ẏ`.
    None,
    /// Static: `F_f = [F_c + (F_s − F_c)·exp(−(ẏ/v_s)²)]·tanh(ẏ/v_t)` (docs/maths.md §1.8).
    Stribeck(StribeckParams),
    /// Dynamic: `ż = ẏ − σ₀|ẏ|z/g(ẏ)`, `F_f = σ₀z + σ₁ż` with the Stribeck `g` (docs/maths.md §1.8, §2.3).
    Lugre(LugreParams),
}

impl Default for Friction {
    fn default() -> Self {
        Friction::Lugre(LugreParams::default())
    }
}

/// Parameters of the static Stribeck curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StribeckParams {
    /// Coulomb level `F_c` \[N\]. docs/maths.md §1.8: 400.
    pub coulomb_n: f64,
    /// Breakaway (static) level `F_s ≥ F_c` \[N\]. docs/maths.md §1.8: 600.
    pub static_n: f64,
    /// Stribeck velocity `v_s` [m/s]. docs/maths.md §1.8: 0.01.
    pub stribeck_velocity_m_s: f64,
    /// Smoothing velocity of the `tanh` sign `v_t` [m/s]. docs/maths.md §1.8: 1e-3.
    pub tanh_velocity_m_s: f64,
}

impl Default for StribeckParams {
    fn default() -> Self {
        Self {
            coulomb_n: 400.0,
            static_n: 600.0,
            stribeck_velocity_m_s: 0.01,
            tanh_velocity_m_s: 1e-3,
        }
    }
}

impl StribeckParams {
    /// The friction force \[N\] at velocity `v` [m/s].
    #[inline]
    pub fn force_n(&self, v_m_s: f64) -> f64 {
        stribeck_level(
            self.coulomb_n,
            self.static_n,
            self.stribeck_velocity_m_s,
            v_m_s,
        ) * (v_m_s / self.tanh_velocity_m_s).tanh()
    }
}

/// Parameters of the LuGre model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LugreParams {
    /// Coulomb level `F_c` \[N\]. docs/maths.md §1.8: 400.
    pub coulomb_n: f64,
    /// Breakaway level `F_s ≥ F_c` \[N\]. docs/maths.md §1.8: 600.
    pub static_n: f64,
    /// Stribeck velocity `v_s` [m/s]. docs/maths.md §1.8: 0.01.
    pub stribeck_velocity_m_s: f64,
    /// Bristle stiffness `σ₀` [N/m]. docs/maths.md §1.8: 1e6.
    pub sigma0_n_per_m: f64,
    /// Bristle damping `σ₁` [N·s/m]. docs/maths.md §1.8: 2e4.
    pub sigma1_n_s_per_m: f64,
}

impl Default for LugreParams {
    fn default() -> Self {
        Self {
            coulomb_n: 400.0,
            static_n: 600.0,
            stribeck_velocity_m_s: 0.01,
            sigma0_n_per_m: 1e6,
            sigma1_n_s_per_m: 2e4,
        }
    }
}

impl LugreParams {
    /// The Stribeck curve `g(v) = F_c + (F_s − F_c)·exp(−(v/v_s)²)` \[N\].
    #[inline]
    pub fn g_n(&self, v_m_s: f64) -> f64 {
        stribeck_level(
            self.coulomb_n,
            self.static_n,
            self.stribeck_velocity_m_s,
            v_m_s,
        )
    }

    /// The bristle relaxation rate `a = σ₀|v|/g(v)` [1/s]; `ż = v − a·z`.
    #[inline]
    pub fn relaxation_rate_per_s(&self, v_m_s: f64) -> f64 {
        self.sigma0_n_per_m * v_m_s.abs() / self.g_n(v_m_s)
    }

    /// The bristle rate `ż` [m/s] and the friction force `F_f = σ₀z + σ₁ż` \[N\].
    #[inline]
    pub fn rate_and_force(&self, v_m_s: f64, z_m: f64) -> (f64, f64) {
        let z_dot = v_m_s - self.relaxation_rate_per_s(v_m_s) * z_m;
        (
            z_dot,
            self.sigma0_n_per_m * z_m + self.sigma1_n_s_per_m * z_dot,
        )
    }

    /// The steady-state deflection `z_ss = sign(v)·g(v)/σ₀` \[m\] at constant velocity.
    #[inline]
    pub fn steady_deflection_m(&self, v_m_s: f64) -> f64 {
        crate::math::sign(v_m_s) * self.g_n(v_m_s) / self.sigma0_n_per_m
    }
}

/// `F_c + (F_s − F_c)·exp(−(v/v_s)²)`. Beyond `(v/v_s)² = 60` the exponential term is below
/// `1e-26·(F_s − F_c)`, far under half an ulp of `F_c` for any sane `F_s/F_c`, so the sum is
/// `F_c` to the bit and the `exp` call is skipped (the plant spends most of its time there).
#[inline]
fn stribeck_level(fc: f64, fs: f64, vs: f64, v: f64) -> f64 {
    let r = v / vs;
    let r2 = r * r;
    if r2 > 60.0 {
        fc
    } else {
        fc + (fs - fc) * (-r2).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stribeck_levels() {
        let s = StribeckParams::default();
        assert!(s.force_n(0.0).abs() < 1e-12);
        // Just past the tanh layer: the Stribeck level times tanh(4).
        let want = (400.0 + 200.0 * (-0.16f64).exp()) * 4f64.tanh();
        assert!((s.force_n(0.004) - want).abs() < 1e-9);
        // Far beyond v_s the Coulomb level remains.
        assert!((s.force_n(0.2) - 400.0).abs() < 1e-6);
        assert_eq!(s.force_n(-0.2), -s.force_n(0.2));
    }

    #[test]
    fn lugre_steady_state_is_the_stribeck_curve() {
        let l = LugreParams::default();
        for &v in &[-0.3, -0.01, 0.002, 0.05] {
            let z = l.steady_deflection_m(v);
            let (z_dot, f) = l.rate_and_force(v, z);
            assert!(z_dot.abs() < 1e-12);
            assert!((f - crate::math::sign(v) * l.g_n(v)).abs() < 1e-6);
        }
    }
}
