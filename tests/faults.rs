//! Faults : one test per fault class of items 3–5, each run through the
//! real processes over real iceoryx2 (`ehactl demo`, or plant and controller started by hand),
//! asserting the detection — which state, after how many cycles — and that no non-finite or
//! out-of-limit command was ever published or applied. No wall-clock time is asserted: value
//! faults run in lockstep (deterministic to the cycle), clock faults count cycles.
//!
//! The kill tests run `EHACTL_KILL_TRIALS` trials each (2 in the suite; 20 by hand:
//! `EHACTL_KILL_TRIALS=20 cargo test --release --test faults kill -- --nocapture`).

mod common;

use common::{ehactl, ok};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;

/// Clock-driven runs share CPU 1 at SCHED_FIFO: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_ehactl")
}

/// `config/rig.toml` plus `extra` TOML, written into `dir`.
fn config(dir: &Path, extra: &str) -> PathBuf {
    config_on(dir, RIG, extra)
}

/// One axis: `config/rig.toml`.
const RIG: &str = "rig.toml";
/// Six axes of different payloads in one loop: `config/rig-6axis.toml`.
const SIX: &str = "rig-6axis.toml";

/// `config/<preset>` plus `extra` TOML, written into `dir`.
fn config_on(dir: &Path, preset: &str, extra: &str) -> PathBuf {
    let mut text = std::fs::read_to_string(common::root().join("config").join(preset)).unwrap();
    text.push('\n');
    text.push_str(extra);
    let p = dir.join(preset);
    std::fs::write(&p, text).unwrap();
    p
}

fn json(p: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())),
    )
    .unwrap()
}

fn csv(p: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// A demo run: its `summary.json` and folder.
struct Run {
    dir: PathBuf,
    s: Value,
}

impl Run {
    fn controller(&self) -> &Value {
        &self.s["controller"]
    }
    fn plant(&self) -> &Value {
        &self.s["plant"]
    }
    fn transitions(&self) -> Vec<(String, String, u64, u64)> {
        self.controller()["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| {
                (
                    t["to"].as_str().unwrap().to_string(),
                    t["fault"].as_str().unwrap().to_string(),
                    t["sample_seq"].as_u64().unwrap(),
                    t["cycle"].as_u64().unwrap(),
                )
            })
            .collect()
    }
    /// The first entry into SafeHold: (fault, sample seq).
    fn first_hold(&self) -> Option<(String, u64)> {
        self.transitions()
            .into_iter()
            .find(|t| t.0 == "safe_hold")
            .map(|t| (t.1, t.2))
    }
    fn rejections(&self, class: &str) -> u64 {
        self.controller()["rejections"][class].as_u64().unwrap()
    }
    /// No command published or applied was non-finite or beyond the limits.
    fn assert_commands_safe(&self, u_max: f64) {
        assert_eq!(self.controller()["commands_out_of_limits"], 0, "{}", self.s);
        assert_eq!(self.plant()["bad_commands"], 0, "{}", self.s);
        for row in csv(&self.dir.join("controller/controller_trace.csv")) {
            assert!(
                row[3].is_finite() && row[3].abs() <= u_max,
                "published {row:?}"
            );
        }
        for row in csv(&self.dir.join("plant/plant_trace.csv")) {
            assert!(
                row[3].is_finite() && row[3].abs() <= u_max,
                "applied {row:?}"
            );
        }
    }
}

fn demo(name: &str, mode: &str, duration: &str, extra: &str, faults: &[&str]) -> Run {
    demo_on(RIG, name, mode, duration, extra, faults)
}

