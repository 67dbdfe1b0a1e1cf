//! Replay and export of recordings made in the test, without the recorder process: a
//! controller core is driven over the simulated P1 rig in-process exactly as the shell drives
//! it (timer mode: stale cycles and overrun checks; lockstep: requests while idle), every
//! journal frame, telemetry frame and plant truth is written into an MCAP file as the
//! recorder writes them (`record::channels` messages, JSON), with the run's config embedded;
//! then the file is replayed and exported and the results compared with the run itself.

mod common;

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::controller::ControllerSettings;
use ehactl::config::live::{LiveConfig, parse_assignments};
use ehactl::config::realtime::Mode;
use ehactl::model::p1::P1Rig;
use ehactl::process::controller::ControllerCore;
use ehactl::record::channels::{
    self, CHANNELS, CycleMsg, ParamChangeMsg, ParamsMsg, PlantMsg, TelemetryMsg,
};
use ehactl::record::export::Exporter;
use ehactl::replay::recording::{
    Gap, ParamReplayError, RecordingReplayArgs, RecordingReplayError, replay, run_recording,
};
use ehactl::replay::source::{self, read_recording};
use ehactl::wire::{
    ControlFrame, ControlRequest, ControllerState, JournalFrame, LAYOUT_VERSION, PlantFrame,
    SensorFrame,
};

const T_S_NS: u64 = 1_000_000;
/// Unix epoch of the recordings' log times \[ns\].
const EPOCH_NS: u64 = 1_765_000_000_000_000_000;

/// A folder of its own under the target directory.
fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("replay_recording-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn base_dir() -> PathBuf {
    common::root().join("config")
}

/// What happens to sample `k` of a scripted run.
#[derive(Clone, Copy, Debug, Default)]
struct Script {
    /// Samples whose frames the plant withholds (a stale stretch).
    withhold: Option<(u64, u64)>,
    /// Operator re-arm at this step.
    rearm_at: Option<u64>,
    /// Operator stop at this step.
    stop_at: Option<u64>,
    /// A live parameter change (`[axis.]key=value` lines) handed to the core at this step's
    /// cycle boundary, as the parameter thread and the loop do, and its `/ehactl/params`
    /// record as the recorder writes it.
    param_at: Option<(u64, &'static str)>,
}

/// One message as the recorder would write it.
struct Msg {
    channel: usize,
    log_time_ns: u64,
    data: Vec<u8>,
}

/// A run driven in-process and what a recorder would have recorded.
struct Run {
    cfg: ClosedLoopConfig,
    messages: Vec<Msg>,
    /// Every journal frame, in order.
    journal: Vec<JournalFrame>,
    /// `plant_trace.csv` rows of the simulated plant (seq, t, y, u, latched).
    plant_rows: Vec<[f64; 5]>,
    core: ControllerCore,
}

impl Run {
    fn push<T: serde::Serialize>(&mut self, channel: usize, t_ns: u64, m: &T) {
        self.messages.push(Msg {
            channel,
            log_time_ns: EPOCH_NS + t_ns,
            data: serde_json::to_vec(m).unwrap(),
        });
    }

