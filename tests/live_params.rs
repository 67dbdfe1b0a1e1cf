//! Live parameter changes through the controller's core, frame by frame with no iceoryx2 and
//! no clock: when a change is refused, where its version shows (status, telemetry, journal,
//! the outcome the parameter thread answers with), that a gain change ramped under
//! `[live] max_step_v` steps the command by no more than that, and that a reference change is
//! crossfaded with no step in position, velocity, acceleration or jerk. The frames come from
//! the simulated P1 rig closed through a core's commands.

mod common;

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::controller::ControllerSettings;
use ehactl::config::live::{LiveConfig, ParamChange, Prepared, parse_assignments};
use ehactl::config::realtime::Mode;
use ehactl::control::reference::{LiveReference, RefSample, Reference};
use ehactl::metrics::instruments::LoopInstruments;
use ehactl::model::p1::P1Rig;
use ehactl::process::controller::ControllerCore;
use ehactl::process::controller::core::ChangeRefused;
use ehactl::wire::{
    CommandFrame, ControllerState, JOURNAL_FRAME, JOURNAL_PARAMS, JournalFrame, SensorFrame,
    TelemetryFrame,
};

const T_S_NS: u64 = 1_000_000;

fn config(edit: impl FnOnce(&mut ClosedLoopConfig)) -> ClosedLoopConfig {
    let mut cfg = common::closed_loop("rig.toml");
    edit(&mut cfg);
    cfg
}

fn rig_of(cfg: &ClosedLoopConfig) -> P1Rig {
    let PlantConfig::P1(p) = &cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed)
}

/// A core of `cfg` in `Starting` (not yet connected).
fn core_of(cfg: &ClosedLoopConfig) -> ControllerCore {
    let s = ControllerSettings::from_config(cfg, &common::root().join("config"), Mode::Lockstep)
        .unwrap();
    ControllerCore::new(s.core, 100_000)
}

fn live_of(cfg: &ClosedLoopConfig) -> LiveConfig {
    let dir = common::root().join("config");
    LiveConfig::new(cfg, &dir.join("rig.toml"), &dir).unwrap()
}

fn prepare(live: &LiveConfig, text: &str) -> Prepared {
    live.prepare(&parse_assignments(text).unwrap()).unwrap()
}

/// Sample `k` of `rig` as a one-axis frame.
fn frame(rig: &mut P1Rig, k: u64) -> SensorFrame {
    let z = rig.measure();
    let mut f = SensorFrame::zeroed();
    f.axis_count = 1;
    f.seq = k;
    f.t_sample_ns = k * T_S_NS;
    f.axes[0].y_m = z.y_m;
    f.axes[0].p_l_pa = z.p_l_pa;
    f.axes[0].v_e_v = z.v_e_v;
    f
}

/// What one step of the loop put out.
struct Out {
    command: CommandFrame,
    telemetry: Option<TelemetryFrame>,
    journal: Option<JournalFrame>,
}

/// One step as the loop does it: the frame, the answer, the telemetry, the cycle's end and
/// the step's journal frame. `t_taken_ns` = sample time + 1 µs.
fn step(core: &mut ControllerCore, f: &SensorFrame) -> Out {
    let t = f.t_sample_ns + 1000;
    core.on_frame(f, t);
    let command = *core.stamp_command(t + 1000);
    let telemetry = core.fill_telemetry(t, t + 1000).copied();
    core.end_cycle();
    let journal = core.take_journal(t, false).copied();
    Out {
        command,
        telemetry,
        journal,
    }
}

/// The command the rig applies for `c` (the safe one outside Running).
fn applied(c: &CommandFrame, cfg: &ClosedLoopConfig) -> f64 {
    if c.controller_state == ControllerState::Running as u32 {
        c.axes[0].u_v
    } else {
        cfg.controller.safe_command_v
    }
}

/// A core connected and closed on its own rig, and the parameter set it runs.
struct Bench {
    cfg: ClosedLoopConfig,
    core: ControllerCore,
    rig: P1Rig,
    live: LiveConfig,
    k: u64,
}

impl Bench {
    fn new(edit: impl FnOnce(&mut ClosedLoopConfig)) -> Self {
        let cfg = config(edit);
        let mut core = core_of(&cfg);
        core.connected();
        let _ = core.announce(0);
        Self {
            rig: rig_of(&cfg),
            live: live_of(&cfg),
            cfg,
            core,
            k: 0,
        }
    }

