//! The configuration of `ehactl sim manipulator` (`config/p3-two-link.toml`,
//! `config/p3-single-link.toml`): P3's arms, their payloads, the ANDO and the controllers,
//! and the cases to run on them.
//!
//! Per-joint values are arrays with one entry per joint (2 for the two-link arm, 1 for the
//! single link); the validation checks their lengths against the plant.

use serde::{Deserialize, Serialize};

use super::models::check_substep;
use super::params::bounds::*;
use super::params::check_transient;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use super::{Scoped, Validate};
use crate::control::obsmc::ArmLaw;
use crate::model::manipulator::{SingleLink, TwoLink};
use crate::observer::ando::{AndoParams, SingularGuard};

/// Which arm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ArmConfig {
    /// P3 eqs. (38)–(42), docs/maths.md §3.6.
    TwoLink(TwoLink),
    /// P3 eq. (43), docs/maths.md §3.7.
    SingleLink(SingleLink),
}

impl ArmConfig {
    /// The number of joints.
    pub fn joints(&self) -> usize {
        match self {
            ArmConfig::TwoLink(_) => 2,
            ArmConfig::SingleLink(_) => 1,
        }
    }

    /// `two_link` or `single_link`.
    pub fn name(&self) -> &'static str {
        match self {
            ArmConfig::TwoLink(_) => "two_link",
            ArmConfig::SingleLink(_) => "single_link",
        }
    }
}

/// Duration and rates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmRun {
    /// Simulated time \[s\]. Default 30 (P3: T = 30 s).
    pub duration_s: f64,
    /// Control and observer period \[s\]. Default 1e-3.
    pub sample_period_s: f64,
    /// RK4 sub-step of the plant \[s\]; divides the sample period. Default 1e-4.
    pub substep_s: f64,
    /// Tracking figures after the transient start here \[s\]. Default 2.
    pub transient_s: f64,
    /// Write every n-th sample to `trace.csv`. Default 10.
    pub trace_every: u32,
}

impl Default for ArmRun {
    fn default() -> Self {
        Self {
            duration_s: 30.0,
            sample_period_s: 1e-3,
            substep_s: 1e-4,
            transient_s: 2.0,
            trace_every: 10,
        }
    }
}

/// One abrupt change of the true payload: from `start_s` on, `Δ = delta_kg`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadStep {
    /// When the payload takes this value \[s\].
    pub start_s: f64,
    /// The payload per joint \[kg\]: `[Δm₁, Δm₂]` (two-link) or `[Δ_m]` (single link).
    pub delta_kg: Vec<f64>,
}

/// `θ_d,i(t) = offset_rad[i] + amplitude_rad[i]·sin(omega_rad_s[i]·t)` (P3: `r = sin 2t`,
/// `r₁ = sin t`, `r₂ = sin 2t`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineReference {
    /// Amplitude per joint \[rad\].
    pub amplitude_rad: Vec<f64>,
    /// Angular frequency per joint \[rad/s\].
    pub omega_rad_s: Vec<f64>,
    /// Offset per joint \[rad\]. Default 0.
    #[serde(default)]
    pub offset_rad: Vec<f64>,
}

impl SineReference {
    /// `(θ_d, θ̇_d, θ̈_d)` of joint `i` at `t`.
    pub fn at(&self, i: usize, t: f64) -> (f64, f64, f64) {
        let (a, w) = (self.amplitude_rad[i], self.omega_rad_s[i]);
        let o = self.offset_rad.get(i).copied().unwrap_or(0.0);
        let (s, c) = (w * t).sin_cos();
        (o + a * s, a * w * c, -a * w * w * s)
    }
}

/// The state at t = 0 relative to the reference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmInitial {
    /// `θ(0) − θ_d(0)` per joint \[rad\]. Default 0.
    pub error_rad: Vec<f64>,
    /// `θ̇(0) − θ̇_d(0)` per joint \[rad/s\]. Default 0.
    pub error_rate_rad_s: Vec<f64>,
}

