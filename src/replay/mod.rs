//! Replay: the controller's pipeline run offline over recorded or foreign rig data.
