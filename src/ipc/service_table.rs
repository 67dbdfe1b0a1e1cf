//! The services of one run as a third-party mirror needs them (`ehactl wire-layout`): per
//! service its suffix, kind, payload type and the QoS both sides request.

use serde::Serialize;

use super::qos::{
    CONTROL, CONTROL_LOG, EVENT, EventQos, LATEST_VALUE, PARAM, PARAM_LOG, PubSubQos, RECORD_ACK,
    RequestResponseQos, STATUS, telemetry_qos,
};
use super::services::{Endpoint, IpcConfig};

/// The services of one run as a third-party mirror needs them (`ehactl wire-layout`): the
/// default prefix, the user header and, per service, its suffix, kind, payload type and the
/// QoS both sides request.
#[derive(Clone, Debug, Serialize)]
pub struct ServiceTable {
    /// [`IpcConfig::prefix`]'s default.
    pub default_prefix: String,
    /// The user header of every service: none, `()` as iceoryx2 records it.
    pub user_header: UserHeader,
    /// Every service, in [`Endpoint::ALL`]'s order.
    pub services: Vec<ServiceEntry>,
}

/// The user header's type as iceoryx2 records it in a service's static config.
#[derive(Clone, Debug, Serialize)]
pub struct UserHeader {
    /// iceoryx2's type name.
    pub type_name: String,
    /// Size \[bytes\].
    pub size: usize,
    /// Alignment \[bytes\].
    pub align: usize,
}

/// One service of [`ServiceTable`].
#[derive(Clone, Debug, Serialize)]
pub struct ServiceEntry {
    /// `{prefix}/` + this.
    pub suffix: &'static str,
    /// `publish_subscribe`, `request_response` or `event`.
    pub kind: &'static str,
    /// The payload's wire type (empty for an event; `Request/Response` for request-response).
    pub payload: &'static str,
    /// What both sides request.
    pub qos: ServiceQos,
}

/// The QoS of one service, under iceoryx2's own setting names.
#[derive(Clone, Copy, Debug, Serialize)]
#[serde(untagged)]
pub enum ServiceQos {
    /// A publish-subscribe service.
    PubSub {
        /// [`PubSubQos::history_size`].
        history_size: usize,
        /// [`PubSubQos::subscriber_buffer`].
        subscriber_max_buffer_size: usize,
        /// [`PubSubQos::safe_overflow`].
        enable_safe_overflow: bool,
        /// [`PubSubQos::max_publishers`].
        max_publishers: usize,
        /// [`PubSubQos::max_subscribers`].
        max_subscribers: usize,
        /// [`PubSubQos::max_nodes`].
        max_nodes: usize,
        /// [`PubSubQos::publisher_max_loans`].
        publisher_max_loaned_samples: usize,
    },
    /// A request-response service.
    RequestResponse {
        /// [`RequestResponseQos::max_servers`].
        max_servers: usize,
        /// [`RequestResponseQos::max_clients`].
        max_clients: usize,
        /// [`RequestResponseQos::max_nodes`].
        max_nodes: usize,
        /// [`RequestResponseQos::max_active_requests_per_client`].
        max_active_requests_per_client: usize,
        /// [`RequestResponseQos::max_response_buffer_size`].
        max_response_buffer_size: usize,
    },
    /// An event service.
    Event {
        /// [`EventQos::max_notifiers`].
        max_notifiers: usize,
        /// [`EventQos::max_listeners`].
        max_listeners: usize,
        /// [`EventQos::max_nodes`].
        max_nodes: usize,
    },
}

impl From<PubSubQos> for ServiceQos {
    fn from(q: PubSubQos) -> Self {
        ServiceQos::PubSub {
            history_size: q.history_size,
            subscriber_max_buffer_size: q.subscriber_buffer,
            enable_safe_overflow: q.safe_overflow,
            max_publishers: q.max_publishers,
            max_subscribers: q.max_subscribers,
            max_nodes: q.max_nodes,
            publisher_max_loaned_samples: q.publisher_max_loans,
        }
    }
}

impl From<RequestResponseQos> for ServiceQos {
    fn from(q: RequestResponseQos) -> Self {
        ServiceQos::RequestResponse {
            max_servers: q.max_servers,
            max_clients: q.max_clients,
            max_nodes: q.max_nodes,
            max_active_requests_per_client: q.max_active_requests_per_client,
            max_response_buffer_size: q.max_response_buffer_size,
        }
    }
}

impl From<EventQos> for ServiceQos {
    fn from(q: EventQos) -> Self {
        ServiceQos::Event {
            max_notifiers: q.max_notifiers,
            max_listeners: q.max_listeners,
            max_nodes: q.max_nodes,
        }
    }
}

/// The services of a run with the default [`IpcConfig`] (its telemetry buffer).
pub fn service_table() -> ServiceTable {
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    let header = TypeDetail::new::<()>(TypeVariant::FixedSize);
    let defaults = IpcConfig::default();
    let pubsub = |payload, qos: PubSubQos| ("publish_subscribe", payload, qos.into());
    let services = Endpoint::ALL
        .iter()
        .map(|&e| {
            let (kind, payload, qos) = match e {
                Endpoint::Sensor => pubsub("SensorFrame", LATEST_VALUE),
                Endpoint::Command => pubsub("CommandFrame", LATEST_VALUE),
                Endpoint::Telemetry => {
                    pubsub("TelemetryFrame", telemetry_qos(defaults.telemetry_buffer))
                }
                Endpoint::Status => pubsub("StatusFrame", STATUS),
                Endpoint::Control => pubsub("ControlFrame", CONTROL),
                Endpoint::Journal => {
                    pubsub("JournalFrame", telemetry_qos(defaults.telemetry_buffer))
                }
                Endpoint::Plant => pubsub("PlantFrame", telemetry_qos(defaults.telemetry_buffer)),
                Endpoint::RecordAck => pubsub("RecorderAck", RECORD_ACK),
                Endpoint::Param => (
                    "request_response",
                    "ParamRequest/ParamResponse",
                    PARAM.into(),
                ),
                Endpoint::ParamLog => pubsub("ParamLog", PARAM_LOG),
                Endpoint::ControlLog => pubsub("ControlNote", CONTROL_LOG),
                Endpoint::SensorReady | Endpoint::CommandReady => ("event", "", EVENT.into()),
            };
            ServiceEntry {
                suffix: e.suffix(),
                kind,
                payload,
                qos,
            }
        })
        .collect();
    ServiceTable {
        default_prefix: defaults.prefix,
        user_header: UserHeader {
            type_name: header.type_name().to_string(),
            size: header.size(),
            align: header.alignment(),
        },
        services,
    }
}
