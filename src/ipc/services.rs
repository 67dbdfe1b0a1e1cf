//! The iceoryx2 services between the controller, the plant or bridge, and recorders:
//! node creation, one constructor per port, and thin send/receive/event helpers.
//!
//! | service | payload / kind | QoS ehactl creates it with | an existing service with other settings |
//! |---|---|---|---|
//! | `{prefix}/sensor` | [`SensorFrame`] | [`LATEST_VALUE`]: history 1, buffer 1, safe overflow, 1 publisher, 8 subscribers, 20 nodes | refused ([`QosMismatch`]) unless it offers at least these |
//! | `{prefix}/command` | [`CommandFrame`] | [`LATEST_VALUE`], as the sensor service | refused unless it offers at least these |
//! | `{prefix}/telemetry` | [`TelemetryFrame`] | [`telemetry_qos`]: history 0, buffer `telemetry_buffer` (256), safe overflow, 1 publisher, 8 subscribers, 20 nodes | the controller's publisher takes it as it is if safe overflow is on; a recorder's subscriber needs its buffer |
//! | `{prefix}/status` | [`StatusFrame`] | [`STATUS`]: history 1, buffer 1, safe overflow, 1 publisher, 8 subscribers, 20 nodes | both sides take it as it is if safe overflow is on (without history a monitor waits for the next status frame) |
//! | `{prefix}/control` | [`ControlFrame`] | [`CONTROL`]: history 0, buffer 4, safe overflow, 4 publishers, 2 subscribers, 20 nodes | both sides take it as it is if it has no history (the controller's queue is then the service's buffer, if smaller than 4) |
//! | `{prefix}/journal` | [`JournalFrame`] | [`telemetry_qos`]`(telemetry_buffer)`, as telemetry | the controller's publisher takes it as it is if safe overflow is on; a recorder's subscriber needs its queue; a live view's small queue takes it as it is |
//! | `{prefix}/plant` | [`PlantFrame`] | as journal (the simulated plant publishes) | as journal |
//! | `{prefix}/record_ack` | [`RecorderAck`] | [`RECORD_ACK`]: as status (latest value, 1 publisher: one recorder per run) | both sides take it as it is if safe overflow is on |
//! | `{prefix}/sensor_ready` | event, notified by the plant or bridge after each sensor frame | [`EVENT`]: 2 notifiers, 8 listeners, 20 nodes | opened if it admits at least these (iceoryx2's defaults, 16 / 16 / 36, do) |
//! | `{prefix}/command_ready` | event, reserved: the controller does not notify it; the I/O side polls the command queue | [`EVENT`] | as `sensor_ready` |
//!
//! A client that creates a service first with iceoryx2's default publish-subscribe settings
//! (`config/iceoryx2.toml`: history 0, buffer 2, safe overflow, 2 publishers, 8 subscribers,
//! 20 nodes) therefore does not stop the controller from starting when the service is
//! `status`, `control` or `telemetry`: the controller uses the service as it is. On
//! `sensor` and `command` it is refused with a message that names the service, its settings
//! and ehactl's, since the loop needs the latest-value history there.
//!
//! Why `command_ready` stays silent: with the plant blocked on it instead of polling, the
//! controller's compute time got worse, not better (timer demo, 60 s: p99 7.0 µs against
//! 5.7 µs), since each notify is a system call on the real-time thread; and the listener's
//! iceoryx2's listener timed wait counts scheduler ticks, so a sub-millisecond give-up instant
//! could not be kept ([`wait_events`] now polls the socket with an hrtimer instead).
//!
//! Every constructor uses `open_or_create`, so either process may start first, and both sides
//! request the same settings (the tables' constants); iceoryx2 rejects an open whose requested
//! limits exceed the existing service's (`DoesNotSupportRequested…`) or whose safe-overflow
//! setting differs (`IncompatibleOverflowBehavior`); the constructors then read the existing
//! settings and decide as the table says. One publisher per data service means a second
//! controller (or plant) fails at port creation instead of fighting the first.
//!
//! A publish-subscribe service that exists with another payload type (iceoryx2's
//! `IncompatibleTypes`: typically a peer of another ehactl build, another wire layout) is
//! refused with [`LayoutMismatch`], which names the type the service carries and this build's:
//! `service "x/sensor" carries ehactl.SensorFrame.v3 (wire layout 3, another ehactl build);
//! this build speaks ehactl.SensorFrame.v4 (layout 4): stop the other peer or use another
//! --prefix`.
//!
//! # Threads
//!
//! Ports of `ipc::Service` hold `Rc`s and are `!Send`: create the node and its ports on the
//! thread that uses them (the pinned RT thread for the controller's ports). Code that must be
//! generic over the service type takes `S: Service`; `local::Service` works for tests.
//!
//! # Isolation
//!
//! iceoryx2 0.10 keeps a *domain* in two global-config fields: `global.root-path` (the directory
//! holding every service's static config and every node's directory, default
//! `/tmp/iceoryx2/`) and `global.prefix` (prefixed to every file and shared-memory object,
//! default `iox2_`). Shared-memory objects are named by per-instance random ids that are only
//! reachable through the static-config files, so two runs are isolated when **either** their
//! service names differ ([`IpcConfig::prefix`]) **or** their root paths differ
//! ([`IpcConfig::root_path`]). Tests and parallel runs set both; a separate root path also
//! keeps node listing and dead-node clean-up per run. `global.prefix` is left to
//! `config/iceoryx2.toml`. Every peer of a run, including Python scripts, must use the same
//! service prefix and root path.
//!
//! # Timing pitfalls (iceoryx2 0.10)
//!
//! * A subscriber that connects after the last `send` gets the history sample only when the
//!   publisher next sends or calls [`update_connections`]; a publisher that is waiting (lockstep)
//!   should call it while it waits.
//! * Events do not fire by themselves: publish, then notify. History delivered on connect
//!   comes without an event, so listeners also poll the subscriber on timeouts and at start.
//! * The first `send` / `receive` / `notify` after a peer attaches sets up that connection
//!   itself: shared-memory mapping, tens of µs, and 20 / 37 / 106 heap allocations once.
//!   [`update_connections`] on each port before the real-time loop pays this up front.
//! * Every `loan_uninit` (hence every [`send_copy`]) allocates one small heap block
//!   (`tests/loop_alloc.rs` counts it); `receive` and the listener waits do not.

