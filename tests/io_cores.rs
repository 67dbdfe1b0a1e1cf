//! The I/O side's cores driven cycle by cycle, without processes, ports, sockets or clocks:
//! the plant ([`PlantCore`]), the bridge ([`BridgeCore`]) and the fake driver
//! ([`DriverCore`]). Instants are made-up numbers; nothing here measures time.

mod common;

use ehactl::bridge::fake_driver::DriverCore;
use ehactl::bridge::node::BridgeCore;
use ehactl::bridge::udp_wire::{self, FLAG_HELD, FLAG_SAFE_COMMAND, SensorDatagram};
use ehactl::config::closed_loop::ClosedLoopConfig;
use ehactl::config::io_nodes::{
    BridgeSettings, FakeDriverSettings, IoSettingsError, PlantSettings,
};
use ehactl::config::realtime::Mode;
use ehactl::faults::{FaultSpec, Publish};
use ehactl::model::p1::P1Rig;
use ehactl::process::plant::{Offered, PlantCore};
use ehactl::wire::{
    CommandFrame, ControllerState, LAYOUT_VERSION, NO_SAMPLE, STATUS_END_OF_RUN,
    STATUS_SAFE_COMMAND_LATCHED, STATUS_SIMULATED,
};
use zerocopy::little_endian::{F64, U16, U32, U64};

const MS: u64 = 1_000_000;

fn rig() -> ClosedLoopConfig {
    common::closed_loop("rig.toml")
}

fn bridge_cfg() -> ClosedLoopConfig {
    common::closed_loop("bridge.toml")
}

fn command(sample_seq: u64, state: ControllerState, u_v: f64) -> CommandFrame {
    let mut c = CommandFrame::zeroed();
    c.axis_count = 1;
    c.sample_seq = sample_seq;
    c.controller_state = state as u32;
    c.axes[0].u_v = u_v;
    c
}

// ------------------------------------------------------------------------------------------
// The plant
// ------------------------------------------------------------------------------------------

fn plant(mode: Mode, samples: u64) -> (PlantSettings, PlantCore) {
    let s = PlantSettings::from_config(&rig(), mode).unwrap();
    let mut core = PlantCore::new(&s, samples);
    core.start(0);
    (s, core)
}

#[test]
fn the_plant_publishes_sample_k_and_flags_the_last_one() {
    let (_, mut core) = plant(Mode::Timer, 3);
    for k in 0..3 {
        assert_eq!(core.sample(k, 10 + k * MS), Publish::Now);
        let f = core.frame();
        assert_eq!((f.layout_version, f.axis_count), (LAYOUT_VERSION, 1));
        assert_eq!((f.seq, f.t_sample_ns), (k, 10 + k * MS));
        let end = if k == 2 { STATUS_END_OF_RUN } else { 0 };
        assert_eq!(f.axes[0].status, STATUS_SIMULATED | end);
        assert_eq!(
            core.offer(&command(k, ControllerState::Running, 0.1), 0),
            Offered::Fresh
        );
        core.end_period(k, 0);
    }
    assert_eq!(core.counts().published, 3);
}

#[test]
fn the_plant_applies_the_command_zero_order_held_as_the_simulation_steps_the_rig() {
    let (s, mut core) = plant(Mode::Timer, 100);
    let (rig, seed) = s.rigs[0];
    let mut reference = P1Rig::new(rig, s.sample_period_s, seed);
    let u = [0.5, -0.25, 1.0];
    for (k, &u_v) in u.iter().enumerate() {
        let k = k as u64;
        core.sample(k, k * MS);
        let z = reference.measure();
        assert_eq!(core.frame().axes[0].y_m, z.y_m, "same noise, same order");
        assert_eq!(core.y_true_m(0), reference.state()[0]);
        assert_eq!(
            core.offer(&command(k, ControllerState::Running, u_v), k * MS + 1),
            Offered::Fresh
        );
        let row = core.end_period(k, k * MS + 2);
        assert_eq!(
            row,
            [k as f64, k as f64 * 1e-3, reference.state()[0], u_v, 0.0]
        );
        reference.step(u_v);
    }
    // No answer for sample 3: the last command is held over its period.
    core.sample(3, 3 * MS);
    reference.measure();
    core.missed();
    let row = core.end_period(3, 3 * MS + 2);
    assert_eq!(row[3], 1.0, "held");
    reference.step(1.0);
    core.sample(4, 4 * MS);
    reference.measure();
    assert_eq!(core.y_true_m(0), reference.state()[0]);
    assert_eq!(core.counts().late, 1);
}

