//! `ehactl gateway`: one rig's status, decimated telemetry, recorder state and parameter
//! version on the lab network over Zenoh, its parameter list and recordings answered, and
//! remote requests forwarded when enabled (`docs/fleet.md`).
//!
//! * [`keys`]: the key expressions (pure);
//! * [`payload`]: the JSON payloads (pure);
//! * [`core`]: when to put the status, the telemetry's rate, the newest recordings (pure);
//! * [`session`]: Zenoh configs and sessions;
//! * [`shell`]: the process — iceoryx2 readers on one side, the Zenoh session on the other.
//!
//! Nothing here is real-time or reaches the controller's loop: the gateway reads the
//! controller's services as a viewer and asks its control and parameter services like the
//! operator's commands do. Killing it leaves the controller as it was.

pub mod core;
pub mod keys;
pub mod payload;
pub mod session;
pub mod shell;