    fn step(&mut self) -> Out {
        let f = frame(&mut self.rig, self.k);
        let out = step(&mut self.core, &f);
        self.rig.step(applied(&out.command, &self.cfg));
        self.k += 1;
        out
    }

    fn run(&mut self, n: u64) -> Out {
        let mut last = None;
        for _ in 0..n {
            last = Some(self.step());
        }
        last.unwrap()
    }

    /// Prepare `text` on the set in force and hand it to the core; the set in force follows
    /// the core's answer, as the parameter thread's does.
    fn set(&mut self, text: &str) -> Result<u32, ChangeRefused> {
        let p = prepare(&self.live, text);
        let mut change = (*p.change).clone();
        let r = self.core.take_change(&mut change);
        if let Ok(v) = r {
            self.live.commit(p, v);
        }
        r
    }

    fn status(&mut self) -> ehactl::wire::StatusFrame {
        *self
            .core
            .fill_status(&LoopInstruments::new(), self.k * T_S_NS)
    }
}

// ---- when a change is refused ----

#[test]
fn a_change_is_refused_while_starting_and_once_stopped() {
    let cfg = config(|_| {});
    let live = live_of(&cfg);
    let mut core = core_of(&cfg);
    let p = prepare(&live, "controller.k_per_s=15.0");
    let mut c = (*p.change).clone();
    assert_eq!(
        core.take_change(&mut c),
        Err(ChangeRefused::State(ControllerState::Starting))
    );
    assert_eq!(core.param_version(), 0, "nothing taken");
    assert!(core.take_param_outcome().is_none());
    core.connected();
    assert_eq!(core.state(), ControllerState::Armed);
    // Armed (no pipeline yet): the settings change, the version moves on.
    assert_eq!(core.take_change(&mut c), Ok(1));
    assert_eq!(core.param_version(), 1);
    core.finish(0);
    assert_eq!(core.state(), ControllerState::Stopped);
    let mut c2 = (*p.change).clone();
    c2.base_version = 1;
    assert_eq!(
        core.take_change(&mut c2),
        Err(ChangeRefused::State(ControllerState::Stopped))
    );
    assert_eq!(core.param_version(), 1);
}

#[test]
fn a_change_checked_against_an_older_version_is_refused_as_stale() {
    let mut b = Bench::new(|_| {});
    b.run(100);
    // Both checked against version 0; the first is taken, the second is stale.
    let first = prepare(&b.live, "observer.y.k_a_per_s=6.5e5");
    let second = prepare(&b.live, "observer.y.k_a_per_s=6e5");
    assert_eq!(b.core.take_change(&mut (*first.change).clone()), Ok(1));
    b.live.commit(first, 1);
    b.run(10);
    assert_eq!(
        b.core.ramp_left(),
        0,
        "an observer gain change takes no ramp here"
    );
    assert_eq!(
        b.core.take_change(&mut (*second.change).clone()),
        Err(ChangeRefused::Stale { checked: 0, now: 1 })
    );
    assert_eq!(b.core.param_version(), 1);
    // Checked again on the set in force, it is taken.
    assert_eq!(b.set("observer.y.k_a_per_s=6e5"), Ok(2));
}

#[test]
fn a_change_is_refused_while_the_last_one_ramps_and_taken_after() {
    let mut b = Bench::new(|c| c.live.max_step_v = 0.05);
    b.run(500);
    assert_eq!(b.set("controller.k_per_s=2000.0"), Ok(1));
    // Before the next frame the pipeline has not decided yet: at least the keys' ramp.
    let left = b.core.ramp_left();
    assert!(left >= 200, "{left}");
    assert_eq!(
        b.set("controller.eta_m_s3=350.0"),
        Err(ChangeRefused::Ramping(left))
    );
    b.step();
    let left = b.core.ramp_left();
    assert!(left > 0, "a 10 → 2000 change of K is ramped");
    assert_eq!(
        b.set("controller.eta_m_s3=350.0"),
        Err(ChangeRefused::Ramping(left))
    );
    let mut n = 1;
    while b.core.ramp_left() > 0 {
        assert_eq!(b.status().param_ramp_left, b.core.ramp_left());
        b.step();
        n += 1;
        assert!(n < 20_000, "the ramp ends");
    }
    assert!(n >= 200, "at least the keys' ramp_s (0.2 s): {n} samples");
    assert_eq!(b.core.param_version(), 1);
    assert_eq!(b.set("controller.eta_m_s3=350.0"), Ok(2));
}

