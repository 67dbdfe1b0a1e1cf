//! The plant sections whose structs live in [`crate::model`]: the simulated P1 rig
//! (`[plant]` of the observer study and of `kind = "p1"`), its actuator (also the observers'
//! nominal model), friction, load, noise and initial state, and P2's cylinder
//! (`kind = "p2"`). Declared and validated here.

use super::params::bounds::*;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use super::{Scoped, Validate};
use crate::model::eha::EhaParams;
use crate::model::friction::{Friction, LugreParams, StribeckParams};
use crate::model::p1::{InitialState, IsolatorLoad, P1RigParams, SensorNoise};
use crate::model::p2::{P2CylinderParams, P2InitialState};

/// The P1 rig's `[plant]` keys (its tables below).
pub const RIG_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`p1` (closed loop only)",
        false,
        "the simulated P1 rig",
    ),
    p(
        "dead_zone_v",
        "V",
        Val("0.2"),
        Within(0.0, 1e3),
        "",
        false,
        "half-width of the valve dead zone in `Ψ(v_e) = k_q·dz(v_e)` (maths §1.8 [A])",
    ),
    p(
        "spool_bias_v",
        "V",
        Val("0.05"),
        Within(-1e3, 1e3),
        "",
        false,
        "spool-signal bias `v_e0` (P1 eq. 1)",
    ),
    p(
        "flow_law",
        "",
        Val("\"physical\""),
        Any,
        "`paper`, `physical`",
        false,
        "`√(P_s − |P_L|)` (P1 eq. 1) or `√(P_s − sign(v)·P_L)` (maths §1.6.7)",
    ),
    p(
        "leakage_m3_per_s_pa",
        "m³/(s·Pa)",
        Val("1e-10"),
        Within(0.0, 1e-3),
        "",
        false,
        "internal leakage `C_L`; 0 is P1 exact (maths §1.8)",
    ),
    p(
        "stroke_min_m",
        "m",
        Val("-0.2"),
        Within(-1e3, 1e3),
        "< stroke_max_m",
        false,
        "lower hard end stop",
    ),
    p(
        "stroke_max_m",
        "m",
        Val("0.2"),
        Within(-1e3, 1e3),
        "> stroke_min_m",
        false,
        "upper hard end stop",
    ),
    p(
        "substep_s",
        "s",
        Val("1e-4"),
        SUBSTEP,
        "divides `sample_period_s`",
        false,
        "RK4 sub-step (maths §5)",
    ),
];

/// `[plant.actuator]` = `[observer.model]`: P1 Table 1.
pub const ACTUATOR_PARAMS: &[Param] = &[
    p(
        "mass_kg",
        "kg",
        Val("440.0"),
        PositiveAtMost(1e6),
        "",
        false,
        "moving mass `m`",
    ),
    p(
        "piston_area_m2",
        "m²",
        Val("0.01"),
        PositiveAtMost(1e2),
        "",
        false,
        "piston area `A_p`, each side",
    ),
    p(
        "chamber_volume_m3",
        "m³",
        Val("0.004"),
        PositiveAtMost(1e2),
        "",
        false,
        "chamber volume `V_0`, piston centred",
    ),
    p(
        "bulk_modulus_pa",
        "Pa",
        Val("1e9"),
        PositiveAtMost(1e12),
        "",
        false,
        "effective bulk modulus `β`",
    ),
    p(
        "kq_m3_per_s_v_sqrt_pa",
        "m³/(s·V·√Pa)",
        Val("6e-7"),
        PositiveAtMost(1.0),
        "",
        false,
        "nominal valve flow gain `k_q`",
    ),
    p(
        "ke_v_per_v",
        "V/V",
        Val("0.49"),
        PositiveAtMost(1e3),
        "",
        false,
        "valve input gain `k_e`",
    ),
    p(
        "valve_omega_rad_s",
        "rad/s",
        Val("152.0"),
        PositiveAtMost(1e6),
        "",
        false,
        "valve natural frequency `ω_nv`",
    ),
    p(
        "valve_zeta",
        "",
        Val("0.92"),
        PositiveAtMost(1e3),
        "",
        false,
        "valve damping ratio `ε_v`",
    ),
    p(
        "supply_pressure_pa",
        "Pa",
        Val("1e7"),
        PositiveAtMost(1e12),
        "",
        false,
        "supply pressure `P_s`",
    ),
    p(
        "viscous_n_s_per_m",
        "N·s/m",
        Val("3000.0"),
        Within(0.0, 1e12),
        "",
        false,
        "viscous coefficient `b`; not in P1 (maths §1.8 [A])",
    ),
];

