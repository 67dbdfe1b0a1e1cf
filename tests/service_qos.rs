//! A client that creates a service before the controller, with iceoryx2's default settings
//! (history 0, buffer 2, 2 publishers, …, as `config/iceoryx2.toml` has them): on `status`
//! and `control` the controller process starts anyway and uses the client's services; on
//! `sensor` it refuses with a message naming the service and both settings. No timing is
//! asserted (the waits are give-up limits only).

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::ipc::services::{self, Endpoint, IpcConfig};
use ehactl::ipc::wire::{ControlFrame, ControllerState, SensorFrame, StatusFrame};
use ehactl::wire::{ControlRequest, FaultCode, LAYOUT_VERSION};
use iceoryx2::prelude::{Node, PortFactory, ServiceName, ipc};

fn ipc_config(name: &str) -> IpcConfig {
    IpcConfig {
        prefix: format!("ehactl-qos-{name}-{}", std::process::id()),
        ..IpcConfig::default()
    }
}

fn name(cfg: &IpcConfig, e: Endpoint) -> ServiceName {
    ServiceName::new(&cfg.service_name(e)).unwrap()
}

fn controller(cfg: &IpcConfig, mode: &str, out: &std::path::Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ehactl"));
    c.args([
        "controller",
        "--mode",
        mode,
        "--prefix",
        &cfg.prefix,
        "--out",
    ])
    .arg(out)
    .current_dir(common::root());
    c
}

/// SIGTERM (the controller's orderly stop) to a child this test started.
fn terminate(child: &mut Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
}

#[test]
fn the_controller_starts_on_status_and_control_services_a_default_client_created_first() {
    let cfg = ipc_config("default-client");
    let node: Node<ipc::Service> = services::create_node(&cfg, "client").unwrap();
    // Exactly what a client using iceoryx2's defaults does: no QoS set.
    let status = node
        .service_builder(&name(&cfg, Endpoint::Status))
        .publish_subscribe::<StatusFrame>()
        .open_or_create()
        .unwrap();
    let control = node
        .service_builder(&name(&cfg, Endpoint::Control))
        .publish_subscribe::<ControlFrame>()
        .open_or_create()
        .unwrap();
    assert_eq!(status.static_config().history_size(), 0);
    assert_eq!(control.static_config().subscriber_max_buffer_size(), 2);
    let monitor = status.subscriber_builder().create().unwrap();
    let operator = control.publisher_builder().create().unwrap();

    let out = common::scratch("qos-default-client");
    let mut child = controller(&cfg, "timer", &out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The controller's status frames reach the client's subscriber; its stop request reaches
    // the controller.
    let give_up = Instant::now() + Duration::from_secs(30);
    let mut seen_status = false;
    let mut stopped = false;
    let mut asked = false;
    while Instant::now() < give_up && !stopped {
        if let Ok(Some(exit)) = child.try_wait() {
            let o = child.wait_with_output().unwrap();
            panic!(
                "the controller ended early ({exit}): {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        if let Some(s) = services::receive_latest(&monitor).unwrap() {
            assert_eq!(s.layout_version, LAYOUT_VERSION);
            seen_status = true;
            stopped = asked
                && s.state == ControllerState::SafeHold as u32
                && s.fault_code == FaultCode::OperatorStop as u32;
        }
        if seen_status && !asked {
            let request = ControlFrame {
                layout_version: LAYOUT_VERSION,
                request: ControlRequest::Stop as u32,
                request_id: 1,
                t_request_ns: 0,
            };
            services::send_copy(&operator, &request).unwrap();
            asked = true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    terminate(&mut child);
    let o = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(seen_status, "no status frame from the controller: {stderr}");
    assert!(stopped, "the stop request was not honoured: {stderr}");
    assert!(o.status.success(), "{}: {stderr}", o.status);
}

#[test]
fn a_sensor_service_without_history_is_refused_naming_the_service_and_both_settings() {
    let cfg = ipc_config("default-sensor");
    let node: Node<ipc::Service> = services::create_node(&cfg, "client").unwrap();
    let _sensor = node
        .service_builder(&name(&cfg, Endpoint::Sensor))
        .publish_subscribe::<SensorFrame>()
        .open_or_create()
        .unwrap();
    let out = common::scratch("qos-default-sensor");
    let o = controller(&cfg, "lockstep", &out).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    let service = cfg.service_name(Endpoint::Sensor);
    for needle in [
        service.as_str(),
        "exists with history_size 0",
        "ehactl creates it with history_size 1",
    ] {
        assert!(stderr.contains(needle), "{needle:?} not in: {stderr}");
    }
}