/// The switching function of eqs. (6) and (33).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchKind {
    /// `sign` as the equations are written.
    Sign,
    /// `x/(|x| + ε)`, as P3 runs its experiments.
    Smooth,
}

/// The controllers (P3 eqs. 2, 6, 33).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmControllerConfig {
    /// `bsmc` (eq. 6) or `obsmc` (eq. 33).
    pub law: ArmLaw,
    /// `Λ` per joint \[1/s\] (eq. 2). docs/maths.md §3.6 \[A\]: 10.
    pub lambda_per_s: Vec<f64>,
    /// OBSMC switching gain `γ` \[kg\] (P3: 0.35).
    pub gamma_kg: f64,
    /// BSMC switching gain `ρ₀` \[N·m\] (P3: 8).
    pub rho0_nm: f64,
    /// `sign` or `smooth`.
    pub switching: SwitchKind,
    /// `ε` of BSMC's `s/(|s| + ε)`, on `s` \[rad/s\].
    pub epsilon_s_rad_s: f64,
    /// `ε` of OBSMC's `Js/(|Js| + ε)`, on `Js` \[N·m·rad/(kg·s)\].
    pub epsilon_js_nm_rad_per_kg_s: f64,
}

/// One case: the base configuration with some choices changed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmCase {
    /// The case's name in the summary (`cases.<name>`) and the trace's column prefix.
    pub name: String,
    /// Override of `controller.law`.
    #[serde(default)]
    pub law: Option<ArmLaw>,
    /// Override of `[reference]`.
    #[serde(default)]
    pub reference: Option<SineReference>,
    /// Override of `observer.guard`.
    #[serde(default)]
    pub guard: Option<SingularGuard>,
}

/// P3 Fig. 10: the estimation error of a lumped acceleration disturbance `d = A·sin(ωt)`
/// (eq. 44) against its frequency, for Chen's NDO (eq. 45, gain `L`) and the ANDO
/// (`Jᵀ = M(θ)`, so `Δ = d`, gain law of `[observer]`), both on the same motion: the arm
/// tracks `[reference]` with no payload under `τ = Φ − M·d̂_NDO` (eq. 33 in the lumped form,
/// `γ = 0`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrequencyStudy {
    /// The disturbance frequencies \[rad/s\]. P3: 0.2, 0.6, 1, 2.
    pub omegas_rad_s: Vec<f64>,
    /// `A` \[rad/s²\]. P3: 1.
    pub amplitude_rad_s2: f64,
    /// Chen's NDO gain `L` \[1/s\]. docs/maths.md §3.7 \[A\]: η.
    pub ndo_gain_per_s: f64,
    /// Simulated time per frequency \[s\].
    pub duration_s: f64,
    /// The steady-state figures start here \[s\].
    pub steady_from_s: f64,
}

impl Default for FrequencyStudy {
    fn default() -> Self {
        Self {
            omegas_rad_s: vec![0.2, 0.6, 1.0, 2.0],
            amplitude_rad_s2: 1.0,
            ndo_gain_per_s: 6.0,
            duration_s: 60.0,
            steady_from_s: 20.0,
        }
    }
}

/// How the estimates are scored.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmScoring {
    /// An estimate has settled once it stays within this fraction of the true payload. 0.05.
    pub settle_band: f64,
}

