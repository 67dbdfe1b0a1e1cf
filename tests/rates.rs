//! Rates 1–4 kHz (issue 16, docs/realtime.md "Rates"): `config/rig.toml` with only the sample
//! period changed — and the plant's RK4 sub-step where rig.toml's 0.1 ms does not divide the
//! period (at 4 kHz: 50 µs, finer) — tracks and observes no worse at 2 and 4 kHz than at 1 kHz
//! on the same reference and seed: every gain, rate and filter of the observer, the mapping
//! and the controller is continuous-time and discretised with `run.sample_period_s`.
//!
//! The figures are those of `ehactl sim closed-loop` (its `summary.json` tracking: RMS and
//! peak of `y − y_d` after `run.transient_s`), and the observer's errors against the plant's
//! truth over the same window, from a copy of the simulation's P1 loop that is checked to give
//! the simulation's tracking figures bit for bit (so they are the figures of the same run).
//!
//! No timing is asserted.

mod common;

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::control::reference::LiveReference;
use ehactl::model::p1::P1Rig;
use ehactl::pipeline::AxisPipeline;
use ehactl::sim::closed_loop::{Tracking, run};

/// The rates of the table.
const RATES_HZ: [u32; 3] = [1000, 2000, 4000];

/// Seeds of the sensor noise that measure how much the figures move with the noise alone.
const SEEDS: [u64; 4] = [1, 2, 3, 4];

/// One run's figures.
#[derive(Clone, Copy, Debug)]
struct Figures {
    /// `ehactl sim closed-loop`'s tracking figures.
    tracking: Tracking,
    /// RMS of `ŷ − y` after the transient \[m\].
    y_m: f64,
    /// RMS of `ŷ̇ − ẏ` after the transient [m/s].
    y_dot_m_s: f64,
    /// RMS of `P̂_L − P_L` after the transient \[Pa\].
    p_l_pa: f64,
    /// RMS of `φ̂₂ − φ₂` (friction and load per unit mass) after the transient [m/s²].
    phi2_m_s2: f64,
}

