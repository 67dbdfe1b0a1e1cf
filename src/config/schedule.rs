//! `[live]` (how changes while running are applied) and `[[schedule]]` (changes at given
//! times), the config sections of live parameters (docs/parameters.md); the checking and
//! preparing of a change is [`super::live`].

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::Scoped;
use super::params::bounds::*;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};

/// `[live]`: how changes while running are applied.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveSettings {
    /// A change whose command at its first sample differs from the old parameters' by more
    /// than this is ramped in \[V\]. Default 0.5.
    pub max_step_v: f64,
    /// The longest ramp \[s\]. Default 10.
    pub max_ramp_s: f64,
    /// A change of the reference crossfades from the old programme over this long \[s\].
    /// Default 1.
    pub reference_blend_s: f64,
}

impl Default for LiveSettings {
    fn default() -> Self {
        Self {
            max_step_v: 0.5,
            max_ramp_s: 10.0,
            reference_blend_s: 1.0,
        }
    }
}

/// `[live]`'s keys.
pub const LIVE_PARAMS: &[Param] = &[
    p(
        "max_step_v",
        "V",
        Val("0.5"),
        PositiveAtMost(1e3),
        "",
        false,
        "a change stepping the command by more is ramped in",
    ),
    p(
        "max_ramp_s",
        "s",
        Val("10.0"),
        Within(0.0, MAX_TIMEOUT_S),
        "",
        false,
        "the longest ramp",
    ),
    p(
        "reference_blend_s",
        "s",
        Val("1.0"),
        Within(0.0, MAX_TIMEOUT_S),
        "",
        false,
        "a reference change crossfades (septic, C³) over this long",
    ),
];

/// One `[[schedule]]` entry: a change applied at a sample, as a live `set` would be.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledChange {
    /// When \[s\]: the change applies from sample `round(at_s / run.sample_period_s)`.
    pub at_s: f64,
    /// The assignments, `{ "controller.k_per_s" = 15.0, "2.controller.eta_m_s3" = 400.0 }`.
    pub set: BTreeMap<String, toml::Value>,
}

/// `[[schedule]]`'s keys.
pub const SCHEDULE_PARAMS: &[Param] = &[
    p(
        "at_s",
        "s",
        Req,
        TIME_SPAN,
        "",
        false,
        "the change applies from sample `round(at_s / T_s)`",
    ),
    p(
        "set",
        "",
        Req,
        Any,
        "`{ \"[axis.]key\" = value, … }`, live keys only",
        false,
        "the assignments, checked as `ehactl param set` checks them",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "live",
        paths: &["live"],
        params: LIVE_PARAMS,
        default: || to_value(&LiveSettings::default()),
    },
    Section {
        id: "schedule",
        paths: &["schedule"],
        params: SCHEDULE_PARAMS,
        default: || {
            to_value(&ScheduledChange {
                at_s: 5.0,
                set: BTreeMap::from([("controller.k_per_s".into(), toml::Value::Float(15.0))]),
            })
        },
    },
];

impl LiveSettings {
    /// The declared ranges.
    pub fn validate(&self, v: &mut Scoped<'_>) {
        check_section(v, LIVE_PARAMS, self);
    }
}