impl Default for ArmScoring {
    fn default() -> Self {
        Self { settle_band: 0.05 }
    }
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManipulatorConfig {
    /// Duration and rates.
    #[serde(default)]
    pub run: ArmRun,
    /// The arm (its nominal model, which the observer and controller also use).
    pub plant: ArmConfig,
    /// The true payload's abrupt changes, in time order; none = no payload.
    #[serde(default)]
    pub payload: Vec<PayloadStep>,
    /// The reference.
    pub reference: SineReference,
    /// The state at t = 0.
    #[serde(default)]
    pub initial: ArmInitial,
    /// The ANDO (eqs. 8, 22).
    pub observer: AndoParams,
    /// The controller.
    pub controller: ArmControllerConfig,
    /// The cases; none means one case `default` as configured.
    #[serde(default)]
    pub cases: Vec<ArmCase>,
    /// P3 Fig. 10's frequency study (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency: Option<FrequencyStudy>,
    /// Scoring.
    #[serde(default)]
    pub scoring: ArmScoring,
}

impl ManipulatorConfig {
    /// The cases to run (at least one).
    pub fn cases(&self) -> Vec<ArmCase> {
        if self.cases.is_empty() {
            vec![ArmCase {
                name: "default".into(),
                law: None,
                reference: None,
                guard: None,
            }]
        } else {
            self.cases.clone()
        }
    }

    /// The true payload at `t` (zero before the first step).
    pub fn payload_at(&self, joint: usize, t: f64) -> f64 {
        self.payload
            .iter()
            .rev()
            .find(|p| t >= p.start_s)
            .map_or(0.0, |p| p.delta_kg[joint])
    }
}

/// `[run]`'s keys (manipulator).
pub const RUN_PARAMS: &[Param] = &[
    p(
        "duration_s",
        "s",
        Val("30.0"),
        RUN_TIME,
        "",
        false,
        "simulated time per case (P3: T = 30 s)",
    ),
    p(
        "sample_period_s",
        "s",
        Val("0.001"),
        SAMPLE_PERIOD,
        "",
        false,
        "control and observer period",
    ),
    p(
        "substep_s",
        "s",
        Val("1e-4"),
        SUBSTEP,
        "divides `sample_period_s`",
        false,
        "RK4 sub-step of the arm",
    ),
    p(
        "transient_s",
        "s",
        Val("2.0"),
        TIME_SPAN,
        "< duration_s",
        false,
        "the \"after transient\" figures start here",
    ),
    p(
        "trace_every",
        "samples",
        Val("10"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "write every n-th sample to `trace.csv` and `frequency.csv`",
    ),
];

/// `kind = "two_link"`: P3 eqs. (38)–(42), point masses at the link ends.
pub const TWO_LINK_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`two_link`",
        false,
        "the two-link arm; the payload `[Δm₁, Δm₂]` is added to the masses",
    ),
    p(
        "r1_m",
        "m",
        Val("0.4"),
        PositiveAtMost(1e3),
        "",
        false,
        "length of link 1",
    ),
    p(
        "r2_m",
        "m",
        Val("0.3"),
        PositiveAtMost(1e3),
        "",
        false,
        "length of link 2",
    ),
    p(
        "m1_kg",
        "kg",
        Val("2.2"),
        PositiveAtMost(1e6),
        "",
        false,
        "nominal end mass 1",
    ),
    p(
        "m2_kg",
        "kg",
        Val("1.6"),
        PositiveAtMost(1e6),
        "",
        false,
        "nominal end mass 2",
    ),
    p(
        "g_m_s2",
        "m/s²",
        Val("9.81"),
        Within(0.0, 1e9),
        "",
        false,
        "gravity",
    ),
];

/// `kind = "single_link"`: P3 eq. (43).
pub const SINGLE_LINK_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`single_link`",
        false,
        "`Mθ̈ + mgL cos θ = τ + Δ_m gL sin θ`, `M = (m_link/3 + m_load)L²`, `m = m_link/2 + m_load`",
    ),
    p(
        "length_m",
        "m",
        Val("0.186"),
        PositiveAtMost(1e3),
        "",
        false,
        "arm length `L`",
    ),
    p(
        "link_mass_kg",
        "kg",
        Val("0.225"),
        Within(0.0, 1e6),
        "",
        false,
        "link mass",
    ),
    p(
        "load_mass_kg",
        "kg",
        Val("0.298"),
        Within(0.0, 1e6),
        "link + load > 0",
        false,
        "load mass at the end",
    ),
    p(
        "g_m_s2",
        "m/s²",
        Val("9.8"),
        Within(0.0, 1e9),
        "",
        false,
        "gravity",
    ),
];

