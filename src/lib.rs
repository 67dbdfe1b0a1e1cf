//! ehactl: the control software of an electro-hydraulic actuator (EHA) test rig.
//!
//! The maths modules ([`model`], [`observer`], [`control`] and [`pipeline`]) are
//! pure: no I/O, no clock, no allocation, fixed-size nalgebra types, and every function
//! names the paper and equation it implements (`seeds/000_…` = P1, `spec/math.md` = spec).
//! [`config`] loads and validates the TOML presets; [`sim`] runs the offline studies;
//! [`metrics`] scores them and holds the latency histograms; [`telemetry`] writes plots.
//! [`process`] holds the real-time controller and plant processes, the UDP bridge and the
//! fake driver; only [`rt`] (thread setup, the absolute clock), [`ipc`] (iceoryx2 wire types
//! and services) and [`bridge::socket`] (the UDP socket) touch the OS. [`bridge`] also holds
//! the UDP datagram codec.
//!
//! See `DESIGN.md` for the architecture and `docs/` for the reproduction reports.

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod bridge;
pub mod config;
pub mod control;
pub mod ipc;
pub mod math;
pub mod metrics;
pub mod model;
pub mod observer;
pub mod pipeline;
pub mod process;
pub mod rt;
pub mod safety;
pub mod sim;
pub mod telemetry;