use core::fmt::Debug;
use core::time::Duration;

use iceoryx2::config::{Config, ConfigCreationError};
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::{ConnectionFailure, UpdateConnections};
use iceoryx2::port::{LoanError, ReceiveError as IoxReceiveError, SendError as IoxSendError};
use iceoryx2::prelude::{
    FileDescriptorBased, FilePath, Node, NodeBuilder, NodeName, Path, SemanticString,
    SemanticStringError, ServiceName, SignalHandlingMode, ZeroCopySend, ipc,
};
use iceoryx2::service::Service;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::service_name::ServiceNameError;
use serde::{Deserialize, Serialize};

use super::qos::PARAM_LOG;
pub use super::qos::{
    CONTROL, CONTROL_LOG, EVENT, EventQos, LATEST_VALUE, PubSubQos, QosMismatch, RECORD_ACK,
    STATUS, telemetry_qos,
};
use super::qos::{
    NEEDS_NO_HISTORY, NEEDS_SAFE_OVERFLOW, OpenFailure, Tolerance, open_pubsub_tolerant,
};
pub use super::root::RootCheck;
use super::root::{self, RootError};
use super::sys::Readable;
use super::wire::{
    CommandFrame, ControlFrame, ControlNote, JournalFrame, ParamLog, PlantFrame, RecorderAck,
    SensorFrame, StatusFrame, TelemetryFrame,
};
use super::wire::{LAYOUT_VERSION, WireType};
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::messaging_pattern::MessagingPattern;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as StaticPattern;

/// Where iceoryx2 itself looks first for its config, relative to the working directory; ehactl
/// reads the same file (see [`iceoryx2_config`]).
pub const ICEORYX2_CONFIG_FILE: &str = "config/iceoryx2.toml";

/// The IPC section of the ehactl configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// Service-name prefix: services are `{prefix}/sensor`, `{prefix}/command`, …
    /// Default `"ehactl"`. Must not be empty, start or end with `/`, or start with `iox2://`.
    pub prefix: String,
    /// iceoryx2 root path (`global.root-path`) for an isolated run; absolute. `None` keeps
    /// the value from `config/iceoryx2.toml` (iceoryx2's default is `/tmp/iceoryx2/`).
    pub root_path: Option<String>,
    /// Subscriber buffer of the telemetry service \[frames\]; ≥ 1. Default 256 (0.256 s at 1 kHz).
    pub telemetry_buffer: usize,
    /// What a root another user can change does to node creation ([`RootCheck`]): refuse
    /// (default) or warn.
    pub root_check: RootCheck,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "ehactl".to_owned(),
            root_path: None,
            telemetry_buffer: 256,
            root_check: RootCheck::Refuse,
        }
    }
}

/// Why an [`IpcConfig`] is unusable.
#[derive(Debug, thiserror::Error)]
pub enum IpcConfigError {
    /// `prefix` gives an invalid iceoryx2 service name.
    #[error("ipc.prefix {prefix:?} is not a valid service-name prefix: {reason}")]
    InvalidPrefix {
        /// The offending prefix.
        prefix: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `root_path` is not an absolute path iceoryx2 accepts.
    #[error("ipc.root_path {path:?} is not a valid absolute path: {reason}")]
    InvalidRootPath {
        /// The offending path.
        path: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `telemetry_buffer` is 0.
    #[error("ipc.telemetry_buffer must be at least 1")]
    ZeroTelemetryBuffer,
}

/// The services of one ehactl run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Endpoint {
    /// Sensor frames, plant/bridge → controller.
    Sensor,
    /// Command frames, controller → plant/bridge.
    Command,
    /// Telemetry frames, controller → recorders.
    Telemetry,
    /// Event: a sensor frame was published.
    SensorReady,
    /// Event: a command frame was published.
    CommandReady,
    /// Controller state and counters, controller → monitors.
    Status,
    /// Operator requests (re-arm, stop), tools → controller.
    Control,
    /// Journal frames (what the core was given, per step), controller → recorders.
    Journal,
    /// The simulated plant's truth per period, plant → recorders.
    Plant,
    /// The recorder's acknowledgements, recorder → controller.
    RecordAck,
    /// The parameter service (request-response), tools → controller → tools.
    Param,
    /// Parameter changes as taken, controller → recorders.
    ParamLog,
    /// Who sent each control request, tools → recorders.
    ControlLog,
}

impl Endpoint {
    /// All endpoints.
    pub const ALL: [Endpoint; 13] = [
        Endpoint::Sensor,
        Endpoint::Command,
        Endpoint::Telemetry,
        Endpoint::SensorReady,
        Endpoint::CommandReady,
        Endpoint::Status,
        Endpoint::Control,
        Endpoint::Journal,
        Endpoint::Plant,
        Endpoint::RecordAck,
        Endpoint::Param,
        Endpoint::ParamLog,
        Endpoint::ControlLog,
    ];