/// `[[payload]]`' keys.
pub const PAYLOAD_PARAMS: &[Param] = &[
    p(
        "start_s",
        "s",
        Req,
        TIME_SPAN,
        "increasing",
        false,
        "from then on the payload is this",
    ),
    p(
        "delta_kg",
        "kg",
        Req,
        Within(-1e6, 1e6),
        "per joint; two-link `m + Δm` > 0",
        false,
        "the payload per joint",
    ),
];

/// `[reference]`'s keys (manipulator; also `reference` of a case).
pub const REFERENCE_PARAMS: &[Param] = &[
    p(
        "amplitude_rad",
        "rad",
        Req,
        Within(-1e4, 1e4),
        "per joint",
        true,
        "amplitude",
    ),
    p(
        "omega_rad_s",
        "rad/s",
        Req,
        Within(-1e6, 1e6),
        "per joint",
        true,
        "angular frequency",
    ),
    p(
        "offset_rad",
        "rad",
        Opt("zeros"),
        Within(-1e4, 1e4),
        "per joint",
        true,
        "offset",
    ),
];

/// `[initial]`'s keys.
pub const INITIAL_PARAMS: &[Param] = &[
    p(
        "error_rad",
        "rad",
        Opt("zeros"),
        Within(-1e4, 1e4),
        "per joint",
        false,
        "`θ(0) − θ_d(0)`",
    ),
    p(
        "error_rate_rad_s",
        "rad/s",
        Opt("zeros"),
        Within(-1e6, 1e6),
        "per joint",
        false,
        "`θ̇(0) − θ̇_d(0)`",
    ),
];

/// `[observer]`'s keys: the ANDO (P3 eqs. 8, 22).
pub const OBSERVER_PARAMS: &[Param] = &[
    p(
        "eta_per_s",
        "1/s",
        Req,
        PositiveAtMost(1e7),
        "η·T_s < 1",
        true,
        "`η`: `l·Jᵀ → ηI` (P3: 10 two-link, 6 single)",
    ),
    p(
        "mu_per_s",
        "1/s",
        Req,
        PositiveAtMost(1e7),
        "μ·T_s < 1",
        true,
        "`μ`: `‖lJᵀ − ηI‖` decays as `e^{−μt}` (P3: 5, 2)",
    ),
];

/// `[observer.guard]`'s keys: where `Jᵀ` is singular.
pub const GUARD_PARAMS: &[Param] = &[
    p(
        "damping",
        "",
        Val("0.01"),
        Within(0.0, 1e6),
        "",
        false,
        "`ρ` of the damped inverse `J(JᵀJ + ρ²I)⁻¹` in (22), in `Jᵀ`'s unit; 0 = plain inverse",
    ),
    p(
        "det_min",
        "",
        Val("0.1"),
        Within(0.0, 1e6),
        "",
        true,
        "the gain is frozen while `|det Jᵀ|` is below this (unit of `det Jᵀ`); 0 = never",
    ),
    p(
        "reseed_on_exit",
        "",
        Val("true"),
        Any,
        "",
        false,
        "on leaving the frozen window restart `l = η(Jᵀ)⁻¹`, `Δ̂` kept continuous",
    ),
];

