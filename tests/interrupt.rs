//! Interrupted orchestration, children that die with their parent, lone lockstep peers and
//! honest run verdicts, through the real processes over real iceoryx2 (docs/reliability.md,
//! "Interrupted runs and lone peers").
//!
//! Each run has its own folder (absolute, so every process of the run names it on its
//! command line) and its own iceoryx2 prefix; the cases run in parallel threads. Nothing here
//! asserts wall-clock time: the tests wait for conditions (the controller Running, the
//! processes gone) with generous bounds.

mod common;

use common::ehactl;

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// Real-time settings that start at once and need no CPU of their own (the cases share the
/// machine): no SCHED_FIFO, no locked or prefaulted memory, no PM-QoS request.
const LIGHT_RT: &str = "cpu = \"none\"\nfifo_priority = \"none\"\nlock_memory = false\n\
                        prefault_stack_bytes = 0\nprefault_heap_bytes = 0\nhold_dma_latency = false\n";

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_ehactl")
}

/// `config/rig.toml` (or, for `udp-demo`, `config/bridge.toml` on free loopback ports) with
/// light real-time settings, the prefix base `base` and the lockstep timeout.
fn config(dir: &Path, udp: bool, base: &str, lockstep_timeout_s: f64) -> PathBuf {
    let name = if udp { "bridge.toml" } else { "rig.toml" };
    let src = std::fs::read_to_string(common::root().join("config").join(name)).unwrap();
    let mut text = String::new();
    if udp {
        let port = || {
            UdpSocket::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        };
        let (pb, pd) = (port(), port());
        // Everything up to the bridge's own thread tables, which are replaced below.
        for line in src.lines().take_while(|l| !l.starts_with("[bridge.rt]")) {
            if line.starts_with("bind = ") {
                text += &format!("bind = \"127.0.0.1:{pb}\"\n");
            } else if line.starts_with("driver = ") {
                text += &format!("driver = \"127.0.0.1:{pd}\"\n");
            } else {
                text += line;
                text.push('\n');
            }
        }
        text += &format!("[bridge.rt]\n{LIGHT_RT}[bridge.driver_rt]\n{LIGHT_RT}");
    } else {
        text = src;
    }
    text += &format!(
        "\n[ipc]\nprefix = \"{base}\"\n[realtime]\nlockstep_timeout_s = {lockstep_timeout_s}\n\
         [realtime.controller]\n{LIGHT_RT}[realtime.plant]\n{LIGHT_RT}"
    );
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn json(p: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The pids and command lines of every process whose command line names `needle`.
fn processes_naming(needle: &str) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let line = String::from_utf8_lossy(&raw).replace('\0', " ");
        if line.contains(needle) {
            found.push((pid, line));
        }
    }
    found
}