#[test]
fn the_plant_ignores_announcements_and_other_samples_while_waiting_for_its_answer() {
    let (_, mut core) = plant(Mode::Timer, 10);
    core.sample(4, 4 * MS);
    for c in [
        command(NO_SAMPLE, ControllerState::Armed, 0.0),
        command(NO_SAMPLE, ControllerState::SafeHold, 0.0),
        command(NO_SAMPLE, ControllerState::Running, 2.0),
        command(3, ControllerState::Running, 2.0),
        CommandFrame {
            layout_version: LAYOUT_VERSION + 1,
            ..command(4, ControllerState::Running, 2.0)
        },
    ] {
        assert_eq!(core.offer(&c, 1), Offered::Ignored, "{c:?}");
    }
    assert_eq!(core.counts().not_running, 0);
    // The controller's last frame (Stopped, answering no sample) ends the wait: safe command.
    assert_eq!(
        core.offer(&command(NO_SAMPLE, ControllerState::Stopped, 2.0), 2),
        Offered::Safe
    );
    assert_eq!(core.u_applied_v(0), 0.0);
}

#[test]
fn a_not_running_controllers_answer_gets_the_safe_command() {
    let mut cfg = rig();
    cfg.realtime.plant_safe_command_v = -0.5;
    let s = PlantSettings::from_config(&cfg, Mode::Timer).unwrap();
    let mut core = PlantCore::new(&s, 10);
    core.sample(0, 0);
    assert_eq!(
        core.offer(&command(0, ControllerState::Running, 0.7), 1),
        Offered::Fresh
    );
    core.end_period(0, 2);
    for (k, state) in [(1, ControllerState::Armed), (2, ControllerState::SafeHold)] {
        core.sample(k, k * MS);
        assert_eq!(core.offer(&command(k, state, 0.7), k * MS), Offered::Safe);
        assert_eq!(core.end_period(k, k * MS)[3], -0.5);
    }
    // A Running controller's non-finite command is no command either.
    core.sample(3, 3 * MS);
    assert_eq!(
        core.offer(&command(3, ControllerState::Running, f64::NAN), 3 * MS),
        Offered::Safe
    );
    assert_eq!(core.counts().not_running, 3);
    assert_eq!(core.counts().bad, 0);
}

#[test]
fn the_plants_watchdog_latches_after_watchdog_periods_and_releases_on_a_running_command() {
    let (s, mut core) = plant(Mode::Timer, 100);
    assert_eq!(s.watchdog_periods, 3);
    core.sample(0, 0);
    core.offer(&command(0, ControllerState::Running, 0.4), 5);
    assert_eq!(core.end_period(0, 5)[4], 0.0);
    // Three periods without a fresh command (one missed, two not Running): latched on the third.
    let mut latched = Vec::new();
    for k in 1..=3 {
        core.sample(k, k * MS);
        if k == 1 {
            core.missed();
        } else {
            core.offer(&command(k, ControllerState::SafeHold, 0.4), k * MS);
        }
        let row = core.end_period(k, k * MS + 7);
        latched.push(row[4]);
        if k == 3 {
            assert_eq!(row[3], s.safe_command_v);
        }
    }
    assert_eq!(latched, [0.0, 0.0, 1.0]);
    assert_eq!(core.watchdog().trips(), 1);
    assert_eq!(core.counts().watchdog_worst_ns, 3 * MS + 7 - 5);
    // The next frames say so; a Running command releases the latch at once.
    core.sample(4, 4 * MS);
    assert_ne!(core.frame().axes[0].status & STATUS_SAFE_COMMAND_LATCHED, 0);
    core.offer(&command(4, ControllerState::Running, 0.3), 4 * MS);
    assert_eq!(core.end_period(4, 4 * MS)[3..], [0.3, 0.0]);
    core.sample(5, 5 * MS);
    assert_eq!(core.frame().axes[0].status & STATUS_SAFE_COMMAND_LATCHED, 0);
    assert_eq!(core.watchdog().latched_periods(), 1);
}

