use super::*;
use crate::ipc::qos::open_pubsub;
use crate::wire::{LAYOUT_VERSION, MAX_AXES, SensorAxis, TelemetryAxis};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A unique service prefix and root path per test; removes the root directory when
/// dropped. Declare it before the nodes and ports so that it is dropped after them.
struct Domain {
    cfg: IpcConfig,
    root: std::path::PathBuf,
}

impl Domain {
    fn new(tag: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let id = format!(
            "ehactl-test-{}-{}-{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let root = std::env::temp_dir().join(&id);
        let cfg = IpcConfig {
            prefix: id,
            root_path: Some(format!("{}/", root.display())),
            ..IpcConfig::default()
        };
        Self { cfg, root }
    }

    fn node(&self, name: &str) -> Node<ipc::Service> {
        create_node(&self.cfg, name).expect("node")
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn sensor(seq: u64) -> SensorFrame {
    let mut f = SensorFrame::zeroed();
    f.axis_count = 1;
    f.seq = seq;
    f.t_sample_ns = 1_000_000 * seq;
    f.axes[0] = SensorAxis {
        y_m: seq as f64 * 1e-3,
        ..SensorAxis::ZERO
    };
    f
}

fn command(seq: u64) -> CommandFrame {
    let mut f = CommandFrame::zeroed();
    f.axis_count = 1;
    f.seq = seq;
    f.sample_seq = seq;
    f.axes[0].u_v = seq as f64;
    f
}

fn telemetry(seq: u64) -> TelemetryFrame {
    let mut f = TelemetryFrame::zeroed();
    f.axis_count = MAX_AXES as u32;
    f.seq = seq;
    f.axes[MAX_AXES - 1] = TelemetryAxis {
        u_v: -(seq as f64),
        ..TelemetryAxis::ZERO
    };
    f
}

#[test]
fn shipped_iceoryx2_config_is_the_0_10_defaults() {
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(ICEORYX2_CONFIG_FILE);
    let path = shipped.to_string_lossy().into_owned();
    let loaded = Config::from_file(&FilePath::new(path.as_bytes()).unwrap()).unwrap();
    // Every value in the file is the 0.10.0 default (see the file's "Decisions"). If a
    // value is changed on purpose, assert the change here instead.
    assert_eq!(loaded, Config::default());

    let cfg = IpcConfig {
        root_path: Some("/tmp/ehactl-root-check/".into()),
        ..IpcConfig::default()
    };
    let c = iceoryx2_config_from(&shipped, &cfg).unwrap();
    assert_eq!(c.global.root_path().to_string(), "/tmp/ehactl-root-check/");
    assert_eq!(c.global.prefix, Config::default().global.prefix);
    assert_eq!(c.defaults, Config::default().defaults);
}

#[test]
fn broken_iceoryx2_config_is_an_error() {
    let file = std::env::temp_dir().join(format!("ehactl-bad-{}.toml", std::process::id()));
    std::fs::write(&file, "[global]\nprefix = 5\n").unwrap();
    let r = iceoryx2_config_from(&file, &IpcConfig::default());
    let _ = std::fs::remove_file(&file);
    assert!(
        matches!(
            r,
            Err(Iceoryx2ConfigError::File {
                source: ConfigCreationError::UnableToDeserializeContents,
                ..
            })
        ),
        "{r:?}"
    );
}

#[test]
fn ipc_config_validation() {
    let ok = IpcConfig::default();
    ok.validate().unwrap();
    assert_eq!(ok.service_name(Endpoint::Sensor), "ehactl/sensor");
    assert_eq!(
        ok.service_name(Endpoint::CommandReady),
        "ehactl/command_ready"
    );

    for prefix in ["", "/ehactl", "ehactl/", "iox2://x"] {
        let c = IpcConfig {
            prefix: prefix.into(),
            ..IpcConfig::default()
        };
        assert!(
            matches!(c.validate(), Err(IpcConfigError::InvalidPrefix { .. })),
            "{prefix:?}"
        );
    }
    let long = IpcConfig {
        prefix: "x".repeat(300),
        ..IpcConfig::default()
    };
    assert!(matches!(
        long.validate(),
        Err(IpcConfigError::InvalidPrefix {
            reason: "too long",
            ..
        })
    ));
    let relative = IpcConfig {
        root_path: Some("tmp/ehactl".into()),
        ..IpcConfig::default()
    };
    assert!(matches!(
        relative.validate(),
        Err(IpcConfigError::InvalidRootPath { .. })
    ));
    let zero = IpcConfig {
        telemetry_buffer: 0,
        ..IpcConfig::default()
    };
    assert!(matches!(
        zero.validate(),
        Err(IpcConfigError::ZeroTelemetryBuffer)
    ));
    // Port constructors refuse an invalid config before touching iceoryx2.
    let d = Domain::new("validate");
    let node = d.node("validate");
    let bad = IpcConfig {
        prefix: String::new(),
        ..d.cfg.clone()
    };
    assert!(matches!(
        sensor_publisher(&node, &bad),
        Err(PublisherOpenError::Config(_))
    ));
}

#[test]
fn wire_type_names_sizes_and_alignments_reach_the_service() {
    use iceoryx2::prelude::PortFactory;
    let d = Domain::new("types");
    let node = d.node("types");
    let check = |endpoint, name: &str, size: usize| {
        let service = ServiceName::new(&d.cfg.service_name(endpoint)).unwrap();
        let details = match endpoint {
            Endpoint::Sensor => {
                open_pubsub::<_, SensorFrame>(&node, &service, &LATEST_VALUE)
                    .unwrap()
                    .static_config()
                    .message_type_details()
                    .payload
            }
            Endpoint::Command => {
                open_pubsub::<_, CommandFrame>(&node, &service, &LATEST_VALUE)
                    .unwrap()
                    .static_config()
                    .message_type_details()
                    .payload
            }
            _ => {
                open_pubsub::<_, TelemetryFrame>(&node, &service, &telemetry_qos(256))
                    .unwrap()
                    .static_config()
                    .message_type_details()
                    .payload
            }
        };
        assert_eq!(details.type_name().to_string(), name);
        assert_eq!((details.size(), details.alignment()), (size, 8));
    };
    check(Endpoint::Sensor, "ehactl.SensorFrame.v4", 536);
    check(Endpoint::Command, "ehactl.CommandFrame.v4", 184);
    check(Endpoint::Telemetry, "ehactl.TelemetryFrame.v4", 2752);
}

#[test]
fn sensor_latest_value_and_late_subscriber_history() {
    let d = Domain::new("sensor");
    let plant = d.node("plant");
    let controller = d.node("controller");
    let publisher = sensor_publisher(&plant, &d.cfg).unwrap();
    let subscriber = sensor_subscriber(&controller, &d.cfg).unwrap();

    assert_eq!(receive_latest(&subscriber).unwrap(), None);
    for seq in 0..10 {
        assert_eq!(send_copy(&publisher, &sensor(seq)).unwrap(), 1);
    }
    // Buffer 1, safe overflow: only the newest frame is queued.
    let mut seen = Vec::new();
    receive_each(&subscriber, |f| seen.push(f.seq)).unwrap();
    assert_eq!(seen, [9]);
    assert_eq!(receive_latest(&subscriber).unwrap(), None);

    send_copy(&publisher, &sensor(10)).unwrap();
    let got = receive_latest(&subscriber).unwrap().unwrap();
    assert_eq!(got, sensor(10));
    assert_eq!(got.layout_version, LAYOUT_VERSION);

    // A subscriber that connects after the last send gets the history sample once the
    // publisher updates its connections (on its next send, or explicitly).
    let late = sensor_subscriber(&controller, &d.cfg).unwrap();
    assert_eq!(
        receive_latest(&late).unwrap(),
        None,
        "history arrives only when the publisher updates its connections"
    );
    update_connections(&publisher).unwrap();
    assert_eq!(receive_latest(&late).unwrap().map(|f| f.seq), Some(10));
    assert_eq!(receive_latest(&late).unwrap(), None);
}

#[test]
fn command_latest_value_and_late_subscriber_history() {
    let d = Domain::new("command");
    let controller = d.node("controller");
    let plant = d.node("plant");
    // The subscriber side may come first: open_or_create on both sides.
    let subscriber = command_subscriber(&plant, &d.cfg).unwrap();
    let publisher = command_publisher(&controller, &d.cfg).unwrap();
    for seq in 0..10 {
        send_copy(&publisher, &command(seq)).unwrap();
    }
    assert_eq!(receive_latest(&subscriber).unwrap(), Some(command(9)));
    assert_eq!(receive_latest(&subscriber).unwrap(), None);

    drop(subscriber);
    let late = command_subscriber(&plant, &d.cfg).unwrap();
    update_connections(&publisher).unwrap();
    assert_eq!(receive_latest(&late).unwrap(), Some(command(9)));
}

#[test]
fn one_publisher_per_data_service() {
    let d = Domain::new("onepub");
    let a = d.node("controller-a");
    let b = d.node("controller-b");
    let first = command_publisher(&a, &d.cfg).unwrap();
    assert!(matches!(
        command_publisher(&b, &d.cfg),
        Err(PublisherOpenError::Port {
            source: PublisherCreateError::ExceedsMaxSupportedPublishers,
            ..
        })
    ));
    drop(first);
    command_publisher(&b, &d.cfg).expect("the slot is free again");
}

#[test]
fn telemetry_keeps_frames_in_order_and_drops_the_oldest_on_overflow() {
    let d = Domain::new("telemetry");
    let controller = d.node("controller");
    let recorder = d.node("recorder");
    let publisher = telemetry_publisher(&controller, &d.cfg).unwrap();
    let subscriber = telemetry_subscriber(&recorder, &d.cfg).unwrap();
    assert_eq!(subscriber.buffer_size(), 256);

    for seq in 0..200 {
        send_copy(&publisher, &telemetry(seq)).unwrap();
    }
    let mut seen = Vec::new();
    let n = receive_each(&subscriber, |f| {
        assert_eq!(f.axes[MAX_AXES - 1].u_v, -(f.seq as f64));
        seen.push(f.seq);
    })
    .unwrap();
    assert_eq!(n, 200);
    assert_eq!(seen, (0..200).collect::<Vec<_>>());

    // 300 more into a 256-deep queue: the 44 oldest are dropped, the gap shows in `seq`.
    for seq in 200..500 {
        send_copy(&publisher, &telemetry(seq)).unwrap();
    }
    seen.clear();
    receive_each(&subscriber, |f| seen.push(f.seq)).unwrap();
    assert_eq!(seen, (244..500).collect::<Vec<_>>());
}

#[test]
fn both_sides_must_request_compatible_settings() {
    let d = Domain::new("compat");
    let controller = d.node("controller");
    let _publisher = telemetry_publisher(&controller, &d.cfg).unwrap();
    let greedy = IpcConfig {
        telemetry_buffer: 512,
        ..d.cfg.clone()
    };
    // A recorder's buffer is its own request: refused, naming both settings.
    match telemetry_subscriber(&controller, &greedy) {
        Err(SubscriberOpenError::Qos(q)) => {
            assert_eq!(
                (q.existing.subscriber_buffer, q.wanted.subscriber_buffer),
                (256, 512)
            );
            let msg = q.to_string();
            assert!(
                msg.contains(&d.cfg.service_name(Endpoint::Telemetry)),
                "{msg}"
            );
            assert!(msg.contains("subscriber_max_buffer_size 256"), "{msg}");
        }
        other => panic!("{other:?}"),
    }
    let modest = IpcConfig {
        telemetry_buffer: 16,
        ..d.cfg.clone()
    };
    let s = telemetry_subscriber(&controller, &modest).expect("a smaller buffer fits");
    assert_eq!(s.buffer_size(), 16);
}

/// A service created first by a client with iceoryx2's defaults (no QoS set).
fn default_service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    d: &Domain,
    e: Endpoint,
) -> PubSubFactory<ipc::Service, T, ()> {
    node.service_builder(&ServiceName::new(&d.cfg.service_name(e)).unwrap())
        .publish_subscribe::<T>()
        .open_or_create()
        .unwrap()
}

#[test]
fn status_and_control_created_with_default_qos_are_used_as_they_are() {
    use iceoryx2::prelude::PortFactory;
    let d = Domain::new("default-qos");
    let client = d.node("client");
    let controller = d.node("controller");
    let status = default_service::<StatusFrame>(&client, &d, Endpoint::Status);
    let _control = default_service::<ControlFrame>(&client, &d, Endpoint::Control);
    let defaults = Config::default().defaults.publish_subscribe;
    assert_eq!(
        status.static_config().history_size(),
        defaults.publisher_history_size
    );
    assert!(defaults.publisher_history_size < STATUS.history_size);
    assert!(defaults.subscriber_max_buffer_size < CONTROL.subscriber_buffer);
    assert!(defaults.max_publishers < CONTROL.max_publishers);

    let publisher = status_publisher(&controller, &d.cfg).expect("status as it is");
    let requests = control_subscriber(&controller, &d.cfg).expect("control as it is");
    assert_eq!(requests.buffer_size(), defaults.subscriber_max_buffer_size);
    let monitor = status_subscriber(&client, &d.cfg).unwrap();
    let operator = control_publisher(&client, &d.cfg).unwrap();
    let mut st = StatusFrame::zeroed();
    st.seq = 3;
    send_copy(&publisher, &st).unwrap();
    assert_eq!(receive_latest(&monitor).unwrap().map(|s| s.seq), Some(3));
    let r = ControlFrame {
        layout_version: LAYOUT_VERSION,
        request: 2,
        request_id: 9,
        t_request_ns: 0,
    };
    send_copy(&operator, &r).unwrap();
    assert_eq!(
        receive_latest(&requests).unwrap().map(|r| r.request_id),
        Some(9)
    );
}

#[test]
fn an_existing_service_the_port_cannot_use_is_refused_naming_it_and_both_settings() {
    let d = Domain::new("bad-qos");
    let client = d.node("client");
    let controller = d.node("controller");
    // Control with history: an old request would reach a controller started later.
    let _control = client
        .service_builder(&ServiceName::new(&d.cfg.service_name(Endpoint::Control)).unwrap())
        .publish_subscribe::<ControlFrame>()
        .history_size(2)
        .open_or_create()
        .unwrap();
    match control_subscriber(&controller, &d.cfg) {
        Err(SubscriberOpenError::Qos(q)) => {
            assert_eq!(q.existing.history_size, 2);
            assert!(q.to_string().contains("old request"), "{q}");
        }
        other => panic!("{other:?}"),
    }
    // Status without safe overflow: the controller's publisher could block.
    let _status = client
        .service_builder(&ServiceName::new(&d.cfg.service_name(Endpoint::Status)).unwrap())
        .publish_subscribe::<StatusFrame>()
        .enable_safe_overflow(false)
        .open_or_create()
        .unwrap();
    match status_publisher(&controller, &d.cfg) {
        Err(PublisherOpenError::Qos(q)) => assert!(!q.existing.safe_overflow),
        other => panic!("{other:?}"),
    }
    // The loop's services need ehactl's settings.
    let _command = default_service::<CommandFrame>(&client, &d, Endpoint::Command);
    match command_publisher(&controller, &d.cfg) {
        Err(PublisherOpenError::Qos(q)) => {
            let msg = q.to_string();
            assert!(
                msg.contains(&d.cfg.service_name(Endpoint::Command)),
                "{msg}"
            );
            assert!(msg.contains("exists with history_size 0"), "{msg}");
            assert!(
                msg.contains("ehactl creates it with history_size 1"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn event_notify_wakes_the_listener() {
    let d = Domain::new("event");
    let plant = d.node("plant");
    let controller = d.node("controller");
    let listener = sensor_ready_listener(&controller, &d.cfg).unwrap();
    let notifier = sensor_ready_notifier(&plant, &d.cfg).unwrap();

    assert_eq!(drain_events(&listener).unwrap(), 0);
    assert_eq!(wait_events(&listener, Duration::from_millis(5)).unwrap(), 0);

    assert_eq!(notify(&notifier).unwrap(), 1);
    assert!(wait_events(&listener, Duration::from_secs(5)).unwrap() >= 1);
    assert_eq!(drain_events(&listener).unwrap(), 0, "wait consumed them");

    for _ in 0..3 {
        notify(&notifier).unwrap();
    }
    assert!(drain_events(&listener).unwrap() >= 1);
    assert_eq!(drain_events(&listener).unwrap(), 0);

    // The other event service is separate.
    let cmd_listener = command_ready_listener(&plant, &d.cfg).unwrap();
    let cmd_notifier = command_ready_notifier(&controller, &d.cfg).unwrap();
    notify(&cmd_notifier).unwrap();
    assert_eq!(drain_events(&listener).unwrap(), 0);
    assert!(wait_events(&cmd_listener, Duration::from_secs(5)).unwrap() >= 1);
}

#[test]
fn different_prefixes_or_root_paths_do_not_see_each_other() {
    let a = Domain::new("iso-a");
    let b = Domain::new("iso-b");
    // Same root path, different service prefixes.
    let b_same_root = IpcConfig {
        root_path: a.cfg.root_path.clone(),
        ..b.cfg.clone()
    };
    // Same service prefix, different root paths.
    let a_other_root = IpcConfig {
        root_path: b.cfg.root_path.clone(),
        ..a.cfg.clone()
    };
    let na = a.node("a");
    let nb = create_node(&b_same_root, "b").unwrap();
    let nc = create_node(&a_other_root, "c").unwrap();
    let pa = sensor_publisher(&na, &a.cfg).unwrap();
    let sa = sensor_subscriber(&na, &a.cfg).unwrap();
    let sb = sensor_subscriber(&nb, &b_same_root).unwrap();
    let sc = sensor_subscriber(&nc, &a_other_root).unwrap();
    let pc = sensor_publisher(&nc, &a_other_root).expect("own service, own publisher slot");

    send_copy(&pa, &sensor(1)).unwrap();
    send_copy(&pc, &sensor(2)).unwrap();
    assert_eq!(receive_latest(&sa).unwrap().map(|f| f.seq), Some(1));
    assert_eq!(receive_latest(&sb).unwrap(), None);
    assert_eq!(receive_latest(&sc).unwrap().map(|f| f.seq), Some(2));
}

/// Bits of SIGINT (2) and SIGTERM (15) in this process's caught-signal mask.
fn caught_int_term() -> (bool, bool) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let hex = status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .unwrap()
        .trim();
    let mask = u64::from_str_radix(hex, 16).unwrap();
    (mask & (1 << (2 - 1)) != 0, mask & (1 << (15 - 1)) != 0)
}

#[test]
fn iceoryx2_installs_no_signal_handlers() {
    let d = Domain::new("signals");
    let node = d.node("signals");
    let listener = sensor_ready_listener(&node, &d.cfg).unwrap();
    let _ = wait_events(&listener, Duration::from_millis(1)).unwrap();
    let _ = node.wait(Duration::from_millis(1));
    assert_eq!(caught_int_term(), (false, false));
}

#[test]
fn a_prefix_outside_the_charset_or_over_64_chars_is_refused_by_every_port() {
    for prefix in [
        "bad!prefix",
        "a//b",
        "with space",
        &"x".repeat(MAX_PREFIX_CHARS + 1),
    ] {
        let c = IpcConfig {
            prefix: prefix.into(),
            ..IpcConfig::default()
        };
        assert!(
            matches!(c.validate(), Err(IpcConfigError::InvalidPrefix { .. })),
            "{prefix:?}"
        );
    }
    let ok = IpcConfig {
        prefix: "lab/rig-1/ehactl_v2.0".into(),
        ..IpcConfig::default()
    };
    assert!(ok.validate().is_ok());
}
