//! The configuration of the offline observer comparison, `ehactl sim observers`
//! (`config/p1-paper.toml`, `config/p1-tuned.toml`).
//!
//! One simulated P1 rig, one excitation, three observers (`hsmo`, `ahsmo`, `aplus`) that
//! share the reading, the `ν` coefficients and the nominal model and differ in their gain laws.

use serde::{Deserialize, Serialize};

use super::params::bounds::*;
use super::params::check_transient;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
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
/// `±u_max_v` (docs/maths.md §1.8: the weak position loop keeps the spool bias from drifting the table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InputConfig {
    /// Constant part \[V\]. Default 0.
    pub offset_v: f64,
    /// The sines. Default: 2 V at 0.5 Hz and 0.5 V at 1.7 Hz (docs/maths.md §1.8).
    pub sines: Vec<Sine>,
    /// Gain of the drift loop on the measured position `k_p` \[V/m\]. Default 5.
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

/// What the three observers share (P1 §3, docs/maths.md §1.3, §1.9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverCommon {
    /// `differentiator` (reading A, default) or `model` (reading B).
    pub form: Form,
    /// Update order for the `model` form: `gauss_seidel` (default) or `euler`.
    pub stepping: Stepping,
    /// `euler` (P1 as written, default) or `taylor` (Livne & Levant 2014).
    pub discretisation: Discretisation,
    /// `ν` of the y channel. P1 eq. (12): \[3, 1.5, 1.1\].
    pub nu_y: [f64; 3],
    /// `ν` of the P_L channel. P1 eq. (12): \[1.5, 1.1\].
    pub nu_p_l: [f64; 2],
    /// `ν` of the v_e channel. P1 eq. (12): \[3, 1.5, 1.1\].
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
/// `M += T_s·rate` per sample, `_per_sample` means `M += rate` per sample (docs/maths.md §1.9).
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
    /// AHSMO rate `k` \[M-units/s\].
    #[serde(default)]
    pub rate_per_s: Option<f64>,
    /// AHSMO rate `k` \[M-units/sample\].
    #[serde(default)]
    pub rate_per_sample: Option<f64>,
    /// A+HSMO coefficient `k_a` \[M-units/(z-unit·s)\].
    #[serde(default)]
    pub k_a_per_s: Option<f64>,
    /// A+HSMO coefficient `k_a` \[M-units/(z-unit·sample)\].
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
        check_section(v, GAIN_PARAMS, self);
        if let Some(m_max) = self.m_max
            && m_max.is_finite()
        {
            v.check(
                "m_max",
                m_max >= self.m0,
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
            if value.is_none() {
                continue;
            }
            if law != self.law {
                v.check(
                    key,
                    false,
                    format!("does not apply to law = {:?}", self.law),
                );
                continue;
            }
            given += 1;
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

/// `[run]`'s keys (observer study).
pub const RUN_PARAMS: &[Param] = &[
    p(
        "duration_s",
        "s",
        Val("20.0"),
        RUN_TIME,
        "",
        false,
        "simulated time",
    ),
    p(
        "sample_period_s",
        "s",
        Val("0.001"),
        SAMPLE_PERIOD,
        "",
        false,
        "sample (control) period `T_s`",
    ),
    p(
        "transient_s",
        "s",
        Val("2.0"),
        TIME_SPAN,
        "< duration_s",
        false,
        "samples before this are left out of the \"after transient\" RMS",
    ),
    p(
        "seed",
        "",
        Val("1"),
        Any,
        "u64",
        false,
        "seed of the sensor noise; the same seed gives a bit-identical trace",
    ),
    p(
        "trace_every",
        "samples",
        Val("1"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "write every n-th sample to `trace.csv`",
    ),
];

/// `[input]`'s keys.
pub const INPUT_PARAMS: &[Param] = &[
    p(
        "offset_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "constant part",
    ),
    p(
        "sines",
        "",
        Opt("2 V @ 0.5 Hz, 0.5 V @ 1.7 Hz"),
        Any,
        "tables as below",
        false,
        "`[[input.sines]]`",
    ),
    p(
        "drift_gain_v_per_m",
        "V/m",
        Val("5.0"),
        Within(0.0, 1e6),
        "",
        false,
        "drift-loop gain `k_p` on the measured position",
    ),
    p(
        "drift_target_m",
        "m",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "position the drift loop holds",
    ),
    p(
        "u_max_v",
        "V",
        Val("10.0"),
        PositiveAtMost(1e3),
        "",
        false,
        "command limit",
    ),
];

/// `[[input.sines]]`' keys.
pub const SINE_PARAMS: &[Param] = &[
    p(
        "amplitude_v",
        "V",
        Req,
        Within(-1e3, 1e3),
        "",
        false,
        "amplitude",
    ),
    p(
        "frequency_hz",
        "Hz",
        Req,
        Within(0.0, 1e5),
        "",
        false,
        "frequency",
    ),
    p(
        "phase_rad",
        "rad",
        Val("0.0"),
        Within(-1e4, 1e4),
        "",
        false,
        "phase",
    ),
];

/// `[observer]`'s keys (observer study; `[observer.common]` in the closed loop).
pub const COMMON_PARAMS: &[Param] = &[
    p(
        "form",
        "",
        Val("\"differentiator\""),
        Any,
        "`differentiator`, `model`",
        false,
        "reading A (differentiators + eq. 13) or B (model injected), maths §1.3, §1.9",
    ),
    p(
        "stepping",
        "",
        Val("\"gauss_seidel\""),
        Any,
        "`gauss_seidel`, `euler`",
        false,
        "channel update order of reading B (maths §1.9)",
    ),
    p(
        "discretisation",
        "",
        Val("\"euler\""),
        Any,
        "`euler`, `taylor`",
        false,
        "P1's explicit Euler, or Livne–Levant (2014) Taylor terms",
    ),
    p(
        "nu_y",
        "",
        Val("[3.0, 1.5, 1.1]"),
        PositiveAtMost(1e6),
        "3 values",
        false,
        "`ν` of the y channel (P1 eq. 12)",
    ),
    p(
        "nu_p_l",
        "",
        Val("[1.5, 1.1]"),
        PositiveAtMost(1e6),
        "2 values",
        false,
        "`ν` of the P_L channel",
    ),
    p(
        "nu_v_e",
        "",
        Val("[3.0, 1.5, 1.1]"),
        PositiveAtMost(1e6),
        "3 values",
        false,
        "`ν` of the v_e channel",
    ),
    p(
        "divergence_y_m",
        "m",
        Val("0.05"),
        PositiveAtMost(1e3),
        "",
        true,
        "`|σ₀ − y|` beyond which the observer counts as diverged",
    ),
    p(
        "divergence_p_l_pa",
        "Pa",
        Val("5e6"),
        PositiveAtMost(1e12),
        "",
        true,
        "the same for P_L",
    ),
    p(
        "divergence_v_e_v",
        "V",
        Val("10.0"),
        PositiveAtMost(1e3),
        "",
        true,
        "the same for v_e",
    ),
];

/// `[observer.initial_error]`: `σ₀ = z₀ + error` at t = 0.
pub const INITIAL_ERROR_PARAMS: &[Param] = &[
    p(
        "y_m",
        "m",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "position channel",
    ),
    p(
        "p_l_pa",
        "Pa",
        Val("0.0"),
        Within(-1e12, 1e12),
        "",
        false,
        "load-pressure channel",
    ),
    p(
        "v_e_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "spool-signal channel",
    ),
];

/// One channel's gain law (`[variants.<name>.<channel>]`, `[observer.<channel>]`). `M` is in
/// the channel's unit (y m/s³, P_L Pa/s², v_e V/s³), `δ` in its measurement unit (m, Pa, V).
pub const GAIN_PARAMS: &[Param] = &[
    p(
        "law",
        "",
        Req,
        Any,
        "`fixed`, `constant_rate`, `error_proportional`",
        false,
        "HSMO; AHSMO (P1 eq. 14); A+HSMO (P1 eq. 15)",
    ),
    p("m0", "M", Req, PositiveAtMost(1e18), "", false, "`M(0)`"),
    p(
        "m_max",
        "M",
        Opt("m0 (fixed), 1e3·m0"),
        Within(-1e18, 1e18),
        "≥ m0",
        true,
        "upper bound on `M` (maths §1.4 [A])",
    ),
    p(
        "delta",
        "z",
        Val("0.0"),
        Within(0.0, 1e18),
        "",
        true,
        "threshold `δ` on `|e₀|` (P1 Table 3)",
    ),
    p(
        "rate_per_s",
        "M/s",
        Opt("— (constant_rate: this or the next)"),
        Within(0.0, 1e18),
        "",
        true,
        "AHSMO rate `k`, `M += T_s·k` per sample",
    ),
    p(
        "rate_per_sample",
        "M/sample",
        Opt("—"),
        Within(0.0, 1e18),
        "",
        true,
        "AHSMO rate `k`, `M += k` per sample",
    ),
    p(
        "k_a_per_s",
        "M/(z·s)",
        Opt("— (error_proportional: this or the next)"),
        Within(0.0, 1e18),
        "",
        true,
        "A+HSMO coefficient `k_a`",
    ),
    p(
        "k_a_per_sample",
        "M/(z·sample)",
        Opt("—"),
        Within(0.0, 1e18),
        "",
        true,
        "A+HSMO coefficient `k_a` per sample",
    ),
];

/// `[scoring]`'s keys (observer study).
pub const SCORING_PARAMS: &[Param] = &[p(
    "convergence_hold_s",
    "s",
    Val("0.2"),
    RUN_TIME,
    "",
    false,
    "a channel has converged at the first time its error stays within tolerance this long",
)];

/// `[scoring.convergence_tolerance]`'s keys.
pub const TOLERANCE_PARAMS: &[Param] = &[
    p(
        "y_m",
        "m",
        Val("3e-4"),
        PositiveAtMost(1e3),
        "",
        false,
        "position (P1's δ₁)",
    ),
    p(
        "p_l_pa",
        "Pa",
        Val("4e4"),
        PositiveAtMost(1e12),
        "",
        false,
        "load pressure",
    ),
    p(
        "v_e_v",
        "V",
        Val("0.1"),
        PositiveAtMost(1e3),
        "",
        false,
        "spool signal",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "observers.run",
        paths: &["run"],
        params: RUN_PARAMS,
        default: || to_value(&RunConfig::default()),
    },
    Section {
        id: "input",
        paths: &["input"],
        params: INPUT_PARAMS,
        default: || to_value(&InputConfig::default()),
    },
    Section {
        id: "input.sines",
        paths: &["input.sines"],
        params: SINE_PARAMS,
        default: || to_value(&InputConfig::default().sines[0]),
    },
    Section {
        id: "observer",
        paths: &["observer", "observer.common"],
        params: COMMON_PARAMS,
        default: || to_value(&ObserverCommon::default()),
    },
    Section {
        id: "observer.initial_error",
        paths: &["observer.initial_error", "observer.common.initial_error"],
        params: INITIAL_ERROR_PARAMS,
        default: || to_value(&InitialError::default()),
    },
    Section {
        id: "gain",
        paths: &["variants.*.*", "observer.y", "observer.p_l", "observer.v_e"],
        params: GAIN_PARAMS,
        default: || {
            to_value(&GainConfig {
                law: LawName::Fixed,
                m0: 1.0,
                m_max: None,
                delta: 0.0,
                rate_per_s: None,
                rate_per_sample: None,
                k_a_per_s: None,
                k_a_per_sample: None,
            })
        },
    },
    Section {
        id: "observers.scoring",
        paths: &["scoring"],
        params: SCORING_PARAMS,
        default: || to_value(&ScoringConfig::default()),
    },
    Section {
        id: "scoring.convergence_tolerance",
        paths: &["scoring.convergence_tolerance"],
        params: TOLERANCE_PARAMS,
        default: || to_value(&ConvergenceTolerance::default()),
    },
];

impl Validate for ObserverCommon {
    fn validate(&self, v: &mut Scoped<'_>) {
        check_section(v, COMMON_PARAMS, self);
        self.model.validate(&mut v.scope("model"));
        check_section(
            &mut v.scope("initial_error"),
            INITIAL_ERROR_PARAMS,
            &self.initial_error,
        );
    }
}

impl Validate for ObserverStudyConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        let r = &self.run;
        {
            let mut v = v.scope("run");
            check_section(&mut v, RUN_PARAMS, r);
            check_transient(r.duration_s, r.transient_s, &mut v);
        }
        {
            let mut v = v.scope("input");
            check_section(&mut v, INPUT_PARAMS, &self.input);
            for (i, s) in self.input.sines.iter().enumerate() {
                check_section(&mut v.scope(&format!("sines[{i}]")), SINE_PARAMS, s);
            }
        }
        validate_rig(&self.plant, r.sample_period_s, &mut v.scope("plant"));
        self.observer.validate(&mut v.scope("observer"));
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
            check_section(&mut v, SCORING_PARAMS, s);
            check_section(
                &mut v.scope("convergence_tolerance"),
                TOLERANCE_PARAMS,
                &s.convergence_tolerance,
            );
        }
    }
}
