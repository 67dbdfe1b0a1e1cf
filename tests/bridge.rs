//! The UDP bridge : the chain controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄
//! fake driver as real processes, malformed datagrams by class, the decoder under a million
//! random and mutated datagrams, SIGKILL on either side of the UDP hop, and the chain across
//! two network namespaces. No timing is asserted.
//!
//! Every test that starts processes uses its own iceoryx2 prefix and its own free UDP ports,
//! so runs in parallel (and other test binaries) never meet.

mod common;

use common::netns::{NetnsPair, netns_unavailable};
use common::{ehactl, ok};

use std::cell::Cell;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::bridge::udp_wire::{
    self, COMMAND_LEN, CommandDatagram, FLAG_HELD, FLAG_SAFE_COMMAND, Malformed, RECV_BUF_LEN,
    SENSOR_LEN, SensorDatagram,
};
use ehactl::ipc::services::{self, IpcConfig};
use ehactl::ipc::wire::{ControllerState, MAX_AXES, STATUS_END_OF_RUN};
use ehactl::orchestrate::udp_chain::{BRIDGE_READY, DRIVER_READY, wait_ready};
use zerocopy::little_endian::{F64, U16, U32, U64};

// ------------------------------------------------------------------------------------------
// Helpers
// ------------------------------------------------------------------------------------------

