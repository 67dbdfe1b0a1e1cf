//! `[bridge]`: the UDP bridge to a rig's driver and the fake driver that plays that driver
//! (issue 7; `config/bridge.toml`, `docs/wire-udp.md`).
//!
//! Optional in a closed-loop config: `ehactl bridge` and `ehactl fake-driver` refuse a file
//! without it; every other command ignores it.

use std::net::SocketAddr;

use serde::{Deserialize, Serialize};

use super::Scoped;
use crate::rt::{RtConfig, RtConfigError};

/// `[bridge]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// The bridge's own UDP address, where sensor datagrams arrive. Default `127.0.0.1:47100`.
    pub bind: SocketAddr,
    /// The driver's UDP address: the only source whose datagrams are accepted, and where the
    /// command datagrams go. Default `127.0.0.1:47101`.
    pub driver: SocketAddr,
    /// Timer and triggered modes: how long after a sensor datagram arrived the bridge waits for
    /// the controller's command before it answers the driver with the held (or safe) command
    /// \[µs\]. Default 800. Lockstep waits `realtime.lockstep_timeout_s` instead.
    pub command_timeout_us: f64,
    /// The bridge's command watchdog: samples in a row without a fresh command from a Running
    /// controller before the safe command goes to the driver, latched and flagged (timer and
    /// triggered modes). Default 3.
    pub watchdog_periods: u32,
    /// The bridge's safe command \[V\]. Default 0.
    pub safe_command_v: f64,
    /// No sensor datagram for this long counts as one loss of the driver in the summary \[ms\].
    /// Default 100.
    pub driver_timeout_ms: f64,
    /// The fake driver's own command watchdog: periods in a row without a command datagram
    /// before it applies its safe command, latched (timer and triggered modes). Default 3.
    pub driver_watchdog_periods: u32,
    /// The fake driver's safe command \[V\]. Default 0.
    pub driver_safe_command_v: f64,
    /// The bridge's thread (default CPU 0, SCHED_FIFO 70, as the plant's; SCHED_OTHER in
    /// lockstep).
    pub rt: RtConfig,
    /// The fake driver's thread (default CPU 0, SCHED_FIFO 60; SCHED_OTHER in lockstep).
    pub driver_rt: RtConfig,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 47100)),
            driver: SocketAddr::from(([127, 0, 0, 1], 47101)),
            command_timeout_us: 800.0,
            watchdog_periods: 3,
            safe_command_v: 0.0,
            driver_timeout_ms: 100.0,
            driver_watchdog_periods: 3,
            driver_safe_command_v: 0.0,
            rt: RtConfig {
                cpu: Some(0),
                fifo_priority: Some(70),
                ..RtConfig::default()
            },
            driver_rt: RtConfig {
                cpu: Some(0),
                fifo_priority: Some(60),
                ..RtConfig::default()
            },
        }
    }
}

impl BridgeConfig {
    /// Record every violated rule in `v` (keys relative to `[bridge]`), given the
    /// controller's command limit and the sample period.
    pub fn validate(&self, u_max_v: f64, sample_period_s: f64, v: &mut Scoped<'_>) {
        for (key, a) in [("bind", self.bind), ("driver", self.driver)] {
            v.check(
                key,
                a.port() != 0,
                format!("must name a port, not 0 (got {a})"),
            );
        }
        v.check(
            "driver",
            self.driver != self.bind,
            format!("must differ from bridge.bind (both {})", self.bind),
        );
        v.check(
            "driver",
            self.driver.is_ipv4() == self.bind.is_ipv4(),
            format!(
                "must be of the same address family as bridge.bind = {} (got {})",
                self.bind, self.driver
            ),
        );
        let period_us = sample_period_s * 1e6;
        v.check(
            "command_timeout_us",
            self.command_timeout_us > 0.0 && self.command_timeout_us < period_us,
            format!(
                "must be in (0, the sample period {period_us} µs) (got {})",
                self.command_timeout_us
            ),
        );
        v.check(
            "watchdog_periods",
            self.watchdog_periods >= 1,
            "must be >= 1",
        );
        v.check(
            "driver_watchdog_periods",
            self.driver_watchdog_periods >= 1,
            "must be >= 1",
        );
        for (key, x) in [
            ("safe_command_v", self.safe_command_v),
            ("driver_safe_command_v", self.driver_safe_command_v),
        ] {
            v.check(
                key,
                x.is_finite() && x.abs() <= u_max_v,
                format!("must lie within ±controller.u_max_v = {u_max_v} (got {x})"),
            );
        }
        v.positive("driver_timeout_ms", self.driver_timeout_ms);
        for (key, c) in [("rt", &self.rt), ("driver_rt", &self.driver_rt)] {
            match c.validate() {
                Ok(()) => {}
                Err(e @ RtConfigError::FifoPriority(_)) => {
                    v.check(&format!("{key}.fifo_priority"), false, e.to_string())
                }
                Err(e @ RtConfigError::Cpu(_)) => {
                    v.check(&format!("{key}.cpu"), false, e.to_string())
                }
            }
        }
    }
}