    /// The part of the service name after `{prefix}/`.
    pub const fn suffix(self) -> &'static str {
        match self {
            Endpoint::Sensor => "sensor",
            Endpoint::Command => "command",
            Endpoint::Telemetry => "telemetry",
            Endpoint::SensorReady => "sensor_ready",
            Endpoint::CommandReady => "command_ready",
            Endpoint::Status => "status",
            Endpoint::Control => "control",
            Endpoint::Journal => "journal",
            Endpoint::Plant => "plant",
            Endpoint::RecordAck => "record_ack",
            Endpoint::Param => "param",
            Endpoint::ParamLog => "param_log",
            Endpoint::ControlLog => "control_log",
        }
    }
}

/// Longest [`IpcConfig::prefix`], in chars: iceoryx2 names are at most 255, and `ehactl demo`
/// and `soak` append a unique suffix and the service's own name.
pub const MAX_PREFIX_CHARS: usize = 64;

impl IpcConfig {
    /// The service name of `endpoint`: `{prefix}/{suffix}`.
    pub fn service_name(&self, endpoint: Endpoint) -> String {
        format!("{}/{}", self.prefix, endpoint.suffix())
    }

    /// Checks every field; the constructors below call it too.
    pub fn validate(&self) -> Result<(), IpcConfigError> {
        let bad_prefix = |reason| IpcConfigError::InvalidPrefix {
            prefix: self.prefix.clone(),
            reason,
        };
        if self.prefix.is_empty() {
            return Err(bad_prefix("empty"));
        }
        if self.prefix.starts_with('/') || self.prefix.ends_with('/') {
            return Err(bad_prefix("starts or ends with '/'"));
        }
        if self.prefix.chars().count() > MAX_PREFIX_CHARS {
            return Err(bad_prefix("too long"));
        }
        let name_ok = |n: &str| {
            !n.is_empty()
                && n.chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        };
        if !self.prefix.split('/').all(name_ok) {
            return Err(bad_prefix(
                "not names of `A-Z a-z 0-9 _ - .` joined by single `/`",
            ));
        }
        for e in Endpoint::ALL {
            match ServiceName::new(&self.service_name(e)) {
                Ok(_) => {}
                Err(ServiceNameError::ExceedsMaximumLength) => return Err(bad_prefix("too long")),
                Err(ServiceNameError::InvalidContent) => {
                    return Err(bad_prefix("reserved or invalid characters"));
                }
            }
        }
        if let Some(p) = &self.root_path {
            root_path(p)?;
        }
        if self.telemetry_buffer == 0 {
            return Err(IpcConfigError::ZeroTelemetryBuffer);
        }
        Ok(())
    }
}

fn root_path(p: &str) -> Result<Path, IpcConfigError> {
    let bad = |reason| IpcConfigError::InvalidRootPath {
        path: p.to_owned(),
        reason,
    };
    // A relative root path would split one run into several domains when peers start in
    // different directories.
    if !p.starts_with('/') {
        return Err(bad("not absolute"));
    }
    Path::new(p.as_bytes()).map_err(|e| {
        bad(match e {
            SemanticStringError::ExceedsMaximumLength => "too long",
            _ => "invalid characters",
        })
    })
}

