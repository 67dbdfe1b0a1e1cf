//! The HSMO gain laws (P1 §3, eqs. 14–15; docs/maths.md §1.4, §1.7).
//!
//! * `Fixed`: the manually tuned HSMO, `Ṁ = 0`.
//! * `ConstantRate` (AHSMO, P1 eq. 14): `Ṁ = k` while `|e_0| > δ`, else 0.
//! * `ErrorProportional` (A+HSMO, P1 eq. 15): `Ṁ = k_a·|e_0|` while `|e_0| > δ`, else 0.
//!
//! Discrete form (docs/maths.md §1.4): `M_{k+1} = min(M_k + T_s·Ṁ, M_max)`. Gains only grow; the cap
//! `M_max` is docs/maths.md's \[A\] addition (without it A+HSMO's positive feedback reached 1e224
//! and then NaN, docs/maths.md §1.9). Rates are always per second here; the config layer converts a
//! per-sample rate by dividing by `T_s`.

use serde::Serialize;

/// How a channel's gain `M` evolves.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "law", rename_all = "snake_case")]
pub enum GainLaw {
    /// `Ṁ = 0` (HSMO with manually tuned gains).
    Fixed,
    /// `Ṁ = k·1[|e_0| > δ]`, `k` in units of M per second (AHSMO, P1 eq. 14).
    ConstantRate {
        /// `k` [M-units/s].
        rate_per_s: f64,
    },
    /// `Ṁ = k_a·|e_0|·1[|e_0| > δ]`, `k_a` in M-units per (z-unit·s) (A+HSMO, P1 eq. 15).
    ErrorProportional {
        /// `k_a` [M-units/(z-unit·s)].
        k_a_per_s: f64,
    },
}

/// A gain law with its threshold, initial value and cap.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GainSchedule {
    /// The law.
    pub law: GainLaw,
    /// `M(0)` (> 0).
    pub m0: f64,
    /// The upper bound `M_max ≥ M(0)`.
    pub m_max: f64,
    /// The dead band `δ ≥ 0` on `|e_0|`, in the channel's measurement unit (P1 Table 3).
    pub delta: f64,
}

impl GainSchedule {
    /// A fixed gain `m`.
    pub fn fixed(m: f64) -> Self {
        Self {
            law: GainLaw::Fixed,
            m0: m,
            m_max: m,
            delta: 0.0,
        }
    }

    /// `Ṁ` for the output-tracking error `e_0` (P1 eqs. 14–15).
    #[inline]
    pub fn rate(&self, e0: f64) -> f64 {
        let a = e0.abs();
        // Written so that a NaN error gives no growth.
        if a.is_nan() || a <= self.delta {
            return 0.0;
        }
        match self.law {
            GainLaw::Fixed => 0.0,
            GainLaw::ConstantRate { rate_per_s } => rate_per_s,
            GainLaw::ErrorProportional { k_a_per_s } => k_a_per_s * a,
        }
    }
}

/// A channel's running gain `M`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveGain {
    /// The current gain.
    pub m: f64,
    schedule: GainSchedule,
}

impl AdaptiveGain {
    /// A gain at `schedule.m0`.
    pub fn new(schedule: GainSchedule) -> Self {
        Self {
            m: schedule.m0,
            schedule,
        }
    }

    /// The schedule.
    pub fn schedule(&self) -> &GainSchedule {
        &self.schedule
    }

    /// A new schedule while running (docs/parameters.md): `M` is kept, capped at the new
    /// `M_max`; `M(0)` is what a re-arm restarts from. Real-time path.
    #[inline]
    pub fn set_schedule(&mut self, schedule: GainSchedule) {
        self.schedule = schedule;
        self.m = self.m.min(schedule.m_max);
    }

    /// Back to `M(0)`.
    pub fn reset(&mut self) {
        self.m = self.schedule.m0;
    }

    /// `M ← min(M + dt·Ṁ(e_0), M_max)` (docs/maths.md §1.4 discrete form). A non-finite `e_0` leaves `M`.
    #[inline]
    pub fn update(&mut self, e0: f64, dt: f64) {
        let m = self.m + dt * self.schedule.rate(e0);
        if m.is_finite() {
            self.m = m.min(self.schedule.m_max);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn sched(law: GainLaw) -> GainSchedule {
        GainSchedule {
            law,
            m0: 10.0,
            m_max: 20.0,
            delta: 0.5,
        }
    }

    #[test]
    fn no_growth_inside_the_threshold() {
        for law in [
            GainLaw::Fixed,
            GainLaw::ConstantRate { rate_per_s: 100.0 },
            GainLaw::ErrorProportional { k_a_per_s: 100.0 },
        ] {
            let mut g = AdaptiveGain::new(sched(law));
            for &e in &[0.0, 0.1, -0.3, 0.5, -0.5] {
                g.update(e, DT);
            }
            assert_eq!(g.m, 10.0, "{law:?}");
        }
    }

    #[test]
    fn a_plus_rate_is_proportional_to_the_error() {
        let law = GainLaw::ErrorProportional { k_a_per_s: 100.0 };
        for &e in &[0.6, 1.0, -2.0, 3.5] {
            let mut g = AdaptiveGain::new(sched(law));
            g.update(e, DT);
            let dm = g.m - 10.0;
            assert!(
                (dm - DT * 100.0 * f64::abs(e)).abs() < 1e-12,
                "e={e}: ΔM={dm}"
            );
        }
    }

    #[test]
    fn ahsmo_rate_is_constant() {
        let law = GainLaw::ConstantRate { rate_per_s: 100.0 };
        for &e in &[0.6, -5.0, 1e6] {
            let mut g = AdaptiveGain::new(sched(law));
            g.update(e, DT);
            assert!((g.m - 10.1).abs() < 1e-12);
        }
    }

    #[test]
    fn the_cap_is_respected() {
        let mut g = AdaptiveGain::new(sched(GainLaw::ErrorProportional { k_a_per_s: 1e9 }));
        for _ in 0..100 {
            g.update(1e3, DT);
            assert!(g.m <= 20.0);
        }
        assert_eq!(g.m, 20.0);
        g.update(f64::NAN, DT);
        assert_eq!(g.m, 20.0);
        g.reset();
        assert_eq!(g.m, 10.0);
    }
}
