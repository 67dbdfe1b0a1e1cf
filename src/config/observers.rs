//! The configuration of the offline observer comparison, `ehactl sim observers`
//! (issue 2; `config/p1-paper.toml`, `config/p1-tuned.toml`).
//!
//! One simulated P1 rig, one excitation, three observers (`hsmo`, `ahsmo`, `aplus`) that
//! share the reading, the `ν` coefficients and the nominal model and differ in their gain laws.

use serde::{Deserialize, Serialize};

use super::{Scoped, Validate, validate_rig};
use crate::model::eha::EhaParams;
use crate::model::p1::P1RigParams;
use crate::observer::{Discretisation, Form, GainLaw, GainSchedule, ObserverParams, Stepping};

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObserverStudyConfig {
    /// Duration, rates, seed.
    #[serde(default)]
    pub run: RunConfig,
    /// The valve command that excites the rig.
    #[serde(default)]
    pub input: InputConfig,
    /// The simulated rig (the "truth").
    #[serde(default)]
    pub plant: P1RigParams,
    /// What the three observers share.
    #[serde(default)]
    pub observer: ObserverCommon,
    /// The gain laws of the three observers.
    pub variants: Variants,
    /// How the comparison is scored.
    #[serde(default)]
    pub scoring: ScoringConfig,
}

/// Duration and rates of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Simulated time \[s\]. Default 20.
    pub duration_s: f64,
    /// Sample (control) period `T_s` \[s\]. Default 1e-3.
    pub sample_period_s: f64,
    /// Samples before this time are left out of the "after transient" RMS \[s\]. Default 2.
    pub transient_s: f64,
    /// Seed of the sensor noise. Default 1.
    pub seed: u64,
    /// Write every n-th sample to `trace.csv` (1 = all). Default 1.
    pub trace_every: u32,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            duration_s: 20.0,
            sample_period_s: 1e-3,
            transient_s: 2.0,
            seed: 1,
            trace_every: 1,
        }
    }
}

/// One sine of the excitation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sine {
    /// Amplitude \[V\].
    pub amplitude_v: f64,
    /// Frequency \[Hz\].
    pub frequency_hz: f64,
    /// Phase \[rad\]. Default 0.
    #[serde(default)]
    pub phase_rad: f64,
}

/// The excitation `u(t) = offset + Σ A·sin(2πft + φ) − k_p·(y_meas − y_target)`, clamped to
/// `±u_max_v` (spec §1.8: the weak position loop keeps the spool bias from drifting the table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Constant part \[V\]. Default 0.
    pub offset_v: f64,
    /// The sines. Default: 2 V at 0.5 Hz and 0.5 V at 1.7 Hz (spec §1.8).
    pub sines: Vec<Sine>,
    /// Gain of the drift loop on the measured position `k_p` [V/m]. Default 5.
    pub drift_gain_v_per_m: f64,
    /// Position the drift loop holds \[m\]. Default 0.
    pub drift_target_m: f64,
    /// Command limit \[V\]. Default 10.
    pub u_max_v: f64,
}

impl Default for InputConfig {
    fn default() -> Self {
        Self {
            offset_v: 0.0,
            sines: vec![
                Sine {
                    amplitude_v: 2.0,
                    frequency_hz: 0.5,
                    phase_rad: 0.0,
                },
                Sine {
                    amplitude_v: 0.5,
                    frequency_hz: 1.7,
                    phase_rad: 0.0,
                },
            ],
            drift_gain_v_per_m: 5.0,
            drift_target_m: 0.0,
            u_max_v: 10.0,
        }
    }
}

impl InputConfig {
    /// The command at time `t_s` given the measured position.
    pub fn command_v(&self, t_s: f64, y_meas_m: f64) -> f64 {
        let mut u = self.offset_v - self.drift_gain_v_per_m * (y_meas_m - self.drift_target_m);
        for s in &self.sines {
            u +=
                s.amplitude_v * (core::f64::consts::TAU * s.frequency_hz * t_s + s.phase_rad).sin();
        }
        u.clamp(-self.u_max_v, self.u_max_v)
    }
}

