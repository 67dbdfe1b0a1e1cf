//! The wire contract as a third party reads it (the module docs of `ehactl::wire`), checked
//! against a real `ehactl controller` process over real iceoryx2: this test plays the I/O
//! side (sensor frames from the simulated P1 rig, in lockstep) and an operator tool, and
//! reads every frame the controller publishes. No wall-clock time is asserted; the waits only
//! bound how long a broken controller can hang the test.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use ehactl::config::closed_loop::PlantConfig;
use ehactl::ipc::services::{self, IpcConfig};
use ehactl::model::p1::P1Rig;
use ehactl::wire::{
    CommandFrame, ControlFrame, ControlRequest, ControllerState, FaultCode, LAYOUT_VERSION,
    NO_AXIS, NO_SAMPLE, STATUS_SIMULATED, SensorFrame, StatusAxis, StatusFrame, TelemetryAxis,
    TelemetryFrame,
};
use serde_json::Value;

/// One controller at a time: the machine is small.
static SERIAL: Mutex<()> = Mutex::new(());

/// How long any one wait may take before the test fails.
const PATIENCE: Duration = Duration::from_secs(30);

/// `config/rig.toml` plus `extra`, written into `dir`.
fn config(dir: &Path, extra: &str) -> PathBuf {
    config_axes(dir, extra, 1)
}

/// `config/rig.toml` with `run.axes` = `axes`, plus `extra`, written into `dir`.
fn config_axes(dir: &Path, extra: &str, axes: u32) -> PathBuf {
    let mut text = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    assert!(
        text.contains("\n[run]\n"),
        "config/rig.toml has a [run] table"
    );
    text = text.replacen("\n[run]\n", &format!("\n[run]\naxes = {axes}\n"), 1);
    text.push('\n');
    text.push_str(extra);
    let p = dir.join("rig.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// `ehactl controller` in lockstep on `prefix`, run from the repository root (so both ends
/// read the same `config/iceoryx2.toml`).
fn controller(dir: &Path, cfg: &Path, prefix: &str) -> Child {
    let log = std::fs::File::create(dir.join("controller.log")).unwrap();
    Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "controller",
            "--mode",
            "lockstep",
            "--prefix",
            prefix,
            "--config",
        ])
        .arg(cfg)
        .arg("--out")
        .arg(dir.join("c"))
        .current_dir(common::root())
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap()
}

fn wait_exit(c: &mut Child) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = c.try_wait().unwrap() {
            return s;
        }
        assert!(start.elapsed() < PATIENCE, "the controller did not exit");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn json(p: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

fn ehactl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(args)
        .current_dir(common::root())
        .output()
        .unwrap()
}

type Ipc = iceoryx2::service::ipc::Service;

/// The I/O side and an operator tool, in this process.
struct Peer {
    _node: iceoryx2::node::Node<Ipc>,
    sensor: iceoryx2::port::publisher::Publisher<Ipc, SensorFrame, ()>,
    command: iceoryx2::port::subscriber::Subscriber<Ipc, CommandFrame, ()>,
    telemetry: iceoryx2::port::subscriber::Subscriber<Ipc, TelemetryFrame, ()>,
    status: iceoryx2::port::subscriber::Subscriber<Ipc, StatusFrame, ()>,
    control: iceoryx2::port::publisher::Publisher<Ipc, ControlFrame, ()>,
    rig: P1Rig,
    k: u64,
    /// Every command frame read, in order.
    seen: Vec<CommandFrame>,
}

