//! The Python client (`clients/python`) against the real Rust build: its ctypes mirrors and
//! QoS against `ehactl wire-layout --json`, and its driver closing the loop with the real
//! `ehactl controller --mode lockstep` over iceoryx2, with Python creating the services in
//! one test and Rust in the other. Needs `python3` with `pip install iceoryx2==0.10.0`; fails
//! (never skips) without it. The parameter client runs against a real `ehactl demo`. No timing
//! is asserted; the time limits only catch hangs.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::time::{Duration, Instant};

const INSTALL: &str = "pip install iceoryx2==0.10.0";

/// A hang guard, not a timing assertion.
const HANG: Duration = Duration::from_secs(120);

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_owned())
}

fn client_dir() -> PathBuf {
    common::root().join("clients/python")
}

/// Fails the test, with the install line, unless `iceoryx2==0.10.0` is importable.
fn require_iceoryx2() {
    let check = "import sys\nfrom ehactl_client import services\ntry:\n    services.require_iceoryx2()\n\
                 except services.Iceoryx2Unavailable as e:\n    sys.exit(str(e))";
    let out = Command::new(python())
        .args(["-c", check])
        .current_dir(client_dir())
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "cannot run `{}` ({e}): the Python client tests need python3 with `{INSTALL}`",
                python()
            )
        });
    assert!(
        out.status.success(),
        "the iceoryx2 Python package is not usable, so the Python client cannot be tested:\n{}\n\
         Install it with: {INSTALL}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

/// A child process whose stdout lines are collected by a reader thread; killed if dropped
/// while still running.
struct Proc {
    name: &'static str,
    child: Child,
    lines: Receiver<String>,
    seen: Vec<String>,
    stderr: PathBuf,
}

impl Proc {
    fn spawn(name: &'static str, cmd: &mut Command, dir: &Path) -> Self {
        let stderr = dir.join(format!("{name}.err"));
        let mut child = cmd
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let out = child.stdout.take().unwrap();
        let (tx, lines) = channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self {
            name,
            child,
            lines,
            seen: Vec::new(),
            stderr,
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Waits for a stdout line containing `needle` (the process's "ready" line).
    fn wait_for(&mut self, needle: &str) -> String {
        let until = Instant::now() + HANG;
        loop {
            match self
                .lines
                .recv_timeout(until.saturating_duration_since(Instant::now()))
            {
                Ok(l) => {
                    self.seen.push(l.clone());
                    if l.contains(needle) {
                        return l;
                    }
                }
                Err(RecvTimeoutError::Timeout) => panic!(
                    "{}: no line with {needle:?}\nstdout: {:?}\nstderr:\n{}",
                    self.name,
                    self.seen,
                    self.stderr()
                ),
                Err(RecvTimeoutError::Disconnected) => panic!(
                    "{} exited before printing {needle:?} ({:?})\nstdout: {:?}\nstderr:\n{}",
                    self.name,
                    self.child.try_wait(),
                    self.seen,
                    self.stderr()
                ),
            }
        }
    }

    /// Waits for the process to end; its exit status and every stdout line.
    fn finish(mut self) -> (ExitStatus, Vec<String>, String) {
        let until = Instant::now() + HANG;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            assert!(
                Instant::now() < until,
                "{} still running after {HANG:?}; stderr:\n{}",
                self.name,
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        // The reader thread ends at EOF.
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(10)) {
            self.seen.push(l);
        }
        (status, std::mem::take(&mut self.seen), self.stderr())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn prefix(tag: &str) -> String {
    format!("ehactl-py-{}-{tag}", std::process::id())
}

fn controller(prefix: &str, dir: &Path) -> Proc {
    let rig = common::root().join("config/rig.toml");
    Proc::spawn(
        "controller",
        Command::new(env!("CARGO_BIN_EXE_ehactl")).args([
            "controller",
            "--mode",
            "lockstep",
            "--prefix",
            prefix,
            "--config",
            rig.to_str().unwrap(),
            "--out",
            "ctl",
        ]),
        dir,
    )
}

fn example(name: &'static str, args: &[&str], dir: &Path) -> Proc {
    let script = client_dir().join("examples").join(format!("{name}.py"));
    Proc::spawn(name, Command::new(python()).arg(script).args(args), dir)
}

fn json_line(lines: &[String], what: &str) -> serde_json::Value {
    let last = lines
        .iter()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("{what}: no JSON line in {lines:?}"));
    serde_json::from_str(last).unwrap_or_else(|e| panic!("{what}: {e}: {last}"))
}

fn ok(status: ExitStatus, what: &str, stderr: &str) {
    assert!(
        status.success(),
        "{what} exited {status:?}\nstderr:\n{stderr}"
    );
}

/// The driver's summary: every frame answered by a Running controller, and the loop tracked
/// `config/rig.toml`'s reference (0 → 50 mm in the first second, then held until t = 4 s).
fn check_driver(s: &serde_json::Value, frames: u64) {
    assert_eq!(s["frames"], frames, "{s}");
    assert_eq!(s["answered"], frames, "{s}");
    assert_eq!(s["missed"], 0, "{s}");
    assert_eq!(s["all_answered"], true, "{s}");
    // Every answer came from a Running controller, except that the last one may be read as the
    // controller's closing Stopped command (answering no sample), which replaces the Running answer
    // in the latest-value queue when the driver polls a moment late.
    let states = s["controller_states"].as_object().unwrap();
    let running = states.get("Running").and_then(|v| v.as_u64()).unwrap_or(0);
    let stopped = states.get("Stopped").and_then(|v| v.as_u64()).unwrap_or(0);
    assert!(
        running + stopped == frames && stopped <= 1,
        "answers not from a Running controller: {s}"
    );
    let y = s["y_final_m"].as_f64().unwrap();
    assert!(
        (y - 0.05).abs() < 1e-3,
        "the loop did not settle at 50 mm: {s}"
    );
    let e = s["rms_tracking_error_m"].as_f64().unwrap();
    assert!(e < 1e-3, "RMS tracking error {e} m: {s}");
}

/// The controller answered exactly the driver's frames and refused none.
fn check_controller(dir: &Path, frames: u64) {
    let p = dir.join("ctl/controller_summary.json");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let c = &s["counters"];
    assert_eq!(c["cycles"], frames, "{s}");
    assert_eq!(c["rejected_frames"], 0, "{s}");
    assert_eq!(c["lost_frames"], 0, "{s}");
}

#[test]
fn python_mirrors_and_qos_match_this_build() {
    require_iceoryx2();
    let out = Command::new(python())
        .args(["-m", "unittest", "discover", "-s", "tests", "-v"])
        .current_dir(client_dir())
        .env("EHACTL_BIN", env!("CARGO_BIN_EXE_ehactl"))
        .env("PYTHONDONTWRITEBYTECODE", "1")
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "Python tests failed:\n{report}");
    assert!(
        report.contains("\nOK") && !report.contains("skipped"),
        "{report}"
    );
    for name in [
        "test_fields_in_order_with_offsets_sizes_and_kinds",
        "test_iceoryx2_sees_the_same_type_names",
        "test_same_services_kinds_payloads_and_qos",
    ] {
        assert!(report.contains(name), "{name} did not run:\n{report}");
    }
}

/// Rust creates the services, Python opens them (`--wait-for-controller` only opens, so a
/// type name, size or QoS the Rust side did not create fails the driver).
#[test]
fn the_python_driver_closes_the_loop_with_a_controller_that_came_first() {
    require_iceoryx2();
    let dir = common::scratch("py-driver-opens");
    let p = prefix("opens");
    let ctl = controller(&p, &dir);
    let frames = 2000u64;
    let n = frames.to_string();
    let mut drv = example(
        "driver",
        &[
            "--prefix",
            &p,
            "--frames",
            &n,
            "--wait-for-controller",
            "--timeout",
            "10",
            "--connect-timeout",
            "60",
        ],
        &dir,
    );
    drv.wait_for("driver: ready");
    let (status, lines, err) = drv.finish();
    ok(status, "driver", &err);
    check_driver(&json_line(&lines, "driver"), frames);
    let (status, _, err) = ctl.finish();
    ok(status, "controller", &err);
    check_controller(&dir, frames);
}

/// Python creates every service (the monitor the command and telemetry services, the driver
/// the sensor and sensor_ready ones) and the controller, started last, opens them: the type
/// names, sizes and QoS Python wrote are the ones Rust accepts. The monitor watches the run
/// to the controller's final Stopped command.
#[test]
fn the_controller_opens_services_that_python_peers_created() {
    require_iceoryx2();
    let dir = common::scratch("py-python-creates");
    let p = prefix("creates");
    let mut mon = example(
        "monitor",
        &[
            "--prefix",
            &p,
            "--json",
            "--exit-on-stop",
            "--interval",
            "0.2",
        ],
        &dir,
    );
    let ready: serde_json::Value = serde_json::from_str(&mon.wait_for("\"ready\"")).unwrap();
    assert_eq!(
        ready["sources"],
        serde_json::json!(["command", "status", "telemetry"])
    );
    let frames = 1500u64;
    let n = frames.to_string();
    let mut drv = example(
        "driver",
        &[
            "--prefix",
            &p,
            "--frames",
            &n,
            "--timeout",
            "10",
            "--connect-timeout",
            "60",
        ],
        &dir,
    );
    drv.wait_for("driver: ready");
    let ctl = controller(&p, &dir);

    let (status, lines, err) = drv.finish();
    ok(status, "driver", &err);
    check_driver(&json_line(&lines, "driver"), frames);
    let (status, _, err) = ctl.finish();
    ok(status, "controller", &err);
    check_controller(&dir, frames);

    let (status, lines, err) = mon.finish();
    ok(status, "monitor", &err);
    let summary = json_line(&lines, "monitor");
    assert_eq!(summary["monitor"], "summary", "{summary}");
    assert_eq!(summary["command"]["stopped"], true, "{summary}");
    assert!(
        summary["command"]["states_seen"]["Running"]
            .as_u64()
            .unwrap()
            > 0,
        "{summary}"
    );
    // The status service: the controller's last status frame is Stopped, counters included.
    assert_eq!(summary["status"]["state"], "Stopped", "{summary}");
    assert_eq!(summary["status"]["fault"], "none", "{summary}");
    assert_eq!(summary["status"]["rejected_frames"], 0, "{summary}");
    let frames_seen = summary["telemetry"]["frames"].as_u64().unwrap();
    let lost = summary["telemetry"]["lost"].as_u64().unwrap();
    assert!(frames_seen > 0, "{summary}");
    assert!(frames_seen + lost <= frames, "{summary}");
    let reports: Vec<serde_json::Value> = lines
        .iter()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v["monitor"] == "report")
        .collect();
    assert!(
        reports
            .iter()
            .any(|r| r["command"]["state"] == "Running" && r["telemetry"]["compute_us"].is_object()),
        "no report with a Running state and latency figures: {reports:?}"
    );
}

/// The Python parameter client (`ehactl_client.params`, iceoryx2 request-response) against a
/// real `ehactl demo` (timer mode, its controller serving `{prefix}/param`): `list` finds K
/// live with its unit and range, `get` reads it, `set` changes it (accepted, version 1, the
/// first sample computed with it named), an out-of-range value and a key that may not change
/// while running are refused with their classes; then the status frame Python reads shows
/// version 1 and one change, and every telemetry frame from the first sample on carries
/// version 1 (every earlier one 0).
#[test]
fn the_python_param_client_lists_gets_and_sets_on_a_running_controller() {
    require_iceoryx2();
    let dir = common::scratch("py-params");
    let mut demo = Proc::spawn(
        "demo",
        Command::new(env!("CARGO_BIN_EXE_ehactl")).args([
            "demo",
            "--duration",
            "10s",
            "--no-record",
            "--out",
            "demo",
        ]),
        &dir,
    );
    let line = demo.wait_for(" prefix ");
    let p = line
        .split(" prefix ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .unwrap_or_else(|| panic!("no prefix in {line:?}"))
        .to_owned();
    let script = client_dir().join("tests/live_param_session.py");
    let session = Proc::spawn(
        "param-session",
        Command::new(python())
            .arg(script)
            .args(["--prefix", &p, "--timeout", "60"]),
        &dir,
    );
    let (status, lines, err) = session.finish();
    ok(status, "the Python parameter session", &err);
    let s = json_line(&lines, "param session");

    let k = &s["list"]["k"];
    assert_eq!(s["list"]["kind"], "done", "{s}");
    assert_eq!(k["live"], true, "{s}");
    assert_eq!(k["unit"], "1/s", "{s}");
    assert_eq!(k["range"], "[0, 1e7]", "{s}");
    assert_eq!(s["list"]["law"]["live"], false, "{s}");
    assert_eq!(s["get"]["k"]["value"], k["value"], "{s}");

    let set = &s["set"];
    assert_eq!(set["kind"], "accepted", "{s}");
    assert_eq!(set["version"], 1, "{s}");
    assert!(set["first_seq"].as_u64().is_some(), "no first_seq: {s}");
    assert_eq!(set["changes"][0]["key"], "controller.k_per_s", "{s}");
    assert_eq!(set["changes"][0]["new"], "15.0", "{s}");
    assert_eq!(s["get_after"]["value"], "15.0", "{s}");

    for (case, class) in [("out_of_range", "out_of_range"), ("not_live", "not_live")] {
        assert_eq!(s[case]["kind"], "refused", "{case}: {s}");
        assert_eq!(s[case]["refusal"], class, "{case}: {s}");
        assert_eq!(
            s[case]["version"], 1,
            "{case}: a refusal changes nothing: {s}"
        );
        assert!(
            s[case]["reason"].as_str().is_some_and(|r| !r.is_empty()),
            "{s}"
        );
    }

    assert_eq!(s["status"]["param_version"], 1, "{s}");
    assert_eq!(s["status"]["param_changes"], 1, "{s}");
    let t = &s["telemetry"];
    assert!(t["with_v1"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(t["wrong"], serde_json::json!([]), "{s}");

    // The demo ends on its own: 0, or 5 if its tracking verdict failed on a loaded machine
    // (a verdict about the run, not about the parameter service).
    let (status, _, err) = demo.finish();
    assert!(
        matches!(status.code(), Some(0 | 5)),
        "demo exited {status:?}\nstderr:\n{err}"
    );
}
