//! The UDP link under attack: a separate sender forging the driver's source address (a raw
//! socket, `tests/forge/spoof_udp.py`) in the middle of a timer-mode run controller ⇄ bridge ⇄
//! fake driver; the keyed MAC and its key-file rules; the fake driver's clock when nobody
//! answers; lone lockstep peers. Real processes, real UDP; behaviour only, no timing asserted.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::bridge::mac::MacKey;
use ehactl::bridge::udp_wire::SensorDatagram;
use ehactl::ipc::services::{self, IpcConfig};
use ehactl::ipc::wire::STATUS_END_OF_RUN;
use ehactl::orchestrate::udp_chain::{BRIDGE_READY, DRIVER_READY, wait_ready};
use zerocopy::little_endian::{F64, U16, U32, U64};

/// The process tests share two cores: one at a time.
static PROCESSES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    PROCESSES.lock().unwrap_or_else(|e| e.into_inner())
}

/// Kills its child on drop, so a failing test leaves nothing running.
struct Guard(Option<Child>, PathBuf);

impl Guard {
    fn start(args: &[&str], cwd: &Path, log: &str) -> Self {
        let log = cwd.join(log);
        let f = std::fs::File::create(&log).unwrap();
        let c = Command::new(env!("CARGO_BIN_EXE_ehactl"))
            .args(args)
            .current_dir(cwd)
            .stdin(Stdio::null())
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .expect("ehactl starts");
        Self(Some(c), log)
    }
    fn ready(&mut self, line: &str) {
        wait_ready(
            self.0.as_mut().unwrap(),
            "child",
            &self.1,
            line,
            Duration::from_secs(30),
        )
        .unwrap();
    }
    /// Wait for the child to end by itself (panics after a minute); its status and log.
    fn wait(&mut self) -> (std::process::ExitStatus, String) {
        let start = Instant::now();
        loop {
            if let Some(st) = self.0.as_mut().unwrap().try_wait().unwrap() {
                self.0 = None;
                return (st, std::fs::read_to_string(&self.1).unwrap_or_default());
            }
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "did not end; log:\n{}",
                std::fs::read_to_string(&self.1).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn loopback(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// `config/bridge.toml` with `bind` and `driver` replaced, `extra` added to `[bridge]`, and
/// a `[realtime]` lockstep timeout of 1 s; written into `dir`.
fn config(dir: &Path, bind: SocketAddr, driver: SocketAddr, extra: &str) -> PathBuf {
    let p = common::bridge_config(dir, bind, driver, extra);
    let mut text = std::fs::read_to_string(&p).unwrap();
    text += "\n[realtime]\nlockstep_timeout_s = 1.0\n";
    std::fs::write(&p, text).unwrap();
    p
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// A plausible sensor datagram numbered `seq`, sealed (CRC right).
fn forged(seq: u64, status: u32) -> Vec<u8> {
    let mut d = SensorDatagram::new();
    d.axis_count = U16::new(1);
    d.seq = U64::new(seq);
    d.t_sample_ns = U64::new(1);
    d.t_send_ns = U64::new(1);
    d.axes[0].y_m = F64::new(0.0);
    d.axes[0].p_l_pa = F64::new(0.0);
    d.axes[0].status = U32::new(status);
    d.seal().to_vec()
}

/// Send `datagrams` to `to` with the forged source address `from` (a separate process with
/// a raw socket). `false` if raw sockets are refused here.
fn spoof(from: SocketAddr, to: SocketAddr, datagrams: &[Vec<u8>]) -> bool {
    let script = common::root().join("tests/forge/spoof_udp.py");
    let mut c = Command::new("python3");
    c.arg(script)
        .arg(from.port().to_string())
        .arg(to.port().to_string());
    for d in datagrams {
        c.arg(hex(d));
    }
    let o = c.output().expect("python3 runs");
    match o.status.code() {
        Some(0) => true,
        Some(77) => false,
        _ => panic!("spoof_udp.py: {o:?}"),
    }
}

/// The highest sensor `seq` the bridge has published so far, once it has published `at_least`.
fn published_seq(frames: &dyn Fn() -> Option<u64>, at_least: u64) -> u64 {
    let start = Instant::now();
    let mut best = 0;
    loop {
        while let Some(s) = frames() {
            best = best.max(s);
        }
        if best >= at_least {
            return best;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no frame {at_least}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Controller, bridge and fake driver in timer mode on `dir`'s config, ports and prefix of
/// their own; `forge(frames, bridge, driver)` runs once the loop is closed. Returns the three
/// summaries after all have ended by themselves.
fn timer_chain(
    name: &str,
    extra: &str,
    forge: impl FnOnce(&dyn Fn() -> Option<u64>, SocketAddr, SocketAddr),
) -> (serde_json::Value, serde_json::Value, serde_json::Value) {
    let dir = common::scratch(name);
    let (pb, pd) = (loopback(free_port()), loopback(free_port()));
    if extra.contains("mac_key_file") {
        write_key(&dir.join("key.hex"), 0o600);
    }
    let cfg = config(&dir, pb, pd, extra);
    let cfg = cfg.to_str().unwrap();
    let pre = format!("ehactl-forged-{name}-{}", std::process::id());
    let mut controller = Guard::start(
        &[
            "controller",
            "--config",
            cfg,
            "--mode",
            "timer",
            "--prefix",
            &pre,
            "--out",
            "c",
        ],
        &dir,
        "controller.log",
    );
    let mut bridge = Guard::start(
        &[
            "bridge", "--config", cfg, "--mode", "timer", "--prefix", &pre, "--out", "b",
        ],
        &dir,
        "bridge.log",
    );
    bridge.ready(BRIDGE_READY);
    let mut driver = Guard::start(
        &[
            "fake-driver",
            "--config",
            cfg,
            "--mode",
            "timer",
            "--duration",
            "2s",
            "--out",
            "d",
        ],
        &dir,
        "driver.log",
    );
    driver.ready(DRIVER_READY);
    let ipc = IpcConfig {
        prefix: pre,
        ..IpcConfig::default()
    };
    let node = services::create_node(&ipc, "test-forger").unwrap();
    let sub = services::sensor_subscriber(&node, &ipc).unwrap();
    let frames = || services::receive_latest(&sub).unwrap().map(|f| f.seq);
    forge(&frames, pb, pd);
    for (g, what) in [(&mut driver, "driver"), (&mut bridge, "bridge")] {
        let (st, log) = g.wait();
        assert!(st.success(), "{what}: {st}\n{log}");
    }
    let (st, log) = controller.wait();
    assert!(st.success(), "controller: {st}\n{log}");
    (
        json(&dir.join("c/controller_summary.json")),
        json(&dir.join("b/bridge_summary.json")),
        json(&dir.join("d/driver_summary.json")),
    )
}

/// The run went on to its end as if nothing had been sent: every sample forwarded and
/// answered, the controller Running to the end and ended by the genuine last sample.
fn assert_unharmed(c: &serde_json::Value, b: &serde_json::Value, d: &serde_json::Value) {
    let n = 2001; // 2 s at 1 kHz, samples 0..=2000
    assert_eq!(d["samples"], n, "{d}");
    assert_eq!(d["ended"], "completed", "{d}");
    assert_eq!(b["forwarded"], n, "{b}");
    assert_eq!(b["commands_sent"], n, "{b}");
    assert_eq!(b["last_seq"], n - 1, "{b}");
    assert_eq!(
        b["ended"], "end_of_run",
        "ended by the genuine last sample: {b}"
    );
    assert_eq!(b["driver_sessions"], 1, "{b}");
    assert_eq!(c["ended"], "end_of_run", "{c}");
    assert_eq!(c["state"], "running", "{c}");
    assert_eq!(c["supervisor"]["safe_holds"], 0, "never SafeHold: {c}");
    assert_eq!(c["counters"]["rejected_frames"], 0, "{c}");
}

fn write_key(path: &Path, mode: u32) {
    std::fs::write(path, format!("{}\n", "5a".repeat(32))).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

// ------------------------------------------------------------------------------------------

/// Forged with the driver's source address and a right CRC, mid-run: `seq` = 2^63, `seq` =
/// last + 10^6 (both beyond `bridge.seq_window`) and a datagram ahead of the driver, within
/// the window, flagged end of run. Each is counted in its class and none is forwarded; the run ends at its duration.
#[test]
fn forged_seq_jumps_and_an_end_of_run_flag_do_not_disturb_a_timer_run() {
    let _s = serial();
    let mut spoofed = true;
    // A wide window, so the flagged datagram is still ahead of the driver when the forger's
    // process gets to send it; both jumps are far beyond it.
    let (c, b, d) = timer_chain("seq", "seq_window = 5000\n", |frames, bridge, driver| {
        let last = published_seq(frames, 300);
        spoofed = spoof(
            driver,
            bridge,
            &[
                forged(1 << 63, 0),
                forged(last + 1_000_000, 0),
                forged(last + 1500, STATUS_END_OF_RUN),
            ],
        );
        // More closed-loop samples after the forgery.
        published_seq(frames, last + 300);
    });
    if !spoofed {
        eprintln!("SKIPPED: raw sockets (IP_HDRINCL) are refused here; run as root");
        return;
    }
    let m = &b["malformed"];
    assert_eq!(m["seq_jump"], 2, "{b}");
    assert_eq!(m["unconfirmed_end_of_run"], 1, "{b}");
    assert_eq!(b["datagrams_received"], 2001 + 3, "{b}");
    assert_unharmed(&c, &b, &d);
}

/// With `bridge.mac_key_file` on both sides the run works as without; forged datagrams
/// without a tag or with a wrong one are dropped as `unauthenticated`, the loop unaffected.
#[test]
fn with_the_mac_a_forged_datagram_without_the_right_tag_is_unauthenticated() {
    let _s = serial();
    let mut spoofed = true;
    let (c, b, d) = timer_chain(
        "mac",
        "mac_key_file = \"key.hex\"\n",
        |frames, bridge, driver| {
            let last = published_seq(frames, 300);
            let untagged = forged(last + 2, 0);
            let mut wrong = forged(last + 2, 0);
            wrong.extend_from_slice(&MacKey::from_bytes(&[0x33; 32]).tag(&untagged));
            spoofed = spoof(driver, bridge, &[untagged, wrong]);
            published_seq(frames, last + 300);
        },
    );
    if !spoofed {
        eprintln!("SKIPPED: raw sockets (IP_HDRINCL) are refused here; run as root");
        return;
    }
    assert_eq!(b["mac"], true, "{b}");
    assert_eq!(d["mac"], true, "{d}");
    assert_eq!(b["malformed"]["unauthenticated"], 2, "{b}");
    assert_eq!(d["malformed"]["unauthenticated"], 0, "{d}");
    assert_unharmed(&c, &b, &d);
}

/// A key file readable by others, or owned by another user, is refused at start: exit 78,
/// naming the key and the file and what is wrong.
#[test]
fn a_key_file_open_to_others_or_owned_by_another_user_is_refused() {
    let dir = common::scratch("forged-keyfile");
    let key = dir.join("key.hex");
    let cfg = config(
        &dir,
        loopback(free_port()),
        loopback(free_port()),
        "mac_key_file = \"key.hex\"\n",
    );
    let cfg = cfg.to_str().unwrap();
    let run = |what: &str| {
        let o = common::ehactl(
            &[what, "--config", cfg, "--mode", "timer", "--out", "o"],
            &dir,
        );
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    write_key(&key, 0o644);
    for what in ["bridge", "fake-driver"] {
        let (code, err) = run(what);
        assert_eq!(code, Some(78), "{what}: {err}");
        assert!(err.contains("mac_key_file"), "{err}");
        assert!(err.contains(&key.display().to_string()), "{err}");
        assert!(err.contains("0644") && err.contains("044"), "{err}");
    }
    write_key(&key, 0o600);
    let chown = Command::new("chown").arg("65534").arg(&key).status();
    if !chown.is_ok_and(|s| s.success()) {
        eprintln!("SKIPPED (owner case): cannot chown here; run as root");
        return;
    }
    for what in ["bridge", "fake-driver"] {
        let (code, err) = run(what);
        assert_eq!(code, Some(78), "{what}: {err}");
        assert!(err.contains("owned by uid 65534"), "{err}");
        assert!(err.contains(&key.display().to_string()), "{err}");
    }
}

/// A fake driver with nobody answering keeps its periods on the clock: every sample sent,
/// every one late, and (nearly) no period missed its deadline. A wait on the socket's receive
/// timeout, rounded up to the kernel's tick, missed nearly all of them.
#[test]
fn an_unanswered_fake_driver_keeps_its_periods_on_the_clock() {
    let _s = serial();
    let dir = common::scratch("forged-clock");
    let cfg = config(&dir, loopback(free_port()), loopback(free_port()), "");
    let o = common::ehactl(
        &[
            "fake-driver",
            "--config",
            cfg.to_str().unwrap(),
            "--mode",
            "timer",
            "--duration",
            "1s",
            "--out",
            "d",
        ],
        &dir,
    );
    common::ok(&o);
    let d = json(&dir.join("d/driver_summary.json"));
    assert_eq!(d["samples"], 1001, "{d}");
    assert_eq!(d["late_commands"], 1001, "{d}");
    let missed = d["missed_deadlines"].as_u64().unwrap();
    assert!(missed < 100, "most periods on time: {d}");
}

/// Lone lockstep peers: a fake driver with no bridge, and a bridge with a driver (this test)
/// but no controller, each give up after `realtime.lockstep_timeout_s`: exit 4, the reason on
/// stderr, the outputs written with why they stopped.
#[test]
fn lone_lockstep_peers_exit_4_with_their_outputs_written() {
    let _s = serial();
    let dir = common::scratch("forged-lone");
    let driver_sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let (pb, pd) = (loopback(free_port()), driver_sock.local_addr().unwrap());
    let cfg = config(&dir, pb, pd, "");
    let cfg = cfg.to_str().unwrap();

    // The bridge: one sample from the "driver", no controller to answer it.
    let pre = format!("ehactl-forged-lone-{}", std::process::id());
    let mut bridge = Guard::start(
        &[
            "bridge", "--config", cfg, "--mode", "lockstep", "--prefix", &pre, "--out", "b",
        ],
        &dir,
        "bridge.log",
    );
    bridge.ready(BRIDGE_READY);
    driver_sock.send_to(&forged(0, 0), pb).unwrap();
    let (st, log) = bridge.wait();
    assert_eq!(st.code(), Some(4), "{log}");
    assert!(
        log.contains("lockstep") && log.contains("sample 0"),
        "{log}"
    );
    let b = json(&dir.join("b/bridge_summary.json"));
    assert_eq!(b["ended"], "no_command", "{b}");
    assert_eq!(b["forwarded"], 1, "{b}");
    assert!(dir.join("b/turnaround.hgrm").exists());
    drop(driver_sock);

    // The fake driver: nobody at the bridge's address.
    let o = common::ehactl(
        &[
            "fake-driver",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1s",
            "--out",
            "d",
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(
        err.contains("lockstep") && err.contains("sample 0"),
        "{err}"
    );
    let d = json(&dir.join("d/driver_summary.json"));
    assert_eq!(d["ended"], "no_command", "{d}");
    assert_eq!(d["samples"], 1, "{d}");
    assert!(dir.join("d/plant_trace.csv").exists());
}
