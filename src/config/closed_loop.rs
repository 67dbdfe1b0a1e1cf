//! The configuration of the closed-loop simulation, `ehactl sim closed-loop`, and of the
//! real-time processes (`config/rig.toml`, `config/p2-paper.toml`).
//!
//! One plant, one controller with its variants (each may change the switching gain, the
//! boundary layer, the law and the reference), and for the P1 rig the A+HSMO in the loop.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::observers::{GainConfig, ObserverCommon};
use super::params::bounds::*;
use super::params::{
    Dflt::*, Param, Range::*, Section, check_section, check_transient, p, to_value,
};
use super::runtime::{validate_faults, validate_ipc, validate_safety};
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
    /// Actuators in the one loop, `1..=MAX_AXES`. Default 1.
    pub axes: u32,
}

impl Default for ClosedLoopRun {
    fn default() -> Self {
        Self {
            duration_s: 12.0,
            sample_period_s: 1e-3,
            transient_s: 5.0,
            seed: 1,
            trace_every: 1,
            axes: 1,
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
    /// How the run is recorded (`ehactl record` and the controller's side of it).
    #[serde(default)]
    pub record: super::record::RecordConfig,
    /// The UDP bridge to a rig's driver and the fake driver (`ehactl bridge`, `ehactl
    /// fake-driver`); absent in a config that runs the simulated plant only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<super::bridge::BridgeConfig>,
    /// How changes while running are applied (docs/parameters.md).
    #[serde(default)]
    pub live: super::schedule::LiveSettings,
    /// Changes at given times (`[[schedule]]`), applied as a live `set` would be.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub schedule: Vec<super::schedule::ScheduledChange>,
    /// Per-axis changes of the shared sections (`[[axis]]`, table `i` for axis `i`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub axis: Vec<AxisOverride>,
}

/// `[run]`'s keys (closed loop).
pub const RUN_PARAMS: &[Param] = &[
    p(
        "duration_s",
        "s",
        Val("12.0"),
        RUN_TIME,
        "",
        false,
        "simulated time (the real-time processes: run length)",
    ),
    p(
        "sample_period_s",
        "s",
        Val("0.001"),
        SAMPLE_PERIOD,
        "",
        false,
        "control period `T_s`",
    ),
    p(
        "transient_s",
        "s",
        Val("5.0"),
        TIME_SPAN,
        "< duration_s",
        false,
        "the \"after transient\" tracking figures start here",
    ),
    p(
        "seed",
        "",
        Val("1"),
        Any,
        "u64",
        false,
        "seed of the sensor noise",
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
    p(
        "axes",
        "",
        Val("1"),
        Ints(1, crate::wire::MAX_AXES as u64),
        "≥ the number of `[[axis]]` tables",
        false,
        "actuators in the one synchronous loop: the simulated plant runs this many, the controller refuses a sensor frame with another `axis_count`; axis `i`'s sensor noise is seeded `seed + i`",
    ),
];

/// `[[axis]]`'s keys: what one axis changes from the shared sections (table `i` is axis `i`;
/// an axis without a table, or a key a table leaves out, takes the shared value).
pub const AXIS_PARAMS: &[Param] = &[
    p(
        "plant",
        "",
        Opt("`[plant]`"),
        Any,
        "keys of `[plant]` (P1 rig; not `kind`)",
        false,
        "this actuator's rig: payload (`actuator.mass_kg`), friction, load, noise, …",
    ),
    p(
        "observer",
        "",
        Opt("`[observer]`"),
        Any,
        "keys of `[observer]`",
        false,
        "this axis's A+HSMO",
    ),
    p(
        "controller",
        "",
        Opt("`[controller]`"),
        Any,
        "keys of `[controller]`",
        false,
        "this axis's NDO-SMC (its safe command too)",
    ),
    p(
        "mapping",
        "",
        Opt("`[mapping]`"),
        Any,
        "keys of `[mapping]`",
        false,
        "how this axis's estimates feed its controller",
    ),
];

/// One `[[axis]]` table: the keys axis `i` changes from the shared `[plant]`, `[observer]`,
/// `[controller]` and `[mapping]` (TOML tables merged key by key over them, then checked as a
/// whole config).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisOverride {
    /// Keys of `[plant]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<toml::Table>,
    /// Keys of `[observer]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observer: Option<toml::Table>,
    /// Keys of `[controller]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<toml::Table>,
    /// Keys of `[mapping]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mapping: Option<toml::Table>,
}

impl AxisOverride {
    /// The sections this table changes, by name.
    fn sections(&self) -> impl Iterator<Item = (&'static str, &toml::Table)> {
        [
            ("plant", self.plant.as_ref()),
            ("observer", self.observer.as_ref()),
            ("controller", self.controller.as_ref()),
            ("mapping", self.mapping.as_ref()),
        ]
        .into_iter()
        .filter_map(|(n, t)| t.map(|t| (n, t)))
    }
}

/// `b` merged into `a`, key by key (tables recursively; any other value replaced).
fn merge_into(a: &mut toml::Table, b: &toml::Table) {
    for (k, v) in b {
        match (a.get_mut(k), v) {
            (Some(toml::Value::Table(at)), toml::Value::Table(bt)) => merge_into(at, bt),
            _ => {
                a.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Whether the dotted key `key` (as the validator names it, `a.b[2].c`) lies inside `t`.
fn table_has(t: &toml::Table, key: &str) -> bool {
    let mut cur = t;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let name = part.split('[').next().unwrap_or(part);
        match cur.get(name) {
            Some(toml::Value::Table(next)) if i + 1 < parts.len() => cur = next,
            Some(_) => return true,
            None => return false,
        }
    }
    true
}

/// Why an axis's config could not be built from its `[[axis]]` table.
#[derive(Debug, thiserror::Error)]
#[error("axis[{axis}].{key}: {message}")]
pub struct AxisConfigError {
    /// The axis.
    pub axis: usize,
    /// The key inside the table (`plant.actuator.mass_kg`).
    pub key: String,
    /// What is wrong.
    pub message: String,
}

/// `[mapping]`'s keys.
pub const MAPPING_PARAMS: &[Param] = &[
    p(
        "friction_lpf_rad_s",
        "rad/s",
        Val("100.0"),
        PositiveAtMost(1e6),
        "",
        false,
        "corner of the low-pass on `φ̂₂` in `x̂₃`",
    ),
    p(
        "bias_lpf_rad_s",
        "rad/s",
        Val("0.5"),
        PositiveAtMost(1e6),
        "",
        false,
        "corner of the low-pass on the spool-bias estimate (≤ 0.5–5)",
    ),
    p(
        "bias_compensation",
        "",
        Val("true"),
        Any,
        "",
        false,
        "compensate the filtered bias in `f̂`",
    ),
];

/// `[controller]`'s keys (the NDO-SMC, P2 eqs. 9–39).
pub const CONTROLLER_PARAMS: &[Param] = &[
    p(
        "law",
        "",
        Req,
        Any,
        "`paper`, `composite`",
        false,
        "P2's eq. (13) (`D̂` only in `Q`), or `D̂` also fed forward (maths §4.3)",
    ),
    p(
        "switching_gain",
        "",
        Req,
        Any,
        "`conventional`, `ndo`, `ndo_bound`, `composite`",
        false,
        "eq. (18); eq. (36); eq. (32); maths §4.3",
    ),
    p(
        "k_per_s",
        "1/s",
        Req,
        Within(0.0, 1e7),
        "",
        true,
        "proportional reaching gain `K`",
    )
    .ramped(0.2),
    p(
        "eta_m_s3",
        "m/s³",
        Req,
        PositiveAtMost(1e12),
        "",
        true,
        "reaching margin `η`; must dominate `sup|e_D|`",
    )
    .ramped(0.2),
    p(
        "d_bar_m_s3",
        "m/s³",
        Val("0.0"),
        Within(0.0, 1e12),
        "",
        true,
        "the conventional gain's bound `D̄`",
    )
    .ramped(0.2),
    p(
        "g_min_factor",
        "",
        Req,
        PositiveAtMost(1e3),
        "≤ g_max_factor",
        false,
        "`g ∈ [g_min, g_max]·g(x)`; `ĝ = √(g_min g_max)`, `β = √(g_max/g_min)`",
    ),
    p(
        "g_max_factor",
        "",
        Req,
        PositiveAtMost(1e3),
        "≥ g_min_factor",
        false,
        "upper factor of the control gain",
    ),
    p(
        "ndo_gain_per_s",
        "1/s",
        Req,
        PositiveAtMost(1e7),
        "",
        true,
        "NDO gain `L`; with `ndo.gain = \"adaptive\"` its start `l(0)`",
    )
    .ramped(0.2),
    p(
        "filter_tau_s",
        "s",
        Req,
        PositiveAtMost(MAX_TIMEOUT_S),
        "< 1/L (1/max(L, η) adaptive)",
        false,
        "`G_f` time constant `τ`",
    ),
    p(
        "u_max_v",
        "V",
        Req,
        PositiveAtMost(1e3),
        "",
        false,
        "command limit",
    ),
    p(
        "safe_command_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within ±u_max_v",
        false,
        "the command sent when an input is not finite",
    ),
];

/// `[controller.ndo]`'s keys.
pub const NDO_PARAMS: &[Param] = &[
    p(
        "gain",
        "",
        Val("\"fixed\""),
        Any,
        "`fixed`, `adaptive`",
        false,
        "P2's constant `L = ndo_gain_per_s` (eq. 25), or P3's adaptive law (eq. 22) in its scalar form: `l(0) = ndo_gain_per_s`, `l̇ = μ(η − l)`",
    ),
    p(
        "eta_per_s",
        "1/s",
        Opt("— (adaptive only)"),
        PositiveAtMost(1e7),
        "`filter_tau_s` < 1/max(L, η)",
        true,
        "`η`, the gain `l` converges to",
    ),
    p(
        "mu_per_s",
        "1/s",
        Opt("— (adaptive only)"),
        PositiveAtMost(1e7),
        "",
        true,
        "`μ`, the rate of that convergence (P3 eq. 30)",
    ),
];

/// `[controller.surface]`'s keys.
pub const SURFACE_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`paper`, `general`",
        false,
        "`S = (d/dt+λ)²e`, or `S = ë + c₁ė + c₀e`",
    ),
    p(
        "lambda_per_s",
        "1/s",
        Opt("— (paper)"),
        PositiveAtMost(1e7),
        "",
        false,
        "`λ` of the paper surface",
    ),
    p(
        "c0_per_s2",
        "1/s²",
        Opt("— (general)"),
        PositiveAtMost(1e14),
        "",
        false,
        "`c₀` of the general surface",
    ),
    p(
        "c1_per_s",
        "1/s",
        Opt("— (general)"),
        Within(0.0, 1e7),
        "",
        false,
        "`c₁` of the general surface",
    ),
];

/// `[controller.boundary_layer]`'s keys.
pub const BOUNDARY_LAYER_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`none`, `fixed`, `varying`",
        false,
        "`sign(S)`; `sat(S/φ)` with a constant `φ`; eq. (39)'s three bands",
    ),
    p(
        "phi_m_s2",
        "m/s²",
        Opt("— (fixed: one, varying: [φ₁, φ₂, φ₃])"),
        PositiveAtMost(1e9),
        "varying: increasing",
        true,
        "the boundary layer `φ`",
    ),
    p(
        "eps_m_s3",
        "m/s³",
        Opt("— (varying)"),
        Within(0.0, 1e12),
        "[ε₁, ε₂] increasing (P2's printed 0.5 > 0.15 is refused, maths §2.9)",
        true,
        "the thresholds on `|ẽ_D|` between the bands",
    ),
    p(
        "dwell_s",
        "s",
        Opt("— (varying)"),
        TIME_SPAN,
        "",
        true,
        "the time a new band must hold before it is taken",
    ),
];

/// `[[variants]]`' keys.
pub const VARIANT_PARAMS: &[Param] = &[
    p(
        "name",
        "",
        Req,
        Any,
        "unique",
        false,
        "the variant's key in `summary.json`",
    ),
    p(
        "switching_gain",
        "",
        Opt("`controller.switching_gain`"),
        Any,
        "",
        false,
        "override",
    ),
    p(
        "boundary_layer",
        "",
        Opt("`controller.boundary_layer`"),
        Any,
        "a table as `[controller.boundary_layer]`",
        false,
        "override",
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
        "surface",
        "",
        Opt("`controller.surface`"),
        Any,
        "a table as `[controller.surface]`",
        false,
        "override",
    ),
    p(
        "reference",
        "",
        Opt("`[reference]`"),
        Any,
        "a name in `[references]`",
        false,
        "the variant's reference",
    ),
];

/// The controller of the sections' default instances (`config/rig.toml`'s).
fn sample_controller() -> SmcParams {
    SmcParams {
        surface: Surface::General {
            c0_per_s2: 1.136e5,
            c1_per_s: 0.0,
        },
        law: Law::Composite,
        switching_gain: SwitchingGain::Composite,
        boundary_layer: BoundaryLayer::Varying {
            phi_m_s2: [0.5, 1.0, 2.0],
            eps_m_s3: [0.15, 0.5],
            dwell_s: 0.02,
        },
        k_per_s: 10.0,
        eta_m_s3: 300.0,
        d_bar_m_s3: 0.0,
        g_min_factor: 0.75,
        g_max_factor: 1.25,
        ndo_gain_per_s: 20.0,
        ndo: NdoGain::Adaptive {
            eta_per_s: 20.0,
            mu_per_s: 1.0,
        },
        filter_tau_s: 0.02,
        u_max_v: 10.0,
        safe_command_v: 0.0,
    }
}

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "closed_loop.run",
        paths: &["run"],
        params: RUN_PARAMS,
        default: || to_value(&ClosedLoopRun::default()),
    },
    Section {
        id: "axis",
        paths: &["axis"],
        params: AXIS_PARAMS,
        default: || to_value(&AxisOverride::default()),
    },
    Section {
        id: "mapping",
        paths: &["mapping"],
        params: MAPPING_PARAMS,
        default: || to_value(&MappingParams::default()),
    },
    Section {
        id: "controller",
        paths: &["controller"],
        params: CONTROLLER_PARAMS,
        default: || to_value(&sample_controller()),
    },
    Section {
        id: "controller.ndo",
        paths: &["controller.ndo"],
        params: NDO_PARAMS,
        default: || to_value(&NdoGain::default()),
    },
    Section {
        id: "controller.surface",
        paths: &["controller.surface", "variants.surface"],
        params: SURFACE_PARAMS,
        default: || to_value(&sample_controller().surface),
    },
    Section {
        id: "controller.boundary_layer",
        paths: &["controller.boundary_layer", "variants.boundary_layer"],
        params: BOUNDARY_LAYER_PARAMS,
        default: || to_value(&sample_controller().boundary_layer),
    },
    Section {
        id: "variants",
        paths: &["variants"],
        params: VARIANT_PARAMS,
        default: || {
            to_value(&VariantConfig {
                name: "default".into(),
                switching_gain: None,
                boundary_layer: None,
                law: None,
                surface: None,
                reference: None,
            })
        },
    },
];

