//! Configuration: TOML presets with `deny_unknown_fields`, validated together, every error
//! naming the file, line and key ([`error`]).
//!
//! Each parameter is declared once, in its struct: the field name carries the unit, the doc
//! comment the meaning and source, `Default` the default, and the struct's `validate` the
//! valid range. `docs/config.md` tabulates them.

pub mod bridge;
pub mod closed_loop;
pub mod controller;
pub mod error;
pub mod io_nodes;
pub mod kind;
pub mod manipulator;
pub mod observers;
pub mod realtime;

pub use error::{ConfigError, ConfigErrors, LoadError, Scoped, Validator};
pub use kind::{ConfigKind, kind_of};

use std::path::Path;

use crate::model::eha::EhaParams;
use crate::model::friction::Friction;
use crate::model::p1::P1RigParams;
use crate::model::p2::P2CylinderParams;

/// The exit code of a process refused for a bad configuration (`EX_CONFIG` of sysexits.h).
pub const EXIT_BAD_CONFIG: i32 = 78;

/// A configuration that can check its own values and cross-field rules.
pub trait Validate {
    /// Record every violated rule in `v`, with keys relative to this struct.
    fn validate(&self, v: &mut Scoped<'_>);
}

/// Parse and validate a config of type `T` from its source text.
pub fn from_str<T>(file: &Path, src: &str) -> Result<T, ConfigErrors>
where
    T: serde::de::DeserializeOwned + Validate,
{
    let cfg: T = error::parse_str(file, src)?;
    let mut v = Validator::new();
    cfg.validate(&mut v.scope(""));
    v.finish(file, src)?;
    Ok(cfg)
}

/// Read, parse and validate a config file.
pub fn load<T>(path: &Path) -> Result<(T, String), LoadError>
where
    T: serde::de::DeserializeOwned + Validate,
{
    let src = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let cfg = from_str(path, &src).map_err(LoadError::Invalid)?;
    Ok((cfg, src))
}

impl Validate for EhaParams {
    fn validate(&self, v: &mut Scoped<'_>) {
        v.positive("mass_kg", self.mass_kg);
        v.positive("piston_area_m2", self.piston_area_m2);
        v.positive("chamber_volume_m3", self.chamber_volume_m3);
        v.positive("bulk_modulus_pa", self.bulk_modulus_pa);
        v.positive("kq_m3_per_s_v_sqrt_pa", self.kq_m3_per_s_v_sqrt_pa);
        v.positive("ke_v_per_v", self.ke_v_per_v);
        v.positive("valve_omega_rad_s", self.valve_omega_rad_s);
        v.positive("valve_zeta", self.valve_zeta);
        v.positive("supply_pressure_pa", self.supply_pressure_pa);
        v.non_negative("viscous_n_s_per_m", self.viscous_n_s_per_m);
    }
}

impl Validate for Friction {
    fn validate(&self, v: &mut Scoped<'_>) {
        let levels = |v: &mut Scoped<'_>, fc: f64, fs: f64, vs: f64| {
            v.positive("coulomb_n", fc);
            v.positive("stribeck_velocity_m_s", vs);
            v.check(
                "static_n",
                fs.is_finite() && fs >= fc,
                format!("must be >= coulomb_n = {fc} (got {fs})"),
            );
        };
        match self {
            Friction::None => {}
            Friction::Stribeck(s) => {
                levels(v, s.coulomb_n, s.static_n, s.stribeck_velocity_m_s);
                v.positive("tanh_velocity_m_s", s.tanh_velocity_m_s);
            }
            Friction::Lugre(l) => {
                levels(v, l.coulomb_n, l.static_n, l.stribeck_velocity_m_s);
                v.positive("sigma0_n_per_m", l.sigma0_n_per_m);
                v.non_negative("sigma1_n_s_per_m", l.sigma1_n_s_per_m);
            }
        }
    }
}

