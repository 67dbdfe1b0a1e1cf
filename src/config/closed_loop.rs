//! The configuration of the closed-loop simulation, `ehactl sim closed-loop` (issue 3;
//! `config/rig.toml`, `config/p2-paper.toml`).
//!
//! One plant, one controller with its variants (each may change the switching gain, the
//! boundary layer, the law and the reference), and for the P1 rig the A+HSMO in the loop.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::observers::{GainConfig, ObserverCommon};
use super::{Scoped, Validate, validate_rig};
use crate::config::realtime::RealtimeConfig;
use crate::control::ndo::NdoGain;
use crate::control::reference::ReferenceConfig;
use crate::control::smc::{BoundaryLayer, Law, SmcParams, Surface, SwitchingGain};
use crate::ipc::services::IpcConfig;
use crate::model::p1::P1RigParams;
use crate::model::p2::P2CylinderParams;
use crate::observer::ObserverParams;
use crate::pipeline::MappingParams;
use crate::safety::SafetyConfig;

/// Which plant closes the loop.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PlantConfig {
    /// The simulated P1 rig; the controller sees it through the A+HSMO.
    P1(P1RigParams),
    /// P2's single-rod cylinder; the controller sees its true state (as P2 assumes).
    P2(P2CylinderParams),
}

/// Duration and rates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClosedLoopRun {
    /// Simulated time \[s\]. Default 12.
    pub duration_s: f64,
    /// Control period \[s\]. Default 1e-3.
    pub sample_period_s: f64,
    /// The "after transient" tracking figures start here \[s\]. Default 5.
    pub transient_s: f64,
    /// Seed of the sensor noise. Default 1.
    pub seed: u64,
    /// Write every n-th sample to `trace.csv`. Default 1.
    pub trace_every: u32,
}

impl Default for ClosedLoopRun {
    fn default() -> Self {
        Self {
            duration_s: 12.0,
            sample_period_s: 1e-3,
            transient_s: 5.0,
            seed: 1,
            trace_every: 1,
        }
    }
}

/// The observer in the loop (P1 rig only): the shared settings and one gain law per channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopObserver {
    /// Reading, ν, nominal model, divergence limits (as in the observer study).
    #[serde(default)]
    pub common: ObserverCommon,
    /// Channel {1}.
    pub y: GainConfig,
    /// Channel {2}.
    pub p_l: GainConfig,
    /// Channel {3}.
    pub v_e: GainConfig,
}

/// One variant: the base controller with some choices changed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    /// The variant's name in the summary (`variants.<name>`).
    pub name: String,
    /// Override of `controller.switching_gain`.
    #[serde(default)]
    pub switching_gain: Option<SwitchingGain>,
    /// Override of `controller.boundary_layer`.
    #[serde(default)]
    pub boundary_layer: Option<BoundaryLayer>,
    /// Override of `controller.law`.
    #[serde(default)]
    pub law: Option<Law>,
    /// Override of `controller.surface`.
    #[serde(default)]
    pub surface: Option<Surface>,
    /// A named reference from `[references]` instead of `[reference]`.
    #[serde(default)]
    pub reference: Option<String>,
}

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopConfig {
    /// Duration and rates.
    #[serde(default)]
    pub run: ClosedLoopRun,
    /// The plant.
    pub plant: PlantConfig,
    /// The observer (required for the P1 rig, ignored for P2's cylinder).
    #[serde(default)]
    pub observer: Option<LoopObserver>,
    /// How the estimates feed the controller (P1 rig).
    #[serde(default)]
    pub mapping: MappingParams,
    /// The controller.
    pub controller: SmcParams,
    /// The default reference.
    pub reference: ReferenceConfig,
    /// Named references the variants may pick.
    #[serde(default)]
    pub references: BTreeMap<String, ReferenceConfig>,
    /// The variants; none means one variant `default` with the controller as configured.
    #[serde(default)]
    pub variants: Vec<VariantConfig>,
    /// The iceoryx2 services of the real-time processes.
    #[serde(default)]
    pub ipc: IpcConfig,
    /// How the real-time processes run.
    #[serde(default)]
    pub realtime: RealtimeConfig,
    /// Input validation, limits and the state machine of the controller process.
    #[serde(default)]
    pub safety: SafetyConfig,
    /// Injected faults (`[[faults]]`; the real-time processes only).
    #[serde(default)]
    pub faults: Vec<crate::faults::FaultSpec>,
    /// The UDP bridge to a rig's driver and the fake driver (`ehactl bridge`, `ehactl
    /// fake-driver`); absent in a config that runs the simulated plant only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<super::bridge::BridgeConfig>,
}

impl ClosedLoopConfig {
    /// The variants to run (at least one).
    pub fn variants(&self) -> Vec<VariantConfig> {
        if self.variants.is_empty() {
            vec![VariantConfig {
                name: "default".into(),
                switching_gain: None,
                boundary_layer: None,
                law: None,
                surface: None,
                reference: None,
            }]
        } else {
            self.variants.clone()
        }
    }