impl ClosedLoopConfig {
    /// The iceoryx2 settings the processes of a run open their services with: `[ipc]`, with
    /// the recording queues (journal, telemetry, plant) sized by `[record]` for this sample
    /// rate ([`RecordConfig::queue_frames`](super::record::RecordConfig::queue_frames)).
    pub fn run_ipc(&self) -> crate::ipc::services::IpcConfig {
        let mut ipc = self.ipc.clone();
        ipc.telemetry_buffer = self
            .record
            .queue_frames(self.run.sample_period_s, self.ipc.telemetry_buffer);
        ipc
    }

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

    /// Axes in the loop (`run.axes`, within `1..=MAX_AXES`).
    pub fn axes(&self) -> usize {
        (self.run.axes as usize).clamp(1, crate::wire::MAX_AXES)
    }

    /// Axis `axis`'s own config: this one with its `[[axis]]` table merged over `[plant]`,
    /// `[observer]`, `[controller]` and `[mapping]` (a copy of this one for an axis without a
    /// table), `run.seed` + `axis` as its noise seed, one axis, no `[[axis]]` tables.
    /// Checked by [`Validate`] on load; allocates (not real-time).
    pub fn axis_config(&self, axis: usize) -> Result<ClosedLoopConfig, AxisConfigError> {
        let mut c = self.clone();
        c.axis.clear();
        c.run.axes = 1;
        c.run.seed = self.run.seed.wrapping_add(axis as u64);
        let Some(o) = self.axis.get(axis) else {
            return Ok(c);
        };
        let err = |key: String, message: String| AxisConfigError { axis, key, message };
        let mut base = match toml::Value::try_from(&c) {
            Ok(toml::Value::Table(t)) => t,
            _ => return Err(err(String::new(), "cannot be written as TOML".into())),
        };
        for (name, t) in o.sections() {
            if name == "plant" && t.contains_key("kind") {
                return Err(err(
                    "plant.kind".into(),
                    "every axis is the loop's plant kind; change its keys, not its kind".into(),
                ));
            }
            match base.get_mut(name) {
                Some(toml::Value::Table(bt)) => merge_into(bt, t),
                _ => {
                    base.insert(name.into(), toml::Value::Table(t.clone()));
                }
            }
        }
        let de = toml::Value::Table(base);
        serde_path_to_error::deserialize::<_, ClosedLoopConfig>(de).map_err(|e| {
            let key = e.path().to_string();
            err(key, e.into_inner().to_string())
        })
    }