/// Checks of the rig that depend on the sample period the rig is stepped with.
pub fn validate_rig(p: &P1RigParams, sample_period_s: f64, v: &mut Scoped<'_>) {
    p.actuator.validate(&mut v.scope("actuator"));
    p.friction.validate(&mut v.scope("friction"));
    v.non_negative("dead_zone_v", p.dead_zone_v);
    v.finite("spool_bias_v", p.spool_bias_v);
    v.non_negative("leakage_m3_per_s_pa", p.leakage_m3_per_s_pa);
    v.non_negative("load.stiffness_n_per_m", p.load.stiffness_n_per_m);
    v.non_negative("load.damping_n_s_per_m", p.load.damping_n_s_per_m);
    v.finite("stroke_min_m", p.stroke_min_m);
    v.check(
        "stroke_max_m",
        p.stroke_max_m.is_finite() && p.stroke_max_m > p.stroke_min_m,
        format!(
            "must be > stroke_min_m = {} (got {})",
            p.stroke_min_m, p.stroke_max_m
        ),
    );
    v.check(
        "initial.y_m",
        p.initial.y_m >= p.stroke_min_m && p.initial.y_m <= p.stroke_max_m,
        format!(
            "must lie within the stroke [{}, {}] (got {})",
            p.stroke_min_m, p.stroke_max_m, p.initial.y_m
        ),
    );
    v.non_negative("noise.y_m", p.noise.y_m);
    v.non_negative("noise.p_l_pa", p.noise.p_l_pa);
    v.non_negative("noise.v_e_v", p.noise.v_e_v);
    check_substep(p.substep_s, sample_period_s, v);
}

/// Checks of P2's cylinder (spec §2.1) stepped at `sample_period_s`.
pub fn validate_p2(p: &P2CylinderParams, sample_period_s: f64, v: &mut Scoped<'_>) {
    v.positive("supply_pressure_pa", p.supply_pressure_pa);
    v.check(
        "tank_pressure_pa",
        p.tank_pressure_pa >= 0.0 && p.tank_pressure_pa < p.supply_pressure_pa,
        format!(
            "must be in [0, supply_pressure_pa) (got {})",
            p.tank_pressure_pa
        ),
    );
    for (k, x) in [
        ("volume1_m3", p.volume1_m3),
        ("volume2_m3", p.volume2_m3),
        ("area1_m2", p.area1_m2),
        ("area2_m2", p.area2_m2),
        ("stroke_m", p.stroke_m),
        ("mass_kg", p.mass_kg),
        ("bulk_modulus_pa", p.bulk_modulus_pa),
        ("density_kg_m3", p.density_kg_m3),
        ("discharge_coefficient", p.discharge_coefficient),
        ("area_gradient1_m", p.area_gradient1_m),
        ("area_gradient2_m", p.area_gradient2_m),
        ("spool_gain_m_per_v", p.spool_gain_m_per_v),
    ] {
        v.positive(k, x);
    }
    v.non_negative("viscous_n_s_per_m", p.viscous_n_s_per_m);
    v.non_negative("load_stiffness_n_per_m", p.load_stiffness_n_per_m);
    v.non_negative("leakage_m3_per_s_pa", p.leakage_m3_per_s_pa);
    Friction::Lugre(p.friction).validate(&mut v.scope("friction"));
    let half = 0.5 * p.stroke_m;
    v.check(
        "volume1_m3",
        p.volume1_m3 > p.area1_m2 * half,
        format!(
            "must exceed area1_m2·stroke_m/2 = {} so chamber 1 never empties",
            p.area1_m2 * half
        ),
    );
    v.check(
        "volume2_m3",
        p.volume2_m3 > p.area2_m2 * half,
        format!(
            "must exceed area2_m2·stroke_m/2 = {} so chamber 2 never empties",
            p.area2_m2 * half
        ),
    );
    v.check(
        "initial.x_p_m",
        p.initial.x_p_m.abs() <= half,
        format!(
            "must lie within ±stroke_m/2 = {half} (got {})",
            p.initial.x_p_m
        ),
    );
    check_substep(p.substep_s, sample_period_s, v);
}

/// `substep_s` is positive and divides the sample period into whole RK4 sub-steps.
fn check_substep(substep_s: f64, sample_period_s: f64, v: &mut Scoped<'_>) {
    v.positive("substep_s", substep_s);
    if substep_s > 0.0 && sample_period_s > 0.0 {
        let n = sample_period_s / substep_s;
        v.check(
            "substep_s",
            n.round() >= 1.0 && (n - n.round()).abs() <= 1e-9 * n,
            format!(
                "must divide the sample period {sample_period_s} s into whole sub-steps \
                 (got {substep_s} s, {n} sub-steps)"
            ),
        );
    }
}