/// Why the iceoryx2 config could not be assembled.
#[derive(Debug, thiserror::Error)]
pub enum Iceoryx2ConfigError {
    /// The [`IpcConfig`] is invalid.
    #[error(transparent)]
    Ipc(#[from] IpcConfigError),
    /// The config file exists but could not be read or parsed.
    #[error("iceoryx2 config {path}: {source}")]
    File {
        /// The file.
        path: String,
        /// iceoryx2's reason (`UnableToDeserializeContents` for a TOML or type error).
        #[source]
        source: ConfigCreationError,
    },
    /// The config file's path is not a path iceoryx2 accepts.
    #[error("iceoryx2 config path {path:?}: {source}")]
    FilePath {
        /// The path.
        path: String,
        /// iceoryx2's reason.
        #[source]
        source: SemanticStringError,
    },
}

/// The iceoryx2 config for `cfg`: [`ICEORYX2_CONFIG_FILE`] if it exists (relative to the
/// working directory), else iceoryx2's own look-up (`~/.config/iceoryx2/iceoryx2.toml`,
/// `/etc/iceoryx2/iceoryx2.toml`, built-in defaults); then `cfg.root_path` on top.
///
/// Unlike iceoryx2, which logs a warning and silently falls back to defaults, a file that
/// exists but does not parse is an error. Note that iceoryx2 ignores unknown keys.
pub fn iceoryx2_config(cfg: &IpcConfig) -> Result<Config, Iceoryx2ConfigError> {
    iceoryx2_config_from(std::path::Path::new(ICEORYX2_CONFIG_FILE), cfg)
}

/// [`iceoryx2_config`] with an explicit file instead of [`ICEORYX2_CONFIG_FILE`].
pub fn iceoryx2_config_from(
    file: &std::path::Path,
    cfg: &IpcConfig,
) -> Result<Config, Iceoryx2ConfigError> {
    cfg.validate()?;
    let mut config = if file.is_file() {
        let path = file.to_string_lossy().into_owned();
        let file_path =
            FilePath::new(path.as_bytes()).map_err(|source| Iceoryx2ConfigError::FilePath {
                path: path.clone(),
                source,
            })?;
        Config::from_file(&file_path)
            .map_err(|source| Iceoryx2ConfigError::File { path, source })?
    } else {
        Config::global_config().clone()
    };
    if let Some(p) = &cfg.root_path {
        config.global.set_root_path(&root_path(p)?);
    }
    Ok(config)
}

/// Why a node could not be created.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The iceoryx2 config could not be assembled.
    #[error(transparent)]
    Config(#[from] Iceoryx2ConfigError),
    /// The node name is not valid for iceoryx2.
    #[error("invalid iceoryx2 node name {name:?}: {source}")]
    InvalidName {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: SemanticStringError,
    },
    /// The root directory is unsafe or not writable ([`root::check`]).
    #[error(transparent)]
    Root(#[from] RootError),
    /// iceoryx2 refused to create the node.
    #[error("cannot create iceoryx2 node {name:?}: {source}")]
    Create {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        #[source]
        source: NodeCreationFailure,
    },
}

/// A node of `ipc::Service` named `name`, with the config of [`iceoryx2_config`] and iceoryx2's
/// signal handling **disabled** (ehactl installs its own SIGINT/SIGTERM handling).
///
/// First the root is checked ([`root::check`]: refused per `cfg.root_check`, or one warning
/// line on stderr) and cleaned ([`root::clean`]: what dead processes left, one line on stderr
/// when something was removed). A node creation iceoryx2 refuses for lack of permission is
/// reported as [`RootError::PermissionDenied`] with the folder.
pub fn create_node(cfg: &IpcConfig, name: &str) -> Result<Node<ipc::Service>, NodeError> {
    let config = iceoryx2_config(cfg)?;
    if let Some(warning) = root::check(&config, cfg.root_check)? {
        eprintln!("{warning}");
    }
    let cleaned = root::clean(&config);
    if !cleaned.is_empty() {
        eprintln!(
            "ipc: cleaned the iceoryx2 root {}: {cleaned}",
            String::from_utf8_lossy(config.global.root_path().as_bytes())
        );
    }
    create_node_with::<ipc::Service>(&config, name).map_err(|e| match e {
        NodeError::Create { .. } => root::permission_problem(&config).map_or(e, NodeError::Root),
        e => e,
    })
}

/// A node of any service type with an explicit iceoryx2 config, signal handling disabled.
pub fn create_node_with<S: Service>(config: &Config, name: &str) -> Result<Node<S>, NodeError> {
    let node_name = NodeName::new(name).map_err(|source| NodeError::InvalidName {
        name: name.to_owned(),
        source,
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|source| NodeError::Create {
            name: name.to_owned(),
            source,
        })
}

/// Why a publisher could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum PublisherOpenError {
    /// The [`IpcConfig`] is invalid.
    #[error(transparent)]
    Config(#[from] IpcConfigError),
    /// The service could not be opened or created (incompatible settings or type, …).
    #[error("service {service:?}: {source}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The service exists with settings this port cannot work with.
    #[error(transparent)]
    Qos(#[from] Box<QosMismatch>),
    /// The service exists with another payload type (another wire layout).
    #[error(transparent)]
    Layout(#[from] Box<LayoutMismatch>),
    /// The publisher port could not be created (e.g. the service already has its publisher).
    #[error("publisher on {service:?}: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: PublisherCreateError,
    },
}

/// Why a subscriber could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum SubscriberOpenError {
    /// The [`IpcConfig`] is invalid.
    #[error(transparent)]
    Config(#[from] IpcConfigError),
    /// The service could not be opened or created (incompatible settings or type, …).
    #[error("service {service:?}: {source}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The service exists with settings this port cannot work with.
    #[error(transparent)]
    Qos(#[from] Box<QosMismatch>),
    /// The service exists with another payload type (another wire layout).
    #[error(transparent)]
    Layout(#[from] Box<LayoutMismatch>),
    /// The subscriber port could not be created.
    #[error("subscriber on {service:?}: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: SubscriberCreateError,
    },
}

/// A publish-subscribe service that exists with another payload type than this build's: iceoryx2
/// said `IncompatibleTypes`, and the existing service's static config names the type it
/// carries (typically the same frame of another wire layout, from a peer of another ehactl
/// build).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayoutMismatch {
    /// The service name.
    pub service: String,
    /// The payload type name the existing service carries (`ehactl.SensorFrame.v3`, …).
    pub existing: String,
    /// The payload type name this build speaks ([`WireType::TYPE_NAME`]).
    pub wanted: &'static str,
}

impl LayoutMismatch {
    /// The wire layout `N` of an `ehactl.<Type>.vN` type name, `None` for any other name.
    pub fn layout_of(type_name: &str) -> Option<u32> {
        let rest = type_name.strip_prefix("ehactl.")?;
        let (_, v) = rest.rsplit_once(".v")?;
        v.parse().ok()
    }
}

impl core::fmt::Display for LayoutMismatch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "service {:?} carries {} (", self.service, self.existing)?;
        match Self::layout_of(&self.existing) {
            Some(v) => write!(f, "wire layout {v}, another ehactl build")?,
            None => write!(f, "not an ehactl wire type")?,
        }
        write!(
            f,
            "); this build speaks {} (layout {LAYOUT_VERSION}): stop the other peer or use \
             another --prefix",
            self.wanted
        )
    }
}

impl std::error::Error for LayoutMismatch {}

/// When opening `name` failed with `IncompatibleTypes`: the payload type name the existing
/// service carries, read from its static config, if it differs from `T`'s. `None` for any
/// other failure, or when the service cannot be read (gone meanwhile, another pattern).
fn layout_mismatch<S: Service, T: WireType>(
    node: &Node<S>,
    name: &ServiceName,
    service: &str,
    e: &PublishSubscribeOpenOrCreateError,
) -> Option<Box<LayoutMismatch>> {
    if !matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::IncompatibleTypes
        )
    ) {
        return None;
    }
    let details = S::details(name, node.config(), MessagingPattern::PublishSubscribe).ok()??;
    let StaticPattern::PublishSubscribe(ps) = details.static_details.messaging_pattern() else {
        return None;
    };
    let existing = ps.message_type_details().payload.type_name().to_string();
    (existing != T::TYPE_NAME).then(|| {
        Box::new(LayoutMismatch {
            service: service.to_owned(),
            existing,
            wanted: T::TYPE_NAME,
        })
    })
}

