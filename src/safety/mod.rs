//! Safety: input validation now; the controller's state machine and watchdogs next (DESIGN §4,
//! issue 5).
//!
//! When it runs: on every sensor frame the controller takes, before the frame can reach the
//! pipeline. Pure: no I/O, no allocation.

pub mod validate;
pub mod watchdog;

pub use validate::{Rejection, RejectionCounts, SafetyConfig, Validator};
pub use watchdog::CommandWatchdog;