/// `[plant.friction]`, `model = "lugre"` (the default).
pub const LUGRE_PARAMS: &[Param] = &[
    p(
        "model",
        "",
        Val("\"lugre\""),
        Any,
        "`none`, `stribeck`, `lugre`",
        false,
        "the friction model",
    ),
    p(
        "coulomb_n",
        "N",
        Val("400.0"),
        PositiveAtMost(1e12),
        "",
        false,
        "Coulomb level `F_c`",
    ),
    p(
        "static_n",
        "N",
        Val("600.0"),
        Within(-1e12, 1e12),
        "≥ coulomb_n",
        false,
        "breakaway level `F_s`",
    ),
    p(
        "stribeck_velocity_m_s",
        "m/s",
        Val("0.01"),
        PositiveAtMost(1e3),
        "",
        false,
        "Stribeck velocity `v_s`",
    ),
    p(
        "sigma0_n_per_m",
        "N/m",
        Val("1e6"),
        PositiveAtMost(1e12),
        "",
        false,
        "bristle stiffness `σ₀`",
    ),
    p(
        "sigma1_n_s_per_m",
        "N·s/m",
        Val("2e4"),
        Within(0.0, 1e12),
        "",
        false,
        "bristle damping `σ₁`",
    ),
];

/// `[plant.friction]`, `model = "stribeck"`.
pub const STRIBECK_PARAMS: &[Param] = &[
    p(
        "model",
        "",
        Req,
        Any,
        "`stribeck`",
        false,
        "the friction model",
    ),
    p(
        "coulomb_n",
        "N",
        Val("400.0"),
        PositiveAtMost(1e12),
        "",
        false,
        "Coulomb level `F_c`",
    ),
    p(
        "static_n",
        "N",
        Val("600.0"),
        Within(-1e12, 1e12),
        "≥ coulomb_n",
        false,
        "breakaway level `F_s`",
    ),
    p(
        "stribeck_velocity_m_s",
        "m/s",
        Val("0.01"),
        PositiveAtMost(1e3),
        "",
        false,
        "Stribeck velocity `v_s`",
    ),
    p(
        "tanh_velocity_m_s",
        "m/s",
        Val("1e-3"),
        PositiveAtMost(1e3),
        "",
        false,
        "smoothing velocity of the `tanh` sign",
    ),
];

/// `[plant.load]`: the isolator under test, `F_ext = k·y + c·ẏ`.
pub const LOAD_PARAMS: &[Param] = &[
    p(
        "stiffness_n_per_m",
        "N/m",
        Val("0.0"),
        Within(0.0, 1e12),
        "",
        false,
        "`k`",
    ),
    p(
        "damping_n_s_per_m",
        "N·s/m",
        Val("0.0"),
        Within(0.0, 1e12),
        "",
        false,
        "`c`",
    ),
];

/// `[plant.noise]`: 1σ Gaussian sensor noise.
pub const NOISE_PARAMS: &[Param] = &[
    p(
        "y_m",
        "m",
        Val("1e-6"),
        Within(0.0, 1e3),
        "",
        false,
        "position noise",
    ),
    p(
        "p_l_pa",
        "Pa",
        Val("2e3"),
        Within(0.0, 1e12),
        "",
        false,
        "load-pressure noise",
    ),
    p(
        "v_e_v",
        "V",
        Val("0.02"),
        Within(0.0, 1e3),
        "",
        false,
        "spool-signal noise",
    ),
];

/// `[plant.initial]`: the P1 rig's state at t = 0.
pub const INITIAL_PARAMS: &[Param] = &[
    p(
        "y_m",
        "m",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within the stroke",
        false,
        "position",
    ),
    p(
        "y_dot_m_s",
        "m/s",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "velocity",
    ),
    p(
        "p_l_pa",
        "Pa",
        Val("0.0"),
        Within(-1e12, 1e12),
        "",
        false,
        "load pressure",
    ),
    p(
        "v_e_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "spool signal",
    ),
    p(
        "v_e_dot_v_s",
        "V/s",
        Val("0.0"),
        Within(-1e9, 1e9),
        "",
        false,
        "its rate",
    ),
];

