//! The controller's core driven frame by frame, with no iceoryx2 and no clock: the state
//! machine, the answer to every frame, re-arming, operator requests, stale cycles and the
//! frame-level contract (command `seq`, unused axis slots, one `t_command_ns`), and with
//! several axes (`config/rig-6axis.toml`) the axis a fault names and the status frame's
//! per-axis state. The frames come from the simulated P1 rigs (one per axis) closed through
//! the core's own commands.

mod common;

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::controller::ControllerSettings;
use ehactl::config::realtime::Mode;
use ehactl::metrics::instruments::LoopInstruments;
use ehactl::model::p1::P1Rig;
use ehactl::process::controller::ControllerCore;
use ehactl::wire::{
    CommandFrame, ControlFrame, ControlRequest, ControllerState, FaultCode, LAYOUT_VERSION,
    NO_AXIS, NO_SAMPLE, SensorFrame, StatusAxis, TelemetryAxis,
};

const T_S_NS: u64 = 1_000_000;

/// A core and the rigs it drives (one per axis, as the plant builds them).
struct Bench {
    cfg: ClosedLoopConfig,
    core: ControllerCore,
    rig: P1Rig,
    /// Axes 1.. (axis 0 is `rig`).
    more: Vec<P1Rig>,
    /// Each axis's safe command.
    safe: Vec<f64>,
    k: u64,
    /// Every command frame the core filled, in order.
    sent: Vec<CommandFrame>,
}

impl Bench {
    fn new(edit: impl FnOnce(&mut ClosedLoopConfig)) -> Self {
        Self::on("rig.toml", edit)
    }

    /// A bench on the preset `name` (every axis of it) with `edit` applied.
    fn on(name: &str, edit: impl FnOnce(&mut ClosedLoopConfig)) -> Self {
        let mut cfg = common::closed_loop(name);
        edit(&mut cfg);
        let s =
            ControllerSettings::from_config(&cfg, &common::root().join("config"), Mode::Lockstep)
                .unwrap();
        let PlantConfig::P1(p) = &cfg.plant else {
            panic!("rig.toml is the P1 rig")
        };
        let rig = P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed);
        let more = (1..cfg.axes())
            .map(|i| {
                let a = cfg.axis_config(i).unwrap();
                let PlantConfig::P1(p) = &a.plant else {
                    unreachable!()
                };
                P1Rig::new(*p, a.run.sample_period_s, a.run.seed)
            })
            .collect();
        let safe = (0..cfg.axes())
            .map(|i| cfg.axis_config(i).unwrap().controller.safe_command_v)
            .collect();
        let mut b = Self {
            core: ControllerCore::new(s.core, 100_000),
            cfg,
            rig,
            more,
            safe,
            k: 0,
            sent: Vec::new(),
        };
        b.core.connected();
        b.announce();
        b
    }

    fn safe_v(&self) -> f64 {
        self.cfg.controller.safe_command_v
    }

    /// Axes in the loop.
    fn n(&self) -> usize {
        1 + self.more.len()
    }

    /// The rigs' next samples as one frame of every axis (not yet applied).
    fn frame(&mut self) -> SensorFrame {
        let mut f = SensorFrame::zeroed();
        f.axis_count = self.n() as u32;
        f.seq = self.k;
        f.t_sample_ns = self.k * T_S_NS;
        for (a, rig) in f
            .axes
            .iter_mut()
            .zip(std::iter::once(&mut self.rig).chain(self.more.iter_mut()))
        {
            let z = rig.measure();
            a.y_m = z.y_m;
            a.p_l_pa = z.p_l_pa;
            a.v_e_v = z.v_e_v;
        }
        f
    }

    /// Answer `f`, apply the answer to the rig (the safe command outside Running) and return
    /// it, as a plant would.
    fn answer(&mut self, f: &SensorFrame) -> CommandFrame {
        let t = f.t_sample_ns + 1000;
        self.core.on_frame(f, t);
        let c = *self.core.stamp_command(t + 1000);
        let _ = self.core.fill_telemetry(t, t + 1000);
        self.core.end_cycle();
        self.sent.push(c);
        let running = c.controller_state == ControllerState::Running as u32;
        for (i, rig) in std::iter::once(&mut self.rig)
            .chain(self.more.iter_mut())
            .enumerate()
        {
            rig.step(if running { c.axes[i].u_v } else { self.safe[i] });
        }
        self.k += 1;
        c
    }

    /// `n` ordinary cycles; the last answer.
    fn run(&mut self, n: u64) -> CommandFrame {
        let mut last = None;
        for _ in 0..n {
            let f = self.frame();
            last = Some(self.answer(&f));
        }
        last.unwrap()
    }

    fn announce(&mut self) -> Option<CommandFrame> {
        let c = self.core.announce(self.k * T_S_NS).copied();
        self.sent.extend(c);
        c
    }

    fn request(&mut self, request: ControlRequest, id: u64) -> bool {
        self.core.on_request(&ControlFrame {
            layout_version: LAYOUT_VERSION,
            request: request as u32,
            request_id: id,
            t_request_ns: 0,
        })
    }
}

