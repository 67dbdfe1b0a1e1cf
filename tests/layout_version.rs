//! A peer of the previous wire layout (3: four axis slots, type names `.v3`) made the service
//! first: this build's openers refuse it with a message that names the type the service
//! carries and the one this build speaks, both in process (the `ipc::services` openers) and
//! as the controller process reports it. No timing is asserted (the waits are give-up limits
//! only).

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ehactl::ipc::services::{self, Endpoint, IpcConfig, LayoutMismatch, SubscriberOpenError};
use ehactl::wire::{SensorFrame, StatusFrame, WireType};
use iceoryx2::prelude::{Node, ServiceName, ZeroCopySend, ipc};

/// The sensor frame of wire layout 3, as an ehactl build of that layout declared it: 4 axis
/// slots of 32 bytes after a 24-byte header, 152 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct SensorFrameV3 {
    layout_version: u32,
    axis_count: u32,
    seq: u64,
    t_sample_ns: u64,
    axes: [[u64; 4]; 4],
}

// SAFETY: `#[repr(C)]`, only fixed-width integers and arrays of them, no pointers and no
// padding; the name is the one layout-3 builds recorded for their sensor frame.
unsafe impl ZeroCopySend for SensorFrameV3 {
    unsafe fn type_name() -> &'static str {
        "ehactl.SensorFrame.v3"
    }
}

/// The status frame of wire layout 3 (248 bytes).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
struct StatusFrameV3 {
    words: [u64; 31],
}

// SAFETY: as above: `#[repr(C)]`, an array of `u64`, no pointers, no padding.
unsafe impl ZeroCopySend for StatusFrameV3 {
    unsafe fn type_name() -> &'static str {
        "ehactl.StatusFrame.v3"
    }
}

const _: () = assert!(size_of::<SensorFrameV3>() == 152);
const _: () = assert!(size_of::<StatusFrameV3>() == 248);

fn ipc_config(name: &str) -> IpcConfig {
    IpcConfig {
        prefix: format!("ehactl-layout-{name}-{}", std::process::id()),
        ..IpcConfig::default()
    }
}

fn name(cfg: &IpcConfig, e: Endpoint) -> ServiceName {
    ServiceName::new(&cfg.service_name(e)).unwrap()
}

#[test]
fn the_openers_name_the_old_and_the_new_type() {
    let cfg = ipc_config("openers");
    let old: Node<ipc::Service> = services::create_node(&cfg, "old-peer").unwrap();
    let _sensor = old
        .service_builder(&name(&cfg, Endpoint::Sensor))
        .publish_subscribe::<SensorFrameV3>()
        .open_or_create()
        .unwrap();
    let _status = old
        .service_builder(&name(&cfg, Endpoint::Status))
        .publish_subscribe::<StatusFrameV3>()
        .open_or_create()
        .unwrap();

    let node: Node<ipc::Service> = services::create_node(&cfg, "new-peer").unwrap();
    let sensor_service = cfg.service_name(Endpoint::Sensor);
    match services::sensor_subscriber(&node, &cfg) {
        Err(SubscriberOpenError::Layout(m)) => {
            assert_eq!(
                *m,
                LayoutMismatch {
                    service: sensor_service.clone(),
                    existing: "ehactl.SensorFrame.v3".into(),
                    wanted: SensorFrame::TYPE_NAME,
                }
            );
            let text = m.to_string();
            assert_eq!(
                text,
                format!(
                    "service {sensor_service:?} carries ehactl.SensorFrame.v3 (wire layout 3, \
                     another ehactl build); this build speaks ehactl.SensorFrame.v4 (layout 4): \
                     stop the other peer or use another --prefix"
                )
            );
        }
        other => panic!("expected a layout mismatch, got {other:?}"),
    }
    let e = services::status_publisher(&node, &cfg).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("ehactl.StatusFrame.v3") && text.contains(StatusFrame::TYPE_NAME),
        "{text}"
    );
    assert!(
        text.contains("wire layout 3") && text.contains("(layout 4)"),
        "{text}"
    );
    // A service this build made is opened as before.
    assert!(services::command_subscriber(&node, &cfg).is_ok());
}

#[test]
fn layout_of_reads_the_version_suffix_only_of_ehactl_names() {
    assert_eq!(LayoutMismatch::layout_of("ehactl.SensorFrame.v3"), Some(3));
    assert_eq!(LayoutMismatch::layout_of("ehactl.StatusAxis.v12"), Some(12));
    assert_eq!(LayoutMismatch::layout_of("other.SensorFrame.v3"), None);
    assert_eq!(LayoutMismatch::layout_of("ehactl.SensorFrame"), None);
    assert_eq!(LayoutMismatch::layout_of("ehactl.SensorFrame.vX"), None);
    let m = LayoutMismatch {
        service: "p/sensor".into(),
        existing: "my_crate::Frame".into(),
        wanted: SensorFrame::TYPE_NAME,
    };
    assert!(
        m.to_string()
            .contains("carries my_crate::Frame (not an ehactl wire type)"),
        "{m}"
    );
}

#[test]
fn the_controller_process_refuses_a_layout_3_sensor_service_naming_both_versions() {
    let cfg = ipc_config("controller");
    let old: Node<ipc::Service> = services::create_node(&cfg, "old-plant").unwrap();
    let _sensor = old
        .service_builder(&name(&cfg, Endpoint::Sensor))
        .publish_subscribe::<SensorFrameV3>()
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .open_or_create()
        .unwrap();
    let dir = common::scratch("layout-version-controller");
    let mut child = Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "controller",
            "--mode",
            "lockstep",
            "--prefix",
            &cfg.prefix,
            "--out",
        ])
        .arg(dir.join("c"))
        .current_dir(common::root())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("the controller did not refuse the layout-3 service");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "{err}");
    assert!(
        err.contains("ehactl.SensorFrame.v3")
            && err.contains("wire layout 3")
            && err.contains("ehactl.SensorFrame.v4 (layout 4)"),
        "{err}"
    );
}
