//! Nodes and ports: [`create_node`](super::create_node), and one constructor per port of the
//! services table in the [module docs](super), each with the QoS both sides request.

use core::fmt::Debug;

use iceoryx2::config::Config;
use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::{
    Node, NodeBuilder, NodeName, SemanticStringError, ServiceName, SignalHandlingMode,
    ZeroCopySend, ipc,
};
use iceoryx2::service::Service;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use crate::ipc::wire::{CommandFrame, ControlFrame, SensorFrame, StatusFrame, TelemetryFrame};

use super::{
    CONTROL, EVENT, Endpoint, Iceoryx2ConfigError, IpcConfig, IpcConfigError, LATEST_VALUE,
    PubSubQos, STATUS, iceoryx2_config, telemetry_qos,
};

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
/// signal handling **disabled** (ehactl installs its own SIGINT/SIGTERM handling). Creating a
/// node also cleans up the resources of dead nodes in the domain (iceoryx2 default).
pub fn create_node(cfg: &IpcConfig, name: &str) -> Result<Node<ipc::Service>, NodeError> {
    create_node_with::<ipc::Service>(&iceoryx2_config(cfg)?, name)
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
fn checked_name(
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

pub(super) fn open_pubsub<S, T>(
    node: &Node<S>,
    name: &ServiceName,
    qos: &PubSubQos,
) -> Result<PubSubFactory<S, T, ()>, PublishSubscribeOpenOrCreateError>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
{
    node.service_builder(name)
        .publish_subscribe::<T>()
        .history_size(qos.history_size)
        .subscriber_max_buffer_size(qos.subscriber_buffer)
        .enable_safe_overflow(qos.safe_overflow)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(qos.max_nodes)
        .open_or_create()
}

fn publisher<S, T>(
    node: &Node<S>,
    cfg: &IpcConfig,
    endpoint: Endpoint,
    qos: &PubSubQos,
) -> Result<Publisher<S, T, ()>, PublisherOpenError>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
{
    let (service, name) = checked_name(cfg, endpoint)?;
    let factory =
        open_pubsub::<S, T>(node, &name, qos).map_err(|source| PublisherOpenError::Service {
            service: service.clone(),
            source,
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
) -> Result<Subscriber<S, T, ()>, SubscriberOpenError>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
{
    let (service, name) = checked_name(cfg, endpoint)?;
    let factory =
        open_pubsub::<S, T>(node, &name, qos).map_err(|source| SubscriberOpenError::Service {
            service: service.clone(),
            source,
        })?;
    factory
        .subscriber_builder()
        .buffer_size(qos.subscriber_buffer)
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

/// The sensor publisher (plant/bridge side), [`LATEST_VALUE`] QoS.
pub fn sensor_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, SensorFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Sensor, &LATEST_VALUE)
}

/// The sensor subscriber (controller side), [`LATEST_VALUE`] QoS.
pub fn sensor_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, SensorFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Sensor, &LATEST_VALUE)
}

/// The command publisher (controller side), [`LATEST_VALUE`] QoS.
pub fn command_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, CommandFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Command, &LATEST_VALUE)
}

/// The command subscriber (plant/bridge side), [`LATEST_VALUE`] QoS.
pub fn command_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, CommandFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Command, &LATEST_VALUE)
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
    )
}

/// The status publisher (controller side), [`STATUS`] QoS.
pub fn status_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, StatusFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Status, &STATUS)
}

/// A status subscriber (monitor side), [`STATUS`] QoS.
pub fn status_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, StatusFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Status, &STATUS)
}

/// A control publisher (operator tool side), [`CONTROL`] QoS.
pub fn control_publisher<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Publisher<S, ControlFrame, ()>, PublisherOpenError> {
    publisher(node, cfg, Endpoint::Control, &CONTROL)
}

/// The control subscriber (controller side), [`CONTROL`] QoS.
pub fn control_subscriber<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<Subscriber<S, ControlFrame, ()>, SubscriberOpenError> {
    subscriber(node, cfg, Endpoint::Control, &CONTROL)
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