/// Wait (bounded) until no process names `needle`; the ones left if some stay.
fn await_gone(needle: &str, bound: Duration) -> Vec<(u32, String)> {
    let start = Instant::now();
    loop {
        let left = processes_naming(needle);
        if left.is_empty() || start.elapsed() > bound {
            return left;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([&format!("-{sig}"), &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill -{sig} {pid}");
}

/// Wait (bounded) until the run's controller's loop runs (its status service says Running,
/// or SafeHold): find
/// the controller process of the run (its `--out` is under `out`), read its `--prefix`, ask
/// `ehactl status`. Panics with the orchestrator's output if it ends first.
fn await_running(orchestrator: &mut Child, out: &Path, dir: &Path) {
    let start = Instant::now();
    let ctl_out = out.join("controller");
    let ctl_out = ctl_out.to_str().unwrap();
    loop {
        if let Some(st) = orchestrator.try_wait().unwrap() {
            panic!("{} ended ({st}) before its controller ran", out.display());
        }
        let prefix = processes_naming(ctl_out).into_iter().find_map(|(_, line)| {
            let mut words = line.split(' ');
            words.find(|w| *w == "--prefix")?;
            words.next().map(str::to_string)
        });
        if let Some(p) = prefix {
            // Its loop runs: Running, or already SafeHold when this shared machine stalls
            // the timer-mode loop enough to starve it of frames.
            let o = ehactl(&["status", "--prefix", &p, "--timeout-s", "1"], dir);
            let text = String::from_utf8_lossy(&o.stdout);
            if text.contains("state Running,") || text.contains("state SafeHold,") {
                return;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{}: the controller never ran",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// An orchestrator that gets SIGTERM if a test ends without waiting for it (a failed
/// assertion), so no run outlives its test.
struct Orchestrator(Child);

impl Drop for Orchestrator {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = Command::new("kill")
                .args(["-TERM", &self.0.id().to_string()])
                .status();
            let _ = self.0.wait();
        }
    }
}

/// Start `ehactl {cmd} --mode {mode}` for a long run in a fresh folder; returns the folder,
/// the run folder and the orchestrator.
fn start(name: &str, cmd: &str, mode: &str, duration: &str) -> (PathBuf, PathBuf, Orchestrator) {
    let dir = common::scratch(&format!("interrupt-{name}"));
    // The orchestrator adds its pid and a time stamp (orchestrate::unique_prefix).
    let base = format!("int-{name}");
    let cfg = config(&dir, cmd == "udp-demo", &base, 10.0);
    let out = dir.join("run");
    let mut args = vec![
        cmd.to_string(),
        "--mode".into(),
        mode.into(),
        "--duration".into(),
        duration.into(),
        "--out".into(),
        out.to_str().unwrap().into(),
        "--config".into(),
        cfg.to_str().unwrap().into(),
    ];
    if cmd == "soak" {
        args.push("--quiet".into());
    }
    let log = std::fs::File::create(dir.join("orchestrator.log")).unwrap();
    let child = Command::new(exe())
        .args(&args)
        .current_dir(&dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    (dir, out, Orchestrator(child))
}

fn wait(child: &mut Child, bound: Duration, what: &str) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if start.elapsed() > bound {
            let _ = child.kill();
            panic!("{what} did not end");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One interruption: `sig` to `cmd` in `mode` once its controller runs.
fn interrupt(cmd: &'static str, mode: &'static str, sig: &'static str) {
    let name = format!("{cmd}-{mode}-{sig}");
    // Lockstep runs as fast as the two processes can: give it the longest run the range
    // allows, so that the signal always lands mid-run.
    let duration = if mode == "lockstep" { "720h" } else { "120s" };
    let (dir, out, mut orch) = start(&name, cmd, mode, duration);
    await_running(&mut orch.0, &out, &dir);
    signal(orch.0.id(), sig);
    let st = wait(&mut orch.0, Duration::from_secs(120), &name);
    let log = std::fs::read_to_string(dir.join("orchestrator.log")).unwrap_or_default();
    let code = match sig {
        "INT" => 130,
        "TERM" => 143,
        _ => 129,
    };
    assert_eq!(st.code(), Some(code), "{name}: {log}");
    assert!(
        log.contains(&format!("interrupted by SIG{sig}")),
        "{name}: {log}"
    );
    let summary = if cmd == "soak" {
        "soak_summary.json"
    } else {
        "summary.json"
    };
    let s = json(&out.join(summary));
    assert_eq!(s["interrupted"], format!("SIG{sig}"), "{name}: {s}");
    assert_eq!(s["verdict"]["ok"], false, "{name}: {s}");
    // The controller was stopped by its signal (not killed): it wrote its summary.
    let c = json(&out.join("controller/controller_summary.json"));
    assert_eq!(c["ended"], "stopped", "{name}: {c}");
    if cmd == "udp-demo" {
        assert!(out.join("driver/driver_summary.json").is_file(), "{name}");
        assert!(out.join("bridge/bridge_summary.json").is_file(), "{name}");
    } else {
        let p = json(&out.join("plant/plant_summary.json"));
        assert_eq!(p["ended"], "stopped", "{name}: {p}");
    }
    if cmd != "soak" {
        assert!(out.join("trace.csv").is_file(), "{name}: the merged trace");
    }
    let left = processes_naming(out.to_str().unwrap());
    assert!(
        left.is_empty(),
        "{name}: processes of the run left: {left:?}"
    );
}

/// SIGINT and SIGTERM to each orchestrating command in timer and lockstep mode, plus SIGHUP
/// to a timer demo: exit 128 + the signal, `interrupted` in the summary, every child stopped
/// by its signal with its outputs written, no process of the run left.
#[test]
fn a_signal_stops_the_children_controller_first_and_the_run_folder_is_written() {
    let mut cases = Vec::new();
    for cmd in ["demo", "soak", "udp-demo"] {
        for mode in ["timer", "lockstep"] {
            for sig in ["INT", "TERM"] {
                cases.push((cmd, mode, sig));
            }
        }
    }
    cases.push(("demo", "timer", "HUP"));
    // At most four runs at a time: the machine is shared.
    for batch in cases.chunks(4) {
        let threads: Vec<_> = batch
            .iter()
            .map(|&(c, m, s)| std::thread::spawn(move || interrupt(c, m, s)))
            .collect();
        let failed: Vec<String> = threads
            .into_iter()
            .filter_map(|t| t.join().err())
            .map(|e| {
                e.downcast_ref::<String>()
                    .cloned()
                    .unwrap_or_else(|| "panic".into())
            })
            .collect();
        assert!(failed.is_empty(), "{}", failed.join("\n\n"));
    }
}

/// SIGKILL of the orchestrator (no word to its children): the children get SIGTERM from the
/// kernel (their parent-death signal), write their outputs and end by themselves.
#[test]
fn children_end_by_themselves_with_their_outputs_when_the_orchestrator_is_killed() {
    let (dir, out, mut orch) = start("sigkill", "demo", "lockstep", "720h");
    await_running(&mut orch.0, &out, &dir);
    orch.0.kill().unwrap();
    orch.0.wait().unwrap();
    let left = await_gone(out.to_str().unwrap(), Duration::from_secs(60));
    assert!(left.is_empty(), "processes of the run left: {left:?}");
    let c = json(&out.join("controller/controller_summary.json"));
    assert_eq!(c["ended"], "stopped", "{c}");
    let p = json(&out.join("plant/plant_summary.json"));
    assert!(
        p["ended"] == "stopped" || p["ended"] == "no_command",
        "the plant stopped by its signal (or, alone, on its timeout): {p}"
    );
    assert!(out.join("plant/plant_trace.csv").is_file());
}

/// A lockstep plant with no controller: after `lockstep_timeout_s` it writes its outputs
/// (`ended` = `no_command`), says why on stderr and exits 4.
#[test]
fn a_lone_lockstep_plant_writes_its_outputs_and_exits_4() {
    let dir = common::scratch("interrupt-lone-plant");
    let prefix = format!("int-{}-lone", std::process::id());
    let cfg = config(&dir, false, &prefix, 0.3);
    let o = ehactl(
        &[
            "plant",
            "--mode",
            "lockstep",
            "--prefix",
            &prefix,
            "--duration",
            "5s",
            "--out",
            "p",
            "--config",
            cfg.to_str().unwrap(),
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(
        err.contains("lockstep: no command for sample 0 within 0.3 s"),
        "{err}"
    );
    assert!(err.contains("outputs written"), "{err}");
    let p = json(&dir.join("p/plant_summary.json"));
    assert_eq!(p["ended"], "no_command", "{p}");
    assert_eq!(p["unanswered_seq"], 0, "{p}");
    assert_eq!(p["samples"], 1, "{p}");
    assert!(dir.join("p/plant_trace.csv").is_file());
    assert!(dir.join("p/end_to_end.hgrm").is_file());
}

/// A run whose sensor frames stop (`--fault stop@…`): the controller ends in SafeHold, the
/// demo writes its run folder and exits 5 with the reasons in `verdict` and first in its
/// printed summary.
#[test]
fn a_run_that_ends_in_safe_hold_has_a_bad_verdict_and_exits_5() {
    let dir = common::scratch("interrupt-verdict");
    let base = "int-verdict".to_string();
    let cfg = config(&dir, false, &base, 10.0);
    let o = ehactl(
        &[
            "demo",
            "--mode",
            "timer",
            "--duration",
            "1.5s",
            "--fault",
            "stop@0.5s",
            "--out",
            "run",
            "--config",
            cfg.to_str().unwrap(),
        ],
        &dir,
    );
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_eq!(o.status.code(), Some(5), "{out}{err}");
    let s = json(&dir.join("run/summary.json"));
    assert_eq!(s["verdict"]["ok"], false, "{s}");
    assert_eq!(s["interrupted"], Value::Null, "{s}");
    let reasons: Vec<&str> = s["verdict"]["reasons"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        reasons.contains(&"the controller ended in SafeHold (fault sensor_stale)"),
        "{reasons:?}"
    );
    assert!(
        reasons
            .iter()
            .any(|r| r.starts_with("the merged trace holds")),
        "{reasons:?}"
    );
    let first = out.lines().nth(1).unwrap_or_default();
    assert_eq!(first, "verdict: BAD", "{out}");
    assert!(err.contains("the run's verdict is bad"), "{err}");
}