fn state(c: &CommandFrame) -> ControllerState {
    c.state().unwrap()
}

#[test]
fn starting_armed_on_connect_running_on_the_first_valid_frame() {
    let mut b = Bench::new(|_| {});
    assert_eq!(b.sent.len(), 1, "arming is announced");
    let a = b.sent[0];
    assert_eq!(state(&a), ControllerState::Armed);
    assert_eq!(a.sample_seq, NO_SAMPLE);
    assert_eq!(a.axes[0].u_v, b.safe_v());
    let c = b.run(1);
    assert_eq!(state(&c), ControllerState::Running);
    assert_eq!((c.sample_seq, c.fault_code), (0, 0));
    let c = b.run(999);
    assert_eq!(state(&c), ControllerState::Running);
    assert_eq!(c.sample_seq, 999);
    assert!(b.sent.iter().all(|c| c.axes[0].u_v.abs() <= 10.0));
    assert!(b.announce().is_none(), "nothing to announce");
}

#[test]
fn a_nan_burst_holds_the_previous_command_then_trips_sensor_invalid() {
    let mut b = Bench::new(|_| {});
    let good = b.run(500);
    let trip_after = b.cfg.safety.trip_after as u64;
    for i in 0..10 {
        let mut f = b.frame();
        f.axes[0].y_m = f64::NAN;
        let c = b.answer(&f);
        assert_eq!(c.sample_seq, f.seq, "every frame is answered");
        if i + 1 < trip_after {
            assert_eq!(state(&c), ControllerState::Running, "refusal {i}");
            assert_eq!(c.axes[0].u_v, good.axes[0].u_v, "the previous command held");
        } else {
            assert_eq!(state(&c), ControllerState::SafeHold, "refusal {i}");
            assert_eq!(c.fault_code, FaultCode::SensorInvalid as u32);
            assert_eq!(
                c.axes[0].u_v,
                b.safe_v(),
                "the safe command outside Running"
            );
        }
    }
    assert_eq!(b.core.rejections().non_finite, 10);
    // Good frames again: SafeHold is latched (no automatic re-arm configured).
    let c = b.run(50);
    assert_eq!(state(&c), ControllerState::SafeHold);
    assert_eq!(c.axes[0].u_v, b.safe_v());
}

#[test]
fn a_refused_frame_outside_running_gets_the_safe_command() {
    let mut b = Bench::new(|_| {});
    let mut f = b.frame();
    f.axes[0].p_l_pa = f64::INFINITY;
    let c = b.answer(&f);
    assert_eq!(state(&c), ControllerState::Armed);
    assert_eq!(c.axes[0].u_v, b.safe_v());
    assert_eq!(c.sample_seq, 0);
    let c = b.run(1);
    assert_eq!(
        state(&c),
        ControllerState::Running,
        "the next valid frame starts"
    );
}

#[test]
fn stale_cycles_trip_sensor_stale_after_stale_after_cycles_and_are_announced() {
    let mut b = Bench::new(|_| {});
    b.run(100);
    let n = b.cfg.safety.stale_after_cycles;
    for i in 1..n {
        assert!(!b.core.on_stale_cycle(), "stale cycle {i}");
        b.core.end_cycle();
        assert_eq!(b.core.state(), ControllerState::Running);
    }
    assert!(
        b.core.on_stale_cycle(),
        "the {n}th stale cycle changes the state"
    );
    assert_eq!(b.core.state(), ControllerState::SafeHold);
    assert_eq!(b.core.fault(), FaultCode::SensorStale);
    let a = b.announce().expect("announced");
    assert_eq!(a.sample_seq, NO_SAMPLE);
    assert_eq!(a.t_sample_ns, 0);
    assert_eq!(state(&a), ControllerState::SafeHold);
    assert_eq!(a.fault_code, FaultCode::SensorStale as u32);
    assert_eq!(a.axes[0].u_v, b.safe_v());
    let inst = LoopInstruments::new();
    assert_eq!(b.core.loop_counters(&inst).stale_cycles, u64::from(n));
}