    fn journal(&mut self, t_wake: u64, finished: bool) {
        if let Some(j) = self.core.take_journal(t_wake, finished).copied() {
            self.journal.push(j);
            self.push(channels::CYCLE, t_wake + 20_000, &CycleMsg::from(&j));
        }
    }
}

fn request(kind: ControlRequest, id: u64) -> ControlFrame {
    ControlFrame {
        layout_version: LAYOUT_VERSION,
        request: kind as u32,
        request_id: id,
        t_request_ns: 0,
    }
}

/// Drive a core over the rig for `steps` periods in `mode`, as the controller's shell does.
fn drive(mode: Mode, steps: u64, script: Script, edit: impl FnOnce(&mut ClosedLoopConfig)) -> Run {
    let mut cfg = common::closed_loop("rig.toml");
    cfg.run.duration_s = steps as f64 * cfg.run.sample_period_s;
    cfg.run.transient_s = 0.5;
    edit(&mut cfg);
    let s = ControllerSettings::from_config(&cfg, &base_dir(), mode).unwrap();
    let PlantConfig::P1(p) = &cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    let mut rig = P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed);
    let safe = cfg.controller.safe_command_v;
    let ts = cfg.run.sample_period_s;
    let mut run = Run {
        core: ControllerCore::new(s.core, 1_000_000),
        cfg,
        messages: Vec::new(),
        journal: Vec::new(),
        plant_rows: Vec::new(),
    };
    // start_loop
    run.core.connected();
    run.core.announce(0);
    run.journal(0, false);
    let mut u_applied = safe;
    let mut ids = 0;
    let mut live = script.param_at.map(|_| {
        let l = LiveConfig::new(&run.cfg, &base_dir().join("rig.toml"), &base_dir()).unwrap();
        l.after_schedule(&run.cfg.schedule).unwrap().1
    });
    for k in 0..steps {
        let t_sample = k * T_S_NS;
        let t_wake = t_sample + 200_000;
        // The plant samples (its truth goes out with the frame).
        let z = rig.measure();
        let y_true = rig.state()[0];
        let mut pf = PlantFrame::zeroed();
        pf.axis_count = 1;
        pf.seq = k;
        pf.t_sample_ns = t_sample;
        pf.axes[0].y_true_m = y_true;
        pf.axes[0].u_applied_v = u_applied;
        run.push(channels::PLANT, t_sample + 10_000, &PlantMsg::from(&pf));
        let withheld = script.withhold.is_some_and(|(a, b)| (a..b).contains(&k));
        let frame = (!withheld).then(|| {
            let mut f = SensorFrame::zeroed();
            f.axis_count = 1;
            f.seq = k;
            f.t_sample_ns = t_sample;
            f.axes[0].y_m = z.y_m;
            f.axes[0].p_l_pa = z.p_l_pa;
            f.axes[0].v_e_v = z.v_e_v;
            f
        });
        // receive: requests, the announcement, the frame.
        for (at, kind) in [
            (script.rearm_at, ControlRequest::Rearm),
            (script.stop_at, ControlRequest::Stop),
        ] {
            if at == Some(k) {
                ids += 1;
                run.core.on_request(&request(kind, ids));
            }
        }
        if let (Some((at, text)), Some(l)) = (script.param_at, live.as_mut())
            && at == k
        {
            let p = l.prepare(&parse_assignments(text).unwrap()).unwrap();
            let mut c = (*p.change).clone();
            let v = run.core.take_change(&mut c).unwrap();
            let changes = p
                .entries
                .iter()
                .map(|e| ParamChangeMsg {
                    key: e.key.clone(),
                    axis: e.axis,
                    old: e.old.clone(),
                    new: e.new.clone(),
                })
                .collect();
            l.commit(p, v);
            let t_first = t_wake + 1_000;
            run.push(
                channels::PARAMS,
                t_first,
                &ParamsMsg {
                    version: v,
                    source: "request".into(),
                    who: "test pid 1".into(),
                    first_seq: Some(k),
                    t_request_ns: t_wake - 100_000,
                    t_first_ns: t_first,
                    request_id: 77,
                    changes,
                },
            );
        }
        if mode != Mode::Lockstep || frame.is_some() {
            run.core.announce(t_wake);
        }
        match frame {
            Some(f) => {
                let t_taken = t_wake + 1_000;
                run.core.on_frame(&f, t_taken);
                let t_command = t_taken + 5_000 + (k % 7) * 100;
                let c = *run.core.stamp_command(t_command);
                if let Some(tm) = run.core.fill_telemetry(t_wake, t_command).copied() {
                    run.push(
                        channels::TELEMETRY,
                        t_command + 5_000,
                        &TelemetryMsg::from(&tm),
                    );
                }
                if mode != Mode::Lockstep {
                    run.core.on_overrun(false);
                }
                run.core.end_cycle();
                u_applied = if c.controller_state == ControllerState::Running as u32 {
                    c.axes[0].u_v
                } else {
                    safe
                };
            }
            None if mode != Mode::Lockstep => {
                if run.core.on_stale_cycle() {
                    run.core.announce(t_wake);
                }
                run.core.end_cycle();
                if run.core.state() != ControllerState::Running {
                    u_applied = safe;
                }
            }
            None => {}
        }
        run.journal(t_wake, false);
        run.plant_rows
            .push([k as f64, k as f64 * ts, y_true, u_applied, 0.0]);
        rig.step(u_applied);
    }
    let t_end = steps * T_S_NS;
    run.journal(t_end, true);
    run.core.finish(t_end);
    run
}

