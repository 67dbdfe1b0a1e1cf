//! The live view: a run's channels served over the Foxglove WebSocket protocol.
//!
//! [`protocol`] builds and parses the messages of the protocol (subprotocol
//! `foxglove.websocket.v1`), [`decimate`] thins each channel to a rate, and [`server`] is the
//! WebSocket server ([`LiveServer`]) on `std::net` and tungstenite. `docs/live-view.md`
//! describes it for users.

pub mod decimate;
pub mod live;
pub mod protocol;
pub mod server;

pub use protocol::{Channel, ServerInfo};
pub use server::{BindError, LiveServer, Options, PublishError, Stats};
