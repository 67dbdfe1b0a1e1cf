//! The triggered controller's wake-up (`ehactl::rt::wake`, docs/realtime.md "Learning that a
//! frame arrived"): the spin is bounded and falls back to the event; frames on a clock are
//! seen once each, in order; and the real `ehactl controller --mode triggered` answers every
//! frame of a plant in order, whether the frames come on the grid (the spin sees them) or at
//! a phase that keeps moving (the event does). No timing is asserted: every wait here is a
//! give-up limit only.

mod common;

use std::cell::Cell;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use ehactl::ipc::answer::{self, WaitPolicy, Waited};
use ehactl::ipc::services::{self, IpcConfig};
use ehactl::ipc::wire::{ControllerState, SensorFrame};
use ehactl::rt::now_ns;
use ehactl::rt::wake::{Seen, SpinSettings, Wake};
use ehactl::wire::{STATUS_END_OF_RUN, STATUS_SIMULATED};

const P: u64 = 1_000_000;

/// A frame that never comes: every wait ends (the spin is bounded), falls back to the event
/// for what is left of the period once the spin has run out, and the periods are counted as
/// without a frame.
#[test]
fn a_spin_that_sees_no_frame_falls_back_to_the_event() {
    let mut w = Wake::new(
        SpinSettings {
            spin_ns: 200_000,
            lead_ns: 50_000,
        },
        P,
    );
    // Learn a phase first: one frame through the event.
    let there = Cell::new(true);
    let r = w.wait(|| there.get(), |_| {});
    assert_eq!(r.seen, Some(Seen::Late));
    there.set(false);
    let fallbacks = Cell::new(0u32);
    for _ in 0..5 {
        let looks_before = Cell::new(0u64);
        let r = w.wait(
            || {
                looks_before.set(looks_before.get() + 1);
                false
            },
            |timeout| {
                fallbacks.set(fallbacks.get() + 1);
                // The fallback never waits longer than a period.
                assert!(timeout <= Duration::from_nanos(P), "{timeout:?}");
                std::thread::sleep(timeout);
            },
        );
        assert_eq!(r.seen, None);
        assert!(
            looks_before.get() >= 2,
            "the spin looked before falling back"
        );
    }
    // (A wake-up later than the whole period — a loaded machine — leaves no time to wait.)
    assert!(fallbacks.get() >= 1, "the event took over after the spin");
    let rep = w.report();
    assert_eq!(rep.none, 5);
    assert_eq!(rep.spin.count, 5);
}

/// A spin of 0 is the event alone: no sleep, no spin, the fallback waits.
#[test]
fn without_a_spin_the_event_alone_waits() {
    let mut w = Wake::new(SpinSettings::EVENT_ONLY, P);
    let n = Cell::new(0u32);
    for _ in 0..3 {
        let r = w.wait(
            || {
                n.set(n.get() + 1);
                n.get().is_multiple_of(2)
            },
            |_| {},
        );
        assert_eq!(r.seen, Some(Seen::Late));
    }
    let rep = w.report();
    assert_eq!((rep.caught, rep.already_there, rep.late), (0, 0, 3));
    assert_eq!(rep.spin.count, 0);
    assert_eq!(rep.sleep_lateness.count, 0);
}

/// Frames on a 1 ms clock at a fixed phase: every period sees exactly its frame, and the spin
/// (not only the event) sees some of them once the phase is learnt.
#[test]
fn frames_on_a_clock_are_each_seen_once_in_order() {
    let mut w = Wake::new(
        SpinSettings {
            spin_ns: 450_000,
            lead_ns: 250_000,
        },
        P,
    );
    let phase = 300_000;
    let first = (now_ns() / P + 2) * P + phase;
    let taken = Cell::new(0u64);
    for _ in 0..100 {
        // Frame k is there from first + k·P until taken.
        let ready = || {
            let due = (now_ns().saturating_sub(first)) / P + u64::from(now_ns() >= first);
            due > taken.get()
        };
        let r = w.wait(ready, |t| {
            std::thread::sleep(t.min(Duration::from_micros(50)))
        });
        if r.seen.is_some() {
            taken.set(taken.get() + 1);
        }
    }
    let rep = w.report();
    assert!(taken.get() >= 90, "{rep:?}");
    assert!(rep.caught + rep.already_there > 0, "{rep:?}");
}