    /// The controller of a variant.
    pub fn controller_for(&self, v: &VariantConfig) -> SmcParams {
        let mut c = self.controller;
        if let Some(x) = v.switching_gain {
            c.switching_gain = x;
        }
        if let Some(x) = v.boundary_layer {
            c.boundary_layer = x;
        }
        if let Some(x) = v.law {
            c.law = x;
        }
        if let Some(x) = v.surface {
            c.surface = x;
        }
        c
    }

    /// The reference config of a variant.
    pub fn reference_for(&self, v: &VariantConfig) -> &ReferenceConfig {
        v.reference
            .as_ref()
            .and_then(|n| self.references.get(n))
            .unwrap_or(&self.reference)
    }

    /// The observer parameters (P1 rig).
    pub fn observer_params(&self) -> Option<ObserverParams> {
        let o = self.observer.as_ref()?;
        let ts = self.run.sample_period_s;
        Some(o.common.params(
            [o.y.schedule(ts), o.p_l.schedule(ts), o.v_e.schedule(ts)],
            ts,
        ))
    }
}

impl Validate for SmcParams {
    fn validate(&self, v: &mut Scoped<'_>) {
        match self.surface {
            Surface::Paper { lambda_per_s } => v.positive("surface.lambda_per_s", lambda_per_s),
            Surface::General {
                c0_per_s2,
                c1_per_s,
            } => {
                v.positive("surface.c0_per_s2", c0_per_s2);
                v.non_negative("surface.c1_per_s", c1_per_s);
            }
        }
        validate_boundary_layer(&self.boundary_layer, &mut v.scope("boundary_layer"));
        v.non_negative("k_per_s", self.k_per_s);
        v.positive("eta_m_s3", self.eta_m_s3);
        v.non_negative("d_bar_m_s3", self.d_bar_m_s3);
        v.positive("g_min_factor", self.g_min_factor);
        v.check(
            "g_max_factor",
            self.g_max_factor.is_finite() && self.g_max_factor >= self.g_min_factor,
            format!(
                "must be >= g_min_factor = {} (got {})",
                self.g_min_factor, self.g_max_factor
            ),
        );
        v.positive("ndo_gain_per_s", self.ndo_gain_per_s);
        if let NdoGain::Adaptive {
            eta_per_s,
            mu_per_s,
        } = self.ndo
        {
            v.positive("ndo.eta_per_s", eta_per_s);
            v.positive("ndo.mu_per_s", mu_per_s);
        }
        v.positive("filter_tau_s", self.filter_tau_s);
        v.positive("u_max_v", self.u_max_v);
        v.check(
            "safe_command_v",
            self.safe_command_v.abs() <= self.u_max_v,
            format!(
                "must lie within ±u_max_v = {} (got {})",
                self.u_max_v, self.safe_command_v
            ),
        );
    }
}

fn validate_boundary_layer(b: &BoundaryLayer, v: &mut Scoped<'_>) {
    match *b {
        BoundaryLayer::None => {}
        BoundaryLayer::Fixed { phi_m_s2 } => v.positive("phi_m_s2", phi_m_s2),
        BoundaryLayer::Varying {
            phi_m_s2,
            eps_m_s3,
            dwell_s,
        } => {
            v.check(
                "phi_m_s2",
                phi_m_s2[0] > 0.0 && phi_m_s2[0] < phi_m_s2[1] && phi_m_s2[1] < phi_m_s2[2],
                format!("must satisfy 0 < φ₁ < φ₂ < φ₃ (got {phi_m_s2:?})"),
            );
            v.check(
                "eps_m_s3",
                eps_m_s3[0] >= 0.0 && eps_m_s3[0] < eps_m_s3[1],
                format!("must satisfy 0 <= ε₁ < ε₂ (got {eps_m_s3:?}; P2's 0.5 > 0.15 is the typo spec §2.9 swaps)"),
            );
            v.non_negative("dwell_s", dwell_s);
        }
    }
}