#[test]
fn a_position_limit_trips_safe_hold() {
    let mut b = Bench::new(|c| c.safety.limits[0].y_max_m = 0.001);
    let mut f = b.frame();
    f.axes[0].y_m = 0.002;
    let c = b.answer(&f);
    assert_eq!(state(&c), ControllerState::SafeHold);
    assert_eq!(c.fault_code, FaultCode::PositionLimit as u32);
    assert_eq!(c.axes[0].u_v, b.safe_v());
}

#[test]
fn the_lockstep_input_timeout_enters_sensor_stale_even_before_the_first_frame() {
    let mut b = Bench::new(|_| {});
    assert!(b.core.on_input_timeout());
    let a = b.announce().unwrap();
    assert_eq!(state(&a), ControllerState::SafeHold);
    assert_eq!(a.fault_code, FaultCode::SensorStale as u32);
    let stop = *b.core.finish(0);
    assert_eq!(state(&stop), ControllerState::Stopped);
    assert_eq!(
        stop.fault_code,
        FaultCode::SensorStale as u32,
        "the reason it stopped"
    );
}

#[test]
fn operator_stop_holds_and_rearm_restarts_from_the_measured_position() {
    let mut b = Bench::new(|c| c.safety.auto_rearm_after_s = 0.05);
    b.run(1000);
    assert!(b.request(ControlRequest::Stop, 7));
    let a = b.announce().expect("the stop is announced");
    assert_eq!(state(&a), ControllerState::SafeHold);
    assert_eq!(a.fault_code, FaultCode::OperatorStop as u32);
    assert!(
        !b.request(ControlRequest::Stop, 7),
        "a repeated id is ignored"
    );
    // The rig drifts under the safe command; auto re-arm never undoes an operator stop.
    let c = b.run(500);
    assert_eq!(state(&c), ControllerState::SafeHold);
    assert_eq!(c.axes[0].u_v, b.safe_v());
    assert!(b.request(ControlRequest::Rearm, 8));
    assert_eq!(b.core.state(), ControllerState::Armed);
    let a = b.announce().expect("the re-arm is announced");
    assert_eq!(state(&a), ControllerState::Armed);
    // The first frame after the re-arm starts the loop at the measured position.
    let f = b.frame();
    let y0 = f.axes[0].y_m;
    let k0 = f.seq;
    b.core.on_frame(&f, 0);
    let c = *b.core.stamp_command(0);
    let t = *b.core.fill_telemetry(0, 0).expect("stepped");
    b.core.end_cycle();
    b.rig.step(c.axes[0].u_v);
    b.k += 1;
    assert_eq!(state(&c), ControllerState::Running);
    assert!(
        (t.axes[0].ref_y_m - y0).abs() < 1e-12,
        "{} vs {y0}",
        t.axes[0].ref_y_m
    );
    assert!(c.axes[0].u_v.abs() < 1.0, "no kick: u = {}", c.axes[0].u_v);
    // Over `rearm_blend_s` the offset fades out: afterwards the reference is the programme's
    // from its own start.
    let blend = (b.cfg.safety.rearm_blend_s * 1000.0) as u64;
    let reference = b
        .cfg
        .reference
        .build(&common::root().join("config"))
        .unwrap();
    let mut max_u: f64 = 0.0;
    for _ in 0..blend + 10 {
        let f = b.frame();
        b.core.on_frame(&f, 0);
        let c = *b.core.stamp_command(0);
        let t = *b.core.fill_telemetry(0, 0).unwrap();
        b.core.end_cycle();
        b.rig.step(c.axes[0].u_v);
        b.k += 1;
        max_u = max_u.max(c.axes[0].u_v.abs());
        let since_s = (f.seq - k0) as f64 * b.cfg.run.sample_period_s;
        if since_s >= b.cfg.safety.rearm_blend_s {
            assert_eq!(t.axes[0].ref_y_m, reference.at(since_s).y_m, "blended in");
        }
    }
    assert!(max_u <= 10.0);
    let r = b.core.requests();
    assert_eq!((r.acted, r.repeated), (2, 1));
    assert_eq!(b.core.supervisor_counters().auto_rearms, 0);
}

