//! A live parameter change is deterministic end to end (real processes over real iceoryx2):
//! a lockstep `ehactl demo` with its recorder gets `ehactl param set controller.k_per_s=15`
//! while it runs; the change's first sample N (the answer's `first_seq`) is then enough to
//! reproduce the run three ways — `ehactl sim closed-loop` with the same change as a
//! `[[schedule]]` entry at N·T_s (byte-identical `trace.csv`), `ehactl replay` of the
//! recording (every command bit for bit, the change re-applied at sample N), and the
//! recording's `/ehactl/params` channel (who asked, old and new value, N).

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::record::channels::{self, CycleMsg, ParamsMsg, TelemetryMsg};
use ehactl::replay::source::{read_recording, recording_files};

/// Rig time of the demo: long enough (lockstep runs a few times faster than real time) that
/// the change lands well inside the run.
const DURATION: &str = "60s";

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// `ehactl param set --prefix P --json controller.k_per_s=15`, retried while the controller is
/// not there yet or not taking changes yet; the answer and the pid of the `ehactl param` that
/// got it accepted.
fn set_k(dir: &Path, prefix: &str) -> (serde_json::Value, u32) {
    let t0 = Instant::now();
    loop {
        let child = Command::new(env!("CARGO_BIN_EXE_ehactl"))
            .args([
                "param",
                "set",
                "--prefix",
                prefix,
                "--json",
                "controller.k_per_s=15",
            ])
            .current_dir(dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let pid = child.id();
        let o = child.wait_with_output().unwrap();
        let out = String::from_utf8_lossy(&o.stdout);
        if o.status.success() {
            let v: serde_json::Value = serde_json::from_str(out.trim())
                .unwrap_or_else(|e| panic!("{e}: {out}"));
            return (v, pid);
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the change was never accepted: exit {:?}\n{out}\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_live_change_is_reproduced_by_the_schedule_the_replay_and_the_recording() {
    let dir = common::scratch("param_determinism");
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    std::fs::write(dir.join("rig.toml"), &rig).unwrap();

    // The run, and the change while it runs.
    let mut demo = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "demo",
            "--config",
            "rig.toml",
            "--mode",
            "lockstep",
            "--duration",
            DURATION,
            "--out",
            "D",
        ])
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(demo.stdout.take().unwrap()).lines();
    let first = lines.next().expect("the demo says something").unwrap();
    let prefix = first
        .split("prefix ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no prefix in `{first}`"))
        .to_string();
    let (answer, pid) = set_k(&dir, &prefix);
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = demo.wait().unwrap();
    assert!(status.success(), "demo: {status:?}\n{first}\n{}", rest.join("\n"));
    assert_eq!(answer["kind"], "accepted", "{answer}");
    assert_eq!(answer["version"], 1, "{answer}");
    let n = answer["first_seq"]
        .as_u64()
        .unwrap_or_else(|| panic!("no first sample: {answer}"));
    let samples = 60_000u64;
    assert!(n > 0 && n < samples, "the change landed at sample {n}");

    // (a) The same change, scheduled at N·T_s, in the in-process simulation.
    let t_s = 0.001;
    let at_s = n as f64 * t_s;
    assert_eq!((at_s / t_s).round() as u64, n);
    let sched = format!("{rig}\n[[schedule]]\nat_s = {at_s:?}\nset = {{ \"controller.k_per_s\" = 15 }}\n");
    std::fs::write(dir.join("scheduled.toml"), sched).unwrap();
    let o = common::ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            "scheduled.toml",
            "--duration",
            DURATION,
            "--out",
            "S",
        ],
        &dir,
    );
    common::ok(&o);
    let a = std::fs::read(dir.join("D/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("S/trace.csv")).unwrap();
    assert_eq!(
        a.iter().filter(|&&c| c == b'\n').count() as u64,
        samples + 2,
        "header + every sample"
    );
    assert!(
        a == b,
        "the demo's trace differs from sim closed-loop with the change scheduled at sample {n}"
    );

    // (b) The replay of the recording re-applies it at sample N, every command bit for bit.
    let o = common::ehactl(&["replay", "D/record", "--out", "R"], &dir);
    common::ok(&o);
    let s = json(&dir.join("R/summary.json"));
    assert_eq!(s["bit_identical"], true, "{s}");
    assert_eq!(s["commands_different"], 0);
    assert_eq!(s["frames"], samples + 1);
    let changes = s["param_changes"].as_array().unwrap();
    assert_eq!(changes.len(), 1, "{s}");
    let c = &changes[0];
    assert_eq!(c["version"], 1);
    assert_eq!(c["replay_version"], 1);
    assert_eq!(c["first_seq"], n, "{c}");
    assert_eq!(c["first_seq_recorded"], n, "{c}");
    assert_eq!(c["set"], serde_json::json!(["controller.k_per_s=15"]));

    // (c) The recording holds the change: who, old, new, first sample; the journal step that
    // took it, and the telemetry's version before and after it.
    let rec = read_recording(&recording_files(&dir.join("D/record")).unwrap()).unwrap();
    let params: Vec<ParamsMsg> = rec
        .messages(channels::PARAMS)
        .iter()
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert_eq!(params.len(), 1, "{params:?}");
    let p = &params[0];
    assert_eq!((p.version, p.source.as_str()), (1, "request"));
    assert!(p.who.ends_with(&format!(" pid {pid}")), "who: {}", p.who);
    assert_eq!(p.first_seq, Some(n));
    assert!(p.t_first_ns >= p.t_request_ns && p.t_request_ns > 0, "{p:?}");
    assert_eq!(p.changes.len(), 1);
    let ch = &p.changes[0];
    assert_eq!(
        (ch.key.as_str(), ch.axis, ch.old.as_str(), ch.new.as_str()),
        ("controller.k_per_s", None, "10.0", "15")
    );
    let took: Vec<CycleMsg> = rec
        .messages(channels::CYCLE)
        .iter()
        .map(|m| serde_json::from_slice::<CycleMsg>(&m.data).unwrap())
        .filter(|c| c.events.params)
        .collect();
    assert_eq!(took.len(), 1);
    assert_eq!(took[0].param_version, 1);
    if let Some(f) = &took[0].sensor {
        assert_eq!(f.seq, n, "the step that took it answered sample N");
    }
    let mut before = 0;
    let mut after = 0;
    for m in rec.messages(channels::TELEMETRY) {
        let t: TelemetryMsg = serde_json::from_slice(&m.data).unwrap();
        let want = u32::from(t.sample_seq >= n);
        assert_eq!(t.param_version, want, "sample {}", t.sample_seq);
        assert_eq!(t.param_changes, want);
        if want == 0 { before += 1 } else { after += 1 }
    }
    assert!(before > 0 && after > 0, "{before} frames before, {after} after");
}
