//! `ehactl bench scale`: bad lists refused with exit 64 and the reason; a tiny real run writes
//! scale.json, scale.md and scale.png with one sane result per combination; without
//! cyclictest the loop's side is still measured and the table says cyclictest was missing.
//! Timings are not asserted (they belong to the benchmark's own output).

mod common;

use common::{ehactl, ok};

fn json(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn bad_lists_are_usage_errors_that_say_why() {
    let dir = common::scratch("scale-bad");
    for (args, says) in [
        (&["--axes", "0"][..], "1..=16"),
        (&["--axes", "1,17"][..], "1..=16"),
        (&["--axes", ""][..], "at least one"),
        (&["--rates", "0"][..], "4 kHz"),
        (&["--rates", "1000,5000"][..], "4 kHz"),
        (&["--rates", "fast"][..], "not a number"),
        (&["--duration", "3s", "--rounds", "2"][..], "per side"),
        (
            &["--duration", "0", "--lockstep-samples", "0"][..],
            "nothing to measure",
        ),
    ] {
        let mut a = vec!["bench", "scale", "--out", "S"];
        a.extend_from_slice(args);
        let o = ehactl(&a, &dir);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(64), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    assert!(!dir.join("S").exists(), "nothing ran");
}

#[test]
fn a_tiny_lockstep_run_writes_sane_outputs() {
    let dir = common::scratch("scale-lockstep");
    let o = ehactl(
        &[
            "bench",
            "scale",
            "--axes",
            "1,2",
            "--rates",
            "1000",
            "--duration",
            "0",
            "--lockstep-samples",
            "500",
            "--out",
            "S",
        ],
        &dir,
    );
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("combination 1/2") && err.contains("combination 2/2"),
        "{err}"
    );
    let out = dir.join("S");
    let s = json(&out.join("scale.json"));
    let results = s["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    for (r, axes) in results.iter().zip([1, 2]) {
        assert_eq!(r["axes"], axes);
        assert_eq!(r["rate_hz"], 1000.0);
        let l = &r["lockstep"];
        assert_eq!(l["ok"], true, "{l}");
        assert!(l["samples"].as_u64().is_some_and(|n| n >= 500), "{l}");
        assert!(l["samples_per_s"].as_f64().is_some_and(|v| v > 0.0), "{l}");
        assert!(
            l["times_real_time"].as_f64().is_some_and(|v| v > 0.0),
            "{l}"
        );
        // No timer part: no wake-ups, no compute times.
        assert_eq!(r["loop_wake"]["count"], 0);
        assert!(r["compute_p50_ns"].is_null(), "NaN is written as null");
        // The combination's config ran that many axes.
        let cfg = std::fs::read_to_string(out.join(format!("a{axes}-r1000/scale.toml"))).unwrap();
        assert!(cfg.contains(&format!("axes = {axes}")), "{cfg}");
    }
    let md = std::fs::read_to_string(out.join("scale.md")).unwrap();
    assert_eq!(md.lines().filter(|l| l.starts_with("| 1 |")).count(), 1);
    assert_eq!(md.lines().filter(|l| l.starts_with("| 2 |")).count(), 1);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("| 2 | 1000 |"),
        "the table is printed"
    );
}

#[test]
fn without_cyclictest_the_loop_side_is_still_measured() {
    let dir = common::scratch("scale-no-cyclictest");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "bench",
            "scale",
            "--axes",
            "2",
            "--rates",
            "1000",
            "--duration",
            "2s",
            "--rounds",
            "1",
            "--lockstep-samples",
            "0",
            "--out",
            "S",
        ])
        .current_dir(&dir)
        // No PATH: cyclictest cannot be found (the children are this executable by its path).
        .env("PATH", "")
        .output()
        .unwrap();
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cyclictest was missing"), "{err}");
    let out = dir.join("S");
    let s = json(&out.join("scale.json"));
    assert_eq!(s["cyclictest_found"], false);
    let r = &s["results"][0];
    assert!(r["cyclictest_wake"].is_null());
    assert!(r["loop_wake"]["count"].as_u64().unwrap() > 1000, "{r}");
    assert!(r["cycles"].as_u64().unwrap() > 1000, "{r}");
    for k in ["compute_p50_ns", "compute_p99_ns", "compute_p99_pct"] {
        assert!(r[k].as_f64().is_some_and(|v| v > 0.0), "{k}: {r}");
    }
    assert!(r["lockstep"].is_null());
    let md = std::fs::read_to_string(out.join("scale.md")).unwrap();
    assert!(md.contains("cyclictest was not found"), "{md}");
    let png = std::fs::read(out.join("scale.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}