#[test]
fn requests_of_another_layout_version_are_dropped_and_counted_and_every_new_id_acts() {
    let mut b = Bench::new(|_| {});
    b.run(10);
    let mut r = ControlFrame {
        layout_version: LAYOUT_VERSION + 1,
        request: ControlRequest::Stop as u32,
        request_id: 1,
        t_request_ns: 0,
    };
    assert!(!b.core.on_request(&r));
    assert_eq!(b.core.state(), ControllerState::Running);
    assert_eq!(b.core.requests().wrong_version, 1);
    // Two requests queued in one cycle: both act, in order.
    r.layout_version = LAYOUT_VERSION;
    assert!(b.core.on_request(&r));
    assert!(b.request(ControlRequest::Rearm, 2));
    assert_eq!(b.core.state(), ControllerState::Armed);
    // An id acted on a few requests ago is still remembered.
    assert!(!b.request(ControlRequest::Stop, 1));
    assert_eq!(b.core.requests().repeated, 1);
}

#[test]
fn command_seq_is_plus_one_per_frame_including_announcements_and_stopped() {
    let mut b = Bench::new(|_| {});
    b.run(20);
    b.request(ControlRequest::Stop, 1);
    b.announce();
    b.run(5);
    b.request(ControlRequest::Rearm, 2);
    b.announce();
    b.run(5);
    let stop = *b.core.finish(123);
    b.sent.push(stop);
    assert_eq!(state(&stop), ControllerState::Stopped);
    assert_eq!(stop.sample_seq, NO_SAMPLE);
    assert_eq!(stop.t_command_ns, 123);
    let seqs: Vec<u64> = b.sent.iter().map(|c| c.seq).collect();
    let want: Vec<u64> = (0..b.sent.len() as u64).collect();
    assert_eq!(seqs, want);
    assert_eq!(b.sent.len(), 1 + 20 + 1 + 5 + 1 + 5 + 1);
}

#[test]
fn unused_axis_slots_are_zero_in_command_and_telemetry() {
    let mut b = Bench::new(|c| c.run.axes = 2);
    let two = |b: &mut Bench| {
        let mut f = b.frame();
        f.axis_count = 2;
        f.axes[1] = f.axes[0];
        f.axes[1].y_m += 1e-4;
        f
    };
    for _ in 0..20 {
        let f = two(&mut b);
        let c = b.answer(&f);
        assert_eq!(c.axis_count, 2);
        assert_ne!(c.axes[1].u_v, 0.0);
        assert!(c.axes[2..].iter().all(|a| a.u_v == 0.0), "{:?}", c.axes);
    }
    let f = two(&mut b);
    let t = f.t_sample_ns;
    b.core.on_frame(&f, t);
    b.core.stamp_command(t);
    let tm = *b.core.fill_telemetry(t, t).unwrap();
    assert_eq!(tm.axis_count, 2);
    assert!(tm.axes[2..].iter().all(|a| *a == TelemetryAxis::ZERO));
    b.core.end_cycle();
    // A frame with another axis count than `run.axes` is refused (as a layout error) and
    // never reaches the command: the previous one is held.
    let mut one = b.frame();
    one.axis_count = 1;
    let before = b.core.rejections().as_array()[0];
    let c = b.answer(&one);
    assert_eq!(b.core.rejections().as_array()[0], before + 1);
    assert_eq!(c.axis_count, 2);
    // And in announcements.
    b.request(ControlRequest::Stop, 1);
    let a = b.announce().unwrap();
    assert_eq!(a.axis_count, 2);
    assert!(a.axes[2..].iter().all(|a| a.u_v == 0.0), "{:?}", a.axes);
}

#[test]
fn an_equal_sample_time_is_accepted_an_earlier_one_refused() {
    let mut b = Bench::new(|_| {});
    b.run(10);
    let mut f = b.frame();
    f.t_sample_ns = (b.k - 1) * T_S_NS; // the previous frame's time: a coarse driver clock
    let c = b.answer(&f);
    assert_eq!(state(&c), ControllerState::Running);
    assert_eq!(b.core.rejections().total(), 0);
    let mut f = b.frame();
    f.t_sample_ns = (b.k - 2) * T_S_NS - 1; // before the last accepted frame's
    b.answer(&f);
    assert_eq!(b.core.rejections().time_backwards, 1);
}

