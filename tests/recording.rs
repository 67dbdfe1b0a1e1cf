//! Recordings end to end: `ehactl record` beside a real controller and plant over real
//! iceoryx2, read back by the Python `mcap` package (`tests/forge/check_recording.py`, a
//! reader nobody here wrote) and by the Python client's reader
//! (`clients/python/tests/test_recording.py`). A lockstep run is recorded whole and its
//! commands bit for bit; a recorder SIGKILLed mid-run costs the run nothing and leaves a file
//! readable up to the damage that `--repair` makes whole; a controller SIGKILLed mid-run
//! leaves the recorder running and its file complete; an unwritable folder and a full disk
//! fail the recorder, not the run. Each test has its own prefix and iceoryx2 root. Needs
//! `python3 -m pip install mcap==1.6.0`; fails (never skips) without it, except the full-disk
//! test, which needs root and `mount` and says so when it skips. No timing is asserted: the
//! limits below only catch hangs.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use common::scratch;

/// A hang guard, not a timing assertion.
const HANG: Duration = Duration::from_secs(120);

const INSTALL: &str = "python3 -m pip install mcap==1.6.0";

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_ehactl")
}

/// `config/rig.toml` with its own `[ipc]` root and prefix (and `extra`) in `dir`.
fn config(dir: &Path, kind: &str, extra: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    let prefix = ehactl::orchestrate::unique_prefix("rec", kind);
    text.push_str(&format!(
        "\n[ipc]\nroot_path = \"{}/\"\nprefix = \"{prefix}\"\n{extra}",
        dir.join("iox").display()
    ));
    std::fs::create_dir_all(dir.join("config")).unwrap();
    std::fs::copy(
        common::root().join("config/iceoryx2.toml"),
        dir.join("config/iceoryx2.toml"),
    )
    .unwrap();
    let p = dir.join("rig.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// `ehactl ROLE --config CFG --mode MODE --duration D --out OUT extra…` in `dir`, its stdout
/// and stderr in `dir/ROLE.out` and `dir/ROLE.err`.
fn spawn(
    dir: &Path,
    role: &str,
    cfg: &Path,
    mode: &str,
    duration: &str,
    out: &str,
    extra: &[&str],
) -> Child {
    Command::new(bin())
        .args([role, "--config", cfg.to_str().unwrap(), "--mode", mode])
        .args(["--duration", duration, "--out", out])
        .args(extra)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(dir.join(format!("{role}.out"))).unwrap())
        .stderr(std::fs::File::create(dir.join(format!("{role}.err"))).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {role}: {e}"))
}

/// What `role` printed (stdout then stderr).
fn said(dir: &Path, role: &str) -> String {
    let mut s = std::fs::read_to_string(dir.join(format!("{role}.out"))).unwrap_or_default();
    s += &std::fs::read_to_string(dir.join(format!("{role}.err"))).unwrap_or_default();
    s
}

/// Polls `cond` until it holds; panics (a hang) after [`HANG`].
fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    let give_up = Instant::now() + HANG;
    while !cond() {
        assert!(Instant::now() < give_up, "hung waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Waits for `child` to exit; kills it and panics on a hang.
fn finish(child: &mut Child, dir: &Path, role: &str) -> ExitStatus {
    let give_up = Instant::now() + HANG;
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > give_up {
            let _ = child.kill();
            panic!("{role} hung:\n{}", said(dir, role));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn assert_ok(s: ExitStatus, dir: &Path, role: &str) {
    assert!(s.success(), "{role} exited {s:?}:\n{}", said(dir, role));
}

/// Starts the recorder into `dir/out` and waits until its ports exist (`record.ready`).
fn start_recorder(dir: &Path, cfg: &Path, mode: &str, duration: &str, out: &str) -> Child {
    let mut rec = spawn(dir, "record", cfg, mode, duration, out, &[]);
    let ready = dir.join(out).join("record.ready");
    wait_until("record.ready", || {
        if let Some(s) = rec.try_wait().unwrap() {
            panic!("the recorder exited {s:?}:\n{}", said(dir, "record"));
        }
        ready.exists()
    });
    rec
}

/// The recording's first file, as the recorder named it in `record.ready`.
fn first_file(dir: &Path, out: &str) -> PathBuf {
    let text = std::fs::read_to_string(dir.join(out).join("record.ready")).unwrap();
    dir.join(text.trim())
}

fn json_file(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `tests/forge/check_recording.py REC --expect EXPECT`: the Python `mcap` package's facts;
/// fails on any mismatch with `expect`.
fn check(rec: &Path, expect: &Value) -> Value {
    let o: Output = Command::new("python3")
        .arg(common::root().join("tests/forge/check_recording.py"))
        .arg(rec)
        .args(["--expect", &expect.to_string()])
        .output()
        .unwrap_or_else(|e| panic!("python3 ({INSTALL}): {e}"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.code() != Some(2),
        "the Python mcap package is missing: {INSTALL}\n{stderr}"
    );
    let facts: Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("check_recording.py printed no JSON ({e}):\n{stderr}"));
    assert_eq!(
        facts["mismatches"],
        json!({}),
        "the Python mcap package disagrees about {}",
        rec.display()
    );
    assert!(o.status.success(), "{stderr}");
    facts
}

fn count(facts: &Value, topic: &str) -> u64 {
    facts["counts"][topic].as_u64().unwrap_or(0)
}

fn total(facts: &Value) -> u64 {
    facts["counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum()
}

/// The `u_v` and `seq` columns of a controller trace.
fn trace_u_v(p: &Path) -> Vec<(u64, f64)> {
    let text = std::fs::read_to_string(p).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (seq, u) = (col("seq"), col("u_v"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[seq].parse().unwrap(), f[u].parse().unwrap())
        })
        .collect()
}

fn signal(child: &Child, sig: &str) {
    let s = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(s.success(), "kill {sig}");
}

#[test]
fn a_lockstep_run_is_recorded_whole_and_its_commands_bit_for_bit() {
    let dir = scratch("rec-lockstep");
    let cfg = config(&dir, "ls", "");
    let mut rec = start_recorder(&dir, &cfg, "lockstep", "3s", "rec");
    let mut ctl = spawn(&dir, "controller", &cfg, "lockstep", "3s", "ctl", &[]);
    let mut plant = spawn(&dir, "plant", &cfg, "lockstep", "3s", "plant", &[]);
    assert_ok(finish(&mut plant, &dir, "plant"), &dir, "plant");
    assert_ok(finish(&mut ctl, &dir, "controller"), &dir, "controller");
    assert_ok(finish(&mut rec, &dir, "record"), &dir, "record");

    let cs = json_file(&dir.join("ctl/controller_summary.json"));
    let ps = json_file(&dir.join("plant/plant_summary.json"));
    let rs = json_file(&dir.join("rec/record_summary.json"));
    let cycles = cs["counters"]["cycles"].as_u64().unwrap();
    assert!(cycles > 2000, "{cycles} cycles");
    assert_eq!(cs["recording"]["recorder"], "recording", "{cs}");
    let facts = check(
        &dir.join("rec"),
        &json!({
            "complete": true,
            "undecodable": 0,
            "malformed": 0,
            "finished": true,
            "cycles": cycles,
            "counts./ehactl/cycle": cs["recording"]["journal_sent"],
            "counts./ehactl/telemetry": cs["telemetry_sent"],
            "seq./ehactl/cycle.gaps": 0,
            "seq./ehactl/telemetry.gaps": 0,
            "seq./ehactl/plant.gaps": 0,
            "seq./ehactl/cycle.restarts": 0,
            "summary.gaps": "0",
            "summary.cycles": cycles.to_string(),
            "run.mode": "lockstep",
            "run.layout_version": ehactl::wire::LAYOUT_VERSION.to_string(),
        }),
    );
    for (topic, schema) in [
        ("/ehactl/cycle", "ehactl.Cycle"),
        ("/ehactl/telemetry", "ehactl.Telemetry"),
        ("/ehactl/status", "ehactl.Status"),
        ("/ehactl/plant", "ehactl.PlantTruth"),
        ("/ehactl/events", "ehactl.Event"),
    ] {
        let c = &facts["channels"][topic];
        assert_eq!(c["schema"], schema, "{topic}");
        assert_eq!(c["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(c["message_encoding"], "json", "{topic}");
        assert!(count(&facts, topic) > 0, "{topic} has messages");
    }
    // The plant publishes sample k's truth after command k came, so its last one comes after
    // the controller's last journal frame; the recorder waits for the queues to be quiet
    // before it ends, so that one is recorded too.
    let truth_sent = ps["truth_sent"].as_u64().unwrap();
    let plant = count(&facts, "/ehactl/plant");
    assert_eq!(plant, truth_sent, "plant truth frames recorded vs sent");
    assert_eq!(facts["seq"]["/ehactl/plant"]["first"], 0);
    assert_eq!(facts["seq"]["/ehactl/plant"]["last"], plant - 1);
    assert!(
        facts["config_toml"].as_u64().unwrap() > 100,
        "config embedded"
    );
    assert_eq!(rs["gaps"], 0, "{rs}");
    assert_eq!(rs["cycles"], cycles, "{rs}");
    assert_eq!(rs["ended"], "finished", "{rs}");
    for (topic, n) in rs["messages"].as_object().unwrap() {
        assert_eq!(count(&facts, topic), n.as_u64().unwrap(), "{topic}");
    }

    // Every command, bit for bit, in the controller's order.
    let trace = trace_u_v(&dir.join("ctl/controller_trace.csv"));
    let u_v = facts["u_v"].as_array().unwrap();
    let seqs = facts["u_v_sample_seq"].as_array().unwrap();
    assert_eq!(u_v.len(), trace.len(), "commands recorded vs trace rows");
    for (i, ((seq, u), (py, s))) in trace.iter().zip(u_v.iter().zip(seqs)).enumerate() {
        let py: f64 = py.as_str().unwrap().parse().unwrap();
        assert_eq!(py.to_bits(), u.to_bits(), "row {i}: {py:?} vs {u:?}");
        assert_eq!(s.as_u64(), Some(*seq), "row {i}");
    }

    // The Python client's reader on the same recording.
    let o = Command::new("python3")
        .args([
            "-m",
            "unittest",
            "discover",
            "-s",
            "tests",
            "-p",
            "test_recording.py",
            "-v",
        ])
        .current_dir(common::root().join("clients/python"))
        .env("EHACTL_TEST_RECORDING", dir.join("rec"))
        .env("EHACTL_TEST_TRACE", dir.join("ctl/controller_trace.csv"))
        .env("EHACTL_TEST_COUNTS", facts["counts"].to_string())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "test_recording.py ({INSTALL}):\n{text}");
    assert!(
        text.contains("test_counts_and_commands_match_the_run") && !text.contains("skipped"),
        "the recording tests ran on the recording:\n{text}"
    );
}

#[test]
fn a_recorder_killed_mid_run_costs_the_run_nothing_and_repair_makes_its_file_whole() {
    let dir = scratch("rec-kill-recorder");
    let cfg = config(&dir, "kr", "[record]\nchunk_s = 0.2\n");
    let mut rec = start_recorder(&dir, &cfg, "timer", "6s", "rec");
    let file = first_file(&dir, "rec");
    let mut ctl = spawn(&dir, "controller", &cfg, "timer", "6s", "ctl", &[]);
    let mut plant = spawn(&dir, "plant", &cfg, "timer", "6s", "plant", &[]);
    // Two chunks closed, with the run's frames in them: they are in the file, whatever
    // happens next.
    wait_until("two closed chunks with cycles and plant truth", || {
        for (child, role) in [
            (&mut rec, "record"),
            (&mut ctl, "controller"),
            (&mut plant, "plant"),
        ] {
            if let Some(s) = child.try_wait().unwrap() {
                panic!(
                    "{role} exited {s:?} before the recorder was killed:\n{}",
                    said(&dir, role)
                );
            }
        }
        ehactl::record::file::read_file(&file).is_ok_and(|r| {
            r.chunks >= 2
                && r.topic("/ehactl/cycle").next().is_some()
                && r.topic("/ehactl/plant").next().is_some()
        })
    });
    let before = ehactl::record::file::read_file(&file)
        .unwrap()
        .messages
        .len() as u64;
    rec.kill().unwrap();
    rec.wait().unwrap();
    assert_ok(finish(&mut ctl, &dir, "controller"), &dir, "controller");
    assert_ok(finish(&mut plant, &dir, "plant"), &dir, "plant");

    let cs = json_file(&dir.join("ctl/controller_summary.json"));
    assert_eq!(cs["ended"], "end_of_run", "{cs}");
    assert_eq!(cs["state"], "running", "it kept controlling: {cs}");
    assert_eq!(cs["recording"]["recorder"], "lost", "{cs}");
    let ps = json_file(&dir.join("plant/plant_summary.json"));
    assert_eq!(ps["ended"], "done", "{ps}");

    // The Python mcap package reads every message up to the damage …
    let cut = check(
        &file,
        &json!({"complete": false, "undecodable": 0, "malformed": 0, "summary": null}),
    );
    assert!(cut["files"][0]["error"].is_string(), "{}", cut["files"]);
    let read = total(&cut);
    eprintln!(
        "recorder killed: {before} messages in closed chunks when killed, {read} readable, damage: {}",
        cut["files"][0]["error"]
    );
    assert!(
        read >= before,
        "{read} messages read, {before} were in closed chunks"
    );
    let ours = ehactl::record::file::read_file(&file).unwrap();
    assert!(ours.truncated.is_some());
    assert_eq!(
        ours.messages.len() as u64,
        read,
        "both readers stop at the damage"
    );
    assert!(count(&cut, "/ehactl/cycle") > 0 && count(&cut, "/ehactl/plant") > 0);

    // … and --repair makes a whole file of it that both read completely.
    let fixed = dir.join("fixed.mcap");
    let o = common::ehactl(
        &[
            "record",
            "--repair",
            file.to_str().unwrap(),
            "--out",
            fixed.to_str().unwrap(),
        ],
        &dir,
    );
    common::ok(&o);
    let whole = check(
        &fixed,
        &json!({"complete": true, "undecodable": 0, "counts": cut["counts"]}),
    );
    assert_eq!(whole["u_v"], cut["u_v"]);
    let ours = ehactl::record::file::read_file(&fixed).unwrap();
    assert!(ours.truncated.is_none(), "{:?}", ours.truncated);
    assert_eq!(ours.messages.len() as u64, read);
}

#[test]
fn a_controller_killed_mid_run_leaves_the_recorder_running_and_its_file_complete() {
    let dir = scratch("rec-kill-controller");
    let cfg = config(&dir, "kc", "[record]\nchunk_s = 0.2\n");
    let mut rec = start_recorder(&dir, &cfg, "timer", "4s", "rec");
    let file = first_file(&dir, "rec");
    let mut ctl = spawn(&dir, "controller", &cfg, "timer", "4s", "ctl", &[]);
    let mut plant = spawn(&dir, "plant", &cfg, "timer", "4s", "plant", &[]);
    let cycles_in = |f: &Path| {
        ehactl::record::file::read_file(f).map_or(0, |r| r.topic("/ehactl/cycle").count() as u64)
    };
    wait_until("cycles in the file", || cycles_in(&file) > 100);
    ctl.kill().unwrap();
    ctl.wait().unwrap();
    let seen = cycles_in(&file);
    eprintln!("controller killed: {seen} cycle messages in the file at the kill");
    let _ = finish(&mut plant, &dir, "plant");
    assert!(
        rec.try_wait().unwrap().is_none(),
        "the recorder waits for the controller's last frame:\n{}",
        said(&dir, "record")
    );
    signal(&rec, "-TERM");
    assert_ok(finish(&mut rec, &dir, "record"), &dir, "record");

    let rs = json_file(&dir.join("rec/record_summary.json"));
    assert_eq!(rs["ended"], "stopped", "{rs}");
    let facts = check(
        &dir.join("rec"),
        &json!({
            "complete": true,
            "undecodable": 0,
            "malformed": 0,
            "finished": false,
            "cycles": rs["cycles"],
            "seq./ehactl/cycle.gaps": rs["journal"]["gaps"],
            "seq./ehactl/cycle.first": 0,
            "summary.ended": "stopped",
        }),
    );
    assert!(count(&facts, "/ehactl/cycle") >= seen, "{facts}");
    assert_eq!(
        facts["seq"]["/ehactl/cycle"]["n"].as_u64(),
        Some(rs["journal"]["received"].as_u64().unwrap())
    );
}

#[test]
fn an_unwritable_folder_fails_the_recorder_not_the_run() {
    let dir = scratch("rec-unwritable");
    let cfg = config(&dir, "uw", "");
    // A file where the recording's folder would be: refused by root too.
    std::fs::write(dir.join("blocker"), "not a folder").unwrap();
    let mut rec = spawn(&dir, "record", &cfg, "lockstep", "2s", "blocker/rec", &[]);
    wait_until("the recorder's ports", || {
        if let Some(s) = rec.try_wait().unwrap() {
            panic!("the recorder exited {s:?}:\n{}", said(&dir, "record"));
        }
        said(&dir, "record").contains("not recording")
    });
    let mut ctl = spawn(&dir, "controller", &cfg, "lockstep", "2s", "ctl", &[]);
    let mut plant = spawn(&dir, "plant", &cfg, "lockstep", "2s", "plant", &[]);
    assert_ok(finish(&mut plant, &dir, "plant"), &dir, "plant");
    assert_ok(finish(&mut ctl, &dir, "controller"), &dir, "controller");
    let s = finish(&mut rec, &dir, "record");
    let text = said(&dir, "record");
    assert_eq!(s.code(), Some(1), "{text}");
    assert!(text.contains("blocker/rec"), "names the folder:\n{text}");

    let cs = json_file(&dir.join("ctl/controller_summary.json"));
    assert_eq!(cs["recording"]["recorder"], "failed", "{cs}");
    assert_eq!(cs["ended"], "end_of_run", "{cs}");
    assert_eq!(cs["state"], "running", "{cs}");
}

/// Unmounts on drop.
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_fails_the_recorder_mid_run_and_what_came_before_reads_back() {
    let dir = scratch("rec-full-disk");
    let disk = dir.join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m", "tmpfs"])
        .arg(&disk)
        .output();
    let _guard = match mounted {
        Ok(o) if o.status.success() => Mounted(disk.clone()),
        Ok(o) => {
            eprintln!(
                "skipped: a 2 MiB tmpfs needs root and mount: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            return;
        }
        Err(e) => {
            eprintln!("skipped: cannot run mount: {e}");
            return;
        }
    };
    let cfg = config(&dir, "fd", "");
    // 10 s of lockstep run is about twice what 2 MiB holds.
    let mut rec = start_recorder(&dir, &cfg, "lockstep", "10s", "disk/rec");
    let file = first_file(&dir, "disk/rec");
    let mut ctl = spawn(&dir, "controller", &cfg, "lockstep", "10s", "ctl", &[]);
    let mut plant = spawn(&dir, "plant", &cfg, "lockstep", "10s", "plant", &[]);
    assert_ok(finish(&mut plant, &dir, "plant"), &dir, "plant");
    assert_ok(finish(&mut ctl, &dir, "controller"), &dir, "controller");
    let s = finish(&mut rec, &dir, "record");
    let text = said(&dir, "record");
    assert_eq!(s.code(), Some(1), "{text}");
    assert!(text.contains("writing failed"), "{text}");

    let cs = json_file(&dir.join("ctl/controller_summary.json"));
    assert_eq!(cs["recording"]["recorder"], "failed", "{cs}");
    assert_eq!(cs["ended"], "end_of_run", "{cs}");
    assert_eq!(cs["state"], "running", "{cs}");
    let cycles = cs["counters"]["cycles"].as_u64().unwrap();

    let facts = check(
        &file,
        &json!({
            "complete": false,
            "undecodable": 0,
            "malformed": 0,
            "seq./ehactl/cycle.first": 0,
            "seq./ehactl/cycle.gaps": 0,
            "seq./ehactl/plant.gaps": 0,
        }),
    );
    let got = facts["cycles"].as_u64().unwrap();
    eprintln!("full disk: {got} of {cycles} cycles readable");
    assert!(
        got > 100 && got < cycles,
        "{got} of {cycles} cycles before the disk filled"
    );
    let ours = ehactl::record::file::read_file(&file).unwrap();
    assert_eq!(
        ours.messages.len() as u64,
        total(&facts),
        "both readers agree"
    );
}
