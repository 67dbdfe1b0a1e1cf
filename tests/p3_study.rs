//! P3's studies on the presets (`docs/reproduction-p3.md`): the payload
//! estimate after abrupt changes, the guard on P3's own reference, BSMC against OBSMC, the
//! frequency study, the ANDO as the EHA controller's NDO, and the presets' documentation.

mod common;

use std::process::Command;

use ehactl::config::closed_loop::ClosedLoopConfig;
use ehactl::config::manipulator::ManipulatorConfig;
use ehactl::control::ndo::NdoGain;
use ehactl::sim::manipulator::{ManipulatorResult, run};

fn preset(name: &str) -> ManipulatorConfig {
    let path = common::root().join("config").join(name);
    ehactl::config::load(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .0
}

fn two_link() -> ManipulatorResult {
    run(&preset("p3-two-link.toml"))
}

/// The default two-link run (`config/p3-two-link.toml`, case `default`): after each abrupt
/// change of either mass the estimate settles within 5 % of the new true value in under 2 s,
/// and the gain law never meets a singular Jᵀ. Deterministic: a second run is identical.
#[test]
fn the_default_two_link_payload_estimate_settles_within_5_percent_in_under_2_s() {
    let r = two_link();
    let c = r.summary.cases.get("default").expect("case default");
    let changes: Vec<_> = c
        .estimation
        .settling
        .iter()
        .filter(|s| s.start_s > 0.0)
        .collect();
    assert_eq!(changes.len(), 4, "two changes of two masses");
    for s in &c.estimation.settling {
        println!(
            "t = {:>4} s, joint {}: {} → {} kg, settled after {:?} s",
            s.start_s, s.joint, s.from_kg, s.to_kg, s.settle_time_s
        );
        let t = s.settle_time_s.expect("settles");
        assert!(t < 2.0, "joint {} after {} s: {t} s", s.joint, s.start_s);
    }
    assert!(c.estimation.max_settle_time_after_change_s.unwrap() < 2.0);
    assert!(c.estimation.max_segment_end_error_kg < 0.005);
    assert_eq!(c.gain.frozen_samples, 0);
    assert_eq!(c.gain.det_sign_changes, 0);
    assert!(c.gain.gain_error_final_per_s < 0.05 * c.gain.gain_error_start_per_s);
    let again = two_link();
    assert_eq!(again.trace, r.trace, "not deterministic");
}

/// P3's reference `sin 2t` on both joints: det Jᵀ changes sign 38 times in 30 s (docs/maths.md §3.8.2).
/// The guard keeps the gain finite, restarts it after each window, and the estimate recovers
/// after each crossing; the plain freeze is worse.
#[test]
fn the_guard_carries_the_estimate_through_p3s_singular_reference() {
    let r = two_link();
    let c = r.summary.cases.get("paper_reference").unwrap();
    let f = r.summary.cases.get("paper_reference_freeze_only").unwrap();
    println!("reseed: {:?}\nfreeze only: {:?}", c.gain, f.gain);
    assert_eq!(c.gain.det_sign_changes, 38);
    assert_eq!(c.gain.reseeds, 38);
    assert!(c.gain.max_abs_gain.is_finite() && c.gain.max_abs_gain < 1e3);
    assert!(c.estimation.final_error_kg.iter().all(|e| e.abs() < 0.01));
    assert!(
        c.iste_rad2_s < f.iste_rad2_s,
        "reseeding must help tracking"
    );
    assert!(
        c.estimation.rms_error_after_transient_kg[0] < f.estimation.rms_error_after_transient_kg[0]
    );
}

/// The single link (`config/p3-single-link.toml`): OBSMC needs far less torque and chatters far
/// less than BSMC with P3's ρ₀ = 8 (Table 1's direction), and its payload estimate is ultimately
/// bounded by P3's 0.003 kg, through every θ = 0 crossing.
#[test]
fn on_the_single_link_obsmc_beats_bsmc_and_the_estimate_stays_within_p3s_bound() {
    let r = run(&preset("p3-single-link.toml"));
    for reference in ["sin_t", "sin_2t"] {
        let o = r.summary.cases.get(&format!("obsmc_{reference}")).unwrap();
        let b = r.summary.cases.get(&format!("bsmc_{reference}")).unwrap();
        println!(
            "{reference}: ISTE {:.3e} / {:.3e}, ISCT {:.1} / {:.1}, TV(τ) {:.2} / {:.1} (OBSMC / BSMC)",
            o.iste_rad2_s,
            b.iste_rad2_s,
            o.isct_n2m2_s,
            b.isct_n2m2_s,
            o.chattering_nm_per_s,
            b.chattering_nm_per_s
        );
        assert!(o.isct_n2m2_s < b.isct_n2m2_s);
        assert!(o.chattering_nm_per_s < 0.01 * b.chattering_nm_per_s);
        let bound = o.estimation.max_abs_error_after_transient_kg;
        assert!(bound < 0.003, "{reference}: |Δ̃| up to {bound} kg");
        // θ(0) = 0 starts the gain frozen: one reseed more than the crossings of θ = 0.
        println!("{:?}", o.gain);
        assert!(o.gain.det_sign_changes >= 9);
        assert_eq!(o.gain.reseeds, o.gain.det_sign_changes + 1);
    }
}

/// P3 Fig. 10 and docs/maths.md §3.8.4: the estimation error grows with the disturbance frequency as
/// `ω/√(ω² + L²)` predicts, for Chen's NDO and the ANDO alike — with `η = L` the two estimates
/// agree to rounding once the gain has converged, so the ANDO has no advantage here.
#[test]
fn the_frequency_study_finds_the_ando_equal_to_chens_ndo() {
    let r = run(&preset("p3-single-link.toml"));
    let f = r.summary.frequency.expect("frequency study");
    let mut last = 0.0;
    for c in &f.cases {
        println!("{c:?}");
        assert!(c.max_ndo_ando_difference_rad_s2 < 1e-9);
        assert!(c.ndo_max_error_rad_s2 > last, "grows with ω");
        last = c.ndo_max_error_rad_s2;
        // At 1 kHz explicit Euler adds about T_s/2·|d(M⁻¹f)/dt| ≈ 0.012 rad/s².
        assert!(c.ndo_max_error_rad_s2 > 0.99 * c.ndo_theory_rad_s2);
        assert!(c.ndo_max_error_rad_s2 < c.ndo_theory_rad_s2 + 0.02);
    }
    assert!(r.frequency_trace.is_some());
}

/// The ANDO as the EHA controller's NDO (`[controller.ndo] gain = "adaptive"`) on the P1 rig:
/// with `η = L` it is the fixed NDO to rounding; from 20 to η = 40 it ends as the fixed L = 40.
#[test]
fn the_adaptive_ndo_in_the_rig_loop_converges_to_the_fixed_ndo_with_gain_eta() {
    let base = common::closed_loop("rig.toml");
    assert_eq!(
        base.controller.ndo,
        NdoGain::Fixed,
        "rig.toml keeps P2's fixed gain"
    );
    let run = |c: &ClosedLoopConfig| {
        ehactl::sim::closed_loop::run(c, &common::root().join("config"))
            .unwrap()
            .summary
            .tracking
    };
    let with = |l: f64, ndo: NdoGain| {
        let mut c = base.clone();
        c.controller.ndo_gain_per_s = l;
        c.controller.ndo = ndo;
        c
    };
    let adaptive = |eta_per_s| NdoGain::Adaptive {
        eta_per_s,
        mu_per_s: 2.0,
    };
    let fixed20 = run(&base);
    let same = run(&with(20.0, adaptive(20.0)));
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(same.rms_error_m, fixed20.rms_error_m) < 1e-9);
    assert!(rel(same.chattering_v_per_s, fixed20.chattering_v_per_s) < 1e-9);
    let to40 = run(&with(20.0, adaptive(40.0)));
    let fixed40 = run(&with(40.0, NdoGain::Fixed));
    println!("fixed 20: {fixed20:?}\nadaptive 20 → 40: {to40:?}\nfixed 40: {fixed40:?}");
    assert!(rel(to40.rms_error_m, fixed40.rms_error_m) < 0.03);
    assert!(rel(to40.peak_error_m, fixed40.peak_error_m) < 0.03);
    assert_eq!(to40.saturated_samples, 0);
}