fn demo_on(
    preset: &str,
    name: &str,
    mode: &str,
    duration: &str,
    extra: &str,
    faults: &[&str],
) -> Run {
    let dir = common::scratch(&format!("faults-{name}"));
    let cfg = config_on(&dir, preset, extra);
    let mut args = vec![
        "demo",
        "--mode",
        mode,
        "--duration",
        duration,
        "--out",
        "run",
        "--config",
        cfg.to_str().unwrap(),
    ];
    for f in faults {
        args.extend(["--fault", f]);
    }
    let o = ehactl(&args, &dir);
    let run = dir.join("run");
    let run = Run {
        s: json(&run.join("summary.json")),
        dir: run,
    };
    // A run the controller ended in SafeHold is judged bad: exit 5, the reason in the
    // summary's verdict.
    if run.controller()["state"] == "safe_hold" {
        assert_eq!(o.status.code(), Some(5), "{}", run.s);
        let want = format!(
            "the controller ended in SafeHold (fault {})",
            run.controller()["fault"].as_str().unwrap()
        );
        assert_eq!(run.s["verdict"]["ok"], false, "{}", run.s);
        assert!(
            run.s["verdict"]["reasons"]
                .as_array()
                .unwrap()
                .iter()
                .any(|r| r == want.as_str()),
            "{}",
            run.s
        );
    } else {
        ok(&o);
    }
    run
}

fn lockstep(name: &str, extra: &str, faults: &[&str]) -> Run {
    demo(name, "lockstep", "1.5s", extra, faults)
}

/// [`lockstep`] on the six-axis preset.
fn lockstep6(name: &str, extra: &str, faults: &[&str]) -> Run {
    demo_on(
        SIX,
        &format!("six-{name}"),
        "lockstep",
        "1.5s",
        extra,
        faults,
    )
}

/// A `[[faults]]` table: `kind` at `at_s` for `frames` frames on `axis`.
fn fault_on(kind: &str, at_s: f64, frames: u64, axis: u32) -> String {
    format!("[[faults]]\nkind = \"{kind}\"\nat_s = {at_s}\nframes = {frames}\naxis = {axis}\n")
}

/// `[[safety.limits]]` for six axes: the defaults on axes 0–4, `axis5` (TOML keys) on axis 5.
fn limits_on_axis_5(axis5: &str) -> String {
    let mut t = "[[safety.limits]]\n".repeat(5);
    t.push_str("[[safety.limits]]\n");
    t.push_str(axis5);
    t.push('\n');
    t
}

// ---- item 3: input validation, one class each (lockstep: exact to the cycle) ---------------

/// `trip_after` (5) refusals in a row trip SafeHold(sensor invalid) on the 5th refused frame;
/// the refused frames never reach the command (the plant gets the safe command from then on).
fn assert_trips_on_fifth(run: &Run, first_bad: u64) {
    assert_eq!(
        run.first_hold(),
        Some(("sensor_invalid".to_string(), first_bad + 4)),
        "{:?}",
        run.transitions()
    );
    assert!(run.plant()["not_running_answers"].as_u64().unwrap() > 0);
    run.assert_commands_safe(10.0);
}

#[test]
fn a_nan_burst_is_refused_and_trips_safe_hold_after_trip_after_frames() {
    let run = lockstep("nan", "", &["nan@0.5s:10"]);
    assert_eq!(run.rejections("non_finite"), 10);
    assert_trips_on_fifth(&run, 500);
}

#[test]
fn an_infinite_pressure_is_refused() {
    let run = lockstep("inf", "", &["inf@0.5s:5"]);
    assert_eq!(run.rejections("non_finite"), 5);
    assert_trips_on_fifth(&run, 500);
}

#[test]
fn a_single_spike_is_refused_without_tripping_and_never_reaches_the_command() {
    let run = lockstep("spike", "", &["spike@0.5s"]);
    assert_eq!(run.rejections("out_of_range"), 1);
    assert_eq!(run.first_hold(), None);
    // The row of the spiked frame: held command, no estimate (the pipeline never saw it),
    // and the same command as the frame before.
    let rows = csv(&run.dir.join("controller/controller_trace.csv"));
    let i = rows.iter().position(|r| r[0] == 500.0).unwrap();
    assert!(rows[i][1].is_nan(), "{:?}", rows[i]);
    assert_eq!(rows[i][3], rows[i - 1][3], "the previous command is held");
    assert_eq!(rows[i][11], 2.0, "still Running");
    run.assert_commands_safe(10.0);
}

#[test]
fn spikes_in_a_row_trip_safe_hold() {
    let run = lockstep("spikes", "", &["spike@0.5s:8"]);
    assert_eq!(run.rejections("out_of_range"), 8);
    assert_trips_on_fifth(&run, 500);
}

