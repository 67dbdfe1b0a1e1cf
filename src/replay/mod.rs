//! Replay: the controller's pipeline run offline over recorded or foreign rig data.

pub mod recording;
pub mod source;