/// `kind = "p2"`: P2's single-rod cylinder (Table 1); `[plant.friction]` takes the LuGre keys.
pub const P2_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`p2`",
        false,
        "P2's cylinder, seen by the controller through its true state",
    ),
    p(
        "supply_pressure_pa",
        "Pa",
        Val("7.5e6"),
        PositiveAtMost(1e12),
        "",
        false,
        "supply pressure `p_s`",
    ),
    p(
        "tank_pressure_pa",
        "Pa",
        Val("0.0"),
        Within(0.0, 1e12),
        "< supply_pressure_pa",
        false,
        "tank pressure",
    ),
    p(
        "volume1_m3",
        "m³",
        Val("0.602e-3"),
        PositiveAtMost(1e2),
        "> area1_m2·stroke_m/2",
        false,
        "cap-side chamber volume at mid-stroke",
    ),
    p(
        "volume2_m3",
        "m³",
        Val("0.496e-3"),
        PositiveAtMost(1e2),
        "> area2_m2·stroke_m/2",
        false,
        "rod-side chamber volume at mid-stroke",
    ),
    p(
        "area1_m2",
        "m²",
        Val("2.29e-3"),
        PositiveAtMost(1e2),
        "",
        false,
        "cap-side area",
    ),
    p(
        "area2_m2",
        "m²",
        Val("1.58e-3"),
        PositiveAtMost(1e2),
        "",
        false,
        "rod-side area",
    ),
    p(
        "stroke_m",
        "m",
        Val("0.3"),
        PositiveAtMost(1e3),
        "",
        false,
        "total stroke; hard stops at ±stroke/2",
    ),
    p(
        "mass_kg",
        "kg",
        Val("20.0"),
        PositiveAtMost(1e6),
        "",
        false,
        "moving mass",
    ),
    p(
        "bulk_modulus_pa",
        "Pa",
        Val("1e9"),
        PositiveAtMost(1e12),
        "",
        false,
        "bulk modulus",
    ),
    p(
        "density_kg_m3",
        "kg/m³",
        Val("850.0"),
        PositiveAtMost(1e5),
        "",
        false,
        "oil density",
    ),
    p(
        "discharge_coefficient",
        "",
        Val("0.6"),
        PositiveAtMost(10.0),
        "",
        false,
        "`C_d`",
    ),
    p(
        "area_gradient1_m",
        "m",
        Val("0.02"),
        PositiveAtMost(1e3),
        "",
        false,
        "metering-edge area gradient `w₁`",
    ),
    p(
        "area_gradient2_m",
        "m",
        Val("0.02"),
        PositiveAtMost(1e3),
        "",
        false,
        "metering-edge area gradient `w₂`",
    ),
    p(
        "spool_gain_m_per_v",
        "m/V",
        Val("2.54e-4"),
        PositiveAtMost(1.0),
        "",
        false,
        "`x_v = k_a·u`",
    ),
    p(
        "viscous_n_s_per_m",
        "N·s/m",
        Val("110.0"),
        Within(0.0, 1e12),
        "",
        false,
        "viscous friction `k_v`",
    ),
    p(
        "load_stiffness_n_per_m",
        "N/m",
        Val("33300.0"),
        Within(0.0, 1e12),
        "",
        false,
        "`F_d = k_df·x_p`",
    ),
    p(
        "leakage_m3_per_s_pa",
        "m³/(s·Pa)",
        Val("0.0"),
        Within(0.0, 1e-3),
        "",
        false,
        "cross-piston leakage",
    ),
    p(
        "substep_s",
        "s",
        Val("1e-4"),
        SUBSTEP,
        "divides `sample_period_s`",
        false,
        "RK4 sub-step",
    ),
];

/// `[plant.initial]` of P2's cylinder.
pub const P2_INITIAL_PARAMS: &[Param] = &[
    p(
        "x_p_m",
        "m",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within ±stroke_m/2",
        false,
        "start position",
    ),
    p(
        "v_p_m_s",
        "m/s",
        Val("0.0"),
        Within(-1e3, 1e3),
        "",
        false,
        "start velocity",
    ),
    p(
        "p1_pa",
        "Pa",
        Opt("force balance with `p₁ + p₂ = p_s + p_t`"),
        Within(-1e12, 1e12),
        "",
        false,
        "cap-side chamber pressure",
    ),
    p(
        "p2_pa",
        "Pa",
        Opt("force balance"),
        Within(-1e12, 1e12),
        "",
        false,
        "rod-side chamber pressure",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "plant.p1",
        paths: &["plant"],
        params: RIG_PARAMS,
        default: || to_value(&P1RigParams::default()),
    },
    Section {
        id: "plant.actuator",
        paths: &["plant.actuator", "observer.model", "observer.common.model"],
        params: ACTUATOR_PARAMS,
        default: || to_value(&EhaParams::default()),
    },
    Section {
        id: "plant.friction.lugre",
        paths: &["plant.friction"],
        params: LUGRE_PARAMS,
        default: || to_value(&Friction::Lugre(LugreParams::default())),
    },
    Section {
        id: "plant.friction.stribeck",
        paths: &["plant.friction"],
        params: STRIBECK_PARAMS,
        default: || to_value(&Friction::Stribeck(StribeckParams::default())),
    },
    Section {
        id: "plant.load",
        paths: &["plant.load"],
        params: LOAD_PARAMS,
        default: || to_value(&IsolatorLoad::default()),
    },
    Section {
        id: "plant.noise",
        paths: &["plant.noise"],
        params: NOISE_PARAMS,
        default: || to_value(&SensorNoise::default()),
    },
    Section {
        id: "plant.initial",
        paths: &["plant.initial"],
        params: INITIAL_PARAMS,
        default: || to_value(&InitialState::default()),
    },
    Section {
        id: "plant.p2",
        paths: &["plant"],
        params: P2_PARAMS,
        default: || to_value(&P2CylinderParams::default()),
    },
    Section {
        id: "plant.p2.initial",
        paths: &["plant.initial"],
        params: P2_INITIAL_PARAMS,
        default: || to_value(&P2InitialState::default()),
    },
];