impl Figures {
    /// The figures compared across rates, with their names and units.
    fn compared(&self) -> [(&'static str, f64); 6] {
        [
            ("tracking RMS [m]", self.tracking.rms_error_m),
            ("tracking peak [m]", self.tracking.peak_error_m),
            ("observer y RMS [m]", self.y_m),
            ("observer ẏ RMS [m/s]", self.y_dot_m_s),
            ("observer P_L RMS [Pa]", self.p_l_pa),
            ("observer φ₂ RMS [m/s²]", self.phi2_m_s2),
        ]
    }
}

/// `config/rig.toml` at `rate_hz` with noise seed `seed`, written to a scratch file and loaded
/// as `ehactl` loads it (so the edited file passes `check-config`).
fn rig_at(rate_hz: u32, seed: u64) -> ClosedLoopConfig {
    let text = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    let period = match rate_hz {
        1000 => "0.001",
        2000 => "0.0005",
        4000 => "0.00025",
        _ => unreachable!(),
    };
    // 0.1 ms divides 1 ms and 0.5 ms; 250 µs takes 5 sub-steps of 50 µs (the config refuses a
    // sub-step that does not divide the period).
    let substep = if rate_hz == 4000 { "0.00005" } else { "0.0001" };
    let mut edited = String::new();
    let mut seen = [false; 3];
    for line in text.lines() {
        let line = if line == "sample_period_s = 0.001" {
            seen[0] = true;
            format!("sample_period_s = {period}")
        } else if line == "substep_s = 0.0001" {
            seen[1] = true;
            format!("substep_s = {substep}")
        } else if line == "seed = 1" {
            seen[2] = true;
            format!("seed = {seed}")
        } else {
            line.to_string()
        };
        edited.push_str(&line);
        edited.push('\n');
    }
    assert_eq!(seen, [true; 3], "rig.toml's [run] and [plant] lines moved");
    if rate_hz == 4000 {
        // The 1 kHz defaults (phase 200 µs, deadline budget 500 µs) do not fit a 250 µs period; the
        // config refuses it (the loop here is simulated, the budget only has to be valid).
        edited.push_str("\n[realtime]\nphase_us = 125.0\ndeadline_budget_us = 200.0\n");
    }
    let dir = common::scratch(&format!("rates-{rate_hz}-{seed}"));
    let path = dir.join("rig.toml");
    std::fs::write(&path, edited).unwrap();
    let cfg: ClosedLoopConfig = ehactl::config::load(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .0;
    assert_eq!(cfg.run.sample_period_s, 1.0 / f64::from(rate_hz));
    cfg
}

/// `ehactl sim closed-loop` on `cfg`, and the observer's errors of the same run.
fn figures(cfg: &ClosedLoopConfig) -> Figures {
    let base = common::root().join("config");
    let sim = run(cfg, &base).expect("runs").summary;
    // The P1 loop of `sim closed-loop` (src/sim/closed_loop.rs) for the default variant of a
    // file without `[[schedule]]`, with the observer compared to the plant's truth.
    assert!(cfg.schedule.is_empty() && cfg.variants.is_empty());
    let PlantConfig::P1(p) = &cfg.plant else {
        panic!("a P1 rig")
    };
    let v = &cfg.variants()[0];
    let ts = cfg.run.sample_period_s;
    let n = ehactl::sim::budget::steps(cfg.run.duration_s, ts);
    let reference = LiveReference::new(cfg.reference_for(v).build(&base).unwrap());
    let mut rig = P1Rig::new(*p, ts, cfg.run.seed);
    let mut z = rig.measure();
    let mut pipe = AxisPipeline::new(
        cfg.observer_params().unwrap(),
        cfg.controller_for(v),
        cfg.mapping,
        &z,
    );
    let mut u_prev = 0.0;
    let (mut sq, mut count, mut peak) = ([0.0; 5], 0u64, 0.0_f64);
    for k in 0..=n {
        let t = k as f64 * ts;
        let r = reference.at(k, t, ts);
        let tel = *pipe.step(&z, &r, u_prev);
        let x = rig.state();
        if t >= cfg.run.transient_s {
            let o = &tel.observer;
            let e = [
                x[0] - r.y_m,
                o.x_hat[0] - x[0],
                o.x_hat[1] - x[1],
                o.x_hat[2] - x[2],
                o.phi_hat[1] - rig.true_disturbance()[1],
            ];
            for (s, e) in sq.iter_mut().zip(e) {
                *s += e * e;
            }
            count += 1;
            peak = peak.max(e[0].abs());
        }
        if k == n {
            break;
        }
        rig.step(tel.control.u_v);
        u_prev = tel.control.u_v;
        z = rig.measure();
    }
    let rms = |i: usize| (sq[i] / count as f64).sqrt();
    assert_eq!(
        (rms(0), peak),
        (sim.tracking.rms_error_m, sim.tracking.peak_error_m),
        "the copy of the loop is the simulation's"
    );
    Figures {
        tracking: sim.tracking,
        y_m: rms(1),
        y_dot_m_s: rms(2),
        p_l_pa: rms(3),
        phi2_m_s2: rms(4),
    }
}

/// The mean over [`SEEDS`] of every compared figure.
fn means(runs: &[Figures]) -> [f64; 6] {
    let mut m = [0.0; 6];
    for f in runs {
        for (m, (_, v)) in m.iter_mut().zip(f.compared()) {
            *m += v / runs.len() as f64;
        }
    }
    m
}

/// At 2 and 4 kHz every figure, averaged over four noise seeds, is at most the 1 kHz average
/// plus the 1 kHz spread over those seeds (max − min). The tolerance: a different rate draws
/// different noise samples (the same seed gives the same sequence, but sample k is at another
/// instant), so two rates never see the same noise realisation; what the noise alone moves a
/// figure by is measured at 1 kHz by changing only the seed (the tracking RMS by about 0.4 %,
/// its peak by 0.9 %, the observer's figures by 4–10 %), and a rate is "no worse" unless it
/// is worse by more than that. The observer's figures are in fact lower at 2 and 4 kHz by more
/// than the spread (its integrators average 2–4× as many samples of the same σ); the tracking
/// error is set by the controller against the plant's disturbances, not by the rate, and is
/// equal within the spread.
#[test]
fn two_and_four_khz_track_and_observe_no_worse_than_one_khz() {
    // figures[rate][seed]
    let all: Vec<Vec<Figures>> = RATES_HZ
        .iter()
        .map(|&r| SEEDS.iter().map(|&s| figures(&rig_at(r, s))).collect())
        .collect();
    for (ri, rate) in RATES_HZ.iter().enumerate() {
        for (si, seed) in SEEDS.iter().enumerate() {
            let f = &all[ri][si];
            println!(
                "{rate} Hz seed {seed}: {:?}",
                f.compared().map(|(_, v)| format!("{v:.4e}"))
            );
            assert_eq!(f.tracking.saturated_samples, 0);
            assert_eq!(f.tracking.invalid_samples, 0);
        }
    }
    // The table of docs/realtime.md "Rates": seed 1 (rig.toml's), in the table's units.
    println!(
        "| rate | tracking RMS [mm] | tracking peak [mm] | ŷ RMS [µm] | ŷ̇ RMS [mm/s] \
         | P̂_L RMS [kPa] | φ̂₂ RMS [m/s²] |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let scale = [1e3, 1e3, 1e6, 1e3, 1e-3, 1.0];
    for (ri, rate) in RATES_HZ.iter().enumerate() {
        let row: Vec<String> = all[ri][0]
            .compared()
            .iter()
            .zip(scale)
            .map(|((_, v), k)| format!("{:.4}", v * k))
            .collect();
        println!("| {} kHz | {} |", rate / 1000, row.join(" | "));
    }
    let names = all[0][0].compared().map(|(n, _)| n);
    let base = means(&all[0]);
    let spread: Vec<f64> = (0..base.len())
        .map(|i| {
            let v = all[0].iter().map(|f| f.compared()[i].1);
            v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
        })
        .collect();
    println!("1 kHz mean over seeds {base:?}, spread {spread:?}");
    for (ri, rate) in RATES_HZ.iter().enumerate().skip(1) {
        let m = means(&all[ri]);
        for (i, name) in names.iter().enumerate() {
            assert!(
                m[i] <= base[i] + spread[i],
                "{rate} Hz: {name} {:.4e} > 1 kHz's {:.4e} + seed spread {:.2e}",
                m[i],
                base[i],
                spread[i]
            );
        }
    }
}

/// The determinism contract at 4 kHz: `ehactl demo --config config/rig-4khz.toml --mode
/// lockstep` (plant and controller as two processes over iceoryx2) and the in-process
/// `ehactl sim closed-loop` on the same file give byte-identical traces, every sample answered.
#[test]
fn a_4khz_lockstep_demo_reproduces_the_in_process_simulation_bit_for_bit() {
    let dir = common::scratch("rates-lockstep-4khz");
    let cfg = common::root().join("config/rig-4khz.toml");
    let cfg = cfg.to_str().unwrap();
    let o = common::ehactl(
        &[
            "demo",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "2s",
            "--out",
            "A",
        ],
        &dir,
    );
    common::ok(&o);
    let o = common::ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            cfg,
            "--duration",
            "2s",
            "--out",
            "B",
        ],
        &dir,
    );
    common::ok(&o);
    let a = std::fs::read(dir.join("A/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("B/trace.csv")).unwrap();
    assert_eq!(
        a.iter().filter(|&&c| c == b'\n').count(),
        8002,
        "header + 8001 samples of 250 µs"
    );
    assert!(
        a == b,
        "lockstep trace differs from the in-process simulation"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("A/summary.json")).unwrap())
            .unwrap();
    let c = &s["controller"]["counters"];
    assert_eq!(c["lost_frames"], 0);
    assert_eq!(c["rejected_frames"], 0);
    assert_eq!(s["plant"]["late_commands"], 0);
}