/// Why a notifier could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum NotifierOpenError {
    /// The [`IpcConfig`] is invalid.
    #[error(transparent)]
    Config(#[from] IpcConfigError),
    /// The event service could not be opened or created.
    #[error("event service {service:?}: {source}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// The notifier port could not be created.
    #[error("notifier on {service:?}: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: NotifierCreateError,
    },
}

/// Why a listener could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ListenerOpenError {
    /// The [`IpcConfig`] is invalid.
    #[error(transparent)]
    Config(#[from] IpcConfigError),
    /// The event service could not be opened or created.
    #[error("event service {service:?}: {source}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// The listener port could not be created.
    #[error("listener on {service:?}: {source}")]
    Port {
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        #[source]
        source: ListenerCreateError,
    },
}

/// A service name that [`IpcConfig::validate`] has accepted.
pub(super) fn checked_name(
    cfg: &IpcConfig,
    endpoint: Endpoint,
) -> Result<(String, ServiceName), IpcConfigError> {
    cfg.validate()?;
    let name = cfg.service_name(endpoint);
    // validate() has built this very name successfully.
    let service = ServiceName::new(&name).map_err(|_| IpcConfigError::InvalidPrefix {
        prefix: cfg.prefix.clone(),
        reason: "reserved or invalid characters",
    })?;
    Ok((name, service))
}

fn publisher<S, T>(
    node: &Node<S>,
    cfg: &IpcConfig,
    endpoint: Endpoint,
    qos: &PubSubQos,
    tolerance: Tolerance,
) -> Result<Publisher<S, T, ()>, PublisherOpenError>
where
    S: Service,
    T: Debug + ZeroCopySend + WireType + 'static,
{
    let (service, name) = checked_name(cfg, endpoint)?;
    let (factory, _) = open_pubsub_tolerant::<S, T>(node, &name, &service, qos, tolerance)
        .map_err(|f| match f {
            OpenFailure::Service(source) => {
                match layout_mismatch::<S, T>(node, &name, &service, &source) {
                    Some(m) => PublisherOpenError::Layout(m),
                    None => PublisherOpenError::Service {
                        service: service.clone(),
                        source,
                    },
                }
            }
            OpenFailure::Qos(q) => PublisherOpenError::Qos(q),
        })?;
    factory
        .publisher_builder()
        .max_loaned_samples(qos.publisher_max_loans)
        .create()
        .map_err(|source| PublisherOpenError::Port { service, source })
}

