//! The NDO-SMC closing the loop: on the P1 rig through the A+HSMO (`config/rig.toml`) and on
//! P2's cylinder (`config/p2-paper.toml`) (docs/maths.md §4, P2 Table 2).

mod common;

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::sim::closed_loop::{ClosedLoopSummary, run};

fn run_cfg(cfg: &ClosedLoopConfig) -> ClosedLoopSummary {
    run(cfg, &common::root().join("config"))
        .expect("runs")
        .summary
}

/// `config/rig.toml`: stable tracking with RMS error under 1 mm on the default reference and
/// the command within its limit, the observer never diverging.
#[test]
fn the_rig_tracks_the_default_reference_within_1_mm() {
    let cfg = common::closed_loop("rig.toml");
    let s = run_cfg(&cfg);
    let t = s.tracking;
    println!("rig: {t:?}");
    let study = run_cfg(&common::closed_loop("rig-study.toml"));
    assert_eq!(
        study.tracking, t,
        "rig-study.toml's first variant must be rig.toml"
    );
    assert!(t.rms_error_m < 1e-3, "RMS error {} m", t.rms_error_m);
    assert!(t.peak_error_m < 5e-3, "peak error {} m", t.peak_error_m);
    assert!(t.peak_abs_u_v <= cfg.controller.u_max_v);
    assert_eq!(t.saturated_samples, 0);
    assert_eq!(t.invalid_samples, 0);
    let first = &s.variants.0[0].1;
    assert_eq!(first.observer_diverged_samples, 0);
    // The filtered spool-bias estimate finds the 0.05 V bias (docs/maths.md §4.4: 0.044).
    assert!(
        (first.spool_bias_estimate_v - 0.05).abs() < 0.01,
        "bias {}",
        first.spool_bias_estimate_v
    );
    // The composite law beats P2's paper mode on this plant (docs/maths.md §4.3: 0.50 vs 0.91 mm).
    let paper = study
        .variants
        .get("paper_mode")
        .unwrap()
        .tracking
        .rms_error_m;
    assert!(
        t.rms_error_m < 0.7 * paper,
        "composite {} vs paper mode {paper}",
        t.rms_error_m
    );
}

/// Still stable with the plant's mass, bulk modulus and valve flow gain off by ±20 % from the
/// controller's and observer's model: each alone, and all eight corners together.
#[test]
fn the_rig_stays_stable_with_the_plant_20_percent_off_the_model() {
    let base = common::closed_loop("rig.toml");
    let mut cases = Vec::new();
    for f in [0.8, 1.2] {
        cases.push((format!("mass ×{f}"), [f, 1.0, 1.0]));
        cases.push((format!("bulk modulus ×{f}"), [1.0, f, 1.0]));
        cases.push((format!("valve gain ×{f}"), [1.0, 1.0, f]));
    }
    for m in [0.8, 1.2] {
        for b in [0.8, 1.2] {
            for q in [0.8, 1.2] {
                cases.push((format!("corner m×{m} β×{b} k_q×{q}"), [m, b, q]));
            }
        }
    }
    for (name, [m, b, q]) in cases {
        let mut cfg = base.clone();
        cfg.variants.truncate(1);
        let PlantConfig::P1(p) = &mut cfg.plant else {
            panic!("rig.toml is the P1 rig")
        };
        p.actuator.mass_kg *= m;
        p.actuator.bulk_modulus_pa *= b;
        p.actuator.kq_m3_per_s_v_sqrt_pa *= q;
        let s = run_cfg(&cfg);
        let t = s.tracking;
        println!(
            "{name}: RMS {:.3} mm, peak {:.3} mm, |u| {:.2} V",
            t.rms_error_m * 1e3,
            t.peak_error_m * 1e3,
            t.peak_abs_u_v
        );
        assert!(
            t.rms_error_m < 1.5e-3,
            "{name}: RMS error {} m",
            t.rms_error_m
        );
        assert!(
            t.peak_error_m < 6e-3,
            "{name}: peak error {} m",
            t.peak_error_m
        );
        assert!(t.peak_abs_u_v < cfg.controller.u_max_v, "{name}: saturated");
        assert_eq!(s.variants.0[0].1.observer_diverged_samples, 0, "{name}");
    }
}

/// P2's cylinder (Table 2): what reproduces and what does not, pinned so the report stays true.
#[test]
fn p2_paper_table_2_comparisons() {
    let s = run_cfg(&common::closed_loop("p2-paper.toml"));
    let v = |n: &str| s.variants.get(n).unwrap_or_else(|| panic!("variant {n}"));
    let (conv, ndo, bound) = (v("conventional"), v("ndo"), v("ndo_bound"));
    let (fixed, varying) = (v("fixed_bl"), v("varying_bl"));
    for (n, x) in &s.variants.0 {
        println!(
            "{n}: SSTE {:.4e} mm², SSCI {:.4e} V², mean Q {:.0}",
            x.sste, x.ssci, x.mean_q_m_s3
        );
        assert!(
            x.tracking.rms_error_m < 1e-5,
            "{n} does not track: {:?}",
            x.tracking
        );
    }
    // The NDO lowers the switching gain (P2's first claim, in part).
    // Eq. (38)'s condition η > sup|e_D| fails on some samples (docs/reproduction-p2.md, "Why"
    // item 4): rarely on test 1, often on test 2, while the proxy ẽ_D stays far below η.
    for x in [conv, ndo, bound] {
        assert!(x.true_ndo_error_above_eta_share > 1e-3 && x.true_ndo_error_above_eta_share < 1e-2);
        assert!(x.max_abs_proxy_ndo_error_m_s3 < 0.2 * 1500.0);
    }
    for x in [fixed, varying] {
        assert!(x.true_ndo_error_above_eta_share > 0.1);
        assert!(x.max_abs_proxy_ndo_error_m_s3 < 0.5 * 1500.0);
    }
    assert!(ndo.mean_q_m_s3 < conv.mean_q_m_s3);
    // With eq. (36) as rebuilt, SSCI does NOT fall (docs/reproduction-p2.md explains why) ...
    assert!(ndo.ssci > conv.ssci);
    // ... with the bound (32) it was derived from, both SSCI and SSTE fall.
    assert!(bound.ssci < conv.ssci && bound.sste < conv.sste);
    // Varying boundary layers lower SSCI, with SSTE no worse than 10 % above the fixed layer's.
    assert!(varying.ssci < fixed.ssci);
    assert!(varying.sste < 1.1 * fixed.sste);
}

/// The closed loop is deterministic: the same config gives a bit-identical trace.
#[test]
fn the_closed_loop_is_bit_identical_run_to_run() {
    let mut cfg = common::closed_loop("rig.toml");
    cfg.run.duration_s = 3.0;
    cfg.run.transient_s = 1.0;
    let dir = common::root().join("config");
    let a = run(&cfg, &dir).unwrap();
    let b = run(&cfg, &dir).unwrap();
    let csv = |t: &ehactl::sim::trace::Trace| {
        let mut v = Vec::new();
        t.write_csv(&mut v).unwrap();
        v
    };
    assert!(csv(&a.trace) == csv(&b.trace));
    assert_eq!(a.summary, b.summary);
}