/// The real controller in triggered mode against a test plant that notifies `sensor_ready`:
/// first 150 frames on the machine-wide 1 ms grid, then 150 whose phase moves by 137 µs every
/// frame (the spin mostly misses them; the event catches them). Every frame is answered, in
/// order.
#[test]
fn a_triggered_controller_answers_every_frame_in_order() {
    let cfg = IpcConfig {
        prefix: format!("ehactl-wake-plant-{}", std::process::id()),
        ..IpcConfig::default()
    };
    let node = services::create_node(&cfg, "wake-plant").unwrap();
    let sensor = services::sensor_publisher(&node, &cfg).unwrap();
    let command = services::command_subscriber(&node, &cfg).unwrap();
    let ready = services::sensor_ready_notifier(&node, &cfg).unwrap();

    let out = common::scratch("wake-triggered");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "controller",
            "--mode",
            "triggered",
            "--prefix",
            &cfg.prefix,
            "--out",
        ])
        .arg(&out)
        .current_dir(common::root())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();

    // Wait until the controller is there (its first announcement on the command service).
    let give_up = Instant::now() + Duration::from_secs(30);
    while services::receive_latest(&command).unwrap().is_none() {
        assert!(Instant::now() < give_up, "no controller");
        let _ = services::update_connections(&sensor);
        std::thread::sleep(Duration::from_millis(5));
    }

    const SAMPLES: u64 = 300;
    let stop = AtomicBool::new(false);
    let mut frame = SensorFrame::zeroed();
    frame.axis_count = 1;
    let mut answered = Vec::new();
    let mut at = (now_ns() / P + 1) * P;
    for k in 0..SAMPLES {
        at += P + if k >= SAMPLES / 2 { 137_000 } else { 0 };
        ehactl::rt::sleep_until_ns(at);
        frame.seq = k;
        frame.t_sample_ns = now_ns();
        let x = k as f64 * 0.37;
        frame.axes[0].y_m = 1e-4 * x.sin();
        frame.axes[0].p_l_pa = 1e3 * x.cos();
        frame.axes[0].v_e_v = 1e-2 * (x * 0.5).sin();
        frame.axes[0].status = STATUS_SIMULATED
            | if k + 1 == SAMPLES {
                STATUS_END_OF_RUN
            } else {
                0
            };
        services::send_copy(&sensor, &frame).unwrap();
        let _ = services::notify(&ready);
        let waited = answer::wait_for_answer(
            WaitPolicy::spin(true, 0),
            now_ns() + 5_000_000_000,
            &stop,
            now_ns,
            |_| {
                Ok::<_, services::ReceiveError>(services::receive_latest(&command)?.filter(|c| {
                    c.sample_seq == k || c.controller_state == ControllerState::Stopped as u32
                }))
            },
            || {},
        )
        .unwrap();
        match waited {
            Waited::Answer(c) => answered.push(c.sample_seq),
            other => {
                let _ = child.kill();
                let o = child.wait_with_output().unwrap();
                panic!(
                    "no command for sample {k}: {other:?}; controller: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    }
    let give_up = Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(10));
    }
    if child.try_wait().unwrap().is_none() {
        let _ = child.kill();
    }
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{}: {stderr}", o.status);
    // In order: the answers are 0, 1, …, except that the controller's last frame (Stopped)
    // may have overwritten the answer to the end-of-run sample.
    let n = answered.len() as u64;
    assert_eq!(n, SAMPLES, "every sample was answered");
    for (k, &s) in answered.iter().enumerate().take(SAMPLES as usize - 1) {
        assert_eq!(s, k as u64, "answer {k} in order");
    }
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("controller_summary.json")).unwrap(),
    )
    .unwrap();
    let w = &s["triggered_wake"];
    let seen = ["caught", "already_there", "late"]
        .iter()
        .map(|k| w[k].as_u64().unwrap())
        .sum::<u64>();
    assert!(seen >= SAMPLES, "{w}");
    assert!(
        w["caught"].as_u64().unwrap() + w["already_there"].as_u64().unwrap() > 0,
        "the spin saw frames: {w}"
    );
    assert!(w["late"].as_u64().unwrap() > 0, "the event saw frames: {w}");
}
