//! A live parameter change is deterministic end to end (real processes over real iceoryx2):
//! a lockstep `ehactl demo` with its recorder gets `controller.k_per_s=15` (as `ehactl param
//! set` sends it) while it runs; the change's first sample N (the answer's `first_seq`) is then enough to
//! reproduce the run three ways — `ehactl sim closed-loop` with the same change as a
//! `[[schedule]]` entry at N·T_s (byte-identical `trace.csv`), `ehactl replay` of the
//! recording (every command bit for bit, the change re-applied at sample N), and the
//! recording's `/ehactl/params` channel (who asked, old and new value, N).

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::ipc::services::IpcConfig;
use ehactl::process::operator;
use ehactl::process::param_client::{self, Answer};
use ehactl::record::channels::{self, CycleMsg, ParamsMsg, TelemetryMsg};
use ehactl::replay::source::{read_recording, recording_files};
use ehactl::wire::{NO_SAMPLE, ParamOp, ParamRefusal, ParamReply};

/// Rig time of the demo: long enough that the change lands well inside the run (lockstep
/// runs unpaced: 60 s of rig time took 1.5 s of wall time).
const DURATION: &str = "120s";
/// Its samples.
const SAMPLES: u64 = 120_000;

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// `controller.k_per_s=15` through the parameter service of the controller on `prefix`
/// (`process::param_client::call`, as `ehactl param set` sends it), once its status shows it
/// runs; retried while the controller refuses changes in its state (still starting). The
/// answer, or `None` if the run ended before it was taken (a request sent as the controller
/// stops gets no answer: the caller runs the demo again).
fn set_k(prefix: &str) -> Option<Answer> {
    let ipc = IpcConfig {
        prefix: prefix.to_string(),
        ..IpcConfig::default()
    };
    // Running, some samples in (a change taken before the first frame would apply from 0).
    loop {
        let st = operator::read_status(&ipc, Duration::from_secs(30))
            .map_err(|e| eprintln!("status: {e}"))
            .ok()?;
        if st.last_sample_seq > 500 {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let t0 = Instant::now();
    loop {
        let a = param_client::call(
            &ipc,
            ParamOp::Set,
            "controller.k_per_s=15",
            Duration::from_secs(5),
        )
        .map_err(|e| eprintln!("param set: {e}"))
        .ok()?;
        if a.kind == ParamReply::Accepted {
            return (a.first_seq != NO_SAMPLE).then_some(a);
        }
        assert!(
            a.refusal == ParamRefusal::StateForbids,
            "refused: {:?} {:?}",
            a.refusal,
            a.reason
        );
        if t0.elapsed() > Duration::from_secs(10) {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// One lockstep demo into `out` with the change sent while it runs: the answer (`None` if it
/// missed the run).
fn demo_with_change(cfg: &Path, out: &Path) -> Option<Answer> {
    let _ = std::fs::remove_dir_all(out);
    let mut demo = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "demo",
            "--config",
            cfg.to_str().unwrap(),
            "--mode",
            "lockstep",
            "--duration",
            DURATION,
            "--out",
            out.to_str().unwrap(),
        ])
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
    let answer = set_k(&prefix);
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    let status = demo.wait().unwrap();
    assert!(
        status.success(),
        "demo: {status:?}\n{first}\n{}",
        rest.join("\n")
    );
    answer
}

#[test]
fn a_live_change_is_reproduced_by_the_schedule_the_replay_and_the_recording() {
    let dir = common::scratch("param_determinism");
    // The run's length in the file too: a `[[schedule]]` entry is checked against the file's
    // `run.duration_s`, before `--duration` overrides it.
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml"))
        .unwrap()
        .replace("duration_s = 12.0", "duration_s = 120.0");
    assert!(rig.contains("duration_s = 120.0"));
    std::fs::write(dir.join("rig.toml"), &rig).unwrap();

    // The run, and the change while it runs. The demo runs in this test's working directory
    // so that it and the in-process client read the same iceoryx2 config.
    let (cfg, out) = (dir.join("rig.toml"), dir.join("D"));
    let answer = (0..3)
        .find_map(|_| demo_with_change(&cfg, &out))
        .expect("the change landed in one of three runs");
    assert_eq!(answer.version, 1, "{:?}", answer.json());
    let n = answer.first_seq;
    assert_ne!(n, NO_SAMPLE, "no first sample: {:?}", answer.json());
    let samples = SAMPLES;
    assert!(n > 0 && n < samples, "the change landed at sample {n}");

    // (a) The same change, scheduled at N·T_s, in the in-process simulation.
    let t_s = 0.001;
    let at_s = n as f64 * t_s;
    assert_eq!((at_s / t_s).round() as u64, n);
    let sched =
        format!("{rig}\n[[schedule]]\nat_s = {at_s:?}\nset = {{ \"controller.k_per_s\" = 15 }}\n");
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
    assert_eq!(p.who, param_client::who());
    assert_eq!(p.first_seq, Some(n));
    assert!(
        p.t_first_ns >= p.t_request_ns && p.t_request_ns > 0,
        "{p:?}"
    );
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
    assert!(
        before > 0 && after > 0,
        "{before} frames before, {after} after"
    );
}
