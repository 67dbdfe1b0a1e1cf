//! Safety (docs/design.md §4): input validation of every sensor frame ([`validate`]), the
//! controller's state machine ([`state`]) and the I/O side's command watchdog ([`watchdog`]).
//!
//! When it runs: in the controller's loop on every cycle (validation before a frame can reach
//! the pipeline, the state machine after), and in the plant or bridge once per period (the
//! watchdog). Pure: no I/O, no clock, no allocation.

pub mod state;
pub mod validate;
pub mod watchdog;

pub use state::{Action, Supervisor, SupervisorConfig};
pub use validate::{AxisLimits, Rejection, RejectionCounts, SafetyConfig, Validator};
pub use watchdog::CommandWatchdog;
