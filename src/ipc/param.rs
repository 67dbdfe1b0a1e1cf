//! The parameter service `{prefix}/param` (docs/parameters.md): iceoryx2 request-response.
//!
//! Request-response rather than a blackboard plus a request queue: every request gets its own
//! answer stream (accepted with the first sample's `seq`, or refused with a reason), answers
//! reach only the client that asked, a `list` streams as many responses as it needs, and
//! iceoryx2 tells a server when a client has gone. The current values are not kept in shared
//! memory for anyone to read: `get` and `list` ask the controller, which is the only one that
//! knows what is in force.
//!
//! The server is the controller's parameter thread (never the real-time thread); clients are
//! `ehactl param` and the Python client.

use core::time::Duration;

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::node::Node;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::service::Service;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;

use super::qos::PARAM;
use super::services::{Endpoint, IpcConfig, IpcConfigError, checked_name};
use super::wire::{ParamReply, ParamRequest, ParamResponse};

/// The server port.
pub type ParamServerPort<S> = Server<S, ParamRequest, (), ParamResponse, ()>;
/// The client port.
pub type ParamClientPort<S> = Client<S, ParamRequest, (), ParamResponse, ()>;
/// A request being answered.
pub type ParamActive<S> = ActiveRequest<S, ParamRequest, (), ParamResponse, ()>;
/// The service's port factory.
type ParamFactory<S> = iceoryx2::service::port_factory::request_response::PortFactory<
    S,
    ParamRequest,
    (),
    ParamResponse,
    (),
>;

/// Why the parameter service's port could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum ParamOpenError {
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
        source: RequestResponseOpenOrCreateError,
    },
    /// The port could not be created (e.g. a second server).
    #[error("{port} on {service:?}: {reason}")]
    Port {
        /// `server` or `client`.
        port: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

fn open<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<(String, ParamFactory<S>), ParamOpenError> {
    let (service, name) = checked_name(cfg, Endpoint::Param)?;
    let q = PARAM;
    let f = node
        .service_builder(&name)
        .request_response::<ParamRequest, ParamResponse>()
        .max_servers(q.max_servers)
        .max_clients(q.max_clients)
        .max_nodes(q.max_nodes)
        .max_active_requests_per_client(q.max_active_requests_per_client)
        .max_response_buffer_size(q.max_response_buffer_size)
        .open_or_create()
        .map_err(|source| ParamOpenError::Service {
            service: service.clone(),
            source,
        })?;
    Ok((service, f))
}

/// The server (the controller's parameter thread).
pub fn param_server<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<ParamServerPort<S>, ParamOpenError> {
    let (service, f) = open(node, cfg)?;
    f.server_builder()
        .create()
        .map_err(|e| ParamOpenError::Port {
            port: "server",
            service,
            reason: e.to_string(),
        })
}

/// A client (`ehactl param`, tests).
pub fn param_client<S: Service>(
    node: &Node<S>,
    cfg: &IpcConfig,
) -> Result<ParamClientPort<S>, ParamOpenError> {
    let (service, f) = open(node, cfg)?;
    f.client_builder()
        .create()
        .map_err(|e| ParamOpenError::Port {
            port: "client",
            service,
            reason: e.to_string(),
        })
}

/// Why a call to the parameter service failed.
#[derive(Debug, thiserror::Error)]
pub enum ParamCallError {
    /// The request could not be sent.
    #[error("sending the request: {0}")]
    Send(String),
    /// Receiving a response failed.
    #[error("receiving a response: {0}")]
    Receive(String),
    /// No server answered (no controller on this prefix, or it did not answer in time).
    #[error("no answer within {0:?} (is a controller running on this prefix?)")]
    Timeout(Duration),
}

/// Send `req` and collect its responses until the last one (`Accepted`, `Refused` or `Done`),
/// or `timeout`. Sent again every 2 ms while no server is connected (one that starts later
/// would not get it); then polls every 200 µs (not real-time).
pub fn call<S: Service>(
    client: &ParamClientPort<S>,
    req: &ParamRequest,
    timeout: Duration,
) -> Result<Vec<ParamResponse>, ParamCallError> {
    let start = std::time::Instant::now();
    // A request reaches the servers connected when it is sent: until the controller's server
    // is there (a controller just started), send it again.
    let pending = loop {
        let pending = client
            .send_copy(*req)
            .map_err(|e| ParamCallError::Send(e.to_string()))?;
        if pending.number_of_server_connections() > 0 {
            break pending;
        }
        drop(pending);
        if start.elapsed() > timeout {
            return Err(ParamCallError::Timeout(timeout));
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let mut out = Vec::new();
    loop {
        while let Some(r) = pending
            .receive()
            .map_err(|e| ParamCallError::Receive(e.to_string()))?
        {
            let r = *r.payload();
            if r.request_id != req.request_id {
                continue;
            }
            let last = !matches!(ParamReply::from_u32(r.kind), Some(ParamReply::Entries));
            out.push(r);
            if last {
                return Ok(out);
            }
        }
        if start.elapsed() > timeout {
            return Err(ParamCallError::Timeout(timeout));
        }
        std::thread::sleep(Duration::from_micros(200));
    }
}

/// Answer one request with `responses` (in order); a client that has gone is not an error.
pub fn respond<S: Service>(active: &ParamActive<S>, responses: &[ParamResponse]) {
    for r in responses {
        if active.send_copy(*r).is_err() {
            return;
        }
    }
}