fn subscriber<S, T>(
    node: &Node<S>,
    cfg: &IpcConfig,
    endpoint: Endpoint,
    qos: &PubSubQos,
    tolerance: Tolerance,
) -> Result<Subscriber<S, T, ()>, SubscriberOpenError>
where
    S: Service,
    T: Debug + ZeroCopySend + WireType + 'static,
{
    let (service, name) = checked_name(cfg, endpoint)?;
    let (factory, in_force) = open_pubsub_tolerant::<S, T>(node, &name, &service, qos, tolerance)
        .map_err(|f| match f {
        OpenFailure::Service(source) => {
            match layout_mismatch::<S, T>(node, &name, &service, &source) {
                Some(m) => SubscriberOpenError::Layout(m),
                None => SubscriberOpenError::Service {
                    service: service.clone(),
                    source,
                },
            }
        }
        OpenFailure::Qos(q) => SubscriberOpenError::Qos(q),
    })?;
    factory
        .subscriber_builder()
        .buffer_size(qos.subscriber_buffer.min(in_force.subscriber_buffer))
        .create()
        .map_err(|source| SubscriberOpenError::Port { service, source })
}

fn open_event<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
) -> Result<EventFactory<S>, EventOpenOrCreateError> {
    node.service_builder(name)
        .event()
        .max_notifiers(EVENT.max_notifiers)
        .max_listeners(EVENT.max_listeners)
        .max_nodes(EVENT.max_nodes)
        .open_or_create()
}

fn notifier<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
    endpoint: Endpoint,
) -> Result<Notifier<S>, NotifierOpenError> {
    let (service, name) = checked_name(cfg, endpoint)?;
    let factory = open_event(node, &name).map_err(|source| NotifierOpenError::Service {
        service: service.clone(),
        source,
    })?;
    factory
        .notifier_builder()
        .create()
        .map_err(|source| NotifierOpenError::Port { service, source })
}

fn listener<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
    endpoint: Endpoint,
) -> Result<Listener<S>, ListenerOpenError> {
    let (service, name) = checked_name(cfg, endpoint)?;
    let factory = open_event(node, &name).map_err(|source| ListenerOpenError::Service {
        service: service.clone(),
        source,
    })?;
    factory
        .listener_builder()
        .create()
        .map_err(|source| ListenerOpenError::Port { service, source })
}

/// The parameter change log's publisher (the controller's parameter thread), [`PARAM_LOG`] QoS.
pub fn param_log_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, ParamLog, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::ParamLog, &PARAM_LOG, None)
}

/// A parameter change log subscriber (recorder side), [`PARAM_LOG`] QoS.
pub fn param_log_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, ParamLog, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::ParamLog, &PARAM_LOG, None)
}

/// The sensor publisher (plant/bridge side), [`LATEST_VALUE`] QoS.
pub fn sensor_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, SensorFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Sensor, &LATEST_VALUE, None)
}

/// The sensor subscriber (controller side), [`LATEST_VALUE`] QoS.
pub fn sensor_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, SensorFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Sensor, &LATEST_VALUE, None)
}

/// The command publisher (controller side), [`LATEST_VALUE`] QoS.
pub fn command_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, CommandFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Command, &LATEST_VALUE, None)
}

/// The command subscriber (plant/bridge side), [`LATEST_VALUE`] QoS.
pub fn command_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, CommandFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Command, &LATEST_VALUE, None)
}

/// The telemetry publisher (controller side), [`telemetry_qos`]`(cfg.telemetry_buffer)`.
pub fn telemetry_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, TelemetryFrame, ()>, PublisherOpenError> {
    publisher(
        node,
        cfg,
        Endpoint::Telemetry,
        &telemetry_qos(cfg.telemetry_buffer),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// A telemetry subscriber (recorder side), [`telemetry_qos`]`(cfg.telemetry_buffer)`.
pub fn telemetry_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, TelemetryFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Telemetry,
        &telemetry_qos(cfg.telemetry_buffer),
        None,
    )
}

/// The journal publisher (controller side), [`telemetry_qos`]`(cfg.telemetry_buffer)`: it
/// takes the service as it is if safe overflow is on (it never blocks).
pub fn journal_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, JournalFrame, ()>, PublisherOpenError> {
    publisher(
        node,
        cfg,
        Endpoint::Journal,
        &telemetry_qos(cfg.telemetry_buffer),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// A journal subscriber (recorder side), [`telemetry_qos`]`(cfg.telemetry_buffer)`; it needs
/// its queue.
pub fn journal_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, JournalFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Journal,
        &telemetry_qos(cfg.telemetry_buffer),
        None,
    )
}

/// A journal subscriber with a queue of `frames` (a live view that wants the newest few),
/// on the service as it is if safe overflow is on.
pub fn journal_viewer<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
    frames: usize,
) -> Result<Subscriber<S, JournalFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Journal,
        &telemetry_qos(frames.max(1)),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// The plant-truth publisher (simulated plant), [`telemetry_qos`]`(cfg.telemetry_buffer)`.
pub fn plant_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, PlantFrame, ()>, PublisherOpenError> {
    publisher(
        node,
        cfg,
        Endpoint::Plant,
        &telemetry_qos(cfg.telemetry_buffer),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// A plant-truth subscriber (recorder side), [`telemetry_qos`]`(cfg.telemetry_buffer)`.
pub fn plant_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, PlantFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Plant,
        &telemetry_qos(cfg.telemetry_buffer),
        None,
    )
}

