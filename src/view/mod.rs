//! The live view: a run's channels served over the Foxglove WebSocket protocol.