/// The initial error of the observers against the first measurement: `σ_0 = z_0 + error`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialError {
    /// \[m\]. Default 0.
    pub y_m: f64,
    /// \[Pa\]. Default 0.
    pub p_l_pa: f64,
    /// \[V\]. Default 0.
    pub v_e_v: f64,
}

/// What the three observers share (P1 §3, spec §1.3, §1.9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverCommon {
    /// `differentiator` (reading A, default) or `model` (reading B).
    pub form: Form,
    /// Update order for the `model` form: `gauss_seidel` (default) or `euler`.
    pub stepping: Stepping,
    /// `euler` (P1 as written, default) or `taylor` (Livne & Levant 2014).
    pub discretisation: Discretisation,
    /// `ν` of the y channel. P1 eq. (12): [3, 1.5, 1.1].
    pub nu_y: [f64; 3],
    /// `ν` of the P_L channel. P1 eq. (12): [1.5, 1.1].
    pub nu_p_l: [f64; 2],
    /// `ν` of the v_e channel. P1 eq. (12): [3, 1.5, 1.1].
    pub nu_v_e: [f64; 3],
    /// `|σ_0 − y|` beyond which the observer counts as diverged \[m\]. Default 0.05.
    pub divergence_y_m: f64,
    /// `|σ_0 − P_L|` beyond which the observer counts as diverged \[Pa\]. Default 5e6.
    pub divergence_p_l_pa: f64,
    /// `|σ_0 − v_e|` beyond which the observer counts as diverged \[V\]. Default 10.
    pub divergence_v_e_v: f64,
    /// The nominal model (P1 Table 1).
    pub model: EhaParams,
    /// The initial error on each channel.
    pub initial_error: InitialError,
}

impl Default for ObserverCommon {
    fn default() -> Self {
        Self {
            form: Form::Differentiator,
            stepping: Stepping::GaussSeidel,
            discretisation: Discretisation::Euler,
            nu_y: [3.0, 1.5, 1.1],
            nu_p_l: [1.5, 1.1],
            nu_v_e: [3.0, 1.5, 1.1],
            divergence_y_m: 0.05,
            divergence_p_l_pa: 5e6,
            divergence_v_e_v: 10.0,
            model: EhaParams::default(),
            initial_error: InitialError::default(),
        }
    }
}

impl ObserverCommon {
    /// The observer parameters with these gain laws at sample period `sample_period_s`.
    pub fn params(&self, gains: [GainSchedule; 3], sample_period_s: f64) -> ObserverParams {
        ObserverParams {
            nominal: self.model,
            form: self.form,
            stepping: self.stepping,
            discretisation: self.discretisation,
            nu_y: self.nu_y,
            nu_p_l: self.nu_p_l,
            nu_v_e: self.nu_v_e,
            gains,
            sample_period_s,
            divergence_limit: [
                self.divergence_y_m,
                self.divergence_p_l_pa,
                self.divergence_v_e_v,
            ],
        }
    }
}

/// The gain-law names of the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawName {
    /// HSMO.
    Fixed,
    /// AHSMO, P1 eq. (14).
    ConstantRate,
    /// A+HSMO, P1 eq. (15).
    ErrorProportional,
}

/// One channel's gain law. The rate's time unit is in its key: `_per_s` means
/// `M += T_s·rate` per sample, `_per_sample` means `M += rate` per sample (spec §1.9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainConfig {
    /// `fixed`, `constant_rate` or `error_proportional`.
    pub law: LawName,
    /// `M(0)` in the channel's unit (y: m/s³, P_L: Pa/s², v_e: V/s³). > 0.
    pub m0: f64,
    /// Upper bound on `M`, ≥ `m0`. Default `m0` for `fixed`, `1e3·m0` otherwise.
    #[serde(default)]
    pub m_max: Option<f64>,
    /// Threshold `δ` on `|e_0|` in the channel's measurement unit (m, Pa, V). ≥ 0. Default 0.
    #[serde(default)]
    pub delta: f64,
    /// AHSMO rate `k` [M-units/s].
    #[serde(default)]
    pub rate_per_s: Option<f64>,
    /// AHSMO rate `k` [M-units/sample].
    #[serde(default)]
    pub rate_per_sample: Option<f64>,
    /// A+HSMO coefficient `k_a` [M-units/(z-unit·s)].
    #[serde(default)]
    pub k_a_per_s: Option<f64>,
    /// A+HSMO coefficient `k_a` [M-units/(z-unit·sample)].
    #[serde(default)]
    pub k_a_per_sample: Option<f64>,
}

