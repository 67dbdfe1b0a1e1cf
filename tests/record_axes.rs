//! Several axes through recording, export and replay: a 3-axis lockstep demo (three P1
//! actuators with different payloads in one loop, `run.axes = 3` and `[[axis]]` tables) is
//! recorded by the real recorder; its `trace.csv` (made from the recording) equals `ehactl sim
//! closed-loop` of the same config byte for byte, `ehactl export` gives the same file again,
//! and `ehactl replay` gives back every axis's commands bit for bit. A recording that names
//! another wire layout is refused by both, naming both layouts (exit 65).

mod common;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use common::{ehactl, ok};

/// `config/rig.toml` with three axes: axis 0 as the shared sections, axes 1 and 2 with a
/// lighter and a heavier payload (the tuning is the shared one: ±10 % of the mass is within
/// what the observer's and controller's nominal model absorb).
fn three_axis_config(dir: &Path) -> std::path::PathBuf {
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    assert!(rig.contains("[run]\n"));
    let mut text = rig.replacen("[run]\n", "[run]\naxes = 3\n", 1);
    text.push_str(
        "\n[[axis]]                       # axis 0: the shared sections\n\
         \n[[axis]]                       # axis 1: a lighter payload\n\
         plant.actuator.mass_kg = 400.0\n\
         \n[[axis]]                       # axis 2: a heavier payload\n\
         plant.actuator.mass_kg = 480.0\n",
    );
    let p = dir.join("rig-3axis.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The column `name` of a CSV file, as bits.
fn column(text: &str, name: &str) -> Vec<u64> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = head
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {head:?}"));
    lines
        .map(|l| {
            l.split(',')
                .nth(at)
                .unwrap()
                .parse::<f64>()
                .unwrap()
                .to_bits()
        })
        .collect()
}

#[test]
fn a_three_axis_lockstep_demo_is_recorded_exported_and_replayed_bit_for_bit() {
    let dir = common::scratch("record-axes-3");
    let cfg = three_axis_config(&dir);
    let cfg = cfg.to_str().unwrap();
    let o = ehactl(
        &[
            "demo",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "2s",
            "--out",
            "D",
        ],
        &dir,
    );
    ok(&o);
    let o = ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            cfg,
            "--duration",
            "2s",
            "--out",
            "S",
        ],
        &dir,
    );
    ok(&o);

    // The demo's trace (made from its recording) is the simulation's, byte for byte.
    let demo = std::fs::read_to_string(dir.join("D/trace.csv")).unwrap();
    let sim = std::fs::read_to_string(dir.join("S/trace.csv")).unwrap();
    let head = demo.lines().next().unwrap();
    for c in [
        "t_s",
        "default_u_v",
        "axis1_u_v",
        "axis2_y_m",
        "axis2_d_true_m_s3",
    ] {
        assert!(head.split(',').any(|h| h == c), "no {c}: {head}");
    }
    assert_eq!(head.split(',').count(), 1 + 3 * 13, "{head}");
    assert_eq!(demo.lines().count(), 2002, "header + 2001 samples");
    assert!(
        demo == sim,
        "the demo's trace differs from the simulation's"
    );
    // The axes really are different rigs.
    assert_ne!(column(&demo, "default_y_m"), column(&demo, "axis2_y_m"));

    // `ehactl export` of the recording writes the same file again.
    let rec = dir.join("D/record");
    let o = ehactl(
        &["export", rec.to_str().unwrap(), "--csv", "E/trace.csv"],
        &dir,
    );
    ok(&o);
    let exported = std::fs::read_to_string(dir.join("E/trace.csv")).unwrap();
    assert!(exported == demo, "the export differs from the demo's trace");
    let ex: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(ex["axes"], 3, "{ex}");
    assert_eq!(ex["tracking_axes"].as_array().unwrap().len(), 3, "{ex}");

    // The replay gives back every axis's commands and telemetry bit for bit.
    let o = ehactl(&["replay", rec.to_str().unwrap(), "--out", "R"], &dir);
    ok(&o);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("axis 2 (axis2): "), "{text}");
    let s = json(&dir.join("R/summary.json"));
    assert_eq!(s["bit_identical"], true, "{s}");
    assert_eq!(s["axis_count"], 3, "{s}");
    let frames = s["frames"].as_u64().unwrap();
    assert!(frames > 2000, "{s}");
    for (i, a) in s["axes"].as_array().unwrap().iter().enumerate() {
        assert_eq!(a["axis"], i, "{a}");
        assert_eq!(a["commands_different"], 0, "{a}");
        assert_eq!(a["commands_identical"], frames, "{a}");
        assert_eq!(a["telemetry_different"], 0, "{a}");
        assert!(a["telemetry_identical"].as_u64().unwrap() > 2000, "{a}");
    }
    let replayed = std::fs::read_to_string(dir.join("R/trace.csv")).unwrap();
    for (new, recorded) in [
        ("default_u_v", "u_recorded_v"),
        ("axis1_u_v", "axis1_u_recorded_v"),
        ("axis2_u_v", "axis2_u_recorded_v"),
    ] {
        let (n, r) = (column(&replayed, new), column(&replayed, recorded));
        assert!(n.len() > 2000);
        assert!(n == r, "{new} differs from {recorded}");
    }
    // Its per-axis commands are the demo's too.
    assert_eq!(
        column(&replayed, "axis2_u_v")[..2000],
        column(&demo, "axis2_u_v")[..2000]
    );
}

/// A recording whose `ehactl.run` metadata names wire layout 3 (four axis slots, no
/// `fault_axis`): replay and export refuse it as bad data, naming both layouts.
#[test]
fn a_recording_of_layout_3_is_refused_naming_both_layouts() {
    let dir = common::scratch("record-axes-layout3");
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    let file = dir.join("old.mcap");
    {
        let f = std::fs::File::create(&file).unwrap();
        let mut w = mcap::Writer::new(BufWriter::new(f)).unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: "ehactl.run".into(),
            metadata: BTreeMap::from([
                ("config_toml".to_string(), rig),
                ("layout_version".to_string(), "3".to_string()),
            ]),
        })
        .unwrap();
        w.finish().unwrap();
    }
    let f = file.to_str().unwrap();
    for args in [
        vec!["replay", f, "--out", "R"],
        vec!["export", f, "--csv", "E.csv"],
    ] {
        let o = ehactl(&args, &dir);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(65), "{args:?}: {err}");
        assert!(err.contains("wire layout 3"), "{args:?}: {err}");
        assert!(err.contains("reads layout 4"), "{args:?}: {err}");
    }
}