#[test]
fn a_seq_regression_a_duplicate_a_jump_and_a_time_step_back_are_each_refused_once() {
    let run = lockstep(
        "seq",
        "",
        &[
            "seq_back@0.3s",
            "duplicate@0.5s",
            "seq_jump@0.7s",
            "time_back@0.9s",
        ],
    );
    for class in ["out_of_order", "duplicate", "jump", "time_backwards"] {
        assert_eq!(run.rejections(class), 1, "{class}: {}", run.s);
    }
    assert_eq!(run.first_hold(), None, "single refusals do not trip");
    // Each fault replaced one honest frame, whose `seq` the controller then never saw.
    assert_eq!(run.controller()["counters"]["lost_frames"], 4);
    run.assert_commands_safe(10.0);
}

#[test]
fn a_wrong_layout_version_is_refused() {
    let run = lockstep("layout", "", &["layout@0.5s:5"]);
    assert_eq!(run.rejections("layout"), 5);
    assert_trips_on_fifth(&run, 500);
}

#[test]
fn a_reading_the_driver_flags_invalid_is_refused() {
    let run = lockstep("flag", "", &["flag@0.5s:5"]);
    assert_eq!(run.rejections("flagged"), 5);
    assert_trips_on_fifth(&run, 500);
}

// ---- item 3 with six axes (config/rig-6axis.toml): a refusal for one axis's values is the
// whole frame's; the 5th in a row takes every axis to SafeHold ---------------------------------

#[test]
fn six_axes_a_nan_burst_on_axis_5_trips_the_whole_rig_after_trip_after_frames() {
    let run = lockstep6("nan", &fault_on("nan", 0.5, 10, 5), &[]);
    assert_eq!(run.rejections("non_finite"), 10);
    assert_eq!(run.controller()["axes"], 6, "{}", run.s);
    assert_eq!(run.controller()["fault_axis"], 5, "{}", run.s);
    // Axis 0 is healthy: its commands show the whole rig held (the safe command from the trip).
    assert_trips_on_fifth(&run, 500);
    let plant = csv(&run.dir.join("plant/plant_trace.csv"));
    assert!(
        plant.iter().filter(|r| r[0] > 505.0).all(|r| r[3] == 0.0),
        "axis 0 gets its safe command once the rig holds"
    );
}

#[test]
fn six_axes_an_infinite_pressure_on_axis_0_and_a_flagged_axis_3_are_refused() {
    let run = lockstep6("inf", "", &["inf@0.5s:5"]);
    assert_eq!(run.rejections("non_finite"), 5);
    assert_trips_on_fifth(&run, 500);
    assert_eq!(run.controller()["fault_axis"], 0, "{}", run.s);
    let run = lockstep6("flag", &fault_on("flag", 0.5, 5, 3), &[]);
    assert_eq!(run.rejections("flagged"), 5);
    assert_trips_on_fifth(&run, 500);
    assert_eq!(run.controller()["fault_axis"], 3, "{}", run.s);
}

#[test]
fn six_axes_a_single_spike_on_axis_2_is_refused_without_tripping() {
    let run = lockstep6("spike", &fault_on("spike", 0.5, 1, 2), &[]);
    assert_eq!(run.rejections("out_of_range"), 1);
    assert_eq!(run.first_hold(), None);
    // The whole frame is refused: axis 0's row of it holds the previous command too.
    let rows = csv(&run.dir.join("controller/controller_trace.csv"));
    let i = rows.iter().position(|r| r[0] == 500.0).unwrap();
    assert!(rows[i][1].is_nan(), "{:?}", rows[i]);
    assert_eq!(rows[i][3], rows[i - 1][3], "the previous command is held");
    assert_eq!(rows[i][11], 2.0, "still Running");
    run.assert_commands_safe(10.0);
}

#[test]
fn six_axes_a_wrong_layout_version_is_refused() {
    let run = lockstep6("layout", "", &["layout@0.5s:5"]);
    assert_eq!(run.rejections("layout"), 5);
    assert_trips_on_fifth(&run, 500);
    assert!(
        run.controller()["fault_axis"].is_null(),
        "a wrong layout is no axis's: {}",
        run.s
    );
}

// ---- item 4: the other injected faults ------------------------------------------------------

