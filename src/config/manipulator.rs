//! The configuration of `ehactl sim manipulator` (issue 6; `config/p3-two-link.toml`,
//! `config/p3-single-link.toml`): P3's arms, their payloads, the ANDO and the controllers,
//! and the cases to run on them.
//!
//! Per-joint values are arrays with one entry per joint (2 for the two-link arm, 1 for the
//! single link); the validation checks their lengths against the plant.

use serde::{Deserialize, Serialize};

use super::{Scoped, Validate};
use crate::control::obsmc::ArmLaw;
use crate::model::manipulator::{SingleLink, TwoLink};
use crate::observer::ando::{AndoParams, SingularGuard};

/// Which arm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ArmConfig {
    /// P3 eqs. (38)–(42), spec §3.6.
    TwoLink(TwoLink),
    /// P3 eq. (43), spec §3.7.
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
    /// Angular frequency per joint [rad/s].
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
    /// `θ̇(0) − θ̇_d(0)` per joint [rad/s]. Default 0.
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
    /// `Λ` per joint [1/s] (eq. 2). Spec §3.6 \[A\]: 10.
    pub lambda_per_s: Vec<f64>,
    /// OBSMC switching gain `γ` \[kg\] (P3: 0.35).
    pub gamma_kg: f64,
    /// BSMC switching gain `ρ₀` [N·m] (P3: 8).
    pub rho0_nm: f64,
    /// `sign` or `smooth`.
    pub switching: SwitchKind,
    /// `ε` of BSMC's `s/(|s| + ε)`, on `s` [rad/s].
    pub epsilon_s_rad_s: f64,
    /// `ε` of OBSMC's `Js/(|Js| + ε)`, on `Js` [N·m·rad/(kg·s)].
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
    /// The disturbance frequencies [rad/s]. P3: 0.2, 0.6, 1, 2.
    pub omegas_rad_s: Vec<f64>,
    /// `A` [rad/s²]. P3: 1.
    pub amplitude_rad_s2: f64,
    /// Chen's NDO gain `L` [1/s]. Spec §3.7 \[A\]: η.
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

/// `xs` has one finite entry per joint.
fn per_joint(v: &mut Scoped<'_>, key: &str, xs: &[f64], n: usize, positive: bool) {
    v.check(
        key,
        xs.len() == n,
        format!("needs one value per joint ({n}), got {}", xs.len()),
    );
    for (i, &x) in xs.iter().enumerate() {
        if positive {
            v.positive(&format!("{key}[{i}]"), x);
        } else {
            v.finite(&format!("{key}[{i}]"), x);
        }
    }
}

fn validate_reference(r: &SineReference, n: usize, v: &mut Scoped<'_>) {
    per_joint(v, "amplitude_rad", &r.amplitude_rad, n, false);
    per_joint(v, "omega_rad_s", &r.omega_rad_s, n, false);
    if !r.offset_rad.is_empty() {
        per_joint(v, "offset_rad", &r.offset_rad, n, false);
    }
}

fn validate_guard(g: &SingularGuard, v: &mut Scoped<'_>) {
    v.non_negative("damping", g.damping);
    v.non_negative("det_min", g.det_min);
}

impl Validate for ManipulatorConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        let n = self.plant.joints();
        let r = &self.run;
        {
            let mut v = v.scope("run");
            v.positive("duration_s", r.duration_s);
            v.positive("sample_period_s", r.sample_period_s);
            v.positive("substep_s", r.substep_s);
            if r.substep_s > 0.0 && r.sample_period_s > 0.0 {
                let k = r.sample_period_s / r.substep_s;
                v.check(
                    "substep_s",
                    k.round() >= 1.0 && (k - k.round()).abs() <= 1e-9 * k,
                    format!(
                        "must divide the sample period {} s into whole sub-steps (got {} s)",
                        r.sample_period_s, r.substep_s
                    ),
                );
            }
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
            let mut v = v.scope("plant");
            match &self.plant {
                ArmConfig::TwoLink(a) => {
                    v.positive("r1_m", a.r1_m);
                    v.positive("r2_m", a.r2_m);
                    v.positive("m1_kg", a.m1_kg);
                    v.positive("m2_kg", a.m2_kg);
                    v.non_negative("g_m_s2", a.g_m_s2);
                }
                ArmConfig::SingleLink(a) => {
                    v.positive("length_m", a.length_m);
                    v.non_negative("link_mass_kg", a.link_mass_kg);
                    v.non_negative("load_mass_kg", a.load_mass_kg);
                    v.check(
                        "load_mass_kg",
                        a.link_mass_kg + a.load_mass_kg > 0.0,
                        "the arm needs some mass (link_mass_kg + load_mass_kg > 0)",
                    );
                    v.non_negative("g_m_s2", a.g_m_s2);
                }
            }
        }
        let mut last = f64::NEG_INFINITY;
        for (i, p) in self.payload.iter().enumerate() {
            let mut v = v.scope(&format!("payload[{i}]"));
            v.check(
                "start_s",
                p.start_s.is_finite() && p.start_s >= 0.0 && p.start_s > last,
                format!(
                    "must be >= 0 and after the previous step's start (got {})",
                    p.start_s
                ),
            );
            last = p.start_s;
            per_joint(&mut v, "delta_kg", &p.delta_kg, n, false);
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
            if !i.error_rad.is_empty() {
                per_joint(&mut v, "error_rad", &i.error_rad, n, false);
            }
            if !i.error_rate_rad_s.is_empty() {
                per_joint(&mut v, "error_rate_rad_s", &i.error_rate_rad_s, n, false);
            }
        }
        {
            let o = &self.observer;
            let mut v = v.scope("observer");
            v.positive("eta_per_s", o.eta_per_s);
            v.positive("mu_per_s", o.mu_per_s);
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
            per_joint(&mut v, "lambda_per_s", &c.lambda_per_s, n, true);
            v.non_negative("gamma_kg", c.gamma_kg);
            v.non_negative("rho0_nm", c.rho0_nm);
            v.positive("epsilon_s_rad_s", c.epsilon_s_rad_s);
            v.positive("epsilon_js_nm_rad_per_kg_s", c.epsilon_js_nm_rad_per_kg_s);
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
            v.check(
                "omegas_rad_s",
                !f.omegas_rad_s.is_empty(),
                "needs at least one frequency",
            );
            for (i, &w) in f.omegas_rad_s.iter().enumerate() {
                v.positive(&format!("omegas_rad_s[{i}]"), w);
            }
            v.positive("amplitude_rad_s2", f.amplitude_rad_s2);
            v.positive("ndo_gain_per_s", f.ndo_gain_per_s);
            v.check(
                "ndo_gain_per_s",
                f.ndo_gain_per_s * r.sample_period_s < 1.0,
                "L·T_s must be < 1 for the explicit Euler step",
            );
            v.positive("duration_s", f.duration_s);
            v.check(
                "steady_from_s",
                f.steady_from_s >= 0.0 && f.steady_from_s < f.duration_s,
                format!(
                    "must be in [0, duration_s = {}) (got {})",
                    f.duration_s, f.steady_from_s
                ),
            );
        }
        {
            let s = &self.scoring;
            let mut v = v.scope("scoring");
            v.check(
                "settle_band",
                s.settle_band > 0.0 && s.settle_band < 1.0,
                format!("must be in (0, 1) (got {})", s.settle_band),
            );
        }
    }
}