/// Allocations made by this thread while counting (thread-local, so parallel tests that
/// start processes do not disturb the figure).
struct ThreadCounting;
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn note_allocation() {
    let _ = COUNTING.try_with(|c| {
        if c.get() {
            let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; only counts, in
// const-initialised thread-locals that never allocate themselves.
unsafe impl std::alloc::GlobalAlloc for ThreadCounting {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: std::alloc::Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        // SAFETY: same contract as the caller's.
        unsafe { std::alloc::System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: ThreadCounting = ThreadCounting;

/// Allocations `f` makes on this thread.
fn allocations_of(f: impl FnOnce()) -> u64 {
    ALLOCATIONS.with(|a| a.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(|a| a.get())
}

/// The process tests share two cores; one chain at a time keeps them from starving each other.
static PROCESSES: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    PROCESSES.lock().unwrap_or_else(|e| e.into_inner())
}

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_ehactl")
}

/// Start `ehactl args…` in `cwd`, its output into `log`.
fn start(args: &[&str], cwd: &Path, log: &Path) -> Child {
    let f = std::fs::File::create(log).unwrap();
    Command::new(exe())
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(f.try_clone().unwrap())
        .stderr(f)
        .spawn()
        .expect("ehactl starts")
}

/// Kills a child on drop (a failing test leaves nothing running).
struct Guard(Option<Child>, &'static str);

impl Guard {
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().unwrap()
    }
    /// Wait for the child to end by itself; panics after `timeout`.
    fn wait(&mut self, timeout: Duration, log: &Path) -> std::process::ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(st) = self.child().try_wait().unwrap() {
                self.0 = None;
                return st;
            }
            assert!(
                start.elapsed() < timeout,
                "{} did not end; log:\n{}",
                self.1,
                std::fs::read_to_string(log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    /// SIGKILL now.
    fn kill(&mut self) {
        if let Some(mut c) = self.0.take() {
            c.kill().unwrap();
            c.wait().unwrap();
        }
    }
    /// SIGTERM, then wait for a clean exit.
    fn terminate(&mut self, log: &Path) -> std::process::ExitStatus {
        let pid = self.child().id().to_string();
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill runs");
        self.wait(Duration::from_secs(20), log)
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

/// Two distinct free UDP ports on loopback.
fn free_ports() -> (u16, u16) {
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").unwrap();
    (
        a.local_addr().unwrap().port(),
        b.local_addr().unwrap().port(),
    )
}

fn loopback(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

fn prefix(name: &str) -> String {
    format!("ehactl-bridge-{name}-{}", std::process::id())
}

/// Deterministic xorshift64*.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn fill(&mut self, b: &mut [u8]) {
        for chunk in b.chunks_mut(8) {
            let x = self.next().to_le_bytes();
            chunk.copy_from_slice(&x[..chunk.len()]);
        }
    }
}

fn sensor(seq: u64, y_m: f64, status: u32) -> SensorDatagram {
    let mut d = SensorDatagram::new();
    d.axis_count = U16::new(1);
    d.seq = U64::new(seq);
    d.t_sample_ns = U64::new(1_000 + seq);
    d.t_send_ns = U64::new(2_000 + seq);
    d.axes[0].y_m = F64::new(y_m);
    d.axes[0].p_l_pa = F64::new(1e5);
    d.axes[0].v_e_v = F64::new(0.5);
    d.axes[0].status = U32::new(status);
    d
}

/// A sensor datagram of layout version 1 (4 axis slots, 164 bytes, CRC at 160), one axis in
/// use, as a driver built for that layout sends it.
fn version_1_sensor(seq: u64, y_m: f64) -> Vec<u8> {
    let mut b = vec![0u8; 164];
    b[..4].copy_from_slice(b"EHAS");
    b[4..6].copy_from_slice(&1u16.to_le_bytes());
    b[6..8].copy_from_slice(&1u16.to_le_bytes());
    b[8..16].copy_from_slice(&seq.to_le_bytes());
    b[32..40].copy_from_slice(&y_m.to_le_bytes());
    let crc = udp_wire::crc32(&b[..160]);
    b[160..].copy_from_slice(&crc.to_le_bytes());
    b
}

// ------------------------------------------------------------------------------------------
// The chain end to end
// ------------------------------------------------------------------------------------------

/// Controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver in lockstep gives byte for byte the trace
/// of the in-process simulation (which `tests/realtime.rs` shows equal to the iceoryx2-only
/// `ehactl demo --mode lockstep`) on the same config and seed.
#[test]
fn a_lockstep_run_through_the_udp_bridge_reproduces_the_simulated_plant_bit_for_bit() {
    let _s = serial();
    let dir = common::scratch("bridge-lockstep");
    let (pb, pd) = free_ports();
    let cfg = common::bridge_config(&dir, loopback(pb), loopback(pd), "");
    let cfg = cfg.to_str().unwrap();
    let o = ehactl(
        &[
            "udp-demo",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "3s",
            "--out",
            "U",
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
            "3s",
            "--out",
            "S",
        ],
        &dir,
    );
    ok(&o);
    let a = std::fs::read(dir.join("U/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("S/trace.csv")).unwrap();
    assert_eq!(
        a.iter().filter(|&&c| c == b'\n').count(),
        3002,
        "header + 3001 samples"
    );
    assert!(a == b, "the UDP chain's trace differs from the simulation");
    let s = json(&dir.join("U/summary.json"));
    assert_eq!(s["bridge"]["forwarded"], 3001, "{s}");
    assert_eq!(s["bridge"]["fresh_commands"], 3001);
    assert_eq!(s["bridge"]["ended"], "end_of_run");
    assert_eq!(s["driver"]["late_commands"], 0);
    assert_eq!(s["driver"]["round_trip"]["count"], 3001);
    for who in ["bridge", "driver"] {
        let m = s[who]["malformed"].as_object().unwrap();
        assert!(m.values().all(|v| v == 0), "{who}: {m:?}");
    }
    assert_eq!(s["controller"]["counters"]["rejected_frames"], 0);
    assert_eq!(s["controller"]["counters"]["lost_frames"], 0);
}

/// Six axes through the bridge in lockstep: the fake driver simulates six rigs (seed
/// `run.seed` + axis, as the plant), the bridge forwards all six both ways, the controller
/// takes every frame, and the trace is the in-process simulation's of the same six axes.
#[test]
fn six_axes_make_the_round_trip_through_the_bridge() {
    let _s = serial();
    let dir = common::scratch("bridge-six-axes");
    let (pb, pd) = free_ports();
    let cfg = common::bridge_config(&dir, loopback(pb), loopback(pd), "");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(
        text.contains("\n[run]\n"),
        "config/bridge.toml has a [run] table"
    );
    std::fs::write(&cfg, text.replacen("\n[run]\n", "\n[run]\naxes = 6\n", 1)).unwrap();
    let cfg = cfg.to_str().unwrap();
    let o = ehactl(
        &[
            "udp-demo",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1s",
            "--out",
            "U",
        ],
        &dir,
    );
    ok(&o);
    let s = json(&dir.join("U/summary.json"));
    assert_eq!(s["bridge"]["forwarded"], 1001, "{s}");
    assert_eq!(s["bridge"]["commands_sent"], 1001, "{s}");
    // Every answer fresh, but the last one may be overtaken in the one-frame command buffer
    // by the controller's Stopped frame (it ends on the end-of-run sample), which the bridge
    // takes as the answer, as the plant does: then that one is held.
    let fresh = s["bridge"]["fresh_commands"].as_u64().unwrap();
    assert!(fresh == 1001 || fresh == 1000, "{s}");
    assert_eq!(s["bridge"]["ended"], "end_of_run");
    assert_eq!(s["driver"]["late_commands"], 0);
    for who in ["bridge", "driver"] {
        let m = s[who]["malformed"].as_object().unwrap();
        assert!(m.values().all(|v| v == 0), "{who}: {m:?}");
    }
    assert_eq!(s["controller"]["counters"]["rejected_frames"], 0, "{s}");
    assert_eq!(s["controller"]["counters"]["lost_frames"], 0);
    let o = ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            cfg,
            "--duration",
            "1s",
            "--out",
            "S",
        ],
        &dir,
    );
    ok(&o);
    // The controller's trace holds axis 0 (the other axes are in its recording); the
    // simulation's holds every axis, axis 0 first: axis 0 is the same bit for bit.
    let a = std::fs::read_to_string(dir.join("U/trace.csv")).unwrap();
    let b = std::fs::read_to_string(dir.join("S/trace.csv")).unwrap();
    assert_eq!(a.lines().count(), 1002, "header + 1001 samples");
    assert_eq!(b.lines().count(), 1002);
    assert!(
        b.lines().next().unwrap().contains("axis5_y_m"),
        "six axes simulated"
    );
    for (i, (u, s)) in a.lines().zip(b.lines()).enumerate() {
        let n = u.split(',').count();
        let s0: Vec<&str> = s.split(',').take(n).collect();
        assert_eq!(
            u,
            s0.join(","),
            "line {i}: axis 0 differs from the simulation"
        );
    }
}

// ------------------------------------------------------------------------------------------
// Malformed datagrams
// ------------------------------------------------------------------------------------------

/// Every class of bad datagram is counted in its own counter and none reaches iceoryx2 or
/// gets an answer; the good ones are forwarded exactly. No controller runs, so the bridge's
/// watchdog answers with the held, then the latched safe command, as the plant's does.
#[test]
fn malformed_datagrams_are_counted_by_class_and_never_forwarded() {
    let _s = serial();
    let dir = common::scratch("bridge-malformed");
    let driver = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    driver
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let bport = UdpSocket::bind("127.0.0.1:0").unwrap();
    let baddr = bport.local_addr().unwrap();
    drop(bport);
    let cfg = common::bridge_config(&dir, baddr, driver.local_addr().unwrap(), "");
    let pre = prefix("malformed");
    let log = dir.join("bridge.log");
    let mut bridge = Guard(
        Some(start(
            &[
                "bridge",
                "--config",
                cfg.to_str().unwrap(),
                "--mode",
                "timer",
                "--prefix",
                &pre,
                "--out",
                "b",
            ],
            &dir,
            &log,
        )),
        "bridge",
    );
    wait_ready(
        bridge.child(),
        "bridge",
        &log,
        BRIDGE_READY,
        Duration::from_secs(30),
    )
    .unwrap();
    let ipc = IpcConfig {
        prefix: pre.clone(),
        ..IpcConfig::default()
    };
    let node = services::create_node(&ipc, "test-malformed").unwrap();
    let frames = services::sensor_subscriber(&node, &ipc).unwrap();

    let mut answer_buf = [0u8; RECV_BUF_LEN];
    let mut answer = |expect_seq: u64| -> CommandDatagram {
        let (len, from) = driver.recv_from(&mut answer_buf).unwrap();
        assert_eq!(from, baddr);
        let c = *udp_wire::decode_command(&answer_buf[..len]).unwrap();
        assert_eq!(c.sample_seq.get(), expect_seq);
        c
    };
    let frame_seen = |expect_seq: u64, y_m: f64| {
        let start = Instant::now();
        loop {
            if let Some(f) = services::receive_latest(&frames).unwrap() {
                assert_eq!((f.seq, f.axes[0].y_m), (expect_seq, y_m));
                return;
            }
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "no frame {expect_seq}"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };

    // A good sample 0: forwarded and answered (held: no controller).
    driver.send_to(sensor(0, 0.010, 0).seal(), baddr).unwrap();
    let c0 = answer(0);
    assert_eq!(c0.flags.get(), FLAG_HELD);
    frame_seen(0, 0.010);

    // One or more of every class. Each carries y = 0.666 so a forwarded one would show.
    let good = *sensor(1, 0.666, 0).seal();
    let send = |b: &[u8]| {
        driver.send_to(b, baddr).unwrap();
    };
    send(&good[..7]); // short: not even a header
    send(&good[..SENSOR_LEN - 1]); // short: a header, but one byte missing
    let mut long = [0u8; SENSOR_LEN + 1];
    long[..SENSOR_LEN].copy_from_slice(&good);
    send(&long); // long
    send(&[0u8; 1000]); // bad magic (and long, but magic is checked first)
    let mut cmd = CommandDatagram::new();
    cmd.axis_count = U16::new(1);
    send(cmd.seal()); // bad magic: a command datagram sent to the bridge
    send(&version_1_sensor(1, 0.666)); // bad version: a driver of datagram layout 1
    let mut v3 = sensor(1, 0.666, 0);
    v3.version = U16::new(3);
    send(v3.seal()); // bad version (its CRC is right)
    let mut flipped = good;
    flipped[40] ^= 0x01;
    send(&flipped); // bad CRC
    let mut axes0 = sensor(1, 0.666, 0);
    axes0.axis_count = U16::new(0);
    send(axes0.seal()); // bad axis count
    let mut axes17 = sensor(1, 0.666, 0);
    axes17.axis_count = U16::new(17);
    send(axes17.seal()); // bad axis count
    stranger.send_to(&good, baddr).unwrap(); // wrong peer
    send(sensor(0, 0.666, 0).seal()); // stale: sample 0 again

    // A good sample 1 after all of them (UDP on loopback keeps the order of one socket).
    driver.send_to(sensor(1, 0.011, 0).seal(), baddr).unwrap();
    assert_eq!(answer(1).flags.get(), FLAG_HELD);
    frame_seen(1, 0.011);
    send(sensor(1, 0.666, 0).seal()); // stale: duplicate
    send(sensor(0, 0.666, 0).seal()); // stale: going back
    // The last sample, flagged end of run: the bridge answers it and ends. Third sample in
    // a row without a controller: the watchdog has latched.
    driver
        .send_to(sensor(2, 0.012, STATUS_END_OF_RUN).seal(), baddr)
        .unwrap();
    let c2 = answer(2);
    assert_eq!(c2.flags.get(), FLAG_SAFE_COMMAND | FLAG_HELD);
    assert_eq!(c2.u_v[0].get(), 0.0, "the safe command");
    frame_seen(2, 0.012);
    assert!(bridge.wait(Duration::from_secs(20), &log).success());
    driver
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    assert!(
        driver.recv_from(&mut answer_buf).is_err(),
        "exactly one answer per good sample"
    );

    let s = json(&dir.join("b/bridge_summary.json"));
    let m = &s["malformed"];
    for (class, n) in [
        ("short", 2),
        ("long", 1),
        ("bad_magic", 2),
        ("bad_version", 2),
        ("bad_crc", 1),
        ("bad_axis_count", 2),
        ("wrong_peer", 1),
        ("stale_seq", 3),
    ] {
        assert_eq!(m[class], n, "{class}: {m}");
    }
    assert_eq!(s["forwarded"], 3, "{s}");
    assert_eq!(s["commands_sent"], 3);
    assert_eq!(s["datagrams_received"], 3 + 14);
    assert_eq!(
        s["foreign_layout"],
        format!(
            "datagram layout version 1 from {}; this build reads version 2",
            driver.local_addr().unwrap()
        ),
        "the first foreign version is named, once, with both versions"
    );
    assert_eq!(s["watchdog_trips"], 1);
    assert_eq!(s["latched_samples"], 1);
    assert_eq!(s["ended"], "end_of_run");
}

/// A bridge needs a `[bridge]` section, and its keys are checked like every other: exit 78
/// with file, line and key.
#[test]
fn bridge_config_errors_name_the_file_line_and_key() {
    let dir = common::scratch("bridge-config");
    let rig = common::root().join("config/rig.toml");
    let o = ehactl(&["bridge", "--config", rig.to_str().unwrap()], &dir);
    assert_eq!(o.status.code(), Some(78));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("rig.toml:1:1: key `bridge`"), "{err}");

    let (pb, pd) = free_ports();
    let cfg = common::bridge_config(
        &dir,
        loopback(pb),
        loopback(pd),
        "command_timeout_us = 5000.0\n",
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("command_timeout_us = 800.0", "");
    std::fs::write(
        &cfg,
        text.replace("fifo_priority = 60", "fifo_priorty = 60"),
    )
    .unwrap();
    let o = ehactl(&["fake-driver", "--config", cfg.to_str().unwrap()], &dir);
    assert_eq!(o.status.code(), Some(78));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("key `bridge.driver_rt.fifo_priorty`: unknown field"),
        "{err}"
    );
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("fifo_priorty", "fifo_priority");
    std::fs::write(&cfg, text).unwrap();
    let o = ehactl(&["bridge", "--config", cfg.to_str().unwrap()], &dir);
    assert_eq!(o.status.code(), Some(78));
    let err = String::from_utf8_lossy(&o.stderr);
    let line = std::fs::read_to_string(&cfg)
        .unwrap()
        .lines()
        .position(|l| l.starts_with("command_timeout_us"))
        .unwrap()
        + 1;
    assert!(
        err.contains(&format!(
            "bridge.toml:{line}:1: key `bridge.command_timeout_us`: must be in (0, the sample period 1000 µs) (got 5000)"
        )),
        "{err}"
    );
}

/// Every key of `config/bridge.toml`'s effective config is in `docs/config.md`.
#[test]
fn every_bridge_key_is_documented() {
    fn leaves(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    leaves(&format!("{prefix}.{k}"), v, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }
    let doc = std::fs::read_to_string(common::root().join("docs/config.md")).unwrap();
    let cfg = common::closed_loop("bridge.toml");
    assert!(cfg.bridge.is_some());
    let v = toml::Value::try_from(&cfg).unwrap();
    let mut keys = Vec::new();
    leaves("", &v["bridge"], &mut keys);
    assert!(keys.len() >= 20, "{keys:?}");
    for k in keys {
        let leaf = k.rsplit('.').next().unwrap();
        assert!(
            doc.contains(&format!("`{leaf}`")),
            "`bridge{k}` is not in docs/config.md"
        );
    }
    assert!(doc.contains("`[bridge.rt]`") && doc.contains("`[bridge.driver_rt]`"));
}

// ------------------------------------------------------------------------------------------
// The decoder under random input
// ------------------------------------------------------------------------------------------

/// A million datagrams (or `EHACTL_FUZZ_DATAGRAMS`): random bytes of random length, random
/// bytes behind a valid header, random contents with a right CRC, and valid datagrams
/// mutated (bytes changed, cut, extended).
/// The decoders never panic and never allocate; a datagram they accept always has a right
/// CRC and axis count; a single changed byte is always caught.
#[test]
fn the_decoders_survive_a_million_random_and_mutated_datagrams() {
    let n: u64 = std::env::var("EHACTL_FUZZ_DATAGRAMS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000_000);
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut valid_s = sensor(7, 0.01, 2);
    valid_s.axis_count = U16::new(3);
    let valid_s = *valid_s.seal();
    let mut valid_c = CommandDatagram::new();
    valid_c.axis_count = U16::new(2);
    valid_c.u_v[1] = F64::new(-3.0);
    let valid_c = *valid_c.seal();
    let mut accepted = 0u64;
    let mut single_byte_missed = 0u64;
    let mut classes = [0u64; 6];
    let class_index = |m: Malformed| match m {
        Malformed::Short => 0,
        Malformed::Long => 1,
        Malformed::BadMagic => 2,
        Malformed::BadVersion => 3,
        Malformed::BadCrc => 4,
        Malformed::BadAxisCount => 5,
    };
    let allocations = allocations_of(|| {
        // The longest datagram (a sensor one, 548 bytes) plus the 16 bytes kind 4 may add.
        let mut buf = [0u8; SENSOR_LEN + 16];
        for i in 0..n {
            let kind = i % 5;
            let template: &[u8] = if i % 8 < 4 { &valid_s } else { &valid_c };
            let mut single = false;
            let len = match kind {
                0 => {
                    let len = rng.below(200) as usize;
                    rng.fill(&mut buf[..len]);
                    len
                }
                1 => {
                    let len = template.len() + rng.below(3) as usize - 1;
                    rng.fill(&mut buf[..len]);
                    buf[..8].copy_from_slice(&template[..8]);
                    len
                }
                2 => {
                    let len = template.len();
                    buf[..len].copy_from_slice(template);
                    let flips = 1 + rng.below(3);
                    single = flips == 1;
                    for _ in 0..flips {
                        let at = rng.below(len as u64) as usize;
                        buf[at] ^= 1 + rng.below(255) as u8;
                    }
                    len
                }
                3 => {
                    // Random contents behind the magic and version, with a right CRC: reaches
                    // the checks after the CRC (axis count).
                    let len = template.len();
                    buf[..6].copy_from_slice(&template[..6]);
                    rng.fill(&mut buf[6..len - 4]);
                    let crc = udp_wire::crc32(&buf[..len - 4]);
                    buf[len - 4..len].copy_from_slice(&crc.to_le_bytes());
                    len
                }
                _ => {
                    let len = rng.below(template.len() as u64 + 16) as usize;
                    let keep = len.min(template.len());
                    buf[..keep].copy_from_slice(&template[..keep]);
                    rng.fill(&mut buf[keep..len]);
                    len
                }
            };
            let bytes = &buf[..len];
            for r in [
                udp_wire::decode_sensor(bytes).map(|d| {
                    (
                        d.compute_crc() == d.crc.get(),
                        d.axis_count.get(),
                        SENSOR_LEN,
                    )
                }),
                udp_wire::decode_command(bytes).map(|d| {
                    (
                        d.compute_crc() == d.crc.get(),
                        d.axis_count.get(),
                        COMMAND_LEN,
                    )
                }),
            ] {
                match r {
                    Ok((crc_ok, axes, expected_len)) => {
                        assert!(
                            crc_ok && (1..=MAX_AXES as u16).contains(&axes) && len == expected_len
                        );
                        accepted += 1;
                        if single && bytes != template {
                            single_byte_missed += 1;
                        }
                    }
                    Err(m) => classes[class_index(m)] += 1,
                }
            }
        }
    });
    assert_eq!(allocations, 0, "decoding allocated");
    assert_eq!(single_byte_missed, 0, "a changed byte got through");
    // The resealed class (kind 3) with an axis count of 1..=16, and the cut/extended class
    // (kind 4) hitting the exact length with an intact template: the only acceptances
    // expected.
    assert!(accepted < n / 20, "accepted {accepted} of {n}");
    assert!(
        classes.iter().all(|&c| c > 0),
        "every class seen: {classes:?}"
    );
    eprintln!(
        "{n} datagrams × 2 decoders: {accepted} accepted; refused short/long/magic/version/crc/axes = {classes:?}"
    );
}

// ------------------------------------------------------------------------------------------
// Faults: SIGKILL on either side of the UDP hop
// ------------------------------------------------------------------------------------------

/// A chain in timer mode: controller, bridge, fake driver. Returns when the loop is closed
/// (the test has seen a Running command on iceoryx2).
struct Chain {
    dir: PathBuf,
    ipc: IpcConfig,
    controller: Guard,
    bridge: Guard,
    driver: Guard,
}

impl Chain {
    fn start(name: &str, driver_duration: &str, controller_duration: &str) -> Self {
        let dir = common::scratch(name);
        let (pb, pd) = free_ports();
        let cfg = common::bridge_config(&dir, loopback(pb), loopback(pd), "");
        let cfg = cfg.to_str().unwrap().to_string();
        let pre = prefix(name);
        let proc = |what: &str, extra: &[&str]| {
            let mut a = vec![what, "--config", &cfg, "--mode", "timer", "--out", what];
            a.extend_from_slice(extra);
            start(&a, &dir, &dir.join(format!("{what}.log")))
        };
        let controller = Guard(
            Some(proc(
                "controller",
                &["--prefix", &pre, "--duration", controller_duration],
            )),
            "controller",
        );
        let mut bridge = Guard(Some(proc("bridge", &["--prefix", &pre])), "bridge");
        wait_ready(
            bridge.child(),
            "bridge",
            &dir.join("bridge.log"),
            BRIDGE_READY,
            Duration::from_secs(30),
        )
        .unwrap();
        let mut driver = Guard(
            Some(proc("fake-driver", &["--duration", driver_duration])),
            "fake-driver",
        );
        wait_ready(
            driver.child(),
            "fake-driver",
            &dir.join("fake-driver.log"),
            DRIVER_READY,
            Duration::from_secs(30),
        )
        .unwrap();
        let ipc = IpcConfig {
            prefix: pre,
            ..IpcConfig::default()
        };
        Self {
            dir,
            ipc,
            controller,
            bridge,
            driver,
        }
    }
}

/// Wait until a command frame satisfying `pred` is published; returns it.
fn await_command<S: iceoryx2::service::Service>(
    sub: &iceoryx2::port::subscriber::Subscriber<S, ehactl::ipc::wire::CommandFrame, ()>,
    what: &str,
    pred: impl Fn(&ehactl::ipc::wire::CommandFrame) -> bool,
) -> ehactl::ipc::wire::CommandFrame {
    let start = Instant::now();
    loop {
        if let Some(c) = services::receive_latest(sub).unwrap()
            && pred(&c)
        {
            return c;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "never: {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn running(c: &ehactl::ipc::wire::CommandFrame) -> bool {
    c.controller_state == ControllerState::Running as u32
}

/// SIGKILL the bridge mid-run: the fake driver gets no more command datagrams and, after
/// `bridge.driver_watchdog_periods` periods, applies its safe command, latched, to the end.
#[test]
fn killing_the_bridge_latches_the_fake_drivers_safe_command() {
    let _s = serial();
    let mut chain = Chain::start("bridge-kill-bridge", "2s", "2s");
    let node = services::create_node(&chain.ipc, "test-kill-bridge").unwrap();
    let commands = services::command_subscriber(&node, &chain.ipc).unwrap();
    await_command(&commands, "a Running command", running);
    // Some closed-loop cycles, then the bridge dies.
    await_command(&commands, "100 closed-loop cycles", |c| {
        running(c) && c.sample_seq >= 100
    });
    chain.bridge.kill();
    let log = chain.dir.join("fake-driver.log");
    assert!(chain.driver.wait(Duration::from_secs(30), &log).success());
    let s = json(&chain.dir.join("fake-driver/driver_summary.json"));
    assert!(s["watchdog_trips"].as_u64().unwrap() >= 1, "{s}");
    let (_, rows) =
        ehactl::telemetry::records::read_csv(&chain.dir.join("fake-driver/plant_trace.csv"))
            .unwrap();
    // Columns: seq, t_s, y_m, u_applied_v, fresh, latched.
    let last_fresh = rows
        .iter()
        .rposition(|r| r[4] == 1.0)
        .expect("commands arrived before the kill");
    assert!(last_fresh >= 100, "closed loop before the kill");
    assert!(
        last_fresh + 100 < rows.len(),
        "the run went on after the kill"
    );
    let periods = 3; // bridge.driver_watchdog_periods in config/bridge.toml
    for (i, r) in rows.iter().enumerate().skip(last_fresh + 1) {
        assert_eq!(r[4], 0.0, "no command after the bridge died (row {i})");
        let latched = i >= last_fresh + periods;
        assert_eq!(
            r[5] == 1.0,
            latched,
            "latched from the 3rd silent period (row {i})"
        );
        if latched {
            assert_eq!(r[3], 0.0, "the safe command is applied (row {i})");
        }
    }
    // The controller has lost its frames too: it holds safe until stopped.
    let clog = chain.dir.join("controller.log");
    let _ = chain.controller.terminate(&clog);
}

/// What the controller does when its sensor frames stop: SafeHold(sensor stale), announced
/// with the safe command in a frame that answers no sample.
fn assert_controller_went_safe(last: &ehactl::ipc::wire::CommandFrame, safe_command_v: f64) {
    assert_eq!(
        last.controller_state,
        ControllerState::SafeHold as u32,
        "{last:?}"
    );
    assert_eq!(
        last.fault_code,
        ehactl::ipc::wire::FaultCode::SensorStale as u32,
        "{last:?}"
    );
    assert_eq!(last.sample_seq, ehactl::ipc::wire::NO_SAMPLE, "{last:?}");
    assert_eq!(last.axes[0].u_v, safe_command_v, "{last:?}");
}

/// SIGKILL the fake driver mid-run: the bridge receives nothing, publishes no more sensor
/// frames and counts the loss; the controller's commands stop being Running-fresh and it
/// goes safe. A restarted driver is then forwarded again.
#[test]
fn killing_the_fake_driver_stops_the_sensor_frames_and_the_controller_goes_safe() {
    let _s = serial();
    let mut chain = Chain::start("bridge-kill-driver", "60s", "60s");
    let node = services::create_node(&chain.ipc, "test-kill-driver").unwrap();
    let commands = services::command_subscriber(&node, &chain.ipc).unwrap();
    let frames = services::sensor_subscriber(&node, &chain.ipc).unwrap();
    await_command(&commands, "100 closed-loop cycles", |c| {
        running(c) && c.sample_seq >= 100
    });
    chain.driver.kill();
    // The controller notices: a command that is not Running (or it exits having published one).
    let last = await_command(&commands, "the controller leaving Running", |c| !running(c));
    let mut last_frame = 0;
    while let Some(f) = services::receive_latest(&frames).unwrap() {
        last_frame = last_frame.max(f.seq);
    }
    assert_eq!(
        services::receive_latest(&frames).unwrap(),
        None,
        "no sensor frame while the driver is dead"
    );
    let clog = chain.dir.join("controller.log");
    if chain.controller.0.is_some() {
        // It may end by itself (today) or hold safe (with the state machine): stop it.
        let _ = chain.controller.terminate(&clog);
    }
    let c = json(&chain.dir.join("controller/controller_summary.json"));
    assert!(c["counters"]["stale_cycles"].as_u64().unwrap() >= 1, "{c}");

    // A restarted driver (counting from 0 again) is a new session: forwarded again, with the
    // published seq continuing; with no controller left, the bridge's watchdog answers it
    // with the latched safe command.
    let cfg = chain.dir.join("bridge.toml");
    let dlog = chain.dir.join("fake-driver-2.log");
    // A driver that restarts counting from 0 must wait out `driver_timeout_ms` (100 ms) to be
    // taken as a new session (docs/wire-udp.md); the controller now notices within 20 ms.
    std::thread::sleep(Duration::from_millis(300));
    let mut again = Guard(
        Some(start(
            &[
                "fake-driver",
                "--config",
                cfg.to_str().unwrap(),
                "--mode",
                "timer",
                "--duration",
                "0.3s",
                "--out",
                "fake-driver-2",
            ],
            &chain.dir,
            &dlog,
        )),
        "fake-driver",
    );
    assert!(again.wait(Duration::from_secs(30), &dlog).success());
    let d2 = json(&chain.dir.join("fake-driver-2/driver_summary.json"));
    assert_eq!(d2["samples"], 301, "{d2}");
    assert!(d2["round_trip"]["count"].as_u64().unwrap() > 0, "{d2}");
    assert!(d2["bridge_safe_commands"].as_u64().unwrap() > 0, "{d2}");

    // The restarted driver's last sample is flagged end of run: the bridge answers it and ends.
    let blog = chain.dir.join("bridge.log");
    assert!(chain.bridge.wait(Duration::from_secs(20), &blog).success());
    let s = json(&chain.dir.join("bridge/bridge_summary.json"));
    let first_session = last_frame;
    assert!(first_session >= 100, "{s}");
    assert_eq!(s["driver_sessions"], 2, "{s}");
    let last_seq = s["last_seq"].as_u64().unwrap();
    assert_eq!(s["forwarded"].as_u64().unwrap(), last_seq + 1, "{s}");
    assert!(
        last_seq > first_session + 200,
        "the new session continues the seq: {s}"
    );
    assert!(s["driver_losses"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(
        s["malformed"]["stale_seq"], 0,
        "a restart is not stale: {s}"
    );
    assert_eq!(s["ended"], "end_of_run");
    assert_controller_went_safe(&last, 0.0);
}

// ------------------------------------------------------------------------------------------
// Across two network namespaces
// ------------------------------------------------------------------------------------------

/// The lockstep chain with the fake driver in one network namespace and the controller and
/// bridge in another, joined by a veth pair: the same trace as the in-process simulation.
/// Skipped (with a message) when not root or without `ip`.
#[test]
fn the_chain_runs_across_two_network_namespaces_joined_by_a_veth_pair() {
    if let Some(why) = netns_unavailable() {
        eprintln!("SKIPPED the_chain_runs_across_two_network_namespaces: {why}");
        return;
    }
    let _s = serial();
    let pair = match NetnsPair::create("bt", 77) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("SKIPPED the_chain_runs_across_two_network_namespaces: {e}");
            return;
        }
    };
    let dir = common::scratch("bridge-netns");
    let cfg = common::bridge_config(
        &dir,
        "10.77.0.1:47100".parse().unwrap(),
        "10.77.0.2:47101".parse().unwrap(),
        "",
    );
    let cfg = cfg.to_str().unwrap();
    let o = ehactl(
        &[
            "udp-demo",
            "--config",
            cfg,
            "--mode",
            "lockstep",
            "--duration",
            "1s",
            "--out",
            "N",
            "--bridge-netns",
            &pair.a,
            "--driver-netns",
            &pair.b,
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
            "1s",
            "--out",
            "S",
        ],
        &dir,
    );
    ok(&o);
    let a = std::fs::read(dir.join("N/trace.csv")).unwrap();
    let b = std::fs::read(dir.join("S/trace.csv")).unwrap();
    assert_eq!(a.iter().filter(|&&c| c == b'\n').count(), 1002);
    assert!(a == b, "the trace across the veth pair differs");
    let s = json(&dir.join("N/summary.json"));
    assert_eq!(s["bridge"]["bind"], "10.77.0.1:47100", "{s}");
    assert_eq!(s["driver"]["bind"], "10.77.0.2:47101");
    assert_eq!(s["driver"]["round_trip"]["count"], 1001);
    drop(pair);
}