#[test]
fn a_frozen_sensor_is_refused_after_frozen_after_frames_and_trips() {
    let run = lockstep("freeze", "", &["freeze@0.5s:400"]);
    // Frames 501…599 repeat the first frozen one 1…99 times (accepted); the 100th repeat,
    // frame 600, is refused, and the 5th refusal trips.
    assert_eq!(
        run.first_hold(),
        Some(("sensor_invalid".to_string(), 604)),
        "{:?}",
        run.transitions()
    );
    assert!(run.rejections("frozen") >= 5);
    run.assert_commands_safe(10.0);
}

#[test]
fn position_pressure_and_command_limits_trip_safe_hold() {
    // The reference moves 0 → 50 mm in the first second.
    let run = lockstep("pos", "[[safety.limits]]\ny_max_m = 0.03\n", &[]);
    let (fault, seq) = run.first_hold().unwrap();
    assert_eq!(fault, "position_limit");
    let plant = csv(&run.dir.join("plant/plant_trace.csv"));
    let y_at = |k: u64| plant.iter().find(|r| r[0] == k as f64).unwrap()[2];
    assert!(y_at(seq) > 0.0299, "tripped where y reached the limit");
    assert!(y_at(seq - 20) < 0.03, "and not long before");
    run.assert_commands_safe(10.0);

    let run = lockstep("pressure", "[[safety.limits]]\np_l_abs_max_pa = 5e5\n", &[]);
    assert_eq!(run.first_hold().unwrap().0, "pressure_limit");
    run.assert_commands_safe(10.0);

    let run = lockstep("command", "[[safety.limits]]\nu_abs_max_v = 0.5\n", &[]);
    assert_eq!(run.first_hold().unwrap().0, "command_limit");
    // The over-limit command was never published.
    run.assert_commands_safe(0.5);
}

#[test]
fn auto_rearm_restarts_the_reference_at_the_measured_position_without_a_jump() {
    let run = lockstep(
        "rearm",
        "[safety]\nauto_rearm_after_s = 0.2\n",
        &["nan@0.5s:10"],
    );
    let t = run.transitions();
    let hold = t.iter().position(|x| x.0 == "safe_hold").unwrap();
    assert_eq!(t[hold].2, 504);
    assert_eq!(t[hold + 1].0, "armed");
    assert_eq!(t[hold + 2].0, "running");
    let back = t[hold + 2].2;
    assert_eq!(
        t[hold + 2].3 - t[hold].3,
        200,
        "re-armed 200 cycles (0.2 s) after the trip"
    );
    assert_eq!(run.controller()["supervisor"]["auto_rearms"], 1);
    let rows = csv(&run.dir.join("controller/controller_trace.csv"));
    let plant = csv(&run.dir.join("plant/plant_trace.csv"));
    let i = rows.iter().position(|r| r[0] == back as f64).unwrap();
    let y = plant.iter().find(|r| r[0] == back as f64).unwrap()[2];
    assert!(
        (rows[i][1] - y).abs() < 1e-4,
        "the reference starts at the measured position: ref {} y {y}",
        rows[i][1]
    );
    assert!(
        rows[i][3].abs() < 1.0,
        "no jump in the command: {}",
        rows[i][3]
    );
    run.assert_commands_safe(10.0);
}

#[test]
fn dropped_frames_are_counted_lost_and_a_stopped_sensor_trips_stale() {
    let _s = serial();
    let run = demo("drop", "timer", "1.5s", "", &["drop@0.5s:5"]);
    assert!(
        run.controller()["counters"]["lost_frames"]
            .as_u64()
            .unwrap()
            >= 5,
        "{}",
        run.s
    );
    run.assert_commands_safe(10.0);

    let run = demo("stop", "timer", "1.5s", "", &["stop@0.5s"]);
    let t = run.transitions();
    let hold = t
        .iter()
        .find(|x| x.0 == "safe_hold")
        .unwrap_or_else(|| panic!("{t:?}"));
    assert_eq!(hold.1, "sensor_stale");
    assert!(
        hold.2 < 500,
        "the last frame seen came before the stop: {hold:?}"
    );
    // The plant's watchdog latched its safe command too (no frames, no answers).
    assert!(run.plant()["watchdog_trips"].as_u64().unwrap() >= 1);
    run.assert_commands_safe(10.0);
}