    /// Every axis's config ([`ClosedLoopConfig::axis_config`] for `0..axes()`).
    pub fn axis_configs(&self) -> Result<Vec<ClosedLoopConfig>, AxisConfigError> {
        (0..self.axes()).map(|i| self.axis_config(i)).collect()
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
        check_section(v, CONTROLLER_PARAMS, self);
        validate_surface(&self.surface, &mut v.scope("surface"));
        validate_boundary_layer(&self.boundary_layer, &mut v.scope("boundary_layer"));
        if self.g_min_factor.is_finite() && self.g_min_factor > 0.0 && self.g_max_factor.is_finite()
        {
            v.check(
                "g_max_factor",
                self.g_max_factor >= self.g_min_factor,
                format!(
                    "must be >= g_min_factor = {} (got {})",
                    self.g_min_factor, self.g_max_factor
                ),
            );
        }
        check_section(&mut v.scope("ndo"), NDO_PARAMS, &self.ndo);
        if self.safe_command_v.is_finite() {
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
}

fn validate_surface(s: &Surface, v: &mut Scoped<'_>) {
    check_section(v, SURFACE_PARAMS, s);
}

fn validate_boundary_layer(b: &BoundaryLayer, v: &mut Scoped<'_>) {
    check_section(v, BOUNDARY_LAYER_PARAMS, b);
    if let BoundaryLayer::Varying {
        phi_m_s2, eps_m_s3, ..
    } = *b
    {
        v.check(
            "phi_m_s2",
            phi_m_s2[0] > 0.0 && phi_m_s2[0] < phi_m_s2[1] && phi_m_s2[1] < phi_m_s2[2],
            format!("must satisfy 0 < φ₁ < φ₂ < φ₃ (got {phi_m_s2:?})"),
        );
        v.check(
            "eps_m_s3",
            eps_m_s3[0] >= 0.0 && eps_m_s3[0] < eps_m_s3[1],
            format!("must satisfy 0 <= ε₁ < ε₂ (got {eps_m_s3:?}; P2's 0.5 > 0.15 is the typo docs/maths.md §2.9 swaps)"),
        );
    }
}

impl ClosedLoopConfig {
    /// `run.axes` and the `[[axis]]` tables: each axis's merged config checked as a whole,
    /// its errors named by the table's key where the table sets it (a shared key the merge
    /// made invalid is named with the axis).
    fn validate_axes(&self, v: &mut Scoped<'_>) {
        let n = self.axes();
        if self.axis.len() > n {
            v.check(
                &format!("axis[{n}]"),
                false,
                format!(
                    "{} [[axis]] tables for run.axes = {} (raise run.axes or remove tables)",
                    self.axis.len(),
                    self.run.axes
                ),
            );
        }
        if n > 1 {
            v.check(
                "run.axes",
                self.variants.is_empty(),
                "several axes need a config without [[variants]] (one controller per axis)",
            );
            v.check(
                "run.axes",
                matches!(self.plant, PlantConfig::P1(_)),
                "several axes need the P1 rig (P2's cylinder runs one axis)",
            );
        }
        for (i, f) in self.faults.iter().enumerate() {
            v.check(
                &format!("faults[{i}].axis"),
                (f.axis as usize) < n,
                format!("must be < run.axes = {n} (got {})", f.axis),
            );
        }
        if self.axis.is_empty() {
            return;
        }
        if !matches!(self.plant, PlantConfig::P1(_)) {
            v.check("axis", false, "[[axis]] tables need the P1 rig");
            return;
        }
        let shared: std::collections::BTreeSet<(String, String)> =
            super::violations(&self.without_axes())
                .into_iter()
                .collect();
        for (i, o) in self.axis.iter().enumerate().take(n) {
            let scope = format!("axis[{i}]");
            match self.axis_config(i) {
                Err(e) => v.check(&format!("{scope}.{}", e.key), false, e.message),
                Ok(c) => {
                    for (key, msg) in super::violations(&c) {
                        if shared.contains(&(key.clone(), msg.clone())) {
                            continue;
                        }
                        let own = o.sections().any(|(name, t)| {
                            key.strip_prefix(name)
                                .and_then(|k| k.strip_prefix('.'))
                                .is_some_and(|k| table_has(t, k))
                        });
                        if own {
                            v.check(&format!("{scope}.{key}"), false, msg);
                        } else {
                            v.check(
                                &key,
                                false,
                                format!("{msg} (with axis {i}'s [[axis]] table)"),
                            );
                        }
                    }
                }
            }
        }
    }

    /// This config without its `[[axis]]` tables and with one axis: the shared sections alone.
    fn without_axes(&self) -> ClosedLoopConfig {
        let mut c = self.clone();
        c.axis.clear();
        c.run.axes = 1;
        c
    }
}

impl Validate for ClosedLoopConfig {
    fn validate(&self, v: &mut Scoped<'_>) {
        let r = &self.run;
        {
            let mut v = v.scope("run");
            check_section(&mut v, RUN_PARAMS, r);
            check_transient(r.duration_s, r.transient_s, &mut v);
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
            o.common.validate(&mut v.scope("common"));
            o.y.validate(&mut v.scope("y"));
            o.p_l.validate(&mut v.scope("p_l"));
            o.v_e.validate(&mut v.scope("v_e"));
        }
        check_section(&mut v.scope("mapping"), MAPPING_PARAMS, &self.mapping);
        self.controller.validate(&mut v.scope("controller"));
        let l_max = self
            .controller
            .ndo
            .max_gain_per_s(self.controller.ndo_gain_per_s);
        v.check(
            "controller.filter_tau_s",
            self.controller.filter_tau_s * l_max < 1.0,
            match self.controller.ndo {
                NdoGain::Fixed => format!("must be < 1/ndo_gain_per_s = {}", 1.0 / l_max),
                NdoGain::Adaptive { .. } => format!(
                    "must be < 1/max(ndo_gain_per_s, ndo.eta_per_s) = {}",
                    1.0 / l_max
                ),
            },
        );
        super::reference::validate_reference(&self.reference, &mut v.scope("reference"));
        for (name, rc) in &self.references {
            let mut v = v.scope("references");
            super::reference::validate_reference(rc, &mut v.scope(name));
        }
        self.realtime.validate(
            matches!(self.plant, PlantConfig::P1(_)).then_some(r.sample_period_s),
            self.controller.u_max_v,
            &mut v.scope("realtime"),
        );
        validate_safety(&self.safety, &mut v.scope("safety"));
        validate_faults(&self.faults, self.realtime.mode, v);
        if let Some(b) = &self.bridge {
            b.validate(
                self.controller.u_max_v,
                r.sample_period_s,
                &mut v.scope("bridge"),
            );
        }
        validate_ipc(&self.ipc, &mut v.scope("ipc"));
        super::record::validate_record(&self.record, &mut v.scope("record"));
        self.live.validate(&mut v.scope("live"));
        for (i, c) in self.schedule.iter().enumerate() {
            let mut v = v.scope(&format!("schedule[{i}]"));
            // An entry after the run's end (`--duration` may shorten it) never applies.
            check_section(&mut v, super::schedule::SCHEDULE_PARAMS, c);
        }
        if !self.schedule.is_empty() {
            v.check(
                "schedule",
                self.variants.is_empty(),
                "a [[schedule]] needs a config without [[variants]] (it changes the one controller)",
            );
            v.check(
                "schedule",
                matches!(self.plant, PlantConfig::P1(_)),
                "a [[schedule]] needs the P1 rig (it changes the real-time pipeline)",
            );
        }
        self.validate_axes(v);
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
            if let Some(s) = &var.surface {
                validate_surface(s, &mut v.scope("surface"));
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

    fn validate_files(&self, base_dir: &Path, v: &mut Scoped<'_>) {
        super::reference::validate_reference_files(
            &self.reference,
            base_dir,
            &mut v.scope("reference"),
        );
        for (name, rc) in &self.references {
            let mut v = v.scope("references");
            super::reference::validate_reference_files(rc, base_dir, &mut v.scope(name));
        }
        // The schedule, checked as `ehactl param set` checks a change (the reference it may
        // rebuild can name a file).
        super::check_schedule(self, base_dir, v);
        // The bridge's and the fake driver's MAC key file, by the rules they load it with.
        if let Some(f) = self.bridge.as_ref().and_then(|b| b.mac_key_file.as_ref()) {
            let key = super::mac_key::read_key(&base_dir.join(f));
            if let Err(e) = key {
                v.check("bridge.mac_key_file", false, e.to_string());
            }
        }
    }
}
