//! `ehactl fleet`: every rig on the lab network, live, from the gateways' status puts
//! (`docs/fleet.md`); and the remote requests (`fleet stop`, `fleet rearm`, `fleet param set`).
//!
//! * [`table`]: the rows (pure);
//! * [`shell`]: the Zenoh subscriptions and the requests;
//! * [`tui`]: the terminal view, redrawn in place.

pub mod shell;
pub mod table;
pub mod tui;