#[test]
fn the_command_and_its_telemetry_carry_one_t_command_ns() {
    let mut b = Bench::new(|_| {});
    b.run(3);
    let f = b.frame();
    b.core.on_frame(&f, 10);
    let c = *b.core.stamp_command(12_345);
    let t = *b.core.fill_telemetry(9, 12_345).unwrap();
    assert_eq!(c.t_command_ns, t.t_command_ns);
    assert_eq!((t.t_wake_ns, t.t_taken_ns), (9, 10));
    assert_eq!((t.sample_seq, c.sample_seq), (f.seq, f.seq));
}

#[test]
fn status_frames_count_and_say_the_state() {
    let mut b = Bench::new(|_| {});
    b.run(100);
    let inst = LoopInstruments::new();
    let s0 = *b.core.fill_status(&inst, 5);
    let s1 = *b.core.fill_status(&inst, 6);
    assert_eq!(s1.seq, s0.seq + 1);
    assert_eq!(s1.state, ControllerState::Running as u32);
    assert_eq!((s1.cycles, s1.last_sample_seq), (100, 99));
}

// ---- several axes: config/rig-6axis.toml -------------------------------------------------------

/// The six-axis preset with axis `i`'s safe command set to `0.1·i` V (distinct, so a command
/// shows whose safe command it is), and `edit` applied.
fn six(edit: impl FnOnce(&mut ClosedLoopConfig)) -> Bench {
    Bench::on("rig-6axis.toml", |c| {
        for (i, a) in c.axis.iter_mut().enumerate() {
            a.controller
                .get_or_insert_with(Default::default)
                .insert("safe_command_v".into(), toml::Value::Float(0.1 * i as f64));
        }
        edit(c)
    })
}

/// Every axis of `c` on its own safe command, the slots above zero.
fn all_safe(b: &Bench, c: &CommandFrame) {
    assert_eq!(c.axis_count, 6);
    for i in 0..6 {
        assert_eq!(c.axes[i].u_v, b.safe[i], "axis {i}: {:?}", c.axes);
    }
    assert!(c.axes[6..].iter().all(|a| a.u_v == 0.0), "{:?}", c.axes);
}

#[test]
fn six_axes_run_each_on_its_own_command() {
    let mut b = six(|_| {});
    assert_eq!(b.n(), 6);
    let want: Vec<f64> = (0..6).map(|i| 0.1 * i as f64).collect();
    assert_eq!(b.safe, want);
    let c = b.run(1000);
    assert_eq!(state(&c), ControllerState::Running);
    assert_eq!((c.axis_count, c.fault_code, c.fault_axis), (6, 0, NO_AXIS));
    // Different payloads, different commands on the same reference.
    for i in 1..6 {
        assert_ne!(c.axes[i].u_v, c.axes[0].u_v, "axis {i}");
    }
    assert!(
        b.sent
            .iter()
            .all(|c| c.axes.iter().all(|a| a.u_v.abs() <= 10.0))
    );
}

#[test]
fn a_position_limit_on_axis_5_holds_every_axis_and_names_axis_5() {
    let mut b = six(|c| c.safety.limits[5].y_max_m = 0.02);
    // The reference moves 0 → 50 mm in the first second: every axis passes 20 mm; the
    // tighter limit of axis 5 trips first.
    let mut trip = None;
    for _ in 0..1500 {
        let f = b.frame();
        let c = b.answer(&f);
        if state(&c) != ControllerState::Running {
            trip = Some((f, c));
            break;
        }
    }
    let (f, c) = trip.expect("tripped");
    assert!(f.axes[5].y_m > 0.02, "{:?}", f.axes[5]);
    assert_eq!(state(&c), ControllerState::SafeHold);
    assert_eq!(c.fault_code, FaultCode::PositionLimit as u32);
    assert_eq!(c.fault_axis, 5);
    all_safe(&b, &c);
    // Latched: every later frame gets every axis's safe command, still naming axis 5.
    for _ in 0..50 {
        let c = b.run(1);
        assert_eq!(state(&c), ControllerState::SafeHold);
        assert_eq!(
            (c.fault_code, c.fault_axis),
            (FaultCode::PositionLimit as u32, 5)
        );
        all_safe(&b, &c);
    }
    // The status frame names the axis and counts the fault against it alone.
    let inst = LoopInstruments::new();
    let s = *b.core.fill_status(&inst, 1);
    assert_eq!(s.state, ControllerState::SafeHold as u32);
    assert_eq!(s.fault_code, FaultCode::PositionLimit as u32);
    assert_eq!((s.axis_count, s.fault_axis), (6, 5));
    for i in 0..6 {
        assert_eq!(
            s.axes[i].faults,
            u32::from(i == 5),
            "axis {i}: {:?}",
            s.axes[i]
        );
        assert_eq!(s.axes[i].refused, 0, "axis {i}");
        assert_eq!(s.axes[i].u_v, b.safe[i], "axis {i}");
    }
    assert!(s.axes[6..].iter().all(|a| *a == StatusAxis::ZERO));
    // The end of the run names it too (the reason it stopped), every axis on its safe command.
    let stop = *b.core.finish(0);
    assert_eq!(state(&stop), ControllerState::Stopped);
    assert_eq!(
        (stop.fault_code, stop.fault_axis),
        (FaultCode::PositionLimit as u32, 5)
    );
    all_safe(&b, &stop);
}

