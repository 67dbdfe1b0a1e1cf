//! The real-time loop as two real processes over real iceoryx2 : the
//! lockstep determinism contract, and a timer-mode demo producing complete histograms. No
//! timing is asserted.

mod common;

use common::{ehactl, ok};

/// `ehactl demo --mode lockstep` (plant and controller as two processes over iceoryx2) and the
/// in-process `ehactl sim closed-loop` on the same config and seed give byte-identical traces.
#[test]
fn a_lockstep_demo_reproduces_the_in_process_simulation_bit_for_bit() {
    let dir = common::scratch("rt-lockstep");
    let o = ehactl(
        &[
            "demo",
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
    let rig = common::root().join("config/rig.toml");
    let o = ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            rig.to_str().unwrap(),
            "--duration",
            "3s",
            "--out",
            "B",
        ],
        &dir,
    );
    ok(&o);
    let a = std::fs::read(dir.join("A/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("B/trace.csv")).unwrap();
    assert_eq!(
        a.iter().filter(|&&c| c == b'\n').count(),
        3002,
        "header + 3001 samples"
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

/// A few seconds of the timer-mode demo: every histogram is filled and written.
#[test]
fn a_timer_demo_produces_complete_histograms() {
    let dir = common::scratch("rt-timer");
    let o = ehactl(
        &["demo", "--mode", "timer", "--duration", "3s", "--out", "T"],
        &dir,
    );
    ok(&o);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("wake-up") && out.contains("end to end"),
        "{out}"
    );
    let t = dir.join("T");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.join("summary.json")).unwrap()).unwrap();
    for fig in ["wake_lateness", "compute", "sample_age"] {
        let h = &s["controller"][fig];
        assert!(h["count"].as_u64().unwrap() > 1000, "{fig}: {h}");
        for k in [
            "p50_ns", "p90_ns", "p99_ns", "p999_ns", "p9999_ns", "max_ns",
        ] {
            assert!(h[k].is_u64(), "{fig}.{k}");
        }
        let hgrm = std::fs::read_to_string(t.join(format!("{fig}.hgrm"))).unwrap();
        assert!(hgrm.contains("#[Max"), "{fig}.hgrm");
    }
    assert!(s["plant"]["end_to_end"]["count"].as_u64().unwrap() > 1000);
    assert!(t.join("end_to_end.hgrm").exists());
    let hist = std::fs::read_to_string(t.join("wake_lateness_histogram.txt")).unwrap();
    assert_eq!(hist.lines().filter(|l| !l.starts_with('#')).count(), 20_001);
    let trace = std::fs::read_to_string(t.join("trace.csv")).unwrap();
    assert!(trace.lines().count() > 1000);
    assert!(t.join("closed_loop.png").exists());
    for k in [
        "cycles",
        "overruns",
        "skipped_periods",
        "deadline_misses",
        "stale_cycles",
        "lost_frames",
    ] {
        assert!(s["controller"]["counters"][k].is_u64(), "counter {k}");
    }
}

/// The plant's command watchdog: with no controller, the safe command is latched after
/// `watchdog_periods` periods, once, and applied to every sample after that.
#[test]
fn without_a_controller_the_plant_latches_its_safe_command() {
    let dir = common::scratch("rt-watchdog");
    let rig = common::root().join("config/rig.toml");
    let prefix = format!("ehactl-watchdog-{}", std::process::id());
    let o = ehactl(
        &[
            "plant",
            "--mode",
            "timer",
            "--duration",
            "0.5s",
            "--prefix",
            &prefix,
            "--out",
            "p",
            "--config",
            rig.to_str().unwrap(),
        ],
        &dir,
    );
    ok(&o);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("p/plant_summary.json")).unwrap())
            .unwrap();
    let samples = s["samples"].as_u64().unwrap();
    assert_eq!(s["watchdog_trips"], 1, "{s}");
    assert_eq!(
        s["latched_samples"].as_u64().unwrap(),
        samples - 2,
        "latched from the 3rd period on: {s}"
    );
    let trace = std::fs::read_to_string(dir.join("p/plant_trace.csv")).unwrap();
    let rows: Vec<Vec<&str>> = trace
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert!(
        rows.iter().all(|r| r[3] == "0"),
        "only the safe command was applied"
    );
    assert!(
        rows.iter().skip(2).all(|r| r[4] == "1") && rows[..2].iter().all(|r| r[4] == "0"),
        "the latch shows in the trace from the 3rd period on"
    );
}