/// Write `messages` into one MCAP file at `path` with `config_toml` embedded (metadata
/// `ehactl.run`, key `config_toml`), zstd chunks.
fn write_mcap(path: &Path, messages: &[Msg], config_toml: Option<&str>) {
    let f = std::fs::File::create(path).unwrap();
    let mut w = mcap::Writer::new(BufWriter::new(f)).unwrap();
    if let Some(toml) = config_toml {
        w.write_metadata(&mcap::records::Metadata {
            name: "ehactl.run".into(),
            metadata: BTreeMap::from([("config_toml".to_string(), toml.to_string())]),
        })
        .unwrap();
    }
    let mut ids = Vec::new();
    for c in &CHANNELS {
        let schema = serde_json::to_vec(&(c.schema)()).unwrap();
        let sid = w
            .add_schema(c.schema_name, channels::SCHEMA_ENCODING, &schema)
            .unwrap();
        ids.push(
            w.add_channel(sid, c.topic, channels::MESSAGE_ENCODING, &BTreeMap::new())
                .unwrap(),
        );
    }
    let mut seqs = [0u32; CHANNELS.len()];
    for m in messages {
        seqs[m.channel] += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ids[m.channel],
                sequence: seqs[m.channel],
                log_time: m.log_time_ns,
                publish_time: m.log_time_ns,
            },
            &m.data,
        )
        .unwrap();
    }
    w.finish().unwrap();
}

fn config_toml(cfg: &ClosedLoopConfig) -> String {
    toml::to_string(cfg).unwrap()
}

/// The timer-mode run with a stale stretch (SafeHold(sensor_stale)) and an operator re-arm.
fn stale_and_rearm() -> Run {
    drive(
        Mode::Timer,
        2500,
        Script {
            withhold: Some((800, 840)),
            rearm_at: Some(1000),
            stop_at: None,
            ..Script::default()
        },
        |_| {},
    )
}

fn states(run: &Run) -> Vec<u32> {
    run.journal
        .iter()
        .filter(|j| j.sensor.axis_count > 0)
        .map(|j| j.command.controller_state)
        .collect()
}

#[test]
fn replay_with_the_embedded_config_reproduces_every_command_bit_for_bit_through_safe_hold_and_rearm()
 {
    let run = stale_and_rearm();
    // The run went Running → SafeHold → (re-arm) → Running.
    let st = states(&run);
    let running = ControllerState::Running as u32;
    let hold = ControllerState::SafeHold as u32;
    let first_hold = st.iter().position(|&s| s == hold).expect("SafeHold");
    assert!(st[..first_hold].contains(&running));
    assert!(
        st[first_hold..].contains(&running),
        "re-armed and running again"
    );
    assert!(
        run.journal
            .iter()
            .any(|j| j.events & ehactl::wire::JOURNAL_STALE != 0)
    );

    let dir = scratch("embedded");
    let file = dir.join("run.mcap");
    write_mcap(&file, &run.messages, Some(&config_toml(&run.cfg)));
    let out = dir.join("replay");
    let s = run_recording(&RecordingReplayArgs {
        input: file.clone(),
        config: None,
        base_dir: Some(base_dir()),
        out: out.clone(),
    })
    .unwrap();
    assert_eq!(s.config, "embedded");
    assert_eq!(s.bit_identical, Some(true), "{s:#?}");
    assert_eq!(s.frames, st.len() as u64);
    assert_eq!(s.commands_identical, s.frames);
    assert_eq!(s.commands_different, 0);
    assert_eq!(s.command_seq_mismatches, 0);
    assert!(s.telemetry_compared > 2000);
    assert_eq!(s.telemetry_identical, s.telemetry_compared);
    assert_eq!(s.max_abs_du_v, 0.0);
    assert!(s.gaps.is_empty());
    assert_eq!(s.journal_frames, run.journal.len() as u64);
    // The outputs: summary.json, the plots, trace.csv with the sim's columns and three more.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["bit_identical"], serde_json::json!(true));
    let csv = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with(
            "t_s,default_ref_y_m,default_y_m,default_y_hat_m,default_e_m,default_u_v,"
        )
    );
    assert!(header.ends_with(",default_d_true_m_s3,u_recorded_v,du_v,d_y_hat_m"));
    assert_eq!(csv.lines().count() as u64, 1 + s.frames);
    assert!(
        std::fs::read_dir(&out).unwrap().count() > 2,
        "plots written"
    );
}