#[test]
fn in_lockstep_the_plants_watchdog_never_latches() {
    let (_, mut core) = plant(Mode::Lockstep, 100);
    for k in 0..10 {
        core.sample(k, 0);
        core.offer(&command(k, ControllerState::Armed, 0.0), 0);
        assert_eq!(core.end_period(k, 0)[4], 0.0);
    }
    assert_eq!(core.watchdog().trips(), 0);
}

fn fault(spec: &str) -> FaultSpec {
    FaultSpec::parse(spec, |t| {
        t.trim_end_matches('s')
            .parse::<f64>()
            .map_err(|e| e.to_string())
    })
    .unwrap()
}

#[test]
fn faults_are_applied_to_the_frame_and_the_answer_is_matched_on_the_published_seq() {
    let mut cfg = rig();
    cfg.faults = vec![fault("drop@0.002s:1"), fault("seq_jump@0.004s:1")];
    let s = PlantSettings::from_config(&cfg, Mode::Timer).unwrap();
    let mut core = PlantCore::new(&s, 10);
    assert_eq!(core.sample(2, 0), Publish::Never);
    core.end_period(2, 0);
    assert_eq!(core.sample(4, 0), Publish::Now);
    let seq = core.frame().seq;
    assert_ne!(seq, 4);
    assert_eq!(
        core.offer(&command(4, ControllerState::Running, 0.1), 0),
        Offered::Ignored
    );
    assert_eq!(
        core.offer(&command(seq, ControllerState::Running, 0.1), 0),
        Offered::Fresh
    );
    assert_eq!(core.faults_injected(), 2);
    assert_eq!(core.counts().published, 1);
    // And lockstep refuses a fault that needs a clock.
    cfg.faults = vec![fault("delay@0.1s:1")];
    assert!(matches!(
        PlantSettings::from_config(&cfg, Mode::Lockstep),
        Err(IoSettingsError::FaultNeedsClock(_))
    ));
}

// ------------------------------------------------------------------------------------------
// The bridge
// ------------------------------------------------------------------------------------------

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

fn bridge(mode: Mode) -> BridgeCore {
    BridgeCore::new(&BridgeSettings::from_config(&bridge_cfg(), mode).unwrap())
}

#[test]
fn the_bridge_refuses_a_wrong_peer_a_stale_seq_and_a_bad_crc_and_counts_each() {
    let mut core = bridge(Mode::Timer);
    let mut d = sensor(5, 0.01, 0);
    assert!(core.datagram(d.seal(), false, 10).is_none(), "wrong peer");
    assert!(core.datagram(d.seal(), true, 20).is_some());
    core.offer(&command(5, ControllerState::Running, 0.2));
    core.answer(21);
    for seq in [5, 4] {
        let mut stale = sensor(seq, 0.01, 0);
        assert!(core.datagram(stale.seal(), true, 30).is_none(), "seq {seq}");
    }
    let mut bad = *sensor(6, 0.01, 0).seal();
    bad[40] ^= 1;
    assert!(core.datagram(&bad, true, 40).is_none());
    assert!(core.datagram(&bad[..10], true, 41).is_none());
    let m = core.malformed();
    assert_eq!(
        (m.wrong_peer, m.stale_seq, m.bad_crc, m.short),
        (1, 2, 1, 1)
    );
    let c = core.counts();
    assert_eq!((c.received, c.forwarded, c.sent), (6, 1, 1));
    assert_eq!(core.last_published(), Some(5));
}

