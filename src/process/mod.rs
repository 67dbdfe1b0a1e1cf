//! The real-time nodes on iceoryx2: the controller and the simulated plant, and the operator's
//! requests to a running controller.
//!
//! * [`plant`]: `ehactl plant` — the simulated P1 rig on its own absolute clock, or in
//!   lockstep (publish sample k, wait for command k); applies commands zero-order-held.
//! * [`controller`]: `ehactl controller` — the loop: take the newest sensor frame, validate
//!   it, step [`crate::pipeline::AxisPipeline`] per axis, publish command and telemetry,
//!   record timings. Modes `timer`, `triggered`, `lockstep`.
//! * [`operator`]: `ehactl rearm | stop | status` — requests over the control service, and
//!   the controller's status frames.
//!
//! When what runs: everything that allocates (ports, histograms, trace buffers, pipelines)
//! is built before the loop; the loop itself only copies frames, steps the maths and records
//! into pre-sized buffers. Only [`crate::rt`] and [`crate::ipc`] touch the OS.

pub mod controller;
pub mod operator;
pub mod param_client;
pub mod plant;