#[test]
fn a_lockstep_run_with_operator_stop_and_rearm_while_idle_replays_bit_for_bit() {
    // Requests reach the core at the step they arrive; in lockstep the announcement waits
    // for the next frame. Stop at 300, re-arm at 600.
    let run = drive(
        Mode::Lockstep,
        1200,
        Script {
            withhold: Some((590, 600)),
            rearm_at: Some(595),
            stop_at: Some(300),
            ..Script::default()
        },
        |_| {},
    );
    let st = states(&run);
    assert!(st.contains(&(ControllerState::SafeHold as u32)));
    assert_eq!(*st.last().unwrap(), ControllerState::Running as u32);
    let dir = scratch("lockstep");
    let file = dir.join("run.mcap");
    write_mcap(&file, &run.messages, Some(&config_toml(&run.cfg)));
    let rec = read_recording(&[file]).unwrap();
    assert_eq!(rec.truncated, None);
    let o = replay(&rec, &run.cfg, &base_dir(), false).unwrap();
    assert_eq!(o.summary.bit_identical, Some(true), "{:#?}", o.summary);
    assert_eq!(o.summary.commands_identical, st.len() as u64);
}

#[test]
fn replay_with_a_changed_switching_gain_shows_differences() {
    let run = stale_and_rearm();
    let dir = scratch("changed");
    let file = dir.join("run.mcap");
    write_mcap(&file, &run.messages, Some(&config_toml(&run.cfg)));
    let mut changed = run.cfg.clone();
    changed.controller.eta_m_s3 *= 2.0;
    let p = dir.join("changed.toml");
    std::fs::write(&p, config_toml(&changed)).unwrap();
    // The reference may name files relative to the config: resolve from config/.
    let rec = read_recording(&source::recording_files(&file).unwrap()).unwrap();
    let o = replay(&rec, &changed, &base_dir(), true).unwrap();
    let s = &o.summary;
    assert_eq!(s.bit_identical, None);
    assert!(s.commands_different > 100, "{s:#?}");
    assert!(s.max_abs_du_v > 0.0 && s.rms_du_v > 0.0);
    let d = s.first_difference.expect("a first difference");
    assert!(d.u_v.to_bits() != d.u_recorded_v.to_bits());
    // The trace carries both commands and their difference.
    let u = o.trace.col("default_u_v").unwrap();
    let ur = o.trace.col("u_recorded_v").unwrap();
    let du = o.trace.col("du_v").unwrap();
    assert!(
        u.iter()
            .zip(ur)
            .zip(du)
            .all(|((a, b), d)| (a - b).to_bits() == d.to_bits() || d.is_nan())
    );
    assert!(du.iter().any(|d| *d != 0.0));
    // And the same through run_recording with --config.
    let s2 = run_recording(&RecordingReplayArgs {
        input: file,
        config: Some(p.clone()),
        base_dir: None,
        out: dir.join("out"),
    })
    .unwrap();
    assert_eq!(s2.config, p.display().to_string());
    assert_eq!(s2.commands_different, s.commands_different);
}

