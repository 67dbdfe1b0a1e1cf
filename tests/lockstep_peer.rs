//! A third-party lockstep plant needs no `sensor_ready` event: this test plays one that never
//! creates a notifier — publish sample k, poll the command service for the command answering
//! k (refreshing the publisher's connections while it waits, so a controller that attaches
//! late still gets the frame), then sample k + 1 — against the real `ehactl controller
//! --mode lockstep`. No timing is asserted (the waits are give-up limits only).

mod common;

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use ehactl::ipc::answer::{self, WaitPolicy, Waited};
use ehactl::ipc::services::{self, IpcConfig};
use ehactl::ipc::wire::{ControllerState, SensorFrame};
use ehactl::wire::{STATUS_END_OF_RUN, STATUS_SIMULATED};

const SAMPLES: u64 = 200;

#[test]
fn a_lockstep_controller_answers_a_plant_that_never_notifies_sensor_ready() {
    let cfg = IpcConfig {
        prefix: format!("ehactl-silent-plant-{}", std::process::id()),
        ..IpcConfig::default()
    };
    let node = services::create_node(&cfg, "silent-plant").unwrap();
    let sensor = services::sensor_publisher(&node, &cfg).unwrap();
    let command = services::command_subscriber(&node, &cfg).unwrap();

    let out = common::scratch("silent-plant");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "controller",
            "--mode",
            "lockstep",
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

    let stop = AtomicBool::new(false);
    let mut frame = SensorFrame::zeroed();
    frame.axis_count = 1;
    let mut states = Vec::new();
    for k in 0..SAMPLES {
        frame.seq = k;
        frame.t_sample_ns = ehactl::rt::now_ns();
        // Small, changing readings (a frozen sensor would be refused).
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
        let give_up = ehactl::rt::now_ns() + 30_000_000_000;
        let waited = answer::wait_for_answer(
            WaitPolicy::spin(true, 0),
            give_up,
            &stop,
            ehactl::rt::now_ns,
            |_| {
                Ok::<_, services::ReceiveError>(services::receive_latest(&command)?.filter(|c| {
                    // The answer, or the controller's last frame (Stopped), which
                    // may overwrite the answer to the end-of-run sample.
                    c.sample_seq == k || c.controller_state == ControllerState::Stopped as u32
                }))
            },
            || {
                let _ = services::update_connections(&sensor);
            },
        )
        .unwrap();
        match waited {
            Waited::Answer(c) => states.push(c.controller_state),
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
    // The controller ends on the end-of-run flag.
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
    assert_eq!(states.len() as u64, SAMPLES, "every sample was answered");
    assert!(
        states
            .iter()
            .all(|&s| s != ControllerState::Starting as u32),
        "{stderr}"
    );
}