// ---- where the version shows ----

#[test]
fn the_version_shows_in_status_telemetry_journal_and_the_outcome() {
    let mut b = Bench::new(|_| {});
    let out = b.run(300);
    let tel = out.telemetry.expect("Running: telemetry");
    assert_eq!((tel.param_version, tel.param_changes), (0, 0));
    let st = b.status();
    assert_eq!((st.param_version, st.param_changes), (0, 0));
    assert!(b.core.take_param_outcome().is_none(), "no change yet");

    assert_eq!(
        b.set("controller.k_per_s=15.0\ncontroller.eta_m_s3=350.0"),
        Ok(1)
    );
    assert!(
        b.core.take_param_outcome().is_none(),
        "no outcome before the first frame computed with it"
    );
    let first_seq = b.k;
    let out = b.step();
    let tel = out.telemetry.expect("telemetry");
    assert_eq!(tel.sample_seq, first_seq);
    assert_eq!((tel.param_version, tel.param_changes), (1, 1));
    let st = b.status();
    assert_eq!((st.param_version, st.param_changes), (1, 1));
    // The journal frame of the step the change was taken in carries it, with the frame.
    let j = out.journal.expect("a journal frame");
    assert!(j.has(JOURNAL_PARAMS), "events {:#x}", j.events);
    assert!(j.has(JOURNAL_FRAME));
    assert_eq!(j.param_version, 1);
    assert_eq!(j.sensor.seq, first_seq);
    // The outcome: the first frame computed with it, once.
    let o = b.core.take_param_outcome().expect("an outcome");
    assert_eq!(o.version, 1);
    assert_eq!(o.first_seq, first_seq);
    assert_eq!(
        o.t_first_ns,
        first_seq * T_S_NS + 1000,
        "when that frame was taken"
    );
    assert!(b.core.take_param_outcome().is_none(), "once");
    // The next steps: no JOURNAL_PARAMS, the version stays.
    let out = b.step();
    let j = out.journal.unwrap();
    assert!(!j.has(JOURNAL_PARAMS));
    assert_eq!(out.telemetry.unwrap().param_version, 1);
    assert!(b.core.take_param_outcome().is_none());
    // Once the ramp is over, a second change: version 2, two changes.
    while b.core.ramp_left() > 0 {
        b.step();
    }
    assert_eq!(b.set("0.controller.k_per_s=12.0"), Ok(2));
    let first_seq = b.k;
    let out = b.step();
    let tel = out.telemetry.unwrap();
    assert_eq!((tel.param_version, tel.param_changes), (2, 2));
    assert_eq!(out.journal.unwrap().param_version, 2);
    let st = b.status();
    assert_eq!((st.param_version, st.param_changes), (2, 2));
    let o = b.core.take_param_outcome().unwrap();
    assert_eq!((o.version, o.first_seq), (2, first_seq));
}

#[test]
fn a_refused_change_leaves_no_trace() {
    let mut b = Bench::new(|_| {});
    b.run(50);
    let p = prepare(&b.live, "controller.k_per_s=15.0");
    let mut c: ParamChange = (*p.change).clone();
    c.base_version = 7;
    assert!(b.core.take_change(&mut c).is_err());
    let out = b.step();
    assert!(!out.journal.unwrap().has(JOURNAL_PARAMS));
    assert_eq!(out.telemetry.unwrap().param_version, 0);
    assert!(b.core.take_param_outcome().is_none());
    assert_eq!(b.status().param_changes, 0);
    assert_eq!(b.core.ramp_left(), 0);
}

// ---- bumpless ----