/// `[controller]`'s keys: BSMC (P3 eq. 6) and OBSMC (eq. 33).
pub const CONTROLLER_PARAMS: &[Param] = &[
    p(
        "law",
        "",
        Req,
        Any,
        "`bsmc`, `obsmc`",
        false,
        "`τ = Φ − ρ₀ sw(s)` or `τ = Φ − Jᵀ(Δ̂ + γ sw(Js))`",
    ),
    p(
        "lambda_per_s",
        "1/s",
        Req,
        PositiveAtMost(1e7),
        "per joint",
        true,
        "`Λ` of `s = ė + Λe`",
    ),
    p(
        "gamma_kg",
        "kg",
        Req,
        Within(0.0, 1e6),
        "",
        true,
        "OBSMC switching gain `γ` (P3: 0.35)",
    ),
    p(
        "rho0_nm",
        "N·m",
        Req,
        Within(0.0, 1e9),
        "",
        true,
        "BSMC switching gain `ρ₀` (P3: 8)",
    ),
    p(
        "switching",
        "",
        Req,
        Any,
        "`sign`, `smooth`",
        false,
        "`sw = sign`, or `x/(|x| + ε)` as P3's experiments",
    ),
    p(
        "epsilon_s_rad_s",
        "rad/s",
        Req,
        PositiveAtMost(1e6),
        "",
        true,
        "BSMC's `ε`, on `s`",
    ),
    p(
        "epsilon_js_nm_rad_per_kg_s",
        "N·m·rad/(kg·s)",
        Req,
        PositiveAtMost(1e9),
        "",
        true,
        "OBSMC's `ε`, on `Js`",
    ),
];

/// `[[cases]]`' keys.
pub const CASE_PARAMS: &[Param] = &[
    p(
        "name",
        "",
        Req,
        Any,
        "unique; letters, digits, `_`, `-`",
        false,
        "the key in `summary.json` and the prefix of the trace columns",
    ),
    p(
        "law",
        "",
        Opt("`controller.law`"),
        Any,
        "",
        false,
        "override",
    ),
    p(
        "reference",
        "",
        Opt("`[reference]`"),
        Any,
        "a table as `[reference]`",
        false,
        "override",
    ),
    p(
        "guard",
        "",
        Opt("`[observer.guard]`"),
        Any,
        "a table as `[observer.guard]`",
        false,
        "override",
    ),
];

/// `[frequency]`'s keys: P3 Fig. 10 (optional).
pub const FREQUENCY_PARAMS: &[Param] = &[
    p(
        "omegas_rad_s",
        "rad/s",
        Val("[0.2, 0.6, 1.0, 2.0]"),
        PositiveAtMost(1e6),
        "at least one",
        false,
        "disturbance frequencies",
    ),
    p(
        "amplitude_rad_s2",
        "rad/s²",
        Val("1.0"),
        PositiveAtMost(1e9),
        "",
        false,
        "`A`",
    ),
    p(
        "ndo_gain_per_s",
        "1/s",
        Val("6.0"),
        PositiveAtMost(1e7),
        "L·T_s < 1",
        false,
        "Chen's NDO gain `L`",
    ),
    p(
        "duration_s",
        "s",
        Val("60.0"),
        RUN_TIME,
        "",
        false,
        "simulated time per frequency",
    ),
    p(
        "steady_from_s",
        "s",
        Val("20.0"),
        TIME_SPAN,
        "< duration_s",
        false,
        "the steady-state maxima start here",
    ),
];

/// `[scoring]`'s keys (manipulator).
pub const SCORING_PARAMS: &[Param] = &[p(
    "settle_band",
    "",
    Val("0.05"),
    PositiveAtMost(1.0),
    "< 1",
    false,
    "an estimate has settled once it stays within this fraction of the true payload until the next change",
)];