#[test]
fn a_gap_in_the_journal_seq_is_reported_and_the_replay_goes_on() {
    let run = drive(Mode::Timer, 1000, Script::default(), |_| {});
    let dir = scratch("gap");
    let file = dir.join("run.mcap");
    // The recorder lost journal frames 500, 501 and 502.
    let kept: Vec<Msg> = run
        .messages
        .into_iter()
        .filter(|m| {
            m.channel != channels::CYCLE || {
                let c: CycleMsg = serde_json::from_slice(&m.data).unwrap();
                !(500..503).contains(&c.seq)
            }
        })
        .collect();
    write_mcap(&file, &kept, Some(&config_toml(&run.cfg)));
    let rec = read_recording(&[file]).unwrap();
    let o = replay(&rec, &run.cfg, &base_dir(), false).unwrap();
    let s = &o.summary;
    assert_eq!(
        s.gaps,
        vec![Gap {
            after_seq: 499,
            missing: 3
        }]
    );
    assert_eq!(s.bit_identical, Some(false));
    assert_eq!(s.journal_frames, run.journal.len() as u64 - 3);
    assert!(s.frames_after_gap > 400);
    assert_eq!(s.frames, s.frames_after_gap + 499);
    // Before the gap everything matched.
    if let Some(d) = s.first_difference {
        assert!(d.after_gap && d.journal_seq >= 503);
    }
}