/// Two cores on the same frames (the rig, with or without its sensor noise, closed through
/// the first, which takes no change);
/// the second takes `text` just before frame `at`. Per sample from `at` on: the step of the
/// second's command caused by the change, `(u₂ − u₁)[k] − (u₂ − u₁)[k − 1]`, and the ramp left
/// after the sample.
fn twin(noise: bool, max_step_v: f64, text: &str, at: u64, after: u64) -> Vec<(f64, u64)> {
    let cfg = config(|c| {
        c.live.max_step_v = max_step_v;
        if let PlantConfig::P1(p) = &mut c.plant
            && !noise
        {
            p.noise.y_m = 0.0;
            p.noise.p_l_pa = 0.0;
            p.noise.v_e_v = 0.0;
        }
    });
    let live = live_of(&cfg);
    let mut rig = rig_of(&cfg);
    let mut base = core_of(&cfg);
    let mut changed = core_of(&cfg);
    for c in [&mut base, &mut changed] {
        c.connected();
        let _ = c.announce(0);
    }
    let p = prepare(&live, text);
    let mut change = (*p.change).clone();
    let mut diff_prev = 0.0;
    let mut out = Vec::new();
    for k in 0..at + after {
        let f = frame(&mut rig, k);
        if k == at {
            assert_eq!(changed.take_change(&mut change), Ok(1));
        }
        let u1 = step(&mut base, &f).command;
        let u2 = step(&mut changed, &f).command;
        assert_eq!(u1.controller_state, ControllerState::Running as u32);
        assert_eq!(u2.controller_state, ControllerState::Running as u32);
        let diff = u2.axes[0].u_v - u1.axes[0].u_v;
        if k < at {
            assert_eq!(diff, 0.0, "identical before the change (sample {k})");
        } else {
            out.push((diff - diff_prev, changed.ramp_left()));
        }
        diff_prev = diff;
        rig.step(applied(&u1, &cfg));
    }
    out
}

/// The samples of the ramp: those after which some is left, and the last.
fn ramp_len(run: &[(f64, u64)]) -> usize {
    run.iter().take_while(|(_, left)| *left > 0).count() + 1
}

fn largest(run: &[(f64, u64)]) -> f64 {
    run.iter().map(|(d, _)| d.abs()).fold(0.0, f64::max)
}

const K_CHANGE: &str = "controller.k_per_s=2000.0";

#[test]
fn a_large_gain_change_is_ramped_so_the_command_steps_by_at_most_max_step_v() {
    let bound = 0.05;
    // K 10 → 2000 s⁻¹ during the 0 → 50 mm move, in the hold, and on the sine. Without the
    // sensor noise, so the difference of the runs is the change's alone (with it, K = 2000
    // amplifies the noise: the runs differ by up to 0.1 V per sample after the ramp).
    for at in [500, 3000, 6125] {
        let ramped = twin(false, bound, K_CHANGE, at, 3000);
        let ramp = ramp_len(&ramped);
        assert!(
            ramp >= 200,
            "at {at}: ramped over {ramp} samples (ramp_s 0.2 s)"
        );
        assert!(ramp < ramped.len(), "the ramp ends within the run");
        println!(
            "at {at}: ramp of {ramp} samples; the change's largest command step {:.4} V",
            largest(&ramped[..ramp])
        );
        for (i, (d, _)) in ramped[..ramp].iter().enumerate() {
            assert!(
                d.abs() <= bound,
                "at {at}, sample {i} of the ramp: the change steps the command by {d} V (> {bound})"
            );
        }
        // The same change taken at once (max_step_v = 1e3) steps by more than the bound.
        let at_once = twin(false, 1e3, K_CHANGE, at, 10);
        assert_eq!(at_once[0].1, 0, "no ramp");
        println!(
            "at {at}: taken at once the command steps by {:.4} V",
            at_once[0].0
        );
        assert!(
            at_once[0].0.abs() > bound,
            "at {at}: taken at once the change steps the command by {} V",
            at_once[0].0
        );
    }
}

#[test]
fn on_the_noisy_rig_the_first_sample_of_a_ramped_change_steps_by_at_most_max_step_v() {
    let bound = 0.05;
    let ramped = twin(true, bound, K_CHANGE, 500, 5);
    let at_once = twin(true, 1e3, K_CHANGE, 500, 5);
    println!(
        "first sample: ramped {:.4} V, at once {:.4} V",
        ramped[0].0, at_once[0].0
    );
    assert!(ramped[0].0.abs() <= bound, "{}", ramped[0].0);
    assert!(at_once[0].0.abs() > bound, "{}", at_once[0].0);
    assert!(ramped[0].1 > 0 && at_once[0].1 == 0);
}