/// A case of the sections' default instances.
fn sample_case() -> ArmCase {
    ArmCase {
        name: "default".into(),
        law: None,
        reference: None,
        guard: None,
    }
}

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "manipulator.run",
        paths: &["run"],
        params: RUN_PARAMS,
        default: || to_value(&ArmRun::default()),
    },
    Section {
        id: "plant.two_link",
        paths: &["plant"],
        params: TWO_LINK_PARAMS,
        default: || to_value(&ArmConfig::TwoLink(TwoLink::default())),
    },
    Section {
        id: "plant.single_link",
        paths: &["plant"],
        params: SINGLE_LINK_PARAMS,
        default: || to_value(&ArmConfig::SingleLink(SingleLink::default())),
    },
    Section {
        id: "payload",
        paths: &["payload"],
        params: PAYLOAD_PARAMS,
        default: || {
            to_value(&PayloadStep {
                start_s: 0.0,
                delta_kg: vec![0.0],
            })
        },
    },
    Section {
        id: "manipulator.reference",
        paths: &["reference", "cases.reference"],
        params: REFERENCE_PARAMS,
        default: || {
            to_value(&SineReference {
                amplitude_rad: vec![1.0],
                omega_rad_s: vec![1.0],
                offset_rad: vec![0.0],
            })
        },
    },
    Section {
        id: "manipulator.initial",
        paths: &["initial"],
        params: INITIAL_PARAMS,
        default: || to_value(&ArmInitial::default()),
    },
    Section {
        id: "manipulator.observer",
        paths: &["observer"],
        params: OBSERVER_PARAMS,
        default: || {
            to_value(&AndoParams {
                eta_per_s: 10.0,
                mu_per_s: 5.0,
                guard: SingularGuard::default(),
            })
        },
    },
    Section {
        id: "observer.guard",
        paths: &["observer.guard", "cases.guard"],
        params: GUARD_PARAMS,
        default: || to_value(&SingularGuard::default()),
    },
    Section {
        id: "manipulator.controller",
        paths: &["controller"],
        params: CONTROLLER_PARAMS,
        default: || {
            to_value(&ArmControllerConfig {
                law: ArmLaw::Obsmc,
                lambda_per_s: vec![10.0],
                gamma_kg: 0.35,
                rho0_nm: 8.0,
                switching: SwitchKind::Smooth,
                epsilon_s_rad_s: 0.01,
                epsilon_js_nm_rad_per_kg_s: 0.01,
            })
        },
    },
    Section {
        id: "cases",
        paths: &["cases"],
        params: CASE_PARAMS,
        default: || to_value(&sample_case()),
    },
    Section {
        id: "frequency",
        paths: &["frequency"],
        params: FREQUENCY_PARAMS,
        default: || to_value(&FrequencyStudy::default()),
    },
    Section {
        id: "manipulator.scoring",
        paths: &["scoring"],
        params: SCORING_PARAMS,
        default: || to_value(&ArmScoring::default()),
    },
];

/// `xs` has one entry per joint (its values' range is declared).
fn per_joint(v: &mut Scoped<'_>, key: &str, xs: &[f64], n: usize) {
    v.check(
        key,
        xs.len() == n,
        format!("needs one value per joint ({n}), got {}", xs.len()),
    );
}

fn validate_reference(r: &SineReference, n: usize, v: &mut Scoped<'_>) {
    check_section(v, REFERENCE_PARAMS, r);
    per_joint(v, "amplitude_rad", &r.amplitude_rad, n);
    per_joint(v, "omega_rad_s", &r.omega_rad_s, n);
    if !r.offset_rad.is_empty() {
        per_joint(v, "offset_rad", &r.offset_rad, n);
    }
}

fn validate_guard(g: &SingularGuard, v: &mut Scoped<'_>) {
    check_section(v, GUARD_PARAMS, g);
}