#[test]
fn delayed_frames_are_stale_cycles_not_a_fault() {
    let _s = serial();
    let run = demo("delay", "timer", "1.5s", "", &["delay@0.5s:30:3000"]);
    let c = run.controller();
    assert!(c["counters"]["stale_cycles"].as_u64().unwrap() >= 30, "{c}");
    assert!(
        c["sample_age"]["max_ns"].as_u64().unwrap() >= 3_000_000,
        "{c}"
    );
    run.assert_commands_safe(10.0);
}

#[test]
fn injected_overruns_are_skipped_and_counted_and_trip_after_overrun_trip_after() {
    let _s = serial();
    let run = demo("overrun", "timer", "1.5s", "", &["overrun@0.5s:40:1500"]);
    let c = run.controller();
    assert!(
        c["counters"]["skipped_periods"].as_u64().unwrap() >= 10,
        "{c}"
    );
    assert!(c["counters"]["overruns"].as_u64().unwrap() >= 10, "{c}");
    assert_eq!(run.first_hold().map(|h| h.0), Some("overruns".to_string()));
    run.assert_commands_safe(10.0);
}

/// A sensor frozen on one axis of six must trip like a frozen sensor of one axis. Today the
/// validator counts a frame as frozen only when every channel of every axis repeats
/// (src/safety/validate.rs, `Validator::frozen`), so axis 4 frozen among five live axes is
/// never refused; its controller then drives it against the limit (SafeHold(position_limit)
/// at sample 900 instead of SafeHold(sensor_invalid) at 604). The fix: a run count per axis.
#[test]
fn six_axes_a_frozen_sensor_on_axis_4_trips() {
    let run = lockstep6("freeze", &fault_on("freeze", 0.5, 400, 4), &[]);
    assert_eq!(
        run.first_hold(),
        Some(("sensor_invalid".to_string(), 604)),
        "{:?}",
        run.transitions()
    );
    assert!(run.rejections("frozen") >= 5);
    run.assert_commands_safe(10.0);
}

#[test]
fn six_axes_position_pressure_and_command_limits_of_axis_5_trip_safe_hold() {
    // Every axis follows the same 0 → 50 mm move; only axis 5's limit is in the way.
    let run = lockstep6("pos", &limits_on_axis_5("y_max_m = 0.03"), &[]);
    let (fault, seq) = run.first_hold().unwrap();
    assert_eq!(fault, "position_limit");
    let plant = csv(&run.dir.join("plant/plant_trace.csv"));
    let y0_at = |k: u64| plant.iter().find(|r| r[0] == k as f64).unwrap()[2];
    assert!(
        (0.025..0.035).contains(&y0_at(seq)),
        "axis 0, on the same reference, is near 30 mm too: {}",
        y0_at(seq)
    );
    assert!(
        plant
            .iter()
            .filter(|r| r[0] > seq as f64 + 1.0)
            .all(|r| r[3] == 0.0),
        "axis 0 gets its safe command once axis 5 tripped"
    );
    assert_eq!(run.controller()["fault_axis"], 5, "{}", run.s);
    run.assert_commands_safe(10.0);

    let run = lockstep6("pressure", &limits_on_axis_5("p_l_abs_max_pa = 5e5"), &[]);
    assert_eq!(run.first_hold().unwrap().0, "pressure_limit");
    assert_eq!(run.controller()["fault_axis"], 5, "{}", run.s);
    run.assert_commands_safe(10.0);

    let run = lockstep6("command", &limits_on_axis_5("u_abs_max_v = 0.5"), &[]);
    assert_eq!(run.first_hold().unwrap().0, "command_limit");
    assert_eq!(run.controller()["fault_axis"], 5, "{}", run.s);
    run.assert_commands_safe(10.0);
}