#[test]
fn a_ramp_is_as_long_as_the_jump_needs_beyond_the_keys_ramp() {
    // Taken at once, the first sample's step is the jump |u_new − u_old| the pipeline
    // measures (both cores were identical until then).
    let jump = twin(false, 1e3, K_CHANGE, 500, 1)[0].0.abs();
    for max_step_v in [0.0005, 0.001] {
        let want = (jump / max_step_v).ceil() as usize;
        assert!(want > 200, "longer than the keys' 0.2 s: {want}");
        let run = twin(false, max_step_v, K_CHANGE, 500, 2000);
        assert_eq!(
            ramp_len(&run),
            want,
            "n = ceil(|Δu| / max_step_v) with |Δu| = {jump} V, max_step_v = {max_step_v} V"
        );
    }
    // ... and never longer than [live] max_ramp_s.
    let cfg = config(|_| {});
    let run = {
        let mut cfg = cfg.clone();
        cfg.live.max_ramp_s = 0.3;
        let live = live_of(&cfg);
        let p = prepare(&live, K_CHANGE);
        assert_eq!(p.change.rule.max_samples, 300);
        p.change.rule
    };
    assert_eq!(
        (run.min_samples, run.max_step_v),
        (200, cfg.live.max_step_v)
    );
}

// ---- the reference crossfade ----

fn channels(r: &RefSample) -> [f64; 4] {
    [r.y_m, r.y_dot_m_s, r.y_ddot_m_s2, r.y_dddot_m_s3]
}

/// The live reference of `old` switched to `new` at sample `s0` over `n` samples.
fn blended(old: &Reference, new: &Reference, s0: u64, n: u64) -> LiveReference {
    let mut l = LiveReference::new(old.clone());
    let mut incoming = new.clone();
    l.switch(&mut incoming, s0, n);
    assert_eq!(&incoming, old, "the old programme comes back");
    l
}

#[test]
fn a_reference_change_is_crossfaded_in_the_core_and_then_is_the_new_programme() {
    let mut b = Bench::new(|_| {});
    let dt = b.cfg.run.sample_period_s;
    let old = b
        .cfg
        .reference
        .build(&common::root().join("config"))
        .unwrap();
    // 6.125 s: the sine is faded in; position and velocity both differ between amplitudes.
    b.run(6125);
    let p = prepare(&b.live, "reference.parts[1].amplitude_m=0.03");
    let n = p.change.blend_samples;
    assert_eq!(n, 1000, "[live] reference_blend_s = 1 s");
    let new = p.change.reference.clone().unwrap();
    assert_eq!(b.set("reference.parts[1].amplitude_m=0.03"), Ok(1));
    let s0 = b.k;
    let mirror = blended(&old, &new, s0, n);
    let mut during = 0;
    for i in 0..n + 200 {
        let out = b.step();
        let seq = s0 + i;
        let tel = out.telemetry.expect("Running");
        assert_eq!(tel.sample_seq, seq);
        let r = tel.axes[0];
        let want = mirror.at(seq, seq as f64 * dt, dt);
        assert_eq!(
            (r.ref_y_m, r.ref_y_dot_m_s),
            (want.y_m, want.y_dot_m_s),
            "sample {seq}"
        );
        if i == 0 {
            let o = old.at(seq as f64 * dt);
            assert_eq!(
                (r.ref_y_m, r.ref_y_dot_m_s),
                (o.y_m, o.y_dot_m_s),
                "from the old"
            );
        }
        if i >= n {
            let w = new.at(seq as f64 * dt);
            assert_eq!(
                (r.ref_y_m, r.ref_y_dot_m_s),
                (w.y_m, w.y_dot_m_s),
                "sample {seq}: the new programme exactly after the blend"
            );
            assert_eq!(b.core.ramp_left(), 0);
        } else {
            during += 1;
            assert_eq!(b.core.ramp_left(), n - 1 - i, "blending at sample {seq}");
            if i + 1 < n {
                assert!(matches!(
                    b.set("controller.k_per_s=12.0"),
                    Err(ChangeRefused::Ramping(_))
                ));
            }
        }
    }
    assert_eq!(during, n);
    assert_eq!(b.set("controller.k_per_s=12.0"), Ok(2));
}

/// Per channel: the largest `|r(k+1) − r(k)|` of `f` over samples `a..b`.
fn largest_step(f: impl Fn(u64) -> RefSample, a: u64, b: u64) -> [f64; 4] {
    let mut out = [0.0_f64; 4];
    for k in a..b {
        let (x, y) = (channels(&f(k)), channels(&f(k + 1)));
        for c in 0..4 {
            out[c] = out[c].max((y[c] - x[c]).abs());
        }
    }
    out
}