impl GainConfig {
    /// The schedule this config means at sample period `sample_period_s`.
    pub fn schedule(&self, sample_period_s: f64) -> GainSchedule {
        let per_s =
            |s: Option<f64>, n: Option<f64>| s.or(n.map(|x| x / sample_period_s)).unwrap_or(0.0);
        let law = match self.law {
            LawName::Fixed => GainLaw::Fixed,
            LawName::ConstantRate => GainLaw::ConstantRate {
                rate_per_s: per_s(self.rate_per_s, self.rate_per_sample),
            },
            LawName::ErrorProportional => GainLaw::ErrorProportional {
                k_a_per_s: per_s(self.k_a_per_s, self.k_a_per_sample),
            },
        };
        let m_max = self.m_max.unwrap_or(match self.law {
            LawName::Fixed => self.m0,
            _ => 1e3 * self.m0,
        });
        GainSchedule {
            law,
            m0: self.m0,
            m_max,
            delta: self.delta,
        }
    }
}

impl Validate for GainConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        v.positive("m0", self.m0);
        v.non_negative("delta", self.delta);
        if let Some(m_max) = self.m_max {
            v.check(
                "m_max",
                m_max.is_finite() && m_max >= self.m0,
                format!("must be >= m0 = {} (got {m_max})", self.m0),
            );
        }
        let rates = [
            ("rate_per_s", self.rate_per_s, LawName::ConstantRate),
            (
                "rate_per_sample",
                self.rate_per_sample,
                LawName::ConstantRate,
            ),
            ("k_a_per_s", self.k_a_per_s, LawName::ErrorProportional),
            (
                "k_a_per_sample",
                self.k_a_per_sample,
                LawName::ErrorProportional,
            ),
        ];
        let mut given = 0;
        for (key, value, law) in rates {
            let Some(x) = value else { continue };
            if law != self.law {
                v.check(
                    key,
                    false,
                    format!("does not apply to law = {:?}", self.law),
                );
                continue;
            }
            given += 1;
            v.non_negative(key, x);
        }
        let wanted = match self.law {
            LawName::Fixed => None,
            LawName::ConstantRate => Some("rate_per_s or rate_per_sample"),
            LawName::ErrorProportional => Some("k_a_per_s or k_a_per_sample"),
        };
        if let Some(w) = wanted {
            v.check(
                "law",
                given == 1,
                format!("needs exactly one of {w} (got {given})"),
            );
        }
    }
}

/// The three channels' gain laws of one observer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    /// Channel {1}, piston position.
    pub y: GainConfig,
    /// Channel {2}, load pressure.
    pub p_l: GainConfig,
    /// Channel {3}, spool signal.
    pub v_e: GainConfig,
}

/// The three observers of the comparison.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variants {
    /// Manually tuned gains (P1 Table 2).
    pub hsmo: VariantConfig,
    /// Constant-rate adaptation (P1 eq. 14).
    pub ahsmo: VariantConfig,
    /// Error-proportional adaptation (P1 eq. 15).
    pub aplus: VariantConfig,
}

impl Variants {
    /// `(name, config)` in summary order.
    pub fn iter(&self) -> [(&'static str, &VariantConfig); 3] {
        [
            ("hsmo", &self.hsmo),
            ("ahsmo", &self.ahsmo),
            ("aplus", &self.aplus),
        ]
    }
}

/// Tolerances of the convergence time (per channel, against the true state).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConvergenceTolerance {
    /// \[m\]. Default 3e-4 (P1's δ₁).
    pub y_m: f64,
    /// \[Pa\]. Default 4e4.
    pub p_l_pa: f64,
    /// \[V\]. Default 0.1.
    pub v_e_v: f64,
}

