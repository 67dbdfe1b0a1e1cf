//! ehactl: the control software of an electro-hydraulic actuator (EHA) test rig.
//!
//! The maths modules ([`model`], [`observer`], [`control`] and [`pipeline`]) are pure: no I/O,
//! no clock, no allocation, fixed-size nalgebra types, and every function names the paper and
//! equation it implements (`docs/maths.md`). [`wire`] defines the frames the processes
//! exchange and [`safety`] judges them (validation, the controller's state machine, the I/O
//! side's watchdog); [`faults`] describes injected faults. [`metrics`] scores runs and holds
//! the latency histograms; [`telemetry`] writes plots and records. Only [`rt`] (thread set-up,
//! the absolute clock, /proc) and [`ipc`] (the iceoryx2 services) touch the OS, with the UDP
//! socket of [`bridge::socket`]. [`config`] loads and validates the TOML presets and builds
//! each process's settings; [`sim`] runs the offline studies; [`process`] holds the controller
//! and the simulated plant, [`bridge`] the UDP bridge and the fake driver; [`orchestrate`]
//! runs several of them as child processes (demo, soak, benchmarks, the UDP chain); [`cli`]
//! is the command line over all of it. With the `lab` feature (on by default), `gateway` puts one rig on the
//! lab network over Zenoh and `fleet` watches (and, when allowed, operates) every rig there;
//! with the UDP socket, their Zenoh sessions are the only network I/O outside [`rt`] and
//! [`ipc`].
//!
//! Layers, bottom to top: `math` < `model` < `observer` < `control` < `pipeline` < `wire` <
//! `safety` < `faults` < `metrics`, `telemetry` < `rt`, `ipc` < `config` < `sim` <
//! `process`, `bridge`, `record` < `replay`, `view` < `gateway` < `fleet` < `orchestrate` <
//! `cli`.
//!
//! A module uses only modules of the layers below its own (`tests/layering.rs` checks it);
//! the architecture as built is `docs/design.md`.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bridge;
pub mod cli;
pub mod config;
pub mod control;
pub mod faults;
#[cfg(feature = "lab")]
pub mod fleet;
#[cfg(feature = "lab")]
pub mod gateway;
pub mod ipc;
pub mod math;
pub mod metrics;
pub mod model;
pub mod observer;
pub mod orchestrate;
pub mod pipeline;
pub mod process;
pub mod record;
pub mod replay;
pub mod rt;
pub mod safety;
pub mod sim;
pub mod telemetry;
pub mod view;
pub mod wire;