impl Peer {
    fn new(ipc: &IpcConfig) -> Self {
        let node = services::create_node(ipc, "wire-contract").unwrap();
        let cfg = common::closed_loop("rig.toml");
        let PlantConfig::P1(p) = &cfg.plant else {
            panic!("rig.toml is the P1 rig")
        };
        Self {
            sensor: services::sensor_publisher(&node, ipc).unwrap(),
            command: services::command_subscriber(&node, ipc).unwrap(),
            telemetry: services::telemetry_subscriber(&node, ipc).unwrap(),
            status: services::status_subscriber(&node, ipc).unwrap(),
            control: services::control_publisher(&node, ipc).unwrap(),
            rig: P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed),
            k: 0,
            seen: Vec::new(),
            _node: node,
        }
    }

    /// The rig's next sample, `axes` axes (the others copies of axis 0, slightly apart).
    fn frame(&mut self, axes: u32) -> SensorFrame {
        let z = self.rig.measure();
        let mut f = SensorFrame::zeroed();
        f.axis_count = axes;
        f.seq = self.k;
        f.t_sample_ns = ehactl::rt::now_ns();
        for (i, a) in f.axes[..axes as usize].iter_mut().enumerate() {
            a.y_m = z.y_m + 1e-4 * i as f64;
            a.p_l_pa = z.p_l_pa;
            a.v_e_v = z.v_e_v;
            a.status = STATUS_SIMULATED;
        }
        f
    }

    /// Read the command service once, recording a new frame.
    fn poll_command(&mut self) -> Option<CommandFrame> {
        let c = services::receive_latest(&self.command).unwrap()?;
        if self.seen.last() != Some(&c) {
            self.seen.push(c);
        }
        Some(c)
    }

    /// Publish `f` and wait for its answer, skipping frames that answer no sample; apply it.
    fn exchange(&mut self, f: &SensorFrame) -> CommandFrame {
        services::send_copy(&self.sensor, f).unwrap();
        let start = Instant::now();
        loop {
            if let Some(c) = self.poll_command()
                && c.sample_seq == f.seq
            {
                let u = if c.state() == Some(ControllerState::Running) {
                    c.axes[0].u_v
                } else {
                    0.0
                };
                self.rig.step(u);
                self.k += 1;
                return c;
            }
            assert!(start.elapsed() < PATIENCE, "no answer to sample {}", f.seq);
            let _ = services::update_connections(&self.sensor);
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    fn run(&mut self, n: u64, axes: u32) -> Vec<CommandFrame> {
        (0..n)
            .map(|_| {
                let f = self.frame(axes);
                self.exchange(&f)
            })
            .collect()
    }

    /// Wait for a status frame that satisfies `ok`.
    fn await_status(&mut self, what: &str, ok: impl Fn(&StatusFrame) -> bool) -> StatusFrame {
        let start = Instant::now();
        loop {
            if let Some(s) = services::receive_latest(&self.status).unwrap()
                && ok(&s)
            {
                return s;
            }
            self.poll_command();
            assert!(start.elapsed() < PATIENCE, "never {what}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn request(&self, request: ControlRequest, id: u64, layout_version: u32) {
        let r = ControlFrame {
            layout_version,
            request: request as u32,
            request_id: id,
            t_request_ns: ehactl::rt::now_ns(),
        };
        services::send_copy(&self.control, &r).unwrap();
    }

    /// Every telemetry frame queued.
    fn telemetry(&self) -> Vec<TelemetryFrame> {
        let mut v = Vec::new();
        let _ = services::receive_each(&self.telemetry, |t: &TelemetryFrame| v.push(*t));
        v
    }
}

fn ipc(prefix: &str) -> IpcConfig {
    IpcConfig {
        prefix: prefix.to_owned(),
        ..IpcConfig::default()
    }
}

#[test]
fn a_lockstep_controller_keeps_the_documented_contract() {
    let _s = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = common::scratch("wire-contract");
    // Two axes (`run.axes` = 2): the controller takes only frames of two axes.
    let cfg = config_axes(&dir, "[realtime]\nlockstep_timeout_s = 60\n", 2);
    let prefix = format!("ehactl-wire-{}", std::process::id());
    let mut c = controller(&dir, &cfg, &prefix);

    // Idle (no sensor frame yet), the controller still publishes its status: `ehactl status`
    // answers.
    let start = Instant::now();
    let text = loop {
        let o = ehactl(&["status", "--prefix", &prefix, "--timeout-s", "3"]);
        if o.status.success() {
            break String::from_utf8_lossy(&o.stdout).to_string();
        }
        assert!(start.elapsed() < PATIENCE, "{o:?}");
    };
    assert!(text.contains("state Armed"), "{text}");

    let mut p = Peer::new(&ipc(&prefix));
    p.await_status("armed", |s| s.state == ControllerState::Armed as u32);
    // The arming announcement is seq 0; the answer to sample 0 is seq 1.
    let first = p.run(1, 2)[0];
    assert_eq!(first.seq, 1, "{:?}", p.seen);
    assert_eq!(first.state(), Some(ControllerState::Running));
    let mut answers = vec![first];
    answers.extend(p.run(40, 2));
    // Both axes answered, the unused slots zero, no fault axis while Running.
    assert!(
        answers.iter().all(|c| c.axis_count == 2
            && c.axes[2..].iter().all(|a| a.u_v == 0.0)
            && (c.fault_code, c.fault_axis, c._reserved) == (0, NO_AXIS, 0)),
        "{answers:?}"
    );
    let st = p.await_status("two axes", |s| s.axis_count == 2);
    assert!(
        st.axes[2..].iter().all(|a| *a == StatusAxis::ZERO),
        "{st:?}"
    );
    assert_eq!(st.fault_axis, NO_AXIS);
    for w in answers.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "+1 per frame without announcements");
    }
    // One t_command_ns in each command and its telemetry frame; unused telemetry slots zero.
    let tel = p.telemetry();
    assert!(!tel.is_empty());
    for t in &tel {
        let c = answers
            .iter()
            .find(|c| c.sample_seq == t.sample_seq)
            .unwrap();
        assert_eq!(t.t_command_ns, c.t_command_ns, "sample {}", t.sample_seq);
        assert!(
            t.axes[t.axis_count as usize..]
                .iter()
                .all(|a| *a == TelemetryAxis::ZERO)
        );
    }
    for w in tel.windows(2) {
        assert_eq!(w[1].seq, w[0].seq + 1, "telemetry seq +1 per frame");
    }
    // An equal sample time is accepted.
    let mut f = p.frame(2);
    f.t_sample_ns = answers.last().unwrap().t_sample_ns;
    let last = p.exchange(&f);
    assert_eq!(last.state(), Some(ControllerState::Running));

    // An operator stop while idle: acted on, the status shows it at once; the announcement
    // goes out with the next frame, before its answer (seq + 2).
    p.request(ControlRequest::Stop, 11, LAYOUT_VERSION);
    let st = p.await_status("operator stop", |s| {
        s.state == ControllerState::SafeHold as u32
            && s.fault_code == FaultCode::OperatorStop as u32
    });
    assert_eq!(
        st.fault_axis, NO_AXIS,
        "an operator stop concerns the whole rig"
    );
    let held = p.run(1, 2)[0];
    assert_eq!(held.state(), Some(ControllerState::SafeHold));
    assert_eq!(
        (held.fault_code, held.fault_axis),
        (FaultCode::OperatorStop as u32, NO_AXIS)
    );
    assert_eq!(
        held.seq,
        last.seq + 2,
        "the stop's announcement took one seq"
    );
    // A re-arm of another layout version is dropped; the valid one acts once.
    p.request(ControlRequest::Rearm, 12, LAYOUT_VERSION + 1);
    p.request(ControlRequest::Rearm, 13, LAYOUT_VERSION);
    p.await_status("re-armed", |s| s.state == ControllerState::Armed as u32);
    let rearmed = p.run(1, 2)[0];
    assert_eq!(rearmed.state(), Some(ControllerState::Running));
    assert_eq!(
        rearmed.seq,
        held.seq + 2,
        "the re-arm's announcement took one seq"
    );
    let tail = p.run(5, 2);

    // Stop the controller: its last frame is Stopped, answers no sample, and has its own seq.
    let _ = Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status();
    let start = Instant::now();
    let stopped = loop {
        if let Some(x) = p.poll_command()
            && x.state() == Some(ControllerState::Stopped)
        {
            break x;
        }
        assert!(start.elapsed() < PATIENCE, "no Stopped frame");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert_eq!(stopped.sample_seq, NO_SAMPLE);
    assert_eq!(stopped.seq, tail.last().unwrap().seq + 1);
    assert!(wait_exit(&mut c).success());
    let s = json(&dir.join("c/controller_summary.json"));
    assert_eq!(s["ended"], "stopped", "{s}");
    assert_eq!(s["commands_sent"], stopped.seq + 1, "{s}");
    assert_eq!(s["request_counts"]["acted"], 2, "{s}");
    assert_eq!(s["request_counts"]["wrong_version"], 1, "{s}");
    assert_eq!(s["rejections"]["time_backwards"], 0, "{s}");
}

#[test]
fn a_lockstep_controller_without_frames_ends_in_sensor_stale_and_writes_its_outputs() {
    let _s = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = common::scratch("wire-contract-timeout");
    let cfg = config(&dir, "[realtime]\nlockstep_timeout_s = 0.5\n");
    let prefix = format!("ehactl-wire-timeout-{}", std::process::id());
    let mut c = controller(&dir, &cfg, &prefix);
    let status = wait_exit(&mut c);
    let log = std::fs::read_to_string(dir.join("controller.log")).unwrap();
    assert_eq!(
        status.code(),
        Some(i32::from(
            ehactl::process::controller::EXIT_LOCKSTEP_TIMEOUT
        )),
        "{log}"
    );
    let s = json(&dir.join("c/controller_summary.json"));
    assert_eq!(s["ended"], "lockstep_timeout", "{s}");
    assert_eq!(s["state"], "safe_hold", "{s}");
    assert_eq!(s["fault"], "sensor_stale", "{s}");
    let t = s["transitions"].as_array().unwrap();
    let to: Vec<&str> = t.iter().map(|x| x["to"].as_str().unwrap()).collect();
    assert_eq!(to, ["armed", "safe_hold", "stopped"], "{s}");
    // Announced: Armed, SafeHold, then Stopped.
    assert_eq!(s["commands_sent"], 3, "{s}");
}

/// The parameter service's contract (the module docs of `ehactl::wire`, "Live parameters"):
/// a `set` is answered `Accepted` with version 1 and the `seq` of the first sensor frame
/// computed with it; telemetry frames before that frame carry `param_version` 0, from it on 1;
/// the status frame shows version 1 and one change; the change log has one record of it; a
/// request of another layout version is refused `malformed` and changes nothing.
#[test]
fn a_live_parameter_change_is_answered_with_its_first_sample_and_marked_in_every_frame() {
    use ehactl::ipc::param;
    use ehactl::process::param_client;
    use ehactl::wire::{ParamOp, ParamRefusal, ParamReply, ParamRequest, ParamSource};

    let _s = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = common::scratch("wire-contract-params");
    let cfg = config(&dir, "[realtime]\nlockstep_timeout_s = 60\n");
    let prefix = format!("ehactl-wire-params-{}", std::process::id());
    let mut c = controller(&dir, &cfg, &prefix);
    let ipc = ipc(&prefix);
    let mut p = Peer::new(&ipc);
    p.await_status("armed", |s| s.state == ControllerState::Armed as u32);
    let log_node = services::create_node(&ipc, "wire-contract-log").unwrap();
    let log = services::param_log_subscriber(&log_node, &ipc).unwrap();
    p.run(20, 1);

    // The controller answers only once a frame was computed with the change: keep the
    // lockstep loop fed while the request is out.
    let ipc2 = ipc.clone();
    let asker = std::thread::spawn(move || {
        param_client::call(&ipc2, ParamOp::Set, "controller.k_per_s=15", PATIENCE)
    });
    while !asker.is_finished() {
        p.run(1, 1);
    }
    let ans = asker.join().unwrap().unwrap();
    assert_eq!(ans.kind, ParamReply::Accepted, "{ans:?}");
    assert_eq!(ans.version, 1, "{ans:?}");
    let first = ans.first_seq;
    assert!(
        first >= 20 && first < p.k,
        "first_seq {first} of {} frames",
        p.k
    );
    assert!(ans.t_first_ns >= ans.t_request_ns, "{ans:?}");
    p.run(5, 1);

    let tel = p.telemetry();
    assert!(
        tel.iter().any(|t| t.sample_seq >= first),
        "no telemetry after the change"
    );
    for t in &tel {
        let want = u32::from(t.sample_seq >= first);
        assert_eq!(
            t.param_version, want,
            "telemetry of sample {}",
            t.sample_seq
        );
        assert_eq!(
            t.param_changes, want,
            "telemetry of sample {}",
            t.sample_seq
        );
    }
    let s = p.await_status("version 1", |s| s.param_version == 1);
    assert_eq!(s.param_changes, 1);

    let mut records = Vec::new();
    let start = Instant::now();
    while records.is_empty() {
        let _ = services::receive_each(&log, |r: &ehactl::wire::ParamLog| records.push(*r));
        assert!(start.elapsed() < PATIENCE, "no change record");
        std::thread::sleep(Duration::from_millis(5));
    }
    let r = &records[0];
    assert_eq!(records.len(), 1);
    assert_eq!(
        (r.layout_version, r.source, r.version, r.first_seq),
        (LAYOUT_VERSION, ParamSource::Request as u32, 1, first)
    );
    let text: Value = serde_json::from_str(r.text().unwrap()).unwrap();
    assert_eq!(text["changes"][0]["key"], "controller.k_per_s", "{text}");
    assert_eq!(text["changes"][0]["new"], "15", "{text}");

    // Another layout version: refused as malformed, the version in force unchanged.
    let node = services::create_node(&ipc, "wire-contract-param").unwrap();
    let client = param::param_client(&node, &ipc).unwrap();
    let mut req = ParamRequest::new(ParamOp::Set, 77, 0, "test", "controller.k_per_s=20");
    req.layout_version = LAYOUT_VERSION + 1;
    let rs = param::call(&client, &req, PATIENCE).unwrap();
    let last = rs.last().unwrap();
    assert_eq!(
        (last.kind, last.refusal, last.version, last.request_id),
        (
            ParamReply::Refused as u32,
            ParamRefusal::Malformed as u32,
            1,
            77
        )
    );

    let _ = Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status();
    assert!(wait_exit(&mut c).success());
}
