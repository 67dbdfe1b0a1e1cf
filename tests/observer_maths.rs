//! The EHA observer on known plants: properties that fail if the maths is wrong
//! (P1 eqs. 7–15; docs/maths.md §1.3, §1.9).

mod common;

use ehactl::model::eha::Measurement;
use ehactl::model::p1::P1Rig;
use ehactl::observer::{EhaObserver, Form, Rejected};
use ehactl::sim::observers::run;

/// Both readings converge on the noise-free nominal plant: once the transient is over, every
/// state is estimated to a small fraction of its own RMS, and the disturbance estimate of a
/// disturbance-free plant stays near zero.
#[test]
fn both_readings_converge_on_the_noise_free_nominal_plant() {
    for form in [Form::Differentiator, Form::Model] {
        let mut cfg = common::preset("p1-tuned.toml");
        cfg.plant = common::nominal_plant(&cfg.plant);
        cfg.observer.form = form;
        cfg.run.duration_s = 10.0;
        let r = run(&cfg);
        let a = r.summary.observers.aplus;
        let rms = |name: &str| {
            let c = r.trace.col(name).unwrap();
            (c.iter().map(|x| x * x).sum::<f64>() / c.len() as f64).sqrt()
        };
        let e = a.rms_after_transient;
        let ratio = [
            e.y_m / rms("true_y_m"),
            e.y_dot_m_s / rms("true_y_dot_m_s"),
            e.p_l_pa / rms("true_p_l_pa"),
            e.v_e_v / rms("true_v_e_v"),
            e.v_e_dot_v_s / rms("true_v_e_dot_v_s"),
        ];
        println!("{form:?}: relative RMS errors {ratio:?}");
        // The pressure channel sits at its discretisation floor μ·M₂·T_s² ≈ 2 kPa (Levant
        // 2003) against a P_L of only ~0.1 MPa RMS on the unloaded nominal plant; the other
        // states are far below 1 %.
        for (i, q) in ratio.iter().enumerate() {
            let limit = if i == 2 { 0.05 } else { 0.01 };
            assert!(*q < limit, "{form:?}: state {i} relative RMS error {q}");
        }
        let floor = 3.0 * a.gains.p_l.end * cfg.run.sample_period_s.powi(2);
        assert!(
            e.p_l_pa < floor,
            "{form:?}: P_L error {} above 3·M₂·T_s² = {floor}",
            e.p_l_pa
        );
        assert_eq!(a.diverged_samples, 0, "{form:?}");
        let tol = cfg.scoring.convergence_tolerance;
        assert!(
            a.convergence_time_s.all.is_some_and(|t| t < 1.0),
            "{form:?}: convergence {:?} (tolerances {tol:?})",
            a.convergence_time_s
        );
    }
}

/// A constant spool bias is recovered within 5 % (eq. 13, `v̂_e0 = φ̂₅/ω_nv²`), on the
/// noise-free nominal plant and on the realistic rig of the tuned preset.
#[test]
fn a_constant_spool_bias_is_recovered_within_5_percent() {
    let mut cfg = common::preset("p1-tuned.toml");
    let realistic = cfg.clone();
    cfg.plant = common::nominal_plant(&cfg.plant);
    cfg.plant.spool_bias_v = 0.05;
    for (what, cfg) in [("nominal", cfg), ("realistic", realistic)] {
        let r = run(&cfg);
        for (name, o) in [
            ("hsmo", r.summary.observers.hsmo),
            ("ahsmo", r.summary.observers.ahsmo),
            ("aplus", r.summary.observers.aplus),
        ] {
            let rel = o.disturbance.spool_bias_rel_error;
            println!(
                "{what} {name}: bias estimate {} V ({rel:+.4})",
                o.disturbance.spool_bias_mean_v
            );
            assert!(rel.abs() < 0.05, "{what} {name}: relative bias error {rel}");
        }
    }
}

fn observer_on_rig() -> (EhaObserver, P1Rig, f64) {
    let cfg = common::preset("p1-tuned.toml");
    let mut rig = P1Rig::new(cfg.plant, cfg.run.sample_period_s, 3);
    let z0 = rig.measure();
    let obs = EhaObserver::new(cfg.observer_params(&cfg.variants.aplus), &z0);
    (obs, rig, cfg.run.sample_period_s)
}