impl Validate for EhaParams {
    fn validate(&self, v: &mut Scoped<'_>) {
        check_section(v, ACTUATOR_PARAMS, self);
    }
}

impl Validate for Friction {
    fn validate(&self, v: &mut Scoped<'_>) {
        let (fc, fs) = match self {
            Friction::None => return,
            Friction::Stribeck(s) => {
                check_section(v, STRIBECK_PARAMS, self);
                (s.coulomb_n, s.static_n)
            }
            Friction::Lugre(l) => {
                check_section(v, LUGRE_PARAMS, self);
                (l.coulomb_n, l.static_n)
            }
        };
        if fs.is_finite() {
            v.check(
                "static_n",
                fs >= fc,
                format!("must be >= coulomb_n = {fc} (got {fs})"),
            );
        }
    }
}

/// Checks of the rig that depend on the sample period the rig is stepped with.
pub fn validate_rig(p: &P1RigParams, sample_period_s: f64, v: &mut Scoped<'_>) {
    check_section(v, RIG_PARAMS, p);
    p.actuator.validate(&mut v.scope("actuator"));
    p.friction.validate(&mut v.scope("friction"));
    check_section(&mut v.scope("load"), LOAD_PARAMS, &p.load);
    check_section(&mut v.scope("noise"), NOISE_PARAMS, &p.noise);
    check_section(&mut v.scope("initial"), INITIAL_PARAMS, &p.initial);
    if p.stroke_min_m.is_finite() && p.stroke_max_m.is_finite() {
        v.check(
            "stroke_max_m",
            p.stroke_max_m > p.stroke_min_m,
            format!(
                "must be > stroke_min_m = {} (got {})",
                p.stroke_min_m, p.stroke_max_m
            ),
        );
    }
    v.check(
        "initial.y_m",
        p.initial.y_m >= p.stroke_min_m && p.initial.y_m <= p.stroke_max_m,
        format!(
            "must lie within the stroke [{}, {}] (got {})",
            p.stroke_min_m, p.stroke_max_m, p.initial.y_m
        ),
    );
    check_substep(p.substep_s, sample_period_s, v);
}

/// Checks of P2's cylinder (docs/maths.md §2.1) stepped at `sample_period_s`.
pub fn validate_p2(p: &P2CylinderParams, sample_period_s: f64, v: &mut Scoped<'_>) {
    check_section(v, P2_PARAMS, p);
    check_section(&mut v.scope("initial"), P2_INITIAL_PARAMS, &p.initial);
    if p.tank_pressure_pa.is_finite() && p.tank_pressure_pa >= 0.0 {
        v.check(
            "tank_pressure_pa",
            p.tank_pressure_pa < p.supply_pressure_pa,
            format!(
                "must be < supply_pressure_pa = {} (got {})",
                p.supply_pressure_pa, p.tank_pressure_pa
            ),
        );
    }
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

/// `substep_s` divides the sample period into whole RK4 sub-steps (its range is declared), so
/// the plant integrates with the step the file names. A sample period changed alone (a faster
/// rate) usually needs a new sub-step: the message names the largest one no longer than the
/// given that divides the period (`T_s / ⌈T_s/h⌉`), keeping the integration at least as
/// accurate.
pub(super) fn check_substep(substep_s: f64, sample_period_s: f64, v: &mut Scoped<'_>) {
    if substep_s > 0.0 && substep_s.is_finite() && sample_period_s > 0.0 {
        let n = sample_period_s / substep_s;
        let fits = crate::model::integrate::substeps(sample_period_s, substep_s);
        v.check(
            "substep_s",
            n.round() >= 1.0 && (n - n.round()).abs() <= 1e-9 * n,
            format!(
                "must divide the sample period {sample_period_s} s into whole sub-steps \
                 (got {substep_s} s, {n} sub-steps; {} s divides it in {fits})",
                sample_period_s / fits as f64
            ),
        );
    }
}