/// A telemetry subscriber with a queue of `frames` (a live view), on the service as it is if
/// safe overflow is on.
pub fn telemetry_viewer<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
    frames: usize,
) -> Result<Subscriber<S, TelemetryFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Telemetry,
        &telemetry_qos(frames.max(1)),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// A plant-truth subscriber with a queue of `frames` (a live view), on the service as it is
/// if safe overflow is on.
pub fn plant_viewer<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
    frames: usize,
) -> Result<Subscriber<S, PlantFrame, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::Plant,
        &telemetry_qos(frames.max(1)),
        NEEDS_SAFE_OVERFLOW,
    )
}

/// The acknowledgement publisher (recorder side), [`RECORD_ACK`] QoS: one recorder per run
/// (a second fails at port creation).
pub fn record_ack_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, RecorderAck, ()>, PublisherOpenError> {
    publisher(
        node,
        cfg,
        Endpoint::RecordAck,
        &RECORD_ACK,
        NEEDS_SAFE_OVERFLOW,
    )
}

/// The acknowledgement subscriber (controller side), [`RECORD_ACK`] QoS.
pub fn record_ack_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, RecorderAck, ()>, SubscriberOpenError> {
    subscriber(
        node,
        cfg,
        Endpoint::RecordAck,
        &RECORD_ACK,
        NEEDS_SAFE_OVERFLOW,
    )
}

/// The status publisher (controller side), [`STATUS`] QoS.
pub fn status_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, StatusFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Status, &STATUS, NEEDS_SAFE_OVERFLOW)
}

/// A status subscriber (monitor side), [`STATUS`] QoS.
pub fn status_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, StatusFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Status, &STATUS, NEEDS_SAFE_OVERFLOW)
}

/// A control publisher (operator tool side), [`CONTROL`] QoS.
pub fn control_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, ControlFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Control, &CONTROL, NEEDS_NO_HISTORY)
}

/// The control subscriber (controller side), [`CONTROL`] QoS.
pub fn control_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, ControlFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Control, &CONTROL, NEEDS_NO_HISTORY)
}

/// The control log's publisher (a tool sending control requests), [`CONTROL_LOG`] QoS.
pub fn control_log_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, ControlNote, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::ControlLog, &CONTROL_LOG, None)
}

/// A control log subscriber (recorder side), [`CONTROL_LOG`] QoS.
pub fn control_log_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, ControlNote, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::ControlLog, &CONTROL_LOG, None)
}

/// The `sensor_ready` notifier (plant/bridge side: notify after each sensor frame).
pub fn sensor_ready_notifier<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Notifier<S>, NotifierOpenError> {
    notifier(node, cfg, Endpoint::SensorReady)
}

/// The `sensor_ready` listener (controller side, `triggered` mode).
pub fn sensor_ready_listener<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Listener<S>, ListenerOpenError> {
    listener(node, cfg, Endpoint::SensorReady)
}

/// The `command_ready` notifier (reserved; the controller does not notify it, see the module
/// docs).
pub fn command_ready_notifier<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Notifier<S>, NotifierOpenError> {
    notifier(node, cfg, Endpoint::CommandReady)
}

/// The `command_ready` listener (reserved, see the module docs).
pub fn command_ready_listener<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Listener<S>, ListenerOpenError> {
    listener(node, cfg, Endpoint::CommandReady)
}

/// Why [`send_copy`] failed.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// No sample could be loaned (all loaned: a previous sample is still held).
    #[error("cannot loan a sample: {0}")]
    Loan(#[source] LoanError),
    /// The sample could not be delivered.
    #[error("cannot send: {0}")]
    Send(#[source] IoxSendError),
}

/// Copies `value` into a loaned sample and sends it; returns how many subscribers it reached
/// (0 when none is connected, which is not an error). Never blocks with safe overflow on.
/// Allocates one small heap block per call in iceoryx2 0.10 (the loan's shared state).
pub fn send_copy<S, T>(publisher: &Publisher<S, T, ()>, value: &T) -> Result<usize, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let sample = publisher.loan_uninit().map_err(SendError::Loan)?;
    sample.write_payload(*value).send().map_err(SendError::Send)
}

/// A sample loaned ahead of time and already holding a value, to be overwritten and sent
/// later ([`loan`], [`send_loaned`]).
pub type Loaned<S, T> = iceoryx2::sample_mut::SampleMut<S, T, ()>;

/// Loans a sample now and writes `value` into it, so that a later [`send_loaned`] only
/// overwrites and publishes: the loan (and iceoryx2 0.10's one small allocation per loan)
/// moves out of the time-critical part of a cycle, and the sample's memory is already mapped
/// and written once. Holds one of the publisher's `max_loaned_samples` until sent or dropped.
pub fn loan<S, T>(publisher: &Publisher<S, T, ()>, value: &T) -> Result<Loaned<S, T>, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    Ok(publisher
        .loan_uninit()
        .map_err(SendError::Loan)?
        .write_payload(*value))
}

/// Overwrites a sample from [`loan`] with `value` and sends it; returns how many subscribers
/// it reached.
pub fn send_loaned<S, T>(mut sample: Loaned<S, T>, value: &T) -> Result<usize, SendError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    *sample.payload_mut() = *value;
    sample.send().map_err(SendError::Send)
}