/// A NaN (or infinite) sample is rejected, leaves every state finite and unchanged, and the
/// observer carries on tracking afterwards.
#[test]
fn a_nan_sample_leaves_the_state_finite() {
    let (mut obs, mut rig, ts) = observer_on_rig();
    let mut u = 0.0;
    for k in 0..3000 {
        let t = k as f64 * ts;
        let mut z = rig.measure();
        if (1000..1010).contains(&k) {
            let before = *obs.estimate();
            let before_sigma = obs.channels().0.sigma;
            if k % 2 == 0 {
                z.p_l_pa = f64::NAN;
            } else {
                z.y_m = f64::INFINITY;
            }
            assert!(matches!(
                obs.step(&z, u),
                Err(Rejected::NonFiniteMeasurement(_))
            ));
            assert_eq!(obs.estimate(), &before);
            assert_eq!(obs.channels().0.sigma, before_sigma);
            assert!(matches!(
                obs.step(&rig.measure(), f64::NAN),
                Err(Rejected::NonFiniteInput)
            ));
        } else {
            let e = obs.step(&z, u).expect("finite sample accepted");
            assert!(
                e.x_hat
                    .iter()
                    .chain(e.phi_hat.iter())
                    .all(|v| v.is_finite())
            );
        }
        u = 2.0 * (std::f64::consts::TAU * 0.5 * t).sin() - 5.0 * z.y_m.clamp(-1.0, 1.0);
        rig.step(u);
    }
    let err = (obs.estimate().x_hat[0] - rig.state()[0]).abs();
    assert!(
        err < 1e-4,
        "still tracking y after the NaN burst: error {err}"
    );
    assert!(!obs.is_diverged());
}

/// A diverged observer is detected and re-initialising it from the measurements recovers it.
#[test]
fn a_diverged_observer_is_detected_and_reinitialised() {
    let (mut obs, mut rig, _) = observer_on_rig();
    for _ in 0..500 {
        let z = rig.measure();
        obs.step(&z, 0.5).unwrap();
        rig.step(0.5);
    }
    assert!(!obs.is_diverged());
    // A wild jump in the measured pressure (a sensor fault, or a corrupted state) puts the
    // P_L channel far beyond its divergence limit.
    let mut z = rig.measure();
    z.p_l_pa += 5e7;
    let e = *obs.step(&z, 0.5).unwrap();
    assert!(e.diverged.is_some(), "not detected: {e:?}");
    assert!(obs.is_diverged());
    let z = rig.measure();
    obs.reinit(&z, true);
    assert!(!obs.is_diverged());
    for _ in 0..200 {
        let z = rig.measure();
        let e = obs.step(&z, 0.5).unwrap();
        assert!(e.diverged.is_none());
        rig.step(0.5);
    }
    let x = rig.state();
    let e = obs.estimate();
    assert!((e.x_hat[0] - x[0]).abs() < 1e-4);
    assert!((e.x_hat[2] - x[2]).abs() < 5e4);
    // Re-initialised with reset gains: back at M(0), and any adaptation since only upward.
    for (g, m) in obs.params().gains.iter().zip(e.gains) {
        assert!(
            m.is_finite() && m >= g.m0 && m <= g.m_max,
            "gain {m} vs {g:?}"
        );
    }
}

/// Sanity of the wiring: the first estimate equals the first measurement plus nothing.
#[test]
fn the_observer_starts_on_the_measurement() {
    let cfg = common::preset("p1-paper.toml");
    let z = Measurement {
        y_m: 0.01,
        p_l_pa: 1e6,
        v_e_v: 0.3,
    };
    let obs = EhaObserver::new(cfg.observer_params(&cfg.variants.hsmo), &z);
    let x = obs.estimate().x_hat;
    assert_eq!([x[0], x[2], x[3]], [0.01, 1e6, 0.3]);
    assert_eq!([x[1], x[4]], [0.0, 0.0]);
}

/// An absurd gain drives the states towards overflow: the observer never keeps a non-finite
/// state, reports itself diverged, and re-initialises cleanly.
#[test]
fn a_state_overflowing_to_infinity_is_never_kept() {
    let cfg = common::preset("p1-paper.toml");
    let mut p = cfg.observer_params(&cfg.variants.hsmo);
    p.gains[0] = ehactl::observer::GainSchedule::fixed(1e300);
    let z = Measurement {
        y_m: 0.0,
        p_l_pa: 0.0,
        v_e_v: 0.0,
    };
    let mut obs = EhaObserver::new(p, &z);
    obs.offset_outputs(&Measurement { y_m: 1e10, ..z });
    let mut diverged = 0;
    for _ in 0..200 {
        let e = *obs.step(&z, 0.0).unwrap();
        let (y, pl, ve) = obs.channels();
        assert!(
            y.sigma
                .iter()
                .chain(pl.sigma.iter())
                .chain(ve.sigma.iter())
                .all(|v| v.is_finite())
        );
        assert!(e.x_hat.iter().all(|v| v.is_finite()));
        diverged += usize::from(e.diverged.is_some());
    }
    assert!(diverged > 0);
    // It got there: the y channel's states sit near the top of the f64 range, where the next
    // update would overflow and was refused.
    let top = obs
        .channels()
        .0
        .sigma
        .iter()
        .fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(top > 1e200, "largest y-channel state {top:e}");
    obs.reinit(&z, true);
    assert!(!obs.is_diverged());
    assert_eq!(obs.estimate().x_hat[0], 0.0);
}