/// The whole story with real processes (plant and controller started by hand, in lockstep so
/// the sample of the fault is exact and no overrun can come first): a NaN burst on axis 5 of 6
/// takes the whole rig to SafeHold, every axis gets its safe command, and the status frame
/// the controller publishes names axis 5 as the cause and counts the refusals and the fault
/// against axis 5 alone (axes 0–4 are not blamed).
#[test]
fn six_axes_a_fault_on_axis_5_is_named_in_the_status_frame_and_no_other_axis_is_blamed() {
    let dir = common::scratch("faults-six-status");
    let cfg = config_on(&dir, SIX, &fault_on("nan", 0.5, 10, 5));
    let prefix = format!("ehactl-six-{}", std::process::id());
    // Long enough to read the status while the rig holds (lockstep runs faster than real time).
    let args = |what: &str, out: &str| -> Vec<String> {
        let mut a = process(what, &prefix, &cfg, "20s", out);
        a[2] = "lockstep".into();
        a
    };
    let mut ctl = start(&args("controller", "c"), &dir, "c.log");
    let mut plant = start(&args("plant", "p"), &dir, "p.log");
    let text = await_state(&prefix, "SafeHold", &dir);
    assert!(text.contains("fault sensor_invalid"), "{text}");
    // The status frame itself, read as `ehactl status` reads it; once the burst is over
    // (10 frames from 0.5 s) its counts are final.
    let (loaded, _) =
        ehactl::config::load::<ehactl::config::closed_loop::ClosedLoopConfig>(&cfg).unwrap();
    let mut ipc = loaded.ipc.clone();
    ipc.prefix = prefix.clone();
    let start_t = Instant::now();
    let s = loop {
        let s = ehactl::process::operator::read_status(&ipc, Duration::from_secs(2)).unwrap();
        if s.axes[5].refused >= 10 || start_t.elapsed() > Duration::from_secs(10) {
            break s;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    // An interrupted run ends cleanly and writes its summaries (docs/reliability.md).
    plant.sigterm();
    ctl.sigterm();
    assert_eq!(s.state, ehactl::wire::ControllerState::SafeHold as u32);
    assert_eq!(s.fault_code, ehactl::wire::FaultCode::SensorInvalid as u32);
    assert_eq!((s.axis_count, s.fault_axis), (6, 5), "{s:?}");
    for i in 0..6 {
        let want = if i == 5 { (10, 1) } else { (0, 0) };
        assert_eq!(
            (s.axes[i].refused, s.axes[i].faults),
            want,
            "axis {i}: {:?}",
            s.axes[i]
        );
        assert_eq!(s.axes[i].u_v, 0.0, "axis {i} on its safe command");
    }
    assert!(
        s.axes[6..]
            .iter()
            .all(|a| *a == ehactl::wire::StatusAxis::ZERO)
    );
    let c = json(&dir.join("c/controller_summary.json"));
    let hold = c["transitions"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["to"] == "safe_hold")
        .cloned()
        .unwrap_or_else(|| panic!("{c}"));
    assert_eq!(hold["fault"], "sensor_invalid", "{c}");
    assert_eq!(c["fault_axis"], 5, "{c}");
    assert_eq!(c["commands_out_of_limits"], 0, "{c}");
    let p = json(&dir.join("p/plant_summary.json"));
    assert_eq!(p["bad_commands"], 0, "{p}");
}

// ---- item 5: kills and restarts, and the operator's stop and re-arm -------------------------

struct Proc(Option<Child>);

impl Proc {
    fn start(args: &[&str], dir: &Path, log: &str) -> Self {
        let f = std::fs::File::create(dir.join(log)).unwrap();
        Proc(Some(
            Command::new(exe())
                .args(args)
                .current_dir(dir)
                .stdin(Stdio::null())
                .stdout(f.try_clone().unwrap())
                .stderr(f)
                .spawn()
                .unwrap(),
        ))
    }
    fn sigkill(&mut self) {
        if let Some(mut c) = self.0.take() {
            c.kill().unwrap();
            c.wait().unwrap();
        }
    }
    fn sigterm(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status();
            let start = Instant::now();
            while c.try_wait().unwrap().is_none() {
                assert!(start.elapsed() < Duration::from_secs(20), "did not stop");
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    fn wait(&mut self) -> bool {
        self.0
            .take()
            .is_none_or(|mut c| c.wait().unwrap().success())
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

fn trials() -> usize {
    std::env::var("EHACTL_KILL_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2)
}

fn process(what: &str, prefix: &str, cfg: &Path, duration: &str, out: &str) -> Vec<String> {
    [
        what,
        "--mode",
        "timer",
        "--prefix",
        prefix,
        "--duration",
        duration,
        "--out",
        out,
        "--config",
        cfg.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

fn start(args: &[String], dir: &Path, log: &str) -> Proc {
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    Proc::start(&a, dir, log)
}

/// Wait until `ehactl status` reports `state` (the controller is up and there).
fn await_state(prefix: &str, state: &str, dir: &Path) -> String {
    let start = Instant::now();
    loop {
        let o = ehactl(&["status", "--prefix", prefix, "--timeout-s", "1"], dir);
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        if text.contains(&format!("state {state},")) {
            return text;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "never {state}: {text}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn killing_the_controller_latches_the_plants_safe_command_and_a_restart_reconnects() {
    let _s = serial();
    for trial in 0..trials() {
        let dir = common::scratch(&format!("faults-kill-controller-{trial}"));
        let cfg = config(&dir, "");
        let prefix = format!("ehactl-killc-{}-{trial}", std::process::id());
        let mut plant = start(&process("plant", &prefix, &cfg, "4s", "p"), &dir, "p.log");
        let mut ctl = start(
            &process("controller", &prefix, &cfg, "4s", "c1"),
            &dir,
            "c1.log",
        );
        await_state(&prefix, "Running", &dir);
        std::thread::sleep(Duration::from_millis(300));
        ctl.sigkill();
        std::thread::sleep(Duration::from_millis(300));
        // A new controller on the same prefix, no clean-up by hand.
        let mut again = start(
            &process("controller", &prefix, &cfg, "4s", "c2"),
            &dir,
            "c2.log",
        );
        assert!(plant.wait(), "plant failed: {}", read(&dir.join("p.log")));
        again.sigterm();
        let p = json(&dir.join("p/plant_summary.json"));
        assert!(
            p["watchdog_trips"].as_u64().unwrap() >= 1,
            "trial {trial}: {p}"
        );
        // From the latch on, only the safe command was applied, until the new controller ran.
        let rows = csv(&dir.join("p/plant_trace.csv"));
        let first = rows.iter().position(|r| r[4] == 1.0).unwrap();
        let released = rows[first..].iter().position(|r| r[4] == 0.0);
        assert!(
            released.is_some(),
            "trial {trial}: the restarted controller took over"
        );
        for r in &rows[first..first + released.unwrap()] {
            assert_eq!(
                r[3], 0.0,
                "trial {trial}: latched rows apply the safe command"
            );
        }
        assert_eq!(p["bad_commands"], 0);
        let c2 = json(&dir.join("c2/controller_summary.json"));
        let t = c2["transitions"].as_array().unwrap();
        assert!(
            t.iter().any(|x| x["to"] == "running"),
            "trial {trial}: the restarted controller ran: {c2}"
        );
        println!(
            "trial {trial}: plant latched {} ns after the last fresh command",
            p["watchdog_worst_ns"]
        );
    }
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_default()
}

#[test]
fn killing_the_plant_puts_the_controller_in_stale_safe_hold_and_a_restarted_plant_is_picked_up() {
    let _s = serial();
    for trial in 0..trials() {
        let dir = common::scratch(&format!("faults-kill-plant-{trial}"));
        let cfg = config(&dir, "");
        let prefix = format!("ehactl-killp-{}-{trial}", std::process::id());
        let mut ctl = start(
            &process("controller", &prefix, &cfg, "3s", "c"),
            &dir,
            "c.log",
        );
        let mut plant = start(&process("plant", &prefix, &cfg, "3s", "p1"), &dir, "p1.log");
        await_state(&prefix, "Running", &dir);
        std::thread::sleep(Duration::from_millis(300));
        plant.sigkill();
        let text = await_state(&prefix, "SafeHold", &dir);
        assert!(text.contains("fault sensor_stale"), "trial {trial}: {text}");
        // A restarted plant (seq from 0 again), then the operator's re-arm.
        let mut again = start(&process("plant", &prefix, &cfg, "1s", "p2"), &dir, "p2.log");
        let o = ehactl(&["rearm", "--prefix", &prefix], &dir);
        ok(&o);
        await_state(&prefix, "Running", &dir);
        assert!(
            again.wait(),
            "restarted plant failed: {}",
            read(&dir.join("p2.log"))
        );
        ctl.sigterm();
        let c = json(&dir.join("c/controller_summary.json"));
        let t: Vec<(String, String)> = c["transitions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| {
                (
                    x["to"].as_str().unwrap().to_string(),
                    x["fault"].as_str().unwrap().to_string(),
                )
            })
            .collect();
        let hold = t.iter().position(|x| x.0 == "safe_hold").unwrap();
        assert_eq!(t[hold].1, "sensor_stale", "trial {trial}: {t:?}");
        assert_eq!(t[hold + 1].0, "armed");
        assert_eq!(t[hold + 2].0, "running", "picked up again: {t:?}");
        assert_eq!(c["commands_out_of_limits"], 0);
    }
}

#[test]
fn an_operator_stop_holds_until_rearmed() {
    let _s = serial();
    let dir = common::scratch("faults-operator");
    let cfg = config(&dir, "[safety]\nauto_rearm_after_s = 0.05\n");
    let prefix = format!("ehactl-operator-{}", std::process::id());
    let mut args = process("controller", &prefix, &cfg, "3s", "c");
    args.push("--record".into());
    let mut ctl = start(&args, &dir, "c.log");
    let mut plant = start(&process("plant", &prefix, &cfg, "3s", "p"), &dir, "p.log");
    await_state(&prefix, "Running", &dir);
    ok(&ehactl(&["stop", "--prefix", &prefix], &dir));
    std::thread::sleep(Duration::from_millis(300));
    let text = await_state(&prefix, "SafeHold", &dir);
    assert!(
        text.contains("fault operator_stop"),
        "auto re-arm never undoes an operator stop: {text}"
    );
    ok(&ehactl(&["rearm", "--prefix", &prefix], &dir));
    await_state(&prefix, "Running", &dir);
    assert!(plant.wait());
    ctl.wait();
    let c = json(&dir.join("c/controller_summary.json"));
    assert_eq!(c["supervisor"]["rearms"], 1, "{c}");
    assert_eq!(c["supervisor"]["auto_rearms"], 0, "{c}");
    // The recording names who sent each request, then the controller taking it, by one id.
    let rec = ehactl::record::file::read_dir(&dir.join("c/record")).expect("a recording");
    let events: Vec<String> = rec
        .topic("/ehactl/events")
        .map(|m| serde_json::from_slice::<serde_json::Value>(&m.data).unwrap())
        .filter(|e| e["kind"] == "request")
        .map(|e| e["message"].as_str().unwrap().to_owned())
        .collect();
    let who = ehactl::process::param_client::who();
    let who = who.rsplit_once(" pid ").unwrap().0;
    for what in ["stop", "re-arm"] {
        let sent = events
            .iter()
            .find(|m| m.starts_with(&format!("{what} sent by {who} pid ")))
            .unwrap_or_else(|| panic!("no `{what} sent by {who}` in {events:?}"));
        let id = sent.rsplit_once("(id ").unwrap().1;
        assert!(
            events.contains(&format!("operator {what} (id {id}")),
            "{what}: {events:?}"
        );
    }
}

// ---- item 7: a short soak ---------------------------------------------------------------------

#[test]
fn a_short_lockstep_soak_loses_nothing_and_its_memory_stays_flat() {
    let dir = common::scratch("faults-soak");
    let o = ehactl(
        &[
            "soak",
            "--mode",
            "lockstep",
            "--duration",
            "120s",
            "--out",
            "s",
            "--quiet",
        ],
        &dir,
    );
    ok(&o);
    let s = json(&dir.join("s/soak_summary.json"));
    assert_eq!(s["samples"], 120_001, "{s}");
    assert_eq!(s["lost_frames"], 0, "{s}");
    assert_eq!(s["bad_commands"], 0, "{s}");
    assert_eq!(s["anything_lost"], false, "{s}");
    assert_eq!(s["state_changes"], 3, "Armed, Running, Stopped: {s}");
    assert!(!s["rss"].as_array().unwrap().is_empty(), "{s}");
    assert_eq!(s["controller_memory"]["grew"], false, "{s}");
    assert_eq!(s["plant_memory"]["grew"], false, "{s}");
}