#[test]
fn a_nan_burst_on_axis_3_is_counted_against_it_and_trips_naming_it() {
    let mut b = six(|_| {});
    let good = b.run(300);
    let trip_after = b.cfg.safety.trip_after as u64;
    for i in 0..trip_after {
        let mut f = b.frame();
        f.axes[3].y_m = f64::NAN;
        let c = b.answer(&f);
        if i + 1 < trip_after {
            assert_eq!(state(&c), ControllerState::Running, "refusal {i}");
            assert_eq!(c.fault_axis, NO_AXIS);
            for k in 0..6 {
                assert_eq!(c.axes[k].u_v, good.axes[k].u_v, "axis {k}: held");
            }
        } else {
            assert_eq!(state(&c), ControllerState::SafeHold);
            assert_eq!(c.fault_code, FaultCode::SensorInvalid as u32);
            assert_eq!(c.fault_axis, 3);
            all_safe(&b, &c);
        }
    }
    let s = *b.core.fill_status(&LoopInstruments::new(), 1);
    assert_eq!(s.fault_axis, 3);
    for i in 0..6 {
        let (refused, faults) = if i == 3 {
            (trip_after as u32, 1)
        } else {
            (0, 0)
        };
        assert_eq!(
            (s.axes[i].refused, s.axes[i].faults),
            (refused, faults),
            "axis {i}"
        );
    }
    assert_eq!(b.core.rejections().non_finite, trip_after);
}

#[test]
fn the_status_frames_largest_error_is_since_the_last_status_frame() {
    let mut b = six(|_| {});
    let inst = LoopInstruments::new();
    b.run(200);
    let _ = b.core.fill_status(&inst, 1);
    // The largest |ref − y| of the frames stepped in this window, from the telemetry.
    let mut worst = [0.0f64; 6];
    let mut last = None;
    for _ in 0..300 {
        let f = b.frame();
        let t = f.t_sample_ns;
        b.core.on_frame(&f, t);
        let c = *b.core.stamp_command(t);
        let tm = *b.core.fill_telemetry(t, t).unwrap();
        b.core.end_cycle();
        last = Some(c);
        for (i, w) in worst.iter_mut().enumerate() {
            *w = w.max((tm.axes[i].ref_y_m - f.axes[i].y_m).abs());
        }
        for (i, rig) in std::iter::once(&mut b.rig)
            .chain(b.more.iter_mut())
            .enumerate()
        {
            rig.step(c.axes[i].u_v);
        }
        b.k += 1;
    }
    let s = *b.core.fill_status(&inst, 2);
    let last = last.unwrap();
    for (i, &w) in worst.iter().enumerate() {
        assert!(w > 0.0);
        assert_eq!(s.axes[i].err_abs_max_m, w, "axis {i}");
        assert_eq!(
            s.axes[i].u_v, last.axes[i].u_v,
            "axis {i}: the last command"
        );
    }
    // Nothing stepped since: the next status frame says 0 on every axis.
    let s = *b.core.fill_status(&inst, 3);
    assert!(
        s.axes[..6].iter().all(|a| a.err_abs_max_m == 0.0),
        "{:?}",
        s.axes
    );
    // Refused frames are not stepped either.
    let mut f = b.frame();
    f.axes[0].p_l_pa = f64::INFINITY;
    b.answer(&f);
    let s = *b.core.fill_status(&inst, 4);
    assert!(
        s.axes[..6].iter().all(|a| a.err_abs_max_m == 0.0),
        "{:?}",
        s.axes
    );
    assert_eq!(s.axes[0].refused, 1);
}

