//! The iceoryx2 services between the controller, the plant or bridge, and recorders
//! (DESIGN §3): node creation, one constructor per port, and thin send/receive/event helpers.
//!
//! | service | payload / kind | QoS ([`LATEST_VALUE`], [`telemetry_qos`], [`EVENT`]) |
//! |---|---|---|
//! | `{prefix}/sensor` | [`SensorFrame`] | history 1, buffer 1, safe overflow, 1 publisher |
//! | `{prefix}/command` | [`CommandFrame`] | history 1, buffer 1, safe overflow, 1 publisher |
//! | `{prefix}/telemetry` | [`TelemetryFrame`] | history 0, buffer `telemetry_buffer`, safe overflow, 1 publisher |
//! | `{prefix}/sensor_ready` | event | notified by the plant after each sensor frame |
//! | `{prefix}/command_ready` | event | reserved: the controller does not notify it; the I/O side polls the command queue |
//!
//! Why `command_ready` stays silent: with the plant blocked on it instead of polling, the
//! controller's compute time got worse, not better (timer demo, 60 s: p99 7.0 µs against
//! 5.7 µs), since each notify is a system call on the real-time thread; and the listener's
//! timed wait counts scheduler ticks, so a sub-millisecond give-up instant cannot be kept.
//!
//! Every constructor uses `open_or_create`, so either process may start first, and both sides
//! request the same settings (the tables' constants); iceoryx2 rejects an open whose requested
//! limits exceed the existing service's (`DoesNotSupportRequested…`) or whose safe-overflow
//! setting differs (`IncompatibleOverflowBehavior`). One publisher per data service means a
//! second controller (or plant) fails at port creation instead of fighting the first.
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
//!   (`tests/ipc_alloc.rs` measures it); `receive` and the listener waits do not.
//!
//! [`SensorFrame`]: super::wire::SensorFrame
//! [`CommandFrame`]: super::wire::CommandFrame
//! [`TelemetryFrame`]: super::wire::TelemetryFrame

use iceoryx2::config::{Config, ConfigCreationError};
use iceoryx2::prelude::{FilePath, Path, SemanticString, SemanticStringError, ServiceName};
use iceoryx2::service::service_name::ServiceNameError;
use serde::{Deserialize, Serialize};

// This file: the configuration (`IpcConfig`, the endpoints, the QoS of each service, the
// iceoryx2 config); `ports`: nodes and one constructor per port; `io`: the send/receive/event
// helpers.
mod io;
mod ports;

pub use io::{
    Loaned, NotifyError, ReceiveError, SendError, UpdateConnectionsError, WaitError, drain_events,
    loan, notify, receive_each, receive_latest, send_copy, send_loaned, update_connections,
    wait_events,
};
pub use ports::{
    ListenerOpenError, NodeError, NotifierOpenError, PublisherOpenError, SubscriberOpenError,
    command_publisher, command_ready_listener, command_ready_notifier, command_subscriber,
    control_publisher, control_subscriber, create_node, create_node_with, sensor_publisher,
    sensor_ready_listener, sensor_ready_notifier, sensor_subscriber, status_publisher,
    status_subscriber, telemetry_publisher, telemetry_subscriber,
};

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
    /// Subscriber buffer of the telemetry service [frames]; ≥ 1. Default 256 (0.256 s at 1 kHz).
    pub telemetry_buffer: usize,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            prefix: "ehactl".to_owned(),
            root_path: None,
            telemetry_buffer: 256,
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

/// The seven services of one ehactl run.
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
}

impl Endpoint {
    /// All endpoints.
    pub const ALL: [Endpoint; 7] = [
        Endpoint::Sensor,
        Endpoint::Command,
        Endpoint::Telemetry,
        Endpoint::SensorReady,
        Endpoint::CommandReady,
        Endpoint::Status,
        Endpoint::Control,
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
        }
    }
}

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

/// Quality of service of a publish-subscribe service, requested identically by both sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PubSubQos {
    /// Samples a late subscriber receives on connect (service `history_size`).
    pub history_size: usize,
    /// Samples each subscriber's queue holds (service `subscriber_max_buffer_size`).
    pub subscriber_buffer: usize,
    /// True: a full subscriber queue drops its oldest sample and `send` never blocks.
    pub safe_overflow: bool,
    /// Publishers the service admits.
    pub max_publishers: usize,
    /// Subscribers the service admits.
    pub max_subscribers: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
    /// Samples a publisher may hold loaned at once (a publisher setting).
    pub publisher_max_loans: usize,
}

/// Latest-value QoS of the sensor and command services: the reader sees only the newest
/// frame; a late reader gets the last one.
pub const LATEST_VALUE: PubSubQos = PubSubQos {
    history_size: 1,
    subscriber_buffer: 1,
    safe_overflow: true,
    max_publishers: 1,
    max_subscribers: 8,
    max_nodes: 20,
    publisher_max_loans: 1,
};

/// QoS of the telemetry service: a deep queue per recorder, no history, oldest dropped when a
/// recorder falls behind (it sees the gap in `seq`).
pub const fn telemetry_qos(buffer: usize) -> PubSubQos {
    PubSubQos {
        history_size: 0,
        subscriber_buffer: buffer,
        safe_overflow: true,
        max_publishers: 1,
        max_subscribers: 8,
        max_nodes: 20,
        publisher_max_loans: 1,
    }
}

/// QoS of the status service: latest value, like sensor and command, for up to 8 monitors.
pub const STATUS: PubSubQos = LATEST_VALUE;

/// QoS of the control service: several operator tools may publish (one at a time in
/// practice); the controller's queue holds 4 requests, no history (a request is meant for the
/// controller running now, not a later one).
pub const CONTROL: PubSubQos = PubSubQos {
    history_size: 0,
    subscriber_buffer: 4,
    safe_overflow: true,
    max_publishers: 4,
    max_subscribers: 2,
    max_nodes: 20,
    publisher_max_loans: 1,
};

/// Limits of the two event services, requested identically by both sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EventQos {
    /// Notifiers the service admits.
    pub max_notifiers: usize,
    /// Listeners the service admits.
    pub max_listeners: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
}

/// Limits of `sensor_ready` and `command_ready`.
pub const EVENT: EventQos = EventQos {
    max_notifiers: 2,
    max_listeners: 8,
    max_nodes: 20,
};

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

#[cfg(test)]
mod tests;
