//! Tests of the P2 cylinder model: the Table 1 defaults, the hydraulic frequency, rest and
//! initial pressures, the end stops, RK4 convergence, the lumped disturbance, acceleration and
//! jerk against finite differences, and the stiff bristle regime.

use super::*;

/// Table 1 without friction, viscous damping, load or leakage: then `ȧ = f + g·u` exactly.
fn ideal() -> P2CylinderParams {
    let mut p = P2CylinderParams::default();
    p.friction.sigma0_n_per_m = 0.0;
    p.friction.sigma1_n_s_per_m = 0.0;
    p.viscous_n_s_per_m = 0.0;
    p.load_stiffness_n_per_m = 0.0;
    p.leakage_m3_per_s_pa = 0.0;
    p
}

#[test]
fn defaults_are_p2_table_1_and_toml_round_trips() {
    let p = P2CylinderParams::default();
    assert_eq!(p.supply_pressure_pa, 7.5e6);
    assert_eq!(p.tank_pressure_pa, 0.0);
    assert_eq!(p.volume1_m3, 0.602e-3);
    assert_eq!(p.volume2_m3, 0.496e-3);
    assert_eq!(p.area1_m2, 2.29e-3);
    assert_eq!(p.area2_m2, 1.58e-3);
    assert_eq!(p.stroke_m, 0.3);
    assert_eq!(p.mass_kg, 20.0);
    assert_eq!(p.bulk_modulus_pa, 1e9);
    assert_eq!(p.density_kg_m3, 850.0);
    assert_eq!(p.discharge_coefficient, 0.6);
    assert_eq!(p.area_gradient1_m, 0.02);
    assert_eq!(p.area_gradient2_m, 0.02);
    assert_eq!(p.spool_gain_m_per_v, 2.54e-4);
    assert_eq!(p.viscous_n_s_per_m, 110.0);
    assert_eq!(p.friction.static_n, 420.0);
    assert_eq!(p.friction.coulomb_n, 310.0);
    assert_eq!(p.friction.sigma0_n_per_m, 14e5);
    assert_eq!(p.friction.sigma1_n_s_per_m, 490.0);
    assert_eq!(p.friction.stribeck_velocity_m_s, 0.02);
    assert_eq!(p.load_stiffness_n_per_m, 33_300.0);
    assert_eq!(p.leakage_m3_per_s_pa, 0.0);
    assert_eq!(p.substep_s, 1e-4);
    assert_eq!(p.initial, P2InitialState::default());
    assert_eq!(p.stroke_limits_m(), (-0.15, 0.15));
    // Both chambers keep a positive (dead) volume at the stops.
    let (v1, _) = p.chamber_volumes_m3(-0.15);
    let (_, v2) = p.chamber_volumes_m3(0.15);
    assert!(v1 > 2.5e-4 && v2 > 2.5e-4);

    let empty: P2CylinderParams = toml::from_str("").unwrap();
    assert_eq!(empty, p);
    let text = toml::to_string(&p).unwrap();
    let back: P2CylinderParams = toml::from_str(&text).unwrap();
    assert_eq!(back, p);
    assert!(toml::from_str::<P2CylinderParams>("mass = 20.0").is_err());
    assert!(toml::from_str::<P2CylinderParams>("[initial]\np3_pa = 1.0").is_err());
    let part: P2CylinderParams =
        toml::from_str("mass_kg = 25.0\n[initial]\nx_p_m = 0.01\np1_pa = 3e6\n").unwrap();
    assert_eq!(part.mass_kg, 25.0);
    assert_eq!(part.initial.p1_pa, Some(3e6));
    assert_eq!(part.initial.p2_pa, None);
    assert_eq!(part.area1_m2, 2.29e-3);
}