#[test]
fn the_bridge_forwards_the_sample_and_the_controllers_command() {
    let mut core = bridge(Mode::Timer);
    let mut d = sensor(7, 0.012, STATUS_SIMULATED);
    let fwd = core.datagram(d.seal(), true, 50_000).unwrap();
    assert_eq!(fwd.sensor_hop_ns, 50_000 - 2_007);
    let f = *fwd.frame;
    assert_eq!((f.seq, f.t_sample_ns, f.axis_count), (7, 50_000, 1));
    assert_eq!((f.axes[0].y_m, f.axes[0].status), (0.012, STATUS_SIMULATED));
    assert!(!core.offer(&command(6, ControllerState::Running, 9.0)));
    assert!(!core.offer(&command(NO_SAMPLE, ControllerState::Armed, 9.0)));
    assert!(core.offer(&command(7, ControllerState::Running, 0.3)));
    let (bytes, end) = core.answer(60_000);
    assert!(!end);
    let a = udp_wire::decode_command(bytes).unwrap();
    assert_eq!((a.sample_seq.get(), a.t_sample_ns.get()), (7, 1_007));
    assert_eq!((a.seq.get(), a.t_command_ns.get()), (0, 60_000));
    assert_eq!(a.controller_state.get(), ControllerState::Running as u32);
    assert_eq!((a.u_v[0].get(), a.flags.get()), (0.3, 0));

    // No answer: the last command held, flagged; after watchdog_periods, the safe command.
    let mut flags = Vec::new();
    for seq in 8..11 {
        let mut d = sensor(seq, 0.0, if seq == 10 { STATUS_END_OF_RUN } else { 0 });
        core.datagram(d.seal(), true, seq * MS).unwrap();
        let (bytes, end) = core.answer(seq * MS);
        let a = udp_wire::decode_command(bytes).unwrap();
        flags.push((a.flags.get(), a.u_v[0].get(), end));
    }
    assert_eq!(
        flags,
        [
            (FLAG_HELD, 0.3, false),
            (FLAG_HELD, 0.3, false),
            (FLAG_HELD | FLAG_SAFE_COMMAND, 0.0, true),
        ]
    );
    let mut d = sensor(11, 0.0, 0);
    let f = core.datagram(d.seal(), true, 11 * MS).unwrap().frame;
    assert_ne!(f.axes[0].status & STATUS_SAFE_COMMAND_LATCHED, 0);
}

#[test]
fn a_restarted_driver_starts_a_new_session_continuing_the_published_seq() {
    let mut core = bridge(Mode::Timer);
    for seq in 0..3 {
        let mut d = sensor(seq, 0.0, 0);
        core.datagram(d.seal(), true, seq * MS).unwrap();
        core.answer(seq * MS);
    }
    core.quiet(2 * MS + 200 * MS); // 200 ms of silence > driver_timeout_ms
    let mut d = sensor(0, 0.0, 0);
    let f = core.datagram(d.seal(), true, 300 * MS).unwrap().frame;
    assert_eq!(f.seq, 3);
    let c = core.counts();
    assert_eq!((c.driver_losses, c.driver_sessions), (1, 2));
}

// ------------------------------------------------------------------------------------------
// The fake driver
// ------------------------------------------------------------------------------------------

#[test]
fn a_sample_makes_the_round_trip_driver_bridge_driver() {
    let cfg = bridge_cfg();
    let s = FakeDriverSettings::from_config(&cfg, Mode::Timer).unwrap();
    assert_eq!(
        (s.bind, s.bridge),
        (
            cfg.bridge.as_ref().unwrap().driver,
            cfg.bridge.as_ref().unwrap().bind
        )
    );
    let mut driver = DriverCore::new(&s, 5);
    let mut bridge = bridge(Mode::Timer);
    let mut reference = P1Rig::new(s.rig, s.sample_period_s, s.seed);
    for k in 0..5u64 {
        driver.sample(k, k * MS);
        let sent = *driver.seal(k * MS + 100);
        let z = reference.measure();
        let f = *bridge.datagram(&sent, true, k * MS + 200).unwrap().frame;
        assert_eq!((f.seq, f.axes[0].y_m), (k, z.y_m));
        let end = f.axes[0].status & STATUS_END_OF_RUN != 0;
        assert_eq!(end, k == 4);
        let u_v = 0.1 * k as f64;
        assert!(bridge.offer(&command(k, ControllerState::Running, u_v)));
        let (reply, last) = bridge.answer(k * MS + 300);
        assert_eq!(last, end);
        let reply = *reply;
        // A late answer to the previous sample is refused before the right one arrives.
        if k > 0 {
            let mut old = udp_wire::CommandDatagram::new();
            old.axis_count = U16::new(1);
            old.sample_seq = U64::new(k - 1);
            assert!(driver.datagram(old.seal(), true, k * MS + 350).is_none());
        }
        assert!(
            driver.datagram(&reply, false, k * MS + 390).is_none(),
            "wrong peer"
        );
        let r = driver.datagram(&reply, true, k * MS + 400).unwrap();
        assert_eq!(
            (r.round_trip_ns, r.command_hop_ns, r.applied),
            (300, 100, true)
        );
        assert!(driver.answered());
        let row = driver.end_period();
        assert_eq!(
            row,
            [
                k as f64,
                k as f64 * 1e-3,
                reference.state()[0],
                u_v,
                1.0,
                0.0
            ]
        );
        reference.step(u_v);
    }
    let m = driver.malformed();
    assert_eq!((m.stale_seq, m.wrong_peer), (4, 5));
    assert_eq!(driver.counts().sent, 5);
}