impl Validate for ManipulatorConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        let n = self.plant.joints();
        let r = &self.run;
        {
            let mut v = v.scope("run");
            check_section(&mut v, RUN_PARAMS, r);
            check_substep(r.substep_s, r.sample_period_s, &mut v);
            check_transient(r.duration_s, r.transient_s, &mut v);
        }
        match &self.plant {
            ArmConfig::TwoLink(_) => {
                check_section(&mut v.scope("plant"), TWO_LINK_PARAMS, &self.plant)
            }
            ArmConfig::SingleLink(a) => {
                let mut v = v.scope("plant");
                check_section(&mut v, SINGLE_LINK_PARAMS, &self.plant);
                v.check(
                    "load_mass_kg",
                    a.link_mass_kg + a.load_mass_kg > 0.0,
                    "the arm needs some mass (link_mass_kg + load_mass_kg > 0)",
                );
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, p) in self.payload.iter().enumerate() {
            let mut v = v.scope(&format!("payload[{i}]"));
            check_section(&mut v, PAYLOAD_PARAMS, p);
            if p.start_s.is_finite() && p.start_s >= 0.0 {
                v.check(
                    "start_s",
                    p.start_s > last,
                    format!(
                        "must be after the previous step's start {last} (got {})",
                        p.start_s
                    ),
                );
            }
            last = p.start_s;
            per_joint(&mut v, "delta_kg", &p.delta_kg, n);
            // The two-link arm's true masses m + Δm must stay positive.
            if let ArmConfig::TwoLink(a) = &self.plant
                && p.delta_kg.len() == 2
            {
                v.check(
                    "delta_kg",
                    a.m1_kg + p.delta_kg[0] > 0.0 && a.m2_kg + p.delta_kg[1] > 0.0,
                    "the true masses m + Δm must stay > 0",
                );
            }
        }
        validate_reference(&self.reference, n, &mut v.scope("reference"));
        {
            let mut v = v.scope("initial");
            let i = &self.initial;
            check_section(&mut v, INITIAL_PARAMS, i);
            if !i.error_rad.is_empty() {
                per_joint(&mut v, "error_rad", &i.error_rad, n);
            }
            if !i.error_rate_rad_s.is_empty() {
                per_joint(&mut v, "error_rate_rad_s", &i.error_rate_rad_s, n);
            }
        }
        {
            let o = &self.observer;
            let mut v = v.scope("observer");
            check_section(&mut v, OBSERVER_PARAMS, o);
            let ts = r.sample_period_s;
            v.check(
                "eta_per_s",
                o.eta_per_s * ts < 1.0,
                format!(
                    "η·T_s must be < 1 for the explicit Euler step (got {})",
                    o.eta_per_s * ts
                ),
            );
            v.check(
                "mu_per_s",
                o.mu_per_s * ts < 1.0,
                format!(
                    "μ·T_s must be < 1 for the explicit Euler step (got {})",
                    o.mu_per_s * ts
                ),
            );
            validate_guard(&o.guard, &mut v.scope("guard"));
        }
        {
            let c = &self.controller;
            let mut v = v.scope("controller");
            check_section(&mut v, CONTROLLER_PARAMS, c);
            per_joint(&mut v, "lambda_per_s", &c.lambda_per_s, n);
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, c) in self.cases.iter().enumerate() {
            let mut v = v.scope(&format!("cases[{i}]"));
            v.check(
                "name",
                !c.name.is_empty()
                    && c.name
                        .chars()
                        .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-'),
                format!(
                    "must be a non-empty name of letters, digits, `_` or `-` (got `{}`)",
                    c.name
                ),
            );
            v.check(
                "name",
                names.insert(c.name.clone()),
                format!("duplicate case name `{}`", c.name),
            );
            if let Some(r) = &c.reference {
                validate_reference(r, n, &mut v.scope("reference"));
            }
            if let Some(g) = &c.guard {
                validate_guard(g, &mut v.scope("guard"));
            }
        }
        if let Some(f) = &self.frequency {
            let mut v = v.scope("frequency");
            check_section(&mut v, FREQUENCY_PARAMS, f);
            v.check(
                "omegas_rad_s",
                !f.omegas_rad_s.is_empty(),
                "needs at least one frequency",
            );
            v.check(
                "ndo_gain_per_s",
                f.ndo_gain_per_s * r.sample_period_s < 1.0,
                "L·T_s must be < 1 for the explicit Euler step",
            );
            if f.steady_from_s.is_finite() && f.steady_from_s >= 0.0 {
                v.check(
                    "steady_from_s",
                    f.steady_from_s < f.duration_s,
                    format!(
                        "must be < duration_s = {} (got {})",
                        f.duration_s, f.steady_from_s
                    ),
                );
            }
        }
        {
            let s = &self.scoring;
            let mut v = v.scope("scoring");
            check_section(&mut v, SCORING_PARAMS, s);
            v.check(
                "settle_band",
                s.settle_band < 1.0,
                format!("must be < 1 (got {})", s.settle_band),
            );
        }
    }
}