#[test]
fn hydraulic_frequency_at_mid_stroke_is_829_rad_s() {
    let c = P2Cylinder::new(P2CylinderParams::default(), 1e-3);
    let w = c.hydraulic_omega_rad_s();
    assert!((w / 829.0 - 1.0).abs() < 0.02, "ω_h = {w}");
    // f = −ω_h² v.
    let mut p = P2CylinderParams::default();
    p.initial.v_p_m_s = 0.1;
    let c = P2Cylinder::new(p, 1e-3);
    let (f, _) = c.model_f_g(1.0);
    assert!((f + w * w * 0.1).abs() < 1e-9 * f.abs());
    // Stiffer towards the ends, where one chamber is small.
    assert!(p.hydraulic_omega_rad_s(0.15) > w && p.hydraulic_omega_rad_s(-0.15) > w);
}

#[test]
fn at_rest_with_zero_input_the_piston_stays_put() {
    let p = P2CylinderParams::default();
    let (p1, p2) = p.balanced_pressures_pa(0.0);
    assert!((p1 - 1.58 / 3.87 * 7.5e6).abs() < 1e-6);
    assert!((p2 - 2.29 / 3.87 * 7.5e6).abs() < 1e-6);
    assert!((p1 + p2 - 7.5e6).abs() < 1e-6);
    for x0 in [0.0, 0.05, -0.1] {
        let mut p = p;
        p.initial.x_p_m = x0;
        let mut c = P2Cylinder::new(p, 1e-3);
        let s0 = c.state();
        assert!(s0.a_p_m_s2.abs() < 1e-9, "a₀ = {}", s0.a_p_m_s2);
        assert!((s0.p1_pa * p.area1_m2 - s0.p2_pa * p.area2_m2 - c.load_force_n()).abs() < 1e-6);
        assert!(c.lumped_disturbance(0.0).abs() < 1e-6);
        for _ in 0..2000 {
            c.step(0.0);
        }
        let s = c.state();
        assert!(
            (s.x_p_m - x0).abs() < 1e-12,
            "x0 = {x0}: drifted to {}",
            s.x_p_m
        );
        assert!(s.v_p_m_s.abs() < 1e-10);
        assert!((s.p1_pa - s0.p1_pa).abs() < 1e-3 && (s.p2_pa - s0.p2_pa).abs() < 1e-3);
    }
}

#[test]
fn given_initial_pressures_are_completed_by_the_force_balance() {
    let mut p = P2CylinderParams::default();
    p.initial.x_p_m = 0.02;
    p.initial.p1_pa = Some(2e6);
    let c = P2Cylinder::new(p, 1e-3);
    assert_eq!(c.state().p1_pa, 2e6);
    assert!(c.state().a_p_m_s2.abs() < 1e-9);
    p.initial.p1_pa = None;
    p.initial.p2_pa = Some(5e6);
    let c = P2Cylinder::new(p, 1e-3);
    assert_eq!(c.state().p2_pa, 5e6);
    assert!(c.state().a_p_m_s2.abs() < 1e-9);
    // Starting in motion: the bristle at steady state, and a₀ = 0.
    p.initial.p2_pa = None;
    p.initial.v_p_m_s = -0.05;
    let c = P2Cylinder::new(p, 1e-3);
    assert!(c.state().a_p_m_s2.abs() < 1e-9);
    assert!((c.plant_state()[ix::Z] + p.friction.g_n(-0.05) / 1.4e6).abs() < 1e-15);
}