impl Default for ConvergenceTolerance {
    fn default() -> Self {
        Self {
            y_m: 3e-4,
            p_l_pa: 4e4,
            v_e_v: 0.1,
        }
    }
}

/// How the comparison is scored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScoringConfig {
    /// A channel has converged at the first time its error stays within tolerance this long \[s\].
    /// Default 0.2.
    pub convergence_hold_s: f64,
    /// The tolerances.
    pub convergence_tolerance: ConvergenceTolerance,
}

impl Default for ScoringConfig {
    fn default() -> Self {
        Self {
            convergence_hold_s: 0.2,
            convergence_tolerance: ConvergenceTolerance::default(),
        }
    }
}

impl ObserverStudyConfig {
    /// The observer parameters of one variant.
    pub fn observer_params(&self, variant: &VariantConfig) -> ObserverParams {
        let ts = self.run.sample_period_s;
        self.observer.params(
            [
                variant.y.schedule(ts),
                variant.p_l.schedule(ts),
                variant.v_e.schedule(ts),
            ],
            ts,
        )
    }
}

impl Validate for ObserverStudyConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        let r = &self.run;
        {
            let mut v = v.scope("run");
            v.positive("duration_s", r.duration_s);
            v.positive("sample_period_s", r.sample_period_s);
            v.check(
                "transient_s",
                r.transient_s >= 0.0 && r.transient_s < r.duration_s,
                format!(
                    "must be in [0, duration_s = {}) (got {})",
                    r.duration_s, r.transient_s
                ),
            );
            v.check("trace_every", r.trace_every >= 1, "must be >= 1");
        }
        {
            let mut v = v.scope("input");
            v.finite("offset_v", self.input.offset_v);
            v.non_negative("drift_gain_v_per_m", self.input.drift_gain_v_per_m);
            v.finite("drift_target_m", self.input.drift_target_m);
            v.positive("u_max_v", self.input.u_max_v);
            for (i, s) in self.input.sines.iter().enumerate() {
                let mut v = v.scope(&format!("sines[{i}]"));
                v.finite("amplitude_v", s.amplitude_v);
                v.non_negative("frequency_hz", s.frequency_hz);
                v.finite("phase_rad", s.phase_rad);
            }
        }
        validate_rig(&self.plant, r.sample_period_s, &mut v.scope("plant"));
        {
            let c = &self.observer;
            let mut v = v.scope("observer");
            for (key, nu) in [
                ("nu_y", &c.nu_y[..]),
                ("nu_p_l", &c.nu_p_l[..]),
                ("nu_v_e", &c.nu_v_e[..]),
            ] {
                for (i, x) in nu.iter().enumerate() {
                    v.positive(&format!("{key}[{i}]"), *x);
                }
            }
            v.positive("divergence_y_m", c.divergence_y_m);
            v.positive("divergence_p_l_pa", c.divergence_p_l_pa);
            v.positive("divergence_v_e_v", c.divergence_v_e_v);
            c.model.validate(&mut v.scope("model"));
            v.finite("initial_error.y_m", c.initial_error.y_m);
            v.finite("initial_error.p_l_pa", c.initial_error.p_l_pa);
            v.finite("initial_error.v_e_v", c.initial_error.v_e_v);
        }
        for (name, variant) in self.variants.iter() {
            let mut v = v.scope("variants");
            let mut v = v.scope(name);
            variant.y.validate(&mut v.scope("y"));
            variant.p_l.validate(&mut v.scope("p_l"));
            variant.v_e.validate(&mut v.scope("v_e"));
        }
        {
            let s = &self.scoring;
            let mut v = v.scope("scoring");
            v.positive("convergence_hold_s", s.convergence_hold_s);
            v.positive("convergence_tolerance.y_m", s.convergence_tolerance.y_m);
            v.positive(
                "convergence_tolerance.p_l_pa",
                s.convergence_tolerance.p_l_pa,
            );
            v.positive("convergence_tolerance.v_e_v", s.convergence_tolerance.v_e_v);
        }
    }
}
