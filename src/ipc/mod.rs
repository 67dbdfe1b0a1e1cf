//! Inter-process communication over iceoryx2 0.10 (docs/design.md §3): the wire types of the sensor,
//! command and telemetry frames ([`wire`]) and the services that carry them ([`services`]);
//! [`answer`] is the I/O side's wait for the answer to a frame (poll, spin, yield or sleep to
//! a deadline), shared by the plant, the bridge and the fake driver.
//!
//! [`root`] checks and cleans the iceoryx2 root directory before a node is created.
//!
//! This module and `rt` are the only ones that touch the OS. Its `unsafe` is the
//! `ZeroCopySend` implementation of each pure wire type of [`crate::wire`] ([`wire`]), which
//! says why the bytes mean the same in every peer, and two system calls of [`root`] (the
//! effective user, `faccessat`) in its private `sys` file.
//!
//! All peers must run exactly iceoryx2 0.10.0 (pinned `=0.10.0`; `iceoryx2==0.10.0` for
//! Python) and use the same service prefix and root path ([`IpcConfig`]).

pub mod answer;
pub mod param;
pub mod qos;
pub mod root;
pub mod service_table;
pub mod services;
mod sys;
pub mod wire;

pub use services::{
    Endpoint, IpcConfig, command_publisher, command_ready_listener, command_ready_notifier,
    command_subscriber, create_node, drain_events, notify, receive_each, receive_latest, send_copy,
    sensor_publisher, sensor_ready_listener, sensor_ready_notifier, sensor_subscriber,
    telemetry_publisher, telemetry_subscriber, update_connections, wait_events,
};
pub use wire::{
    CommandAxis, CommandFrame, ControllerState, LAYOUT_VERSION, MAX_AXES, SensorAxis, SensorFrame,
    TelemetryAxis, TelemetryFrame,
};