#[test]
fn constant_input_drives_the_piston_into_the_stop_without_nan() {
    for u in [2.0, -2.0] {
        let p = P2CylinderParams::default();
        let p_max = PRESSURE_CEILING_FACTOR * p.supply_pressure_pa;
        let stop = 0.15 * sign(u);
        let mut c = P2Cylinder::new(p, 1e-3);
        let mut reached = None;
        for k in 0..3000 {
            c.step(u);
            let s = c.state();
            assert!(c.plant_state().iter().all(|v| v.is_finite()), "k = {k}");
            assert!(s.a_p_m_s2.is_finite() && c.lumped_disturbance(u).is_finite());
            assert!((0.0..=p_max).contains(&s.p1_pa) && (0.0..=p_max).contains(&s.p2_pa));
            assert!(s.x_p_m.abs() <= 0.15);
            if k == 20 {
                assert!(
                    s.x_p_m * u > 0.0 && s.v_p_m_s * u > 0.0,
                    "u = {u}: wrong way"
                );
            }
            if reached.is_none() && s.x_p_m == stop {
                reached = Some(k);
            }
        }
        assert!(reached.is_some(), "u = {u}: stop not reached");
        let s = c.state();
        assert_eq!(s.x_p_m, stop);
        assert_eq!(s.v_p_m_s, 0.0);
        // Pinned: the stop takes the net force.
        assert_eq!(s.a_p_m_s2, 0.0);
        assert_eq!(c.jerk_m_s3(u), 0.0);
        assert_eq!(c.state_derivative(u)[ix::V_P], 0.0);
        // Held by the stop, the supplied chamber fills to p_s and the other drains.
        let (p_in, p_out) = if u > 0.0 {
            (s.p1_pa, s.p2_pa)
        } else {
            (s.p2_pa, s.p1_pa)
        };
        assert!((p_in - p.supply_pressure_pa).abs() < 1e3, "p_in = {p_in}");
        assert!(p_out < 1e3, "p_out = {p_out}");
        // Reversing the command pulls the piston off the stop.
        for _ in 0..50 {
            c.step(-u);
        }
        assert!(c.state().x_p_m.abs() < 0.15 && c.state().v_p_m_s * u < 0.0);
    }
}

/// RK4 converges at fourth order on a smooth case: full Table 1 physics plus leakage,
/// constant `u > 0` (the spool never changes sign, `v > 0` throughout, pressures away from
/// the rails and the piston away from the stops).
#[test]
fn rk4_shows_fourth_order_convergence() {
    let period = 1e-3;
    let run = |substep: f64| {
        let p = P2CylinderParams {
            substep_s: substep,
            leakage_m3_per_s_pa: 1e-12,
            ..Default::default()
        };
        let mut c = P2Cylinder::new(p, period);
        for _ in 0..30 {
            c.step(1.0);
            assert!(c.state().v_p_m_s > 0.0);
        }
        *c.plant_state()
    };
    let reference = run(period / 320.0);
    let err = |x: P2Vector| {
        let d = x - reference;
        (d[0] / 1e-3).abs()
            + (d[1] / 1e-2).abs()
            + (d[2] / 1e5).abs()
            + (d[3] / 1e5).abs()
            + (d[4] / 1e-4).abs()
    };
    let (e1, e2, e3) = (
        err(run(period / 5.0)),
        err(run(period / 10.0)),
        err(run(period / 20.0)),
    );
    let (r1, r2) = (e1 / e2, e2 / e3);
    assert!(
        (13.0..19.0).contains(&r1),
        "h→h/2 error ratio {r1} (e = {e1:e}, {e2:e})"
    );
    assert!(
        (13.0..19.0).contains(&r2),
        "h/2→h/4 error ratio {r2} (e = {e2:e}, {e3:e})"
    );
}