#[test]
fn a_frame_of_another_axis_count_is_refused_as_layout_and_the_command_held() {
    let mut b = six(|_| {});
    let mut good = b.run(100);
    for (i, count) in [5u32, 7, 1, 16, 0].into_iter().enumerate() {
        let mut f = b.frame();
        f.axis_count = count;
        let c = b.answer(&f);
        assert_eq!(
            b.core.rejections().layout,
            i as u64 + 1,
            "axis_count {count}"
        );
        assert_eq!(c.axis_count, 6, "axis_count {count}");
        assert_eq!(c.sample_seq, f.seq, "still answered");
        assert_eq!(state(&c), ControllerState::Running, "axis_count {count}");
        for k in 0..6 {
            assert_eq!(c.axes[k].u_v, good.axes[k].u_v, "axis_count {count}: held");
        }
        // A layout refusal is no axis's: nothing counted against one.
        let s = *b.core.fill_status(&LoopInstruments::new(), i as u64);
        assert!(s.axes[..6].iter().all(|a| a.refused == 0), "{:?}", s.axes);
        // A good frame in between, so the refusals never trip.
        good = b.run(1);
        assert_eq!(state(&good), ControllerState::Running);
    }
}

/// Before its first valid frame the core sizes its answers by the last command's axis count,
/// which is still 0: the arming announcement and the answer to a refused first frame say
/// `axis_count` 1 and carry axis 0's safe command only (src/process/controller/core.rs,
/// `announce` and `on_frame`'s refused branch; the fix: start `command.axis_count` at
/// `run.axes`).
#[test]
fn before_the_first_frame_a_six_axis_controller_speaks_for_six_axes() {
    let mut b = six(|_| {});
    let a = b.sent[0];
    assert_eq!(state(&a), ControllerState::Armed);
    all_safe(&b, &a);
    // A refused first frame: the safe command of every axis.
    let mut f = b.frame();
    f.axes[2].v_e_v = f64::NAN;
    let c = b.answer(&f);
    assert_eq!(state(&c), ControllerState::Armed);
    all_safe(&b, &c);
}

/// The journal frame is taken in place and emptied when the next step first writes to it:
/// every frame taken must read as if each step had started from an empty one.
#[test]
fn each_journal_frame_holds_only_its_own_step() {
    use ehactl::wire::{JOURNAL_FRAME, JOURNAL_STALE, JournalFrame};
    let mut b = Bench::new(|c| c.run.axes = 3);
    let _ = b.core.take_journal(0, false);
    b.run(5);
    // A frame step with a request: the request, the frame's active axes, the command.
    let mut f = b.frame();
    // A slot beyond `axis_count` is not part of the frame: it is not journalled.
    f.axes[5].y_m = 0.25;
    assert!(b.request(ControlRequest::Stop, 77));
    b.answer(&f);
    let j = *b.core.take_journal(1, false).unwrap();
    assert!(j.has(JOURNAL_FRAME));
    assert_eq!(j.request_count, 1);
    assert_eq!(j.requests[0].request_id, 77);
    assert_eq!(j.sensor.seq, f.seq);
    assert_eq!(&j.sensor.axes[..3], &f.axes[..3]);
    assert_eq!(j.sensor.axes[5].y_m, 0.0);
    assert_eq!(j.command, *b.core.command());
    assert!(!b.core.journal_pending(false), "taken: nothing new yet");
    // A step without a frame: no sensor, no command, no request left over.
    b.core.on_stale_cycle();
    let j = *b.core.take_journal(2, false).unwrap();
    assert_eq!(j.events, JOURNAL_STALE);
    assert_eq!(j.request_count, 0);
    assert_eq!(j.requests[0].request_id, 0);
    assert_eq!(j.sensor, JournalFrame::ZERO_SENSOR);
    assert_eq!(j.command, JournalFrame::ZERO_COMMAND);
    assert_eq!(j.t_taken_ns, 2);
    // The last frame, asked for with nothing new: only `finished`.
    let j = *b.core.take_journal(3, true).unwrap();
    let mut empty = JournalFrame::zeroed();
    empty.events = ehactl::wire::JOURNAL_FINISHED;
    (empty.seq, empty.cycles, empty.t_wake_ns, empty.t_taken_ns) = (j.seq, j.cycles, 3, 3);
    assert_eq!(j, empty);
}