#[test]
fn export_writes_the_demo_trace_from_the_recording_alone() {
    let run = stale_and_rearm();
    let dir = scratch("export");
    // What `ehactl demo` would have merged: the plant's and the controller's traces.
    let pt = dir.join("plant_trace.csv");
    let mut rec = ehactl::telemetry::records::Recorder::new(
        ehactl::process::plant::PLANT_COLS,
        run.plant_rows.len(),
    );
    for r in &run.plant_rows {
        rec.push(*r);
    }
    rec.write_csv(&pt).unwrap();
    let ct = dir.join("controller_trace.csv");
    run.core.trace().write_csv(&ct).unwrap();
    let duration = run.cfg.run.duration_s;
    let transient = run.cfg.run.transient_s.min(0.5 * duration);
    let (trace, tracking) =
        ehactl::orchestrate::demo::merge(&pt, &ct, transient, duration).unwrap();
    let mut expected = Vec::new();
    trace.write_csv(&mut expected).unwrap();

    // The recording, exported through the command line.
    let file = dir.join("run.mcap");
    write_mcap(&file, &run.messages, Some(&config_toml(&run.cfg)));
    let csv = dir.join("out/trace.csv");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(["export"])
        .arg(&file)
        .arg("--csv")
        .arg(&csv)
        .arg("--plots")
        .arg(dir.join("plots"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = std::fs::read(&csv).unwrap();
    assert_eq!(got.len(), expected.len());
    assert!(got == expected, "export differs from the demo's merge");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["rows"].as_u64().unwrap() as usize, trace.len());
    for k in [
        "rms_error_m",
        "peak_error_m",
        "observer_rms_y_m",
        "peak_abs_u_v",
        "chattering_v_per_s",
    ] {
        let v = summary["tracking"][k].as_f64().unwrap();
        let e = serde_json::to_value(tracking).unwrap()[k].as_f64().unwrap();
        assert_eq!(v.to_bits(), e.to_bits(), "{k}");
    }
    assert!(std::fs::read_dir(dir.join("plots")).unwrap().count() > 0);

    // Without plant truth: one row per answered frame, y the measured position.
    let no_plant: Vec<Msg> = run
        .messages
        .iter()
        .filter(|m| m.channel != channels::PLANT)
        .map(|m| Msg {
            channel: m.channel,
            log_time_ns: m.log_time_ns,
            data: m.data.clone(),
        })
        .collect();
    let file2 = dir.join("no_plant.mcap");
    write_mcap(&file2, &no_plant, Some(&config_toml(&run.cfg)));
    let mut buf = Vec::new();
    let mut ex = Exporter::new(&mut buf, false);
    let r = read_recording(&[file2]).unwrap();
    ex.set_config(&r.config_toml().unwrap()).unwrap();
    let mut all: Vec<(usize, &source::RecordedMessage)> = Vec::new();
    for c in 0..CHANNELS.len() {
        all.extend(r.messages(c).iter().map(|m| (c, m)));
    }
    all.sort_by_key(|(_, m)| m.log_time_ns);
    for (c, m) in all {
        ex.push(c, m.log_time_ns, &m.data).unwrap();
    }
    let s = ex.finish(None).unwrap();
    let frames = states(&run).len() as u64;
    assert_eq!(s.plant, 0);
    assert_eq!(s.rows, frames);
    let text = String::from_utf8(buf).unwrap();
    assert_eq!(text.lines().count() as u64, frames + 1);
    // Row of sample 10: y is the measured position of its frame.
    let j = run
        .journal
        .iter()
        .find(|j| j.sensor.axis_count > 0 && j.sensor.seq == 10)
        .unwrap();
    let row = text.lines().find(|l| l.starts_with("0.01,")).unwrap();
    let y: f64 = row.split(',').nth(2).unwrap().parse().unwrap();
    assert_eq!(y.to_bits(), j.sensor.axes[0].y_m.to_bits());
}

fn with_a_change(mode: Mode) -> Run {
    drive(
        mode,
        3000,
        Script {
            param_at: Some((1500, "controller.k_per_s=15\ncontroller.eta_m_s3=350")),
            ..Script::default()
        },
        |_| {},
    )
}

fn replay_dir(run: &Run, name: &str, messages: &[Msg]) -> PathBuf {
    let dir = scratch(name);
    write_mcap(
        &dir.join("run.mcap"),
        messages,
        Some(&config_toml(&run.cfg)),
    );
    dir
}

fn replay_args(dir: &Path) -> RecordingReplayArgs {
    RecordingReplayArgs {
        input: dir.to_path_buf(),
        config: None,
        base_dir: Some(base_dir()),
        out: dir.join("out"),
    }
}

#[test]
fn a_live_change_replays_bit_for_bit_and_is_reported_at_its_sample() {
    for mode in [Mode::Timer, Mode::Lockstep] {
        let run = with_a_change(mode);
        let plain = drive(mode, 3000, Script::default(), |_| {});
        let differ = run
            .journal
            .iter()
            .zip(&plain.journal)
            .filter(|(a, b)| a.command.axes[0].u_v.to_bits() != b.command.axes[0].u_v.to_bits())
            .count();
        assert!(
            differ > 1000,
            "{mode:?}: the change changed {differ} commands"
        );
        let dir = replay_dir(&run, &format!("live-{mode:?}"), &run.messages);
        let s = run_recording(&replay_args(&dir)).unwrap();
        assert_eq!(s.bit_identical, Some(true), "{mode:?}: {s:?}");
        assert_eq!(s.param_changes.len(), 1);
        let c = &s.param_changes[0];
        assert_eq!((c.version, c.replay_version), (1, 1));
        assert_eq!(
            (c.first_seq, c.first_seq_recorded),
            (Some(1500), Some(1500))
        );
        assert_eq!(c.who, "test pid 1");
        assert_eq!(c.set, ["controller.k_per_s=15", "controller.eta_m_s3=350"]);
    }
}

#[test]
fn a_change_without_its_record_or_that_no_longer_checks_is_bad_data() {
    let run = with_a_change(Mode::Lockstep);
    // The record lost: the journal step names a version nothing describes.
    let lost: Vec<Msg> = run
        .messages
        .iter()
        .filter(|m| m.channel != channels::PARAMS)
        .map(|m| Msg {
            channel: m.channel,
            log_time_ns: m.log_time_ns,
            data: m.data.clone(),
        })
        .collect();
    let dir = replay_dir(&run, "live-lost", &lost);
    let e = run_recording(&replay_args(&dir)).unwrap_err();
    assert!(
        matches!(
            e,
            RecordingReplayError::Params(ParamReplayError::Missing { version: 1, .. })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("version 1"), "{e}");
    // A value the config's ranges refuse: the error names the change.
    let bad: Vec<Msg> = run
        .messages
        .iter()
        .map(|m| Msg {
            channel: m.channel,
            log_time_ns: m.log_time_ns,
            data: if m.channel == channels::PARAMS {
                String::from_utf8(m.data.clone())
                    .unwrap()
                    .replace("\"new\":\"15\"", "\"new\":\"-1.0\"")
                    .into_bytes()
            } else {
                m.data.clone()
            },
        })
        .collect();
    let dir = replay_dir(&run, "live-bad", &bad);
    let e = run_recording(&replay_args(&dir)).unwrap_err();
    assert!(
        matches!(
            e,
            RecordingReplayError::Params(ParamReplayError::Refused { .. })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("controller.k_per_s=-1.0"), "{e}");
}

#[test]
fn a_recording_without_a_config_is_refused_without_config_flag() {
    let run = drive(Mode::Lockstep, 50, Script::default(), |_| {});
    let dir = scratch("noconfig");
    let file = dir.join("run.mcap");
    write_mcap(&file, &run.messages, None);
    let e = run_recording(&RecordingReplayArgs {
        input: dir.clone(),
        config: None,
        base_dir: None,
        out: dir.join("out"),
    })
    .unwrap_err();
    assert!(e.to_string().contains("no config"), "{e}");
}

// ------------------------------------------------------------------------------------------
// End to end: real runs recorded by the real recorder, replayed by the binary
// ------------------------------------------------------------------------------------------

/// The `(u_recorded_v, u_v)` pairs of a replay's `trace.csv`, as bits.
fn command_columns(trace: &Path) -> Vec<(u64, u64)> {
    let text = std::fs::read_to_string(trace).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (rec, new) = (at("u_recorded_v"), at("default_u_v"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let p = |s: &str| s.parse::<f64>().unwrap().to_bits();
            (p(f[rec]), p(f[new]))
        })
        .collect()
}

fn summary(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Record a real run with `demo` (the recorder beside it), then replay the recording with its
/// embedded config: every command is the recorded one, bit for bit — for a lockstep run and
/// for a timer-mode run with an injected `stop` (stale cycles, SafeHold). With a changed gain
/// the replay's commands differ from the recorded ones.
#[test]
fn real_recordings_of_lockstep_and_timer_runs_replay_bit_for_bit_and_a_new_gain_shows() {
    let dir = common::scratch("replay-real");
    let runs: [(&str, &[&str]); 2] = [
        ("L", &["--mode", "lockstep", "--duration", "2s"]),
        (
            "T",
            &[
                "--mode",
                "timer",
                "--duration",
                "3s",
                "--fault",
                "stop@1s:400",
            ],
        ),
    ];
    for (name, args) in runs {
        let mut a = vec!["demo", "--out", name];
        a.extend_from_slice(args);
        let o = common::ehactl(&a, &dir);
        // The timer run ends in SafeHold (the plant stopped): a bad verdict, outputs written.
        assert!(
            matches!(o.status.code(), Some(0) | Some(5)),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let rec = dir.join(name).join("record");
        let out = format!("{name}-replay");
        let o = common::ehactl(&["replay", rec.to_str().unwrap(), "--out", &out], &dir);
        common::ok(&o);
        let s = summary(&dir.join(&out).join("summary.json"));
        assert_eq!(s["bit_identical"], true, "{name}: {s}");
        assert_eq!(s["commands_different"], 0, "{name}");
        let pairs = command_columns(&dir.join(&out).join("trace.csv"));
        assert!(pairs.len() > 500, "{name}: {} rows", pairs.len());
        assert!(
            pairs.iter().all(|(r, n)| r == n),
            "{name}: a command differs"
        );
        if name == "T" {
            let d = summary(&dir.join("T/summary.json"));
            assert!(
                d["controller"]["counters"]["stale_cycles"]
                    .as_u64()
                    .unwrap()
                    > 0,
                "the stop fault made stale cycles"
            );
        }
    }
    // The lockstep run again with twice the switching gain.
    let cfg = std::fs::read_to_string(dir.join("L/rig.toml")).unwrap();
    assert!(cfg.contains("eta_m_s3 = 300.0"));
    std::fs::write(
        dir.join("gain.toml"),
        cfg.replace("eta_m_s3 = 300.0", "eta_m_s3 = 600.0"),
    )
    .unwrap();
    let rec = dir.join("L/record");
    let o = common::ehactl(
        &[
            "replay",
            rec.to_str().unwrap(),
            "--config",
            "gain.toml",
            "--out",
            "G",
        ],
        &dir,
    );
    common::ok(&o);
    let s = summary(&dir.join("G/summary.json"));
    assert!(s["commands_different"].as_u64().unwrap() > 1000, "{s}");
    assert!(s["max_abs_du_v"].as_f64().unwrap() > 1e-3, "{s}");
    let pairs = command_columns(&dir.join("G/trace.csv"));
    assert!(pairs.iter().filter(|(r, n)| r != n).count() > 1000);
}