/// With friction, load and leakage all zero, `ȧ = f + g·u` holds identically: this
/// checks `f` and `g` (both spool directions) against the plant's own derivatives.
#[test]
fn lumped_disturbance_vanishes_for_the_ideal_plant() {
    let mut c = P2Cylinder::new(ideal(), 1e-3);
    let mut worst = 0.0f64;
    for k in 0..600 {
        let t = k as f64 * 1e-3;
        let u = 3.0 * (2.0 * std::f64::consts::PI * 4.0 * t).sin() + 0.3;
        let (f, g) = c.model_f_g(u);
        let d = c.lumped_disturbance(u);
        let scale = f.abs() + (g * u).abs();
        worst = worst.max(d.abs() / scale.max(1e-300));
        assert!(
            d.abs() <= 1e-9 * scale + 1e-9,
            "k = {k}: D = {d}, |f|+|gu| = {scale}"
        );
        c.step(u);
    }
    assert!(worst < 1e-9, "worst relative D = {worst:e}");
    // The same motion with Table 1's friction and load has a clearly non-zero D.
    let mut c = P2Cylinder::new(P2CylinderParams::default(), 1e-3);
    for _ in 0..50 {
        c.step(1.0);
    }
    let (f, g) = c.model_f_g(1.0);
    let d = c.lumped_disturbance(1.0);
    assert!(d.abs() > 1e-3 * (f.abs() + g.abs()), "D = {d}");
    // Load alone gives D = −k_df v/m; leakage alone −β C_tl (p₁−p₂)(A₁/V₁ + A₂/V₂)/m.
    for (k_df, c_tl) in [(33_300.0, 0.0), (0.0, 1e-11)] {
        let p = P2CylinderParams {
            load_stiffness_n_per_m: k_df,
            leakage_m3_per_s_pa: c_tl,
            ..ideal()
        };
        let mut c = P2Cylinder::new(p, 1e-3);
        for _ in 0..50 {
            c.step(-1.0);
        }
        let s = c.state();
        let (v1, v2) = p.chamber_volumes_m3(s.x_p_m);
        let want = -(k_df * s.v_p_m_s
            + p.bulk_modulus_pa * c_tl * (s.p1_pa - s.p2_pa) * (p.area1_m2 / v1 + p.area2_m2 / v2))
            / p.mass_kg;
        let d = c.lumped_disturbance(-1.0);
        assert!(want.abs() > 1.0, "want = {want}");
        assert!((d - want).abs() < 1e-6 * want.abs(), "D = {d}, want {want}");
    }
}

/// Differences of successive samples (fourth-order central stencil, so the check
/// resolves far below the size of `D`) match the reported `a_p` and the jerk
/// `ȧ_p = f + g·u + D` (full Table 1 physics, so `D` holds `Ḟ_f` and `k_df v`).
#[test]
fn finite_differences_match_acceleration_and_jerk() {
    const N: usize = 600;
    let period = 1e-4;
    let p = P2CylinderParams {
        substep_s: 1e-5,
        ..Default::default()
    };
    let mut c = P2Cylinder::new(p, period);
    let u = 1.0;
    let (mut v, mut a, mut jerk, mut d) = ([0.0f64; N], [0.0f64; N], [0.0f64; N], [0.0f64; N]);
    for k in 0..N {
        let s = c.state();
        v[k] = s.v_p_m_s;
        a[k] = s.a_p_m_s2;
        let (f, g) = c.model_f_g(u);
        d[k] = c.lumped_disturbance(u);
        jerk[k] = f + g * u + d[k];
        assert!((jerk[k] - c.jerk_m_s3(u)).abs() <= 1e-9 * jerk[k].abs().max(1.0));
        c.step(u);
    }
    assert!(c.state().x_p_m < 0.1 && v.iter().skip(1).all(|&v| v > 0.0));
    let diff = |y: &[f64; N], k: usize| {
        (-y[k + 2] + 8.0 * (y[k + 1] - y[k - 1]) + y[k - 2]) / (12.0 * period)
    };
    let max_abs = |y: &[f64]| y.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let (mut ea, mut ej) = (0.0f64, 0.0f64);
    for k in 10..N - 2 {
        ea = ea.max((diff(&v, k) - a[k]).abs());
        ej = ej.max((diff(&a, k) - jerk[k]).abs());
    }
    let (a_max, d_max) = (max_abs(&a), max_abs(&d[10..]));
    assert!(
        ea < 2e-5 * a_max,
        "a: max FD error {ea:e}, max |a| {a_max:e}"
    );
    assert!(
        ej < 1e-3 * d_max,
        "ȧ: max FD error {ej:e}, max |D| {d_max:e}"
    );
}

#[test]
fn stiff_bristle_regime_uses_the_exponential_update_and_stays_finite() {
    let mut p = P2CylinderParams::default();
    p.friction.sigma0_n_per_m = 1e9;
    p.substep_s = 1e-3;
    let mut c = P2Cylinder::new(p, 1e-3);
    for k in 0..3000 {
        c.step(3.0 * (k as f64 * 0.005).sin());
        assert!(c.plant_state().iter().all(|v| v.is_finite()), "k = {k}");
    }
}
