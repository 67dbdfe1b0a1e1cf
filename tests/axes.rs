//! Several actuators in one loop, end to end, on `config/rig-6axis.toml` (six P1 actuators,
//! 300 to 900 kg): it passes `check-config`, every axis tracks in `ehactl sim closed-loop`,
//! axis 0 is `config/rig.toml`'s rig sample for sample, and the two-process lockstep demo
//! reproduces the in-process simulation byte for byte (the determinism contract of
//! tests/realtime.rs, at six axes).

mod common;

use common::{ehactl, ok};
use serde_json::Value;

const PRESET: &str = "config/rig-6axis.toml";

fn json(p: &std::path::Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

/// `ehactl sim closed-loop --config <cfg> --duration <d> --out <out>` in `dir`.
fn sim(cfg: &str, duration: &str, dir: &std::path::Path, out: &str) -> Value {
    let cfg = common::root().join(cfg);
    let o = ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            duration,
            "--out",
            out,
        ],
        dir,
    );
    ok(&o);
    json(&dir.join(out).join("summary.json"))
}

/// The axis names of `sim closed-loop`'s summary and trace: `default`, `axis1`, …
fn axis_name(i: usize) -> String {
    if i == 0 {
        "default".into()
    } else {
        format!("axis{i}")
    }
}

#[test]
fn the_six_axis_preset_checks_and_its_axes_take_their_own_payloads() {
    let cfg = common::closed_loop("rig-6axis.toml");
    assert_eq!(cfg.axes(), 6);
    let o = ehactl(
        &[
            "check-config",
            common::root().join(PRESET).to_str().unwrap(),
        ],
        &common::root(),
    );
    ok(&o);
    let masses: Vec<f64> = cfg
        .axis_configs()
        .unwrap()
        .iter()
        .map(|c| {
            let ehactl::config::closed_loop::PlantConfig::P1(p) = &c.plant else {
                panic!("P1")
            };
            let m = p.actuator.mass_kg;
            // The observer's nominal model and the surface follow the payload
            // (c0 = 2βA²/(mV0), 4 significant digits in the file).
            let o = c.observer.as_ref().unwrap();
            assert_eq!(o.common.model.mass_kg, m);
            let ehactl::control::smc::Surface::General { c0_per_s2, .. } = c.controller.surface
            else {
                panic!("general surface")
            };
            let a = p.actuator;
            let c0 = 2.0 * a.bulk_modulus_pa * a.piston_area_m2.powi(2) / (m * a.chamber_volume_m3);
            assert!(
                (c0_per_s2 / c0 - 1.0).abs() < 5e-4,
                "{m} kg: {c0_per_s2} vs {c0}"
            );
            m
        })
        .collect();
    assert_eq!(masses, [440.0, 300.0, 550.0, 660.0, 780.0, 900.0]);
    // Axis i's noise is seeded run.seed + i; axis 0 is rig.toml's loop.
    let rig = common::closed_loop("rig.toml");
    let a0 = cfg.axis_config(0).unwrap();
    assert_eq!(a0.plant, rig.plant);
    assert_eq!(a0.observer, rig.observer);
    assert_eq!(a0.controller, rig.controller);
    assert_eq!(a0.run.seed, rig.run.seed);
    assert_eq!(cfg.axis_config(5).unwrap().run.seed, rig.run.seed + 5);
}

/// The whole 12 s programme: every axis tracks after the transient within 1 mm RMS (the bound
/// tests/closed_loop.rs holds `config/rig.toml` to) and 2.5 mm peak, within the command
/// range, and no observer diverges.
#[test]
fn every_axis_of_the_six_axis_preset_tracks_in_sim_closed_loop() {
    let dir = common::scratch("axes-track");
    let s = sim(PRESET, "12s", &dir, "B");
    for i in 0..6 {
        let v = &s["variants"][axis_name(i)];
        let t = &v["tracking"];
        let rms = t["rms_error_m"].as_f64().unwrap();
        let peak = t["peak_error_m"].as_f64().unwrap();
        println!(
            "axis {i} ({}): rms {:.2} µm, peak {:.2} µm, rms from start {:.2} µm, peak |u| {:.2} V",
            axis_name(i),
            rms * 1e6,
            peak * 1e6,
            t["rms_error_from_start_m"].as_f64().unwrap() * 1e6,
            t["peak_abs_u_v"].as_f64().unwrap(),
        );
        assert!(rms < 1e-3, "axis {i}: rms {rms} m: {v}");
        assert!(peak < 2.5e-3, "axis {i}: peak {peak} m: {v}");
        assert!(
            t["peak_abs_u_v"].as_f64().unwrap() < 10.0,
            "axis {i}: saturated: {v}"
        );
        assert_eq!(v["observer_diverged_samples"], 0, "axis {i}: {v}");
    }
    assert!(s["variants"][axis_name(6)].is_null(), "six axes, no more");
}