#[test]
fn the_fake_drivers_watchdog_latches_its_safe_command_without_answers() {
    let mut cfg = bridge_cfg();
    cfg.bridge.as_mut().unwrap().driver_safe_command_v = 0.25;
    let s = FakeDriverSettings::from_config(&cfg, Mode::Timer).unwrap();
    let mut driver = DriverCore::new(&s, 10);
    let mut rows = Vec::new();
    for k in 0..4 {
        driver.sample(k, k * MS);
        driver.seal(k * MS);
        driver.missed();
        rows.push(driver.end_period()[3..].to_vec());
    }
    assert_eq!(
        rows,
        [
            vec![0.0, 0.0, 0.0],
            vec![0.0, 0.0, 0.0],
            vec![0.25, 0.0, 1.0],
            vec![0.25, 0.0, 1.0]
        ]
    );
    assert_eq!(driver.counts().late, 4);
    driver.sample(4, 4 * MS);
    // The next sensor datagram carries the latch.
    let sent = *driver.seal(4 * MS);
    let d = udp_wire::decode_sensor(&sent).unwrap();
    assert_ne!(d.axes[0].status.get() & STATUS_SAFE_COMMAND_LATCHED, 0);
}

#[test]
fn settings_refuse_a_config_the_process_cannot_run() {
    let p2 = common::closed_loop("p2-paper.toml");
    assert_eq!(
        PlantSettings::from_config(&p2, Mode::Timer).unwrap_err(),
        IoSettingsError::NotP1
    );
    assert_eq!(
        BridgeSettings::from_config(&rig(), Mode::Timer).unwrap_err(),
        IoSettingsError::NoBridgeSection
    );
    let b = BridgeSettings::from_config(&bridge_cfg(), Mode::Lockstep).unwrap();
    assert_eq!(b.command_wait_ns(), 10_000_000_000);
    assert_eq!(b.rt.fifo_priority, None, "lockstep runs SCHED_OTHER");
}

/// The controller's last frame (`Stopped`, `sample_seq` = none) may overwrite the answer to
/// the bridge's last sample in the latest-value command buffer: the bridge takes it as the
/// answer (the safe command, not fresh), as the plant does, instead of waiting out the
/// lockstep timeout.
#[test]
fn the_bridge_takes_the_controllers_last_frame_as_the_answer() {
    let mut core = bridge(Mode::Lockstep);
    let mut d = sensor(3, 0.01, STATUS_END_OF_RUN);
    core.datagram(d.seal(), true, 1_000).unwrap();
    assert!(!core.offer(&command(NO_SAMPLE, ControllerState::Armed, 9.0)));
    assert!(core.offer(&command(NO_SAMPLE, ControllerState::Stopped, 9.0)));
    let (bytes, _) = core.answer(2_000);
    let a = udp_wire::decode_command(bytes).unwrap();
    assert_eq!(a.controller_state.get(), ControllerState::Stopped as u32);
    assert_ne!(
        a.u_v[0].get(),
        9.0,
        "a Stopped controller's command is not applied"
    );
}