#[test]
fn the_reference_crossfade_has_no_step_in_position_velocity_acceleration_or_jerk() {
    let cfg = config(|_| {});
    let live = live_of(&cfg);
    let dt = cfg.run.sample_period_s;
    let old = cfg.reference.build(&common::root().join("config")).unwrap();
    let p = prepare(&live, "reference.parts[1].amplitude_m=0.03");
    let new = p.change.reference.clone().unwrap();
    let n = p.change.blend_samples;
    let s0 = 6125;
    let l = blended(&old, &new, s0, n);
    let at = |k: u64| l.at(k, k as f64 * dt, dt);
    let o = |k: u64| old.at(k as f64 * dt);
    let w = |k: u64| new.at(k as f64 * dt);
    // The reference as the core evaluates it: the old programme before the switch.
    let at = |k: u64| if k < s0 { o(k) } else { at(k) };
    // At the switch: the old programme exactly, all four channels.
    assert_eq!(at(s0), o(s0));
    // The first sample after it differs from the old by about one sample's normal change of
    // that channel ("normal": the programmes' largest per-sample change over the blend; the
    // jerk's is 1.1 of it, the septic blend's fourth derivative being 840/F⁴ at its start),
    // while switching at once would jump by ten and more.
    let normal = {
        let a = largest_step(o, s0, s0 + n);
        let b = largest_step(w, s0, s0 + n);
        [0, 1, 2, 3].map(|c| a[c].max(b[c]))
    };
    let first = channels(&at(s0 + 1));
    let old1 = channels(&o(s0 + 1));
    let new1 = channels(&w(s0 + 1));
    for c in 0..4 {
        let dev = (first[c] - old1[c]).abs();
        let jump = (new1[c] - old1[c]).abs();
        println!(
            "channel {c}: deviation {dev:.3e}, normal step {:.3e}, switch at once {jump:.3e}",
            normal[c]
        );
        assert!(
            dev <= 2.0 * normal[c],
            "channel {c}: {dev} vs {}",
            normal[c]
        );
        assert!(
            jump > 10.0 * normal[c],
            "channel {c}: the programmes differ"
        );
    }
    // Over the whole blend no channel steps by more than a few samples' normal change (the
    // jerk's largest step is 3.7 of it: the blend's own snap, up to 840·|Δy|/F⁴; a switch at
    // once steps it by 98).
    let blend = largest_step(at, s0 - 10, s0 + n + 10);
    for c in 0..4 {
        println!(
            "channel {c}: largest step over the blend {:.3e} ({:.2} × normal)",
            blend[c],
            blend[c] / normal[c]
        );
        assert!(blend[c] <= 5.0 * normal[c], "channel {c}: {}", blend[c]);
    }
    // After the blend: the new programme exactly.
    for k in s0 + n..s0 + n + 500 {
        assert_eq!(at(k), w(k), "sample {k}");
    }
    assert_eq!(l.blend_left(s0), n);
    assert_eq!(l.blend_left(s0 + n - 1), 1);
    assert_eq!(l.blend_left(s0 + n), 0);
}

#[test]
fn the_reference_crossfade_is_c3_its_first_step_shrinks_with_the_sample_period() {
    // The same 1 s crossfade from t0 = 6.125 s, sampled at 1 ms and at 0.1 ms: a C³ blend's
    // deviation from the old programme one sample after the switch shrinks at least as fast
    // as the sample period in every channel (a jump in a channel would not shrink).
    let cfg = config(|_| {});
    let live = live_of(&cfg);
    let old = cfg.reference.build(&common::root().join("config")).unwrap();
    let new = prepare(&live, "reference.parts[1].amplitude_m=0.03")
        .change
        .reference
        .clone()
        .unwrap();
    let dev = |dt: f64| {
        let s0 = (6.125 / dt).round() as u64;
        let n = (1.0 / dt).round() as u64;
        let l = blended(&old, &new, s0, n);
        let k = s0 + 1;
        let a = channels(&l.at(k, k as f64 * dt, dt));
        let b = channels(&old.at(k as f64 * dt));
        [0, 1, 2, 3].map(|c| (a[c] - b[c]).abs())
    };
    let (coarse, fine) = (dev(1e-3), dev(1e-4));
    for c in 0..4 {
        println!(
            "channel {c}: {:.3e} at 1 ms, {:.3e} at 0.1 ms",
            coarse[c], fine[c]
        );
        assert!(coarse[c] > 0.0, "channel {c} moves");
        assert!(
            fine[c] <= coarse[c] / 9.0,
            "channel {c}: {} at 0.1 ms vs {} at 1 ms",
            fine[c],
            coarse[c]
        );
    }
}