/// Every key of the P3 presets' effective configs is in `docs/config.md` (as
/// `tests/config_doc.rs` checks for the other presets), and the adaptive NDO's keys too.
#[test]
fn every_p3_config_key_is_documented() {
    let doc = std::fs::read_to_string(common::root().join("docs/config.md")).unwrap();
    let mut keys = Vec::new();
    for name in ["p3-two-link.toml", "p3-single-link.toml"] {
        common::leaf_keys("", &toml::Value::try_from(preset(name)).unwrap(), &mut keys);
    }
    let mut rig = common::closed_loop("rig.toml");
    rig.controller.ndo = NdoGain::Adaptive {
        eta_per_s: 40.0,
        mu_per_s: 2.0,
    };
    common::leaf_keys("", &toml::Value::try_from(rig).unwrap(), &mut keys);
    assert!(keys.len() > 60);
    for key in keys {
        let leaf = key.rsplit('.').next().unwrap();
        assert!(
            doc.contains(&format!("`{leaf}`")),
            "`{key}` is not in docs/config.md"
        );
    }
}

/// `ehactl sim manipulator` writes the summary, the traces and the plots.
#[test]
fn sim_manipulator_writes_summary_trace_and_plots() {
    let dir = common::scratch("cli-manipulator");
    let cfg = common::root().join("config/p3-single-link.toml");
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(["sim", "manipulator", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for case in ["obsmc_sin_t", "bsmc_sin_t"] {
        for k in ["iste_rad2_s", "isct_n2m2_s", "chattering_nm_per_s"] {
            assert!(s["cases"][case][k].is_number(), "{case}.{k}");
        }
    }
    assert_eq!(s["frequency"]["cases"].as_array().unwrap().len(), 4);
    let header = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(header.starts_with("t_s,obsmc_sin_t_theta_d_rad_1,obsmc_sin_t_theta_rad_1"));
    for png in [
        "payload.png",
        "tracking.png",
        "frequency.png",
        "frequency_max_error.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    assert!(out.join("frequency.csv").exists());
}
