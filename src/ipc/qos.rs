//! The settings (QoS) of the ten services ([`super::services`] tabulates them) and the
//! rule for a service that another client created first with other settings: open it as it
//! is when it still serves the port, refuse it by name otherwise ([`QosMismatch`]).

use core::fmt::Debug;

use iceoryx2::prelude::{Node, ServiceName, ZeroCopySend};
use iceoryx2::service::Service;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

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

/// QoS of the recorder's acknowledgements: latest value; one publisher, so one recorder per
/// run.
pub const RECORD_ACK: PubSubQos = LATEST_VALUE;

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

/// QoS of the parameter change log (`{prefix}/param_log`, controller → recorders): one
/// publisher (the controller's parameter thread), a queue of 64 changes per recorder and a
/// history of 8 for a recorder that attaches late; oldest dropped (never blocks).
pub const PARAM_LOG: PubSubQos = PubSubQos {
    history_size: 8,
    subscriber_buffer: 64,
    safe_overflow: true,
    max_publishers: 1,
    max_subscribers: 4,
    max_nodes: 20,
    publisher_max_loans: 1,
};

/// QoS of the control log (`{prefix}/control_log`, request senders → recorders): the
/// publishers of [`CONTROL`], a queue of 16 notes per recorder, no history (a note belongs to
/// the run recording now, as a request to the controller running now); oldest dropped (never
/// blocks).
pub const CONTROL_LOG: PubSubQos = PubSubQos {
    history_size: 0,
    subscriber_buffer: 16,
    safe_overflow: true,
    max_publishers: 4,
    max_subscribers: 4,
    max_nodes: 20,
    publisher_max_loans: 1,
};

/// Limits of the parameter service (`{prefix}/param`, request-response), requested identically
/// by both sides: one server (the controller), up to 8 clients with 2 requests in flight each,
/// and room for the 32 responses of a `list`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RequestResponseQos {
    /// Servers the service admits.
    pub max_servers: usize,
    /// Clients the service admits.
    pub max_clients: usize,
    /// Nodes that may open the service at once.
    pub max_nodes: usize,
    /// Requests one client may have in flight.
    pub max_active_requests_per_client: usize,
    /// Responses one pending request buffers.
    pub max_response_buffer_size: usize,
}

/// [`RequestResponseQos`] of the parameter service.
pub const PARAM: RequestResponseQos = RequestResponseQos {
    max_servers: 1,
    max_clients: 8,
    max_nodes: 20,
    max_active_requests_per_client: 2,
    max_response_buffer_size: 32,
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

impl std::fmt::Display for PubSubQos {
    /// The service settings (not the publisher's loans), as iceoryx2 names them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "history_size {}, subscriber_max_buffer_size {}, safe overflow {}, max_publishers {}, max_subscribers {}, max_nodes {}",
            self.history_size,
            self.subscriber_buffer,
            if self.safe_overflow { "on" } else { "off" },
            self.max_publishers,
            self.max_subscribers,
            self.max_nodes
        )
    }
}

/// A service that exists with settings (created by another client, e.g. with iceoryx2's
/// defaults) which the port cannot work with.
#[derive(Debug, thiserror::Error)]
#[error(
    "service {service:?} exists with {existing}; ehactl cannot use it: {reason} (ehactl creates it with {wanted}; stop the client that created it, or create it with ehactl's settings)"
)]
pub struct QosMismatch {
    /// The service name.
    pub service: String,
    /// What the existing service has.
    pub existing: PubSubQos,
    /// What ehactl requests when it creates the service.
    pub wanted: PubSubQos,
    /// What is wrong.
    pub reason: &'static str,
}

/// Whether a port may use an existing service whose settings differ from the requested ones
/// (`None`: it may not; the requested settings are required), and on what condition.
pub(super) type Tolerance = Option<fn(&PubSubQos) -> Result<(), &'static str>>;

/// Status (both sides) and the telemetry publisher: any limits, but safe overflow on, so
/// the controller's publisher never blocks on a slow reader.
pub(super) const NEEDS_SAFE_OVERFLOW: Tolerance = Some(|q| {
    if q.safe_overflow {
        Ok(())
    } else {
        Err("safe overflow is off, so the controller's publisher could block on a slow reader")
    }
});

/// Control (both sides): any limits, but no history, so a request never reaches a controller
/// started after it.
pub(super) const NEEDS_NO_HISTORY: Tolerance = Some(|q| {
    if q.history_size == 0 {
        Ok(())
    } else {
        Err("its history would hand an old request to a controller started later")
    }
});

/// The open errors that mean "the service exists, with other settings".
fn is_qos_mismatch(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            E::DoesNotSupportRequestedMinBufferSize
                | E::DoesNotSupportRequestedMinHistorySize
                | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | E::DoesNotSupportRequestedAmountOfPublishers
                | E::DoesNotSupportRequestedAmountOfSubscribers
                | E::DoesNotSupportRequestedAmountOfNodes
                | E::IncompatibleOverflowBehavior
        )
    )
}

/// Why [`open_pubsub_tolerant`] failed.
pub(super) enum OpenFailure {
    /// iceoryx2's reason.
    Service(PublishSubscribeOpenOrCreateError),
    /// The existing service does not serve the port.
    Qos(Box<QosMismatch>),
}

/// [`open_pubsub`]; if the service exists with other settings and `tolerance` allows it, the
/// existing service as it is. Returns the factory and the settings in force.
pub(super) fn open_pubsub_tolerant<S, T>(
    node: &Node<S>,
    name: &ServiceName,
    service: &str,
    qos: &PubSubQos,
    tolerance: Tolerance,
) -> Result<(PubSubFactory<S, T, ()>, PubSubQos), OpenFailure>
where
    S: Service,
    T: Debug + ZeroCopySend + 'static,
{
    let first = match open_pubsub::<S, T>(node, name, qos) {
        Ok(f) => return Ok((f, *qos)),
        Err(e) if is_qos_mismatch(&e) => e,
        Err(e) => return Err(OpenFailure::Service(e)),
    };
    // Open without requirements to read what the service has.
    let factory = match node.service_builder(name).publish_subscribe::<T>().open() {
        Ok(f) => f,
        Err(_) => return Err(OpenFailure::Service(first)),
    };
    let sc = iceoryx2::prelude::PortFactory::static_config(&factory);
    let existing = PubSubQos {
        history_size: sc.history_size(),
        subscriber_buffer: sc.subscriber_max_buffer_size(),
        safe_overflow: sc.has_safe_overflow(),
        max_publishers: sc.max_publishers(),
        max_subscribers: sc.max_subscribers(),
        max_nodes: sc.max_nodes(),
        publisher_max_loans: qos.publisher_max_loans,
    };
    let refuse = |reason| {
        OpenFailure::Qos(Box::new(QosMismatch {
            service: service.to_owned(),
            existing,
            wanted: *qos,
            reason,
        }))
    };
    match tolerance {
        None => Err(refuse(
            "the sensor and command services carry the loop and need at least ehactl's settings, as does a telemetry subscriber's buffer",
        )),
        Some(accept) => {
            accept(&existing).map_err(refuse)?;
            Ok((factory, existing))
        }
    }
}