/// Axis 0 of the six (440 kg, seed + 0) is `config/rig.toml`'s loop: its trace columns are
/// rig.toml's `default_*` columns character for character.
#[test]
fn axis_0_of_the_six_is_rig_toml_sample_for_sample() {
    let dir = common::scratch("axes-axis0");
    sim(PRESET, "2s", &dir, "six");
    sim("config/rig.toml", "2s", &dir, "one");
    let read = |out: &str| std::fs::read_to_string(dir.join(out).join("trace.csv")).unwrap();
    let (six, one) = (read("six"), read("one"));
    let header: Vec<&str> = six.lines().next().unwrap().split(',').collect();
    let one_header: Vec<&str> = one.lines().next().unwrap().split(',').collect();
    // The 1-axis trace's columns, found by name in the 6-axis one.
    let at: Vec<usize> = one_header
        .iter()
        .map(|c| {
            header
                .iter()
                .position(|h| h == c)
                .unwrap_or_else(|| panic!("{c} not in the 6-axis trace: {header:?}"))
        })
        .collect();
    for k in 1..6 {
        let p = format!("axis{k}_");
        assert!(header.iter().any(|h| h.starts_with(&p)), "no {p}* column");
    }
    assert_eq!(six.lines().count(), one.lines().count());
    for (n, (a, b)) in six.lines().zip(one.lines()).enumerate().skip(1) {
        let a: Vec<&str> = a.split(',').collect();
        let picked: Vec<&str> = at.iter().map(|&i| a[i]).collect();
        assert_eq!(picked.join(","), b, "row {n}");
    }
}

/// `ehactl demo --mode lockstep` of the six-axis preset (plant and controller as two
/// processes over iceoryx2, the trace exported from the recording) gives the trace of
/// `ehactl sim closed-loop` byte for byte, every axis's columns included.
#[test]
fn a_six_axis_lockstep_demo_reproduces_sim_closed_loop_byte_for_byte() {
    let dir = common::scratch("axes-lockstep");
    let cfg = common::root().join(PRESET);
    let o = ehactl(
        &[
            "demo",
            "--config",
            cfg.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--duration",
            "3s",
            "--out",
            "A",
        ],
        &dir,
    );
    ok(&o);
    sim(PRESET, "3s", &dir, "B");
    let a = std::fs::read_to_string(dir.join("A/trace.csv")).unwrap();
    let b = std::fs::read_to_string(dir.join("B/trace.csv")).unwrap();
    assert_eq!(a.lines().count(), 3002, "header + 3001 samples");
    assert_eq!(
        a.lines().next(),
        b.lines().next(),
        "the demo's trace has the columns of sim closed-loop"
    );
    if let Some((n, (x, y))) = a
        .lines()
        .zip(b.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        panic!("the lockstep trace differs from sim closed-loop at line {n}:\n{x}\n{y}");
    }
    assert!(a == b, "the lockstep trace differs from sim closed-loop");
    let s = json(&dir.join("A/summary.json"));
    let c = &s["controller"]["counters"];
    assert_eq!(c["lost_frames"], 0, "{s}");
    assert_eq!(c["rejected_frames"], 0, "{s}");
    assert_eq!(s["plant"]["late_commands"], 0, "{s}");
    assert_eq!(s["plant"]["bad_commands"], 0, "{s}");
    assert_ne!(s["controller"]["state"], "safe_hold", "{s}");
}
