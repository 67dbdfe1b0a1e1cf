//! The lab network over Zenoh with real processes: controller, plant and gateway on one side,
//! the fleet view (or a Python subscriber) on the other, through the shipped example configs
//! of `config/zenoh/` (multicast scouting turned off, endpoints named, so that nothing else on
//! the machine joins in). Across two network namespaces joined by a veth pair when root with
//! `ip`; the request tests run on loopback.

// Built with the lab network (feature `lab`, on by default; not with `--no-default-features`).
#![cfg(feature = "lab")]

mod common;

use common::netns::{NetnsPair, netns_unavailable};

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// One test at a time: each starts a controller, a plant and Zenoh peers.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_ehactl")
}

/// A child killed on drop.
struct Proc(Option<Child>, String);

impl Proc {
    /// `ehactl args…` in `dir` (inside network namespace `ns` when given), output into `log`.
    fn start(ns: Option<&str>, args: &[&str], dir: &Path, log: &str) -> Self {
        let f = std::fs::File::create(dir.join(log)).unwrap();
        Proc(
            Some(
                command(ns, args)
                    .current_dir(dir)
                    .stdin(Stdio::null())
                    .stdout(f.try_clone().unwrap())
                    .stderr(f)
                    .spawn()
                    .unwrap(),
            ),
            dir.join(log).display().to_string(),
        )
    }
    fn log(&self) -> String {
        std::fs::read_to_string(&self.1).unwrap_or_default()
    }
    /// Wait until the log contains `text`.
    fn await_log(&self, text: &str, timeout: Duration) {
        let start = Instant::now();
        while !self.log().contains(text) {
            assert!(
                start.elapsed() < timeout,
                "`{text}` never came; log {}:\n{}",
                self.1,
                self.log()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    fn sigterm(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status();
            let start = Instant::now();
            while c.try_wait().unwrap().is_none() {
                if start.elapsed() > Duration::from_secs(20) {
                    let _ = c.kill();
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn command(ns: Option<&str>, args: &[&str]) -> Command {
    match ns {
        None => {
            let mut c = Command::new(exe());
            c.args(args);
            c
        }
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns, exe()]).args(args);
            c
        }
    }
}

fn run(ns: Option<&str>, args: &[&str], dir: &Path) -> std::process::Output {
    command(ns, args).current_dir(dir).output().unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A free TCP port on loopback.
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The shipped `config/zenoh/<name>` with each `(from, to)` replaced (every `from` must be
/// there: the shipped files and these tests stay in step), written into `dir`.
fn zenoh_config(dir: &Path, name: &str, edits: &[(&str, String)]) -> PathBuf {
    let mut t = std::fs::read_to_string(common::root().join("config/zenoh").join(name)).unwrap();
    for (from, to) in edits {
        assert!(t.contains(from), "config/zenoh/{name} has no `{from}`");
        t = t.replace(from, to);
    }
    let p = dir.join(format!("{}-{name}", edits.len()));
    std::fs::write(&p, t).unwrap();
    p
}

const MULTICAST_ON: &str = "multicast: { enabled: true }";
fn multicast_off() -> (&'static str, String) {
    (MULTICAST_ON, "multicast: { enabled: false }".into())
}

/// The gateway's config listening on `endpoint`, with the shipped users file.
fn gateway_config(dir: &Path, endpoint: &str) -> PathBuf {
    let users = common::root().join("config/zenoh/users.txt");
    zenoh_config(
        dir,
        "gateway.json5",
        &[
            ("\"tcp/0.0.0.0:7447\"", format!("\"{endpoint}\"")),
            multicast_off(),
            (
                "\"config/zenoh/users.txt\"",
                format!("\"{}\"", users.display()),
            ),
        ],
    )
}

/// A fleet config (`fleet.json5` or `fleet-operator.json5`) connecting to `endpoints`;
/// `anonymous` removes its credentials.
fn fleet_config(dir: &Path, name: &str, endpoints: &[String], anonymous: bool) -> PathBuf {
    let src = std::fs::read_to_string(common::root().join("config/zenoh").join(name)).unwrap();
    let connect_line = src
        .lines()
        .find(|l| l.trim_start().starts_with("// connect:"))
        .expect("a commented connect line")
        .to_string();
    let list: Vec<String> = endpoints.iter().map(|e| format!("\"{e}\"")).collect();
    let auth_line = src
        .lines()
        .find(|l| l.contains("usrpwd"))
        .unwrap()
        .to_string();
    let mut edits = vec![
        (
            connect_line.as_str(),
            format!("connect: {{ endpoints: [{}] }},", list.join(", ")),
        ),
        multicast_off(),
    ];
    if anonymous {
        edits.push((auth_line.as_str(), String::new()));
    }
    let p = zenoh_config(dir, name, &edits);
    let named = dir.join(format!(
        "{}{}",
        if anonymous { "anonymous-" } else { "" },
        name
    ));
    std::fs::rename(&p, &named).unwrap();
    named
}

/// Controller and plant in timer mode on `prefix` (in `ns`), for `duration`.
fn rig(ns: Option<&str>, dir: &Path, prefix: &str, duration: &str, record: bool) -> (Proc, Proc) {
    let mut c = vec![
        "controller",
        "--mode",
        "timer",
        "--prefix",
        prefix,
        "--duration",
        duration,
        "--out",
        "c",
    ];
    if record {
        c.push("--record");
    }
    let ctl = Proc::start(ns, &c, dir, "controller.log");
    let plant = Proc::start(
        ns,
        &[
            "plant",
            "--mode",
            "timer",
            "--prefix",
            prefix,
            "--duration",
            duration,
            "--out",
            "p",
        ],
        dir,
        "plant.log",
    );
    await_status(prefix, dir, |s| s["state_name"] == "running");
    (ctl, plant)
}

/// `ehactl status --json` until `pred` holds (20 s at most).
fn await_status(prefix: &str, dir: &Path, pred: impl Fn(&Value) -> bool) -> Value {
    let start = Instant::now();
    loop {
        let o = run(
            None,
            &["status", "--prefix", prefix, "--json", "--timeout-s", "1"],
            dir,
        );
        if let Ok(v) = serde_json::from_slice::<Value>(&o.stdout)
            && pred(&v)
        {
            return v;
        }
        assert!(start.elapsed() < Duration::from_secs(20), "{}", text(&o));
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A running `ehactl fleet --json --follow`, its documents as they come.
struct Follower {
    _proc: Proc,
    rx: mpsc::Receiver<Value>,
}

impl Follower {
    fn start(ns: Option<&str>, cfg: &Path, dir: &Path) -> Self {
        let mut child = command(
            ns,
            &[
                "fleet",
                "--zenoh",
                cfg.to_str().unwrap(),
                "--json",
                "--follow",
                "--every-s",
                "0.25",
                "--stale-after-s",
                "2",
            ],
        )
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(dir.join("follower.log")).unwrap())
        .spawn()
        .unwrap();
        let out = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line)
                    && tx.send(v).is_err()
                {
                    return;
                }
            }
        });
        Self {
            _proc: Proc(Some(child), dir.join("follower.log").display().to_string()),
            rx,
        }
    }

    /// The first document whose row of `rig` satisfies `pred`, within `timeout`; the time it took.
    fn until(
        &self,
        rig: &str,
        timeout: Duration,
        pred: impl Fn(&Value) -> bool,
    ) -> (Value, Duration) {
        let start = Instant::now();
        let mut last = Value::Null;
        while start.elapsed() < timeout {
            if let Ok(v) = self.rx.recv_timeout(Duration::from_millis(200)) {
                if let Some(r) = row(&v, rig)
                    && pred(&r)
                {
                    return (r, start.elapsed());
                }
                last = v;
            }
        }
        panic!("rig {rig} never as expected within {timeout:?}; last: {last}");
    }
}

fn row(doc: &Value, rig: &str) -> Option<Value> {
    doc["rigs"]
        .as_array()?
        .iter()
        .find(|r| r["rig"] == rig)
        .cloned()
}

fn gateway(
    ns: Option<&str>,
    dir: &Path,
    prefix: &str,
    rig: &str,
    cfg: &Path,
    extra: &[&str],
) -> Proc {
    let mut a = vec![
        "gateway",
        "--prefix",
        prefix,
        "--rig",
        rig,
        "--zenoh",
        cfg.to_str().unwrap(),
    ];
    if !extra.contains(&"--telemetry-hz") {
        a.extend_from_slice(&["--telemetry-hz", "20"]);
    }
    a.extend_from_slice(extra);
    let g = Proc::start(ns, &a, dir, &format!("gateway-{rig}.log"));
    g.await_log("gateway: rig", Duration::from_secs(20));
    g
}

// ------------------------------------------------------------------------------------------
// Across two network namespaces
// ------------------------------------------------------------------------------------------

/// Controller, plant and gateway in one namespace, the fleet view in the other: the rig is
/// seen Running with its figures; the link down makes it stale within the timeout while the
/// controller runs on; the link up makes it live again.
#[test]
fn across_a_veth_pair_the_fleet_sees_the_rig_live_stale_on_link_loss_and_live_again() {
    if let Some(why) = netns_unavailable() {
        eprintln!("SKIPPED across_a_veth_pair: {why}");
        return;
    }
    let _s = serial();
    let pair = match NetnsPair::create("f", 78) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("SKIPPED across_a_veth_pair: {e}");
            return;
        }
    };
    let dir = common::scratch("fleet-netns");
    let prefix = format!("ehactl-fleet-ns-{}", std::process::id());
    let (_ctl, _plant) = rig(Some(&pair.a), &dir, &prefix, "60s", false);
    let gw_cfg = gateway_config(&dir, "tcp/10.78.0.1:7447");
    let fleet_cfg = fleet_config(&dir, "fleet.json5", &["tcp/10.78.0.1:7447".into()], false);
    let gw = gateway(Some(&pair.a), &dir, &prefix, "ns-rig", &gw_cfg, &[]);

    // Once, for scripts.
    let o = run(
        Some(&pair.b),
        &[
            "fleet",
            "--zenoh",
            fleet_cfg.to_str().unwrap(),
            "--json",
            "--wait-s",
            "2",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    let r = row(&doc, "ns-rig").unwrap_or_else(|| panic!("{}\n{}", doc, gw.log()));
    assert_eq!(r["link"], "live", "{r}");
    assert_eq!(r["state"], "running", "{r}");
    assert_eq!(r["fault"], "none", "{r}");
    assert_eq!(r["param_version"], 0, "{r}");
    assert!(r["deadline_misses"].is_u64(), "{r}");
    assert!(
        r["tracking_err_max_m"].as_f64().is_some_and(|e| e < 0.01),
        "{r}"
    );
    assert!(r["recorder"].is_string(), "{r}");
    assert!(r["last_heard_s"].as_f64().unwrap() < 2.0, "{r}");

    // Live, then the link goes down.
    let f = Follower::start(Some(&pair.b), &fleet_cfg, &dir);
    f.until("ns-rig", Duration::from_secs(10), |r| {
        r["link"] == "live" && r["telemetry"].as_u64() > Some(0)
    });
    let bytes_0 = pair.tx_bytes();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(2));
    let rate = (pair.tx_bytes() - bytes_0) as f64 / t0.elapsed().as_secs_f64();
    eprintln!(
        "gateway side of the veth sent {rate:.0} B/s (status at 1 Hz, telemetry at 20 Hz, one view)"
    );
    let cycles_before = await_status(&prefix, &dir, |_| true)["cycles"]
        .as_u64()
        .unwrap();
    pair.link(false);
    let (r, took) = f.until("ns-rig", Duration::from_secs(6), |r| r["link"] == "stale");
    eprintln!("stale {took:?} after the link went down: {r}");
    let s = await_status(&prefix, &dir, |_| true);
    assert_eq!(s["state_name"], "running", "the controller runs on: {s}");
    assert!(s["cycles"].as_u64().unwrap() > cycles_before + 1000, "{s}");
    std::thread::sleep(Duration::from_secs(2));
    pair.link(true);
    let (r, took) = f.until("ns-rig", Duration::from_secs(20), |r| r["link"] == "live");
    eprintln!("live again {took:?} after the link came up: {r}");
    assert_eq!(r["state"], "running");

    // The gateway killed (SIGKILL, no clean-up): the view marks the rig stale, the controller
    // runs on; a new gateway brings the rig back live.
    let cycles_before = await_status(&prefix, &dir, |_| true)["cycles"]
        .as_u64()
        .unwrap();
    drop(gw);
    f.until("ns-rig", Duration::from_secs(6), |r| r["link"] == "stale");
    let s = await_status(&prefix, &dir, |_| true);
    assert_eq!(s["state_name"], "running", "the controller runs on: {s}");
    assert!(s["cycles"].as_u64().unwrap() > cycles_before + 1000, "{s}");
    let mut gw = gateway(Some(&pair.a), &dir, &prefix, "ns-rig", &gw_cfg, &[]);
    let (r, took) = f.until("ns-rig", Duration::from_secs(20), |r| r["link"] == "live");
    eprintln!("live {took:?} after the gateway restarted: {r}");
    assert_eq!(r["state"], "running", "{r}");
    gw.sigterm();
    assert!(gw.log().contains("\"status_puts\""), "{}", gw.log());
    drop(pair);
}

// ------------------------------------------------------------------------------------------
// Remote requests
// ------------------------------------------------------------------------------------------

/// The remote stop: refused by a gateway without `--remote-ops`, refused without credentials,
/// refused to the viewer, accepted from the operator (the controller in
/// SafeHold(operator_stop), the answer saying so), and in the recording; a remote parameter
/// change is recorded with who sent it. On the same rig, before the stop, a Python subscriber
/// decodes the status and telemetry.
#[test]
fn a_remote_stop_needs_the_operators_credentials_and_is_recorded() {
    let _s = serial();
    let dir = common::scratch("fleet-remote");
    let prefix = format!("ehactl-fleet-op-{}", std::process::id());
    let (mut ctl, _plant) = rig(None, &dir, &prefix, "60s", true);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let gw_cfg = gateway_config(&dir, &endpoint);
    let viewer = fleet_config(&dir, "fleet.json5", std::slice::from_ref(&endpoint), false);
    let anonymous = fleet_config(&dir, "fleet.json5", std::slice::from_ref(&endpoint), true);
    let operator = fleet_config(
        &dir,
        "fleet-operator.json5",
        std::slice::from_ref(&endpoint),
        false,
    );
    let stop = |cfg: &Path| {
        run(
            None,
            &[
                "fleet",
                "--zenoh",
                cfg.to_str().unwrap(),
                "stop",
                "op-rig",
                "--timeout-s",
                "2",
                "--json",
            ],
            &dir,
        )
    };

    // A gateway without --remote-ops refuses even the operator.
    let mut gw = gateway(None, &dir, &prefix, "op-rig", &gw_cfg, &[]);
    let o = stop(&operator);
    assert_eq!(o.status.code(), Some(6), "{}", text(&o));
    assert!(text(&o).contains("remote operation is off"), "{}", text(&o));
    gw.sigterm();

    let gw = gateway(
        None,
        &dir,
        &prefix,
        "op-rig",
        &gw_cfg,
        &[
            "--remote-ops",
            "--record-dir",
            "c/record",
            "--status-hz",
            "4",
        ],
    );
    python_subscriber_decodes_status_and_telemetry(&dir, &endpoint, "op-rig");
    let o = stop(&anonymous);
    assert_eq!(
        o.status.code(),
        Some(1),
        "no credentials, no session: {}",
        text(&o)
    );
    assert!(text(&o).contains("not heard"), "{}", text(&o));
    let o = stop(&viewer);
    assert_eq!(o.status.code(), Some(6), "{}", text(&o));
    assert!(
        text(&o).contains("access control does not let user `viewer`"),
        "{}",
        text(&o)
    );
    let s = await_status(&prefix, &dir, |_| true);
    assert_eq!(
        s["state_name"], "running",
        "refused requests change nothing: {s}"
    );

    let o = run(
        None,
        &[
            "fleet",
            "--zenoh",
            operator.to_str().unwrap(),
            "param",
            "set",
            "op-rig",
            "controller.k_per_s=12",
            "--json",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", text(&o));
    let a: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(
        (a["accepted"].as_bool(), a["param_version"].as_u64()),
        (Some(true), Some(1)),
        "{a}"
    );

    let o = stop(&operator);
    assert!(o.status.success(), "{}", text(&o));
    let a: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(a["accepted"], true, "{a}");
    assert_eq!(a["user"], "operator", "{a}");
    assert_eq!(
        (a["state_name"].as_str(), a["fault_name"].as_str()),
        (Some("safe_hold"), Some("operator_stop")),
        "{a}"
    );
    let s = await_status(&prefix, &dir, |_| true);
    assert_eq!(
        (s["state_name"].as_str(), s["fault_name"].as_str()),
        (Some("safe_hold"), Some("operator_stop")),
        "{s}"
    );
    let log = gw.log();
    assert!(
        log.contains("\"remote_request\":\"stop\"") && log.contains("\"user\":\"operator\""),
        "{log}"
    );
    assert!(
        !log.contains("\"user\":\"viewer\""),
        "a refused peer never reaches the gateway: {log}"
    );

    // The recordings' names are answered; then the run ends and its recording shows both.
    let o = run(
        None,
        &[
            "fleet",
            "--zenoh",
            viewer.to_str().unwrap(),
            "--json",
            "--wait-s",
            "1",
        ],
        &dir,
    );
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    let r = row(&doc, "op-rig").expect("the rig is seen");
    assert_eq!(
        (r["state"].as_str(), r["remote_ops"].as_bool()),
        (Some("safe_hold"), Some(true)),
        "{r}"
    );
    ctl.sigterm();
    drop(gw);
    let rec = ehactl::record::file::read_dir(&dir.join("c/record")).expect("a recording");
    let events: Vec<Value> = rec
        .topic("/ehactl/events")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    // Who sent the stop (the operator, through the gateway), then the controller taking it.
    let requests: Vec<&str> = events
        .iter()
        .filter(|e| e["kind"] == "request")
        .filter_map(|e| e["message"].as_str())
        .collect();
    let sent = requests
        .iter()
        .find(|m| m.starts_with("stop sent by zenoh:operator "))
        .unwrap_or_else(|| panic!("no remote stop naming its sender in {requests:?}"));
    let id = sent.rsplit_once("(id ").unwrap().1;
    assert!(
        requests.contains(&format!("operator stop (id {id}").as_str()),
        "{requests:?}"
    );
    let params: Vec<Value> = rec
        .topic("/ehactl/params")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    assert!(
        params.iter().any(|p| p["who"]
            .as_str()
            .unwrap_or("")
            .starts_with("zenoh:operator ")),
        "{params:?}"
    );
}

/// Zenoh's Python package (`eclipse-zenoh`, the version of the Rust crate: a client nobody
/// here wrote) subscribes to the documented keys as `viewer` and decodes the status and
/// telemetry payloads with `json.loads` (run inside the request test, on its rig).
fn python_subscriber_decodes_status_and_telemetry(dir: &Path, endpoint: &str, rig: &str) {
    let script = common::root().join("tests/python/fleet_subscriber.py");
    let o = Command::new("python3")
        .arg(&script)
        .args([
            "--connect",
            endpoint,
            "--user",
            "viewer",
            "--password",
            "change-me-viewer",
        ])
        .args(["--rig", rig, "--count", "3", "--timeout-s", "20"])
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the Python subscriber (pip install eclipse-zenoh==1.10.2): {}",
        text(&o)
    );
    let v: Value = serde_json::from_slice(&o.stdout).unwrap_or_else(|_| panic!("{}", text(&o)));
    assert_eq!(v["zenoh_version"], "1.10.2", "{v}");
    assert_eq!(v["status"]["state_name"], "running", "{v}");
    assert_eq!(v["status"]["rig"], rig, "{v}");
    assert!(v["status"]["deadline_misses"].is_u64(), "{v}");
    assert_eq!(v["queried"][0]["rig"], rig, "{v}");
    assert_eq!(v["telemetry"]["rig"], rig, "{v}");
    assert!(v["telemetry"]["axes"][0]["u_v"].is_number(), "{v}");
    assert!(v["telemetry_count"].as_u64().unwrap() >= 3, "{v}");
}

// ------------------------------------------------------------------------------------------
// Four rigs, one view (and what it costs: `cost.json`)
// ------------------------------------------------------------------------------------------

/// CPU time of process `pid` so far \[s\] (user + system, from `/proc`).
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<u64> = after
        .split_whitespace()
        .filter_map(|x| x.parse().ok())
        .collect();
    // Fields 14 and 15 of stat (utime, stime), counted after the state (field 3).
    let ticks = f.get(10).copied().unwrap_or(0) + f.get(11).copied().unwrap_or(0);
    ticks as f64 / 100.0
}

/// Four timer-mode rigs with a gateway each on one machine, one fleet view on all of them:
/// every rig seen live, each with the state its controller reports; the gateways' CPU and
/// payload bytes per rig per second printed (and written to `fleet-scale/cost.json` under the
/// target's temporary folder) over 10 s, or `EHACTL_FLEET_WINDOW_S` (a figure worth quoting
/// needs a quiet machine). Four real-time loops on a small machine may go to SafeHold: the
/// view shows what they report either way.
#[test]
fn four_rigs_one_view_cost() {
    let _s = serial();
    let dir = common::scratch("fleet-scale");
    let mut rigs = Vec::new();
    let mut gateways = Vec::new();
    let mut endpoints = Vec::new();
    for i in 0..4 {
        let sub = dir.join(format!("rig{i}"));
        std::fs::create_dir_all(&sub).unwrap();
        let prefix = format!("ehactl-fleet-scale{i}-{}", std::process::id());
        rigs.push(rig(None, &sub, &prefix, "120s", false));
        let endpoint = format!("tcp/127.0.0.1:{}", free_port());
        let cfg = gateway_config(&sub, &endpoint);
        // The default rates: status at 1 Hz, telemetry at 10 Hz.
        gateways.push(gateway(
            None,
            &sub,
            &prefix,
            &format!("scale-{i}"),
            &cfg,
            &["--telemetry-hz", "10"],
        ));
        endpoints.push(endpoint);
    }
    let view_cfg = fleet_config(&dir, "fleet.json5", &endpoints, false);
    let f = Follower::start(None, &view_cfg, &dir);
    for i in 0..4 {
        f.until(&format!("scale-{i}"), Duration::from_secs(20), |r| {
            r["link"] == "live"
        });
    }
    let pids: Vec<u32> = gateways
        .iter()
        .map(|g| g.0.as_ref().unwrap().id())
        .collect();
    let view_pid = f._proc.0.as_ref().unwrap().id();
    let cpu0: Vec<f64> = pids.iter().map(|&p| cpu_s(p)).collect();
    let view0 = cpu_s(view_pid);
    let t0 = Instant::now();
    let window_s: f64 = std::env::var("EHACTL_FLEET_WINDOW_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10.0);
    std::thread::sleep(Duration::from_secs_f64(window_s));
    let span = t0.elapsed().as_secs_f64();
    let cpu: Vec<f64> = pids
        .iter()
        .zip(&cpu0)
        .map(|(&p, c0)| (cpu_s(p) - c0) / span)
        .collect();
    let view_cpu = (cpu_s(view_pid) - view0) / span;
    let mut states = Vec::new();
    for i in 0..4 {
        let (r, _) = f.until(&format!("scale-{i}"), Duration::from_secs(5), |_| true);
        assert_eq!(r["link"], "live", "{r}");
        assert!(
            r["state"].is_string() && r["deadline_misses"].is_u64(),
            "{r}"
        );
        states.push(r["state"].clone());
    }
    let mut per_rig = Vec::new();
    for ((g, c), state) in gateways.iter_mut().zip(&cpu).zip(states) {
        g.sigterm();
        let log = g.log();
        let report: Value = log
            .lines()
            .find_map(|l| {
                serde_json::from_str::<Value>(l)
                    .ok()
                    .filter(|v| v.get("gateway").is_some())
            })
            .unwrap_or_else(|| panic!("{log}"));
        let r = &report["gateway"];
        let bytes_per_s = r["bytes_put"].as_f64().unwrap() / r["elapsed_s"].as_f64().unwrap();
        per_rig.push(serde_json::json!({
            "state": state,
            "cpu_fraction": c,
            "payload_bytes_per_s": bytes_per_s,
            "status_puts": r["status_puts"],
            "telemetry_puts": r["telemetry_puts"],
            "elapsed_s": r["elapsed_s"],
        }));
    }
    let out = serde_json::json!({
        "rigs": 4,
        "window_s": span,
        "gateways": per_rig,
        "view_cpu_fraction": view_cpu,
    });
    std::fs::write(
        dir.join("cost.json"),
        serde_json::to_string_pretty(&out).unwrap(),
    )
    .unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&out).unwrap());
}