impl Validate for ClosedLoopConfig {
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
        match &self.plant {
            PlantConfig::P1(p) => {
                validate_rig(p, r.sample_period_s, &mut v.scope("plant"));
                v.check(
                    "observer",
                    self.observer.is_some(),
                    "the P1 rig needs an [observer] section",
                );
            }
            PlantConfig::P2(p) => super::validate_p2(p, r.sample_period_s, &mut v.scope("plant")),
        }
        if let Some(o) = &self.observer {
            let mut v = v.scope("observer");
            o.common.model.validate(&mut v.scope("common.model"));
            o.y.validate(&mut v.scope("y"));
            o.p_l.validate(&mut v.scope("p_l"));
            o.v_e.validate(&mut v.scope("v_e"));
        }
        {
            let m = &self.mapping;
            let mut v = v.scope("mapping");
            v.positive("friction_lpf_rad_s", m.friction_lpf_rad_s);
            v.positive("bias_lpf_rad_s", m.bias_lpf_rad_s);
        }
        self.controller.validate(&mut v.scope("controller"));
        let l_max = self
            .controller
            .ndo
            .max_gain_per_s(self.controller.ndo_gain_per_s);
        v.check(
            "controller.filter_tau_s",
            self.controller.filter_tau_s * l_max < 1.0,
            match self.controller.ndo {
                NdoGain::Fixed => format!(
                    "must be < 1/ndo_gain_per_s = {} (spec §4.4: τ < 1/L)",
                    1.0 / l_max
                ),
                NdoGain::Adaptive { .. } => format!(
                    "must be < 1/max(ndo_gain_per_s, ndo.eta_per_s) = {} (spec §4.4: τ < 1/L)",
                    1.0 / l_max
                ),
            },
        );
        if matches!(self.plant, PlantConfig::P1(_)) {
            let rc = &self.realtime;
            let mut v = v.scope("realtime");
            let period_us = r.sample_period_s * 1e6;
            let mut within_period = |key: &str, x: f64| {
                v.check(
                    key,
                    (0.0..period_us).contains(&x),
                    format!("must be in [0, the sample period {period_us} µs) (got {x})"),
                )
            };
            within_period("phase_us", rc.phase_us);
            within_period("prewarm_us", rc.prewarm_us);
            v.positive("deadline_budget_us", rc.deadline_budget_us);
            v.positive("lockstep_timeout_s", rc.lockstep_timeout_s);
            v.check("watchdog_periods", rc.watchdog_periods >= 1, "must be >= 1");
            v.check(
                "plant_safe_command_v",
                rc.plant_safe_command_v.is_finite()
                    && rc.plant_safe_command_v.abs() <= self.controller.u_max_v,
                format!(
                    "must lie within ±controller.u_max_v (got {})",
                    rc.plant_safe_command_v
                ),
            );
            for (key, c) in [("controller", &rc.controller), ("plant", &rc.plant)] {
                if let Err(e) = c.validate() {
                    v.check(&format!("{key}.fifo_priority"), false, e.to_string());
                }
            }
        }
        {
            let sc = &self.safety;
            let mut v = v.scope("safety");
            v.check(
                "y_max_m",
                sc.y_min_m.is_finite() && sc.y_max_m.is_finite() && sc.y_max_m > sc.y_min_m,
                format!("must be > y_min_m = {} (got {})", sc.y_min_m, sc.y_max_m),
            );
            v.positive("p_l_max_pa", sc.p_l_max_pa);
            v.positive("v_e_max_v", sc.v_e_max_v);
            v.check("max_seq_jump", sc.max_seq_jump >= 1, "must be >= 1");
            v.check("trip_after", sc.trip_after >= 1, "must be >= 1");
            v.check(
                "stale_after_cycles",
                sc.stale_after_cycles >= 1,
                "must be >= 1",
            );
            v.check(
                "overrun_trip_after",
                sc.overrun_trip_after >= 1,
                "must be >= 1",
            );
            v.check(
                "status_every_cycles",
                sc.status_every_cycles >= 1,
                "must be >= 1",
            );
            v.non_negative("auto_rearm_after_s", sc.auto_rearm_after_s);
            v.non_negative("rearm_blend_s", sc.rearm_blend_s);
            // Axes beyond the file's last table repeat it: check each distinct entry once.
            for (i, l) in sc.limits.iter().enumerate() {
                if i > 0 && sc.limits[i - 1] == *l {
                    continue;
                }
                let mut v = v.scope(&format!("limits[{i}]"));
                v.check(
                    "y_max_m",
                    l.y_min_m.is_finite() && l.y_max_m.is_finite() && l.y_max_m > l.y_min_m,
                    format!("must be > y_min_m = {} (got {})", l.y_min_m, l.y_max_m),
                );
                v.positive("p_l_abs_max_pa", l.p_l_abs_max_pa);
                v.positive("u_abs_max_v", l.u_abs_max_v);
            }
        }
        for (i, f) in self.faults.iter().enumerate() {
            let mut v = v.scope(&format!("faults[{i}]"));
            for (key, msg) in f.problems() {
                v.check(key, false, msg);
            }
        }
        if let Some(b) = &self.bridge {
            b.validate(
                self.controller.u_max_v,
                r.sample_period_s,
                &mut v.scope("bridge"),
            );
        }
        v.check(
            "ipc.prefix",
            !self.ipc.prefix.is_empty() && !self.ipc.prefix.contains(char::is_whitespace),
            format!(
                "must be a non-empty name without spaces (got `{}`)",
                self.ipc.prefix
            ),
        );
        let mut names = std::collections::BTreeSet::new();
        for (i, var) in self.variants.iter().enumerate() {
            let mut v = v.scope(&format!("variants[{i}]"));
            v.check(
                "name",
                names.insert(var.name.clone()),
                format!("duplicate variant name `{}`", var.name),
            );
            if let Some(b) = &var.boundary_layer {
                validate_boundary_layer(b, &mut v.scope("boundary_layer"));
            }
            if let Some(n) = &var.reference {
                v.check(
                    "reference",
                    self.references.contains_key(n),
                    format!("no reference `{n}` in [references]"),
                );
            }
        }
    }
}