/// Why a subscriber could not receive.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// iceoryx2 could not receive (connection to a publisher failed, or too many borrows).
    #[error("cannot receive: {0}")]
    Receive(#[from] IoxReceiveError),
}

/// Drains the subscriber's queue and returns a copy of the newest frame, `None` when nothing
/// new arrived. Every sample is released before returning. Takes at most `buffer_size`
/// samples per call, so it is bounded even against a fast publisher.
pub fn receive_latest<S, T>(subscriber: &Subscriber<S, T, ()>) -> Result<Option<T>, ReceiveError>
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    let mut latest = None;
    for _ in 0..subscriber.buffer_size().max(1) {
        match subscriber.receive()? {
            Some(sample) => latest = Some(*sample.payload()),
            None => break,
        }
    }
    Ok(latest)
}

/// Hands every queued frame, oldest first, to `f` and releases it; returns how many. Takes at
/// most `buffer_size` samples per call.
pub fn receive_each<S, T, F>(
    subscriber: &Subscriber<S, T, ()>,
    mut f: F,
) -> Result<usize, ReceiveError>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
    F: FnMut(&T),
{
    let mut n = 0;
    for _ in 0..subscriber.buffer_size().max(1) {
        match subscriber.receive()? {
            Some(sample) => {
                f(sample.payload());
                n += 1;
            }
            None => break,
        }
    }
    Ok(n)
}

/// Why [`update_connections`] failed.
#[derive(Debug, thiserror::Error)]
pub enum UpdateConnectionsError {
    /// A connection to a subscriber could not be established.
    #[error("cannot update connections: {0}")]
    Connection(#[from] ConnectionFailure),
}

/// Sets up the connections to peers that attached since the port's last send, receive or
/// notify, now: a publisher connects new subscribers and delivers their history, a subscriber
/// maps new publishers' data segments, a notifier connects new listeners. iceoryx2 has no
/// background thread and otherwise does this inside the next hot-path call, with heap
/// allocations and tens of µs. Call it on every port once the peers
/// are up, before the real-time loop; and on a waiting publisher (lockstep) so a late
/// controller still gets the pending frame.
pub fn update_connections<P: UpdateConnections>(port: &P) -> Result<(), UpdateConnectionsError> {
    Ok(port.update_connections()?)
}

/// Whether the subscriber holds a sample [`receive_latest`] would return, without taking it
/// (a look at shared memory, no system call; `false` when a connection cannot be set up).
/// The triggered controller's spin polls it. Real-time path: allocates nothing once the
/// connections are set up.
#[inline]
pub fn has_samples<S, T>(subscriber: &Subscriber<S, T, ()>) -> bool
where
    S: Service,
    T: Debug + ZeroCopySend + Copy + 'static,
{
    subscriber.has_samples().unwrap_or(false)
}

/// Why [`notify`] failed.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// iceoryx2 could not notify.
    #[error("cannot notify: {0}")]
    Notify(#[from] NotifierNotifyError),
}

/// Wakes every listener of the notifier's service; returns how many were notified.
pub fn notify<S: Service>(notifier: &Notifier<S>) -> Result<usize, NotifyError> {
    Ok(notifier.notify()?)
}

/// Why waiting on a listener failed.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// A signal interrupted the wait; check the shutdown flag and wait again.
    #[error("wait interrupted by a signal")]
    Interrupted,
    /// iceoryx2 could not wait.
    #[error("cannot wait for events: {0}")]
    Wait(#[source] ListenerWaitError),
    /// `ppoll` on the listener's socket failed (errno).
    #[error("cannot wait for events: ppoll failed, errno {0}")]
    Poll(i32),
}

impl From<ListenerWaitError> for WaitError {
    fn from(e: ListenerWaitError) -> Self {
        match e {
            ListenerWaitError::InterruptSignal => WaitError::Interrupted,
            e => WaitError::Wait(e),
        }
    }
}

/// Consumes every pending notification without blocking; returns how many there were.
pub fn drain_events<S: Service>(listener: &Listener<S>) -> Result<u64, WaitError> {
    Ok(listener.try_wait(|_| {})?)
}

/// Waits up to `timeout` for a notification, then consumes every pending one; returns how many
/// (0 on timeout). The wait is a `ppoll` on the listener's socket, whose timeout is an
/// hrtimer: iceoryx2's own `timed_wait` sets the socket's `SO_RCVTIMEO`, which the kernel
/// counts in scheduler ticks (a 1 ms wait lasted up to a tick, 4 ms at HZ = 250, and
/// longer). A relative wait: not a clock. Allocates nothing.
pub fn wait_events<S>(listener: &Listener<S>, timeout: Duration) -> Result<u64, WaitError>
where
    S: Service,
    Listener<S>: FileDescriptorBased,
{
    match super::sys::wait_readable(listener.file_descriptor(), timeout) {
        Readable::Yes | Readable::TimedOut => drain_events(listener),
        Readable::Interrupted => Err(WaitError::Interrupted),
        Readable::Failed(errno) => Err(WaitError::Poll(errno)),
    }
}

#[cfg(test)]
mod tests;
