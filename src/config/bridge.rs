//! `[bridge]`: the UDP bridge to a rig's driver and the fake driver that plays that driver
//! (`config/bridge.toml`, `docs/wire-udp.md`).
//!
//! Optional in a closed-loop config: `ehactl bridge` and `ehactl fake-driver` refuse a file
//! without it; every other command ignores it.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::Scoped;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use super::realtime::{MAX_WATCHDOG_PERIODS, validate_rt};
use crate::rt::RtConfig;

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
    /// A sensor datagram whose `seq` is more than this ahead of the last accepted one is
    /// refused (`seq_jump`), never adopted \[samples\]. Default 500.
    pub seq_window: u64,
    /// The shared key of the datagrams' HMAC-SHA256 tag, for the bridge and the fake driver
    /// (`docs/wire-udp.md`); relative to the config file's folder. Absent: no MAC.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mac_key_file: Option<PathBuf>,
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
            seq_window: 500,
            mac_key_file: None,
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

/// Largest `driver_timeout_ms`, in ms: a minute.
pub const MAX_DRIVER_TIMEOUT_MS: f64 = 60_000.0;

/// Largest `seq_window`: a million samples.
pub const MAX_SEQ_WINDOW: u64 = 1_000_000;

/// `[bridge]`'s keys (`rt` and `driver_rt` take [`super::realtime::RT_PARAMS`]).
pub const PARAMS: &[Param] = &[
    p(
        "bind",
        "",
        Val("\"127.0.0.1:47100\""),
        Any,
        "`IP:port`, port ≠ 0",
        false,
        "the bridge's UDP socket, where sensor datagrams arrive (the fake driver sends there)",
    ),
    p(
        "driver",
        "",
        Val("\"127.0.0.1:47101\""),
        Any,
        "`IP:port`, port ≠ 0, ≠ `bind`, same family",
        false,
        "the driver's socket: the only source the bridge accepts, where its commands go (the fake driver binds it)",
    ),
    p(
        "command_timeout_us",
        "µs",
        Val("800.0"),
        PositiveAtMost(1e6),
        "< the sample period",
        false,
        "timer/triggered: how long after a sensor datagram the bridge waits for the controller's command before answering with the held (or safe) command; lockstep waits `realtime.lockstep_timeout_s`",
    ),
    p(
        "watchdog_periods",
        "periods",
        Val("3"),
        Ints(1, MAX_WATCHDOG_PERIODS),
        "",
        false,
        "the bridge's command watchdog: samples in a row without a fresh command from a Running controller before the safe command goes to the driver, latched and flagged (timer/triggered)",
    ),
    p(
        "safe_command_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within ±controller.u_max_v",
        false,
        "the bridge's safe command",
    ),
    p(
        "driver_timeout_ms",
        "ms",
        Val("100.0"),
        PositiveAtMost(MAX_DRIVER_TIMEOUT_MS),
        "",
        false,
        "a silence of the driver this long counts as one loss (`driver_losses`)",
    ),
    p(
        "driver_watchdog_periods",
        "periods",
        Val("3"),
        Ints(1, MAX_WATCHDOG_PERIODS),
        "",
        false,
        "the fake driver's own watchdog: periods without a command datagram before its safe command, latched (timer/triggered)",
    ),
    p(
        "driver_safe_command_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within ±controller.u_max_v",
        false,
        "the fake driver's safe command",
    ),
    p(
        "seq_window",
        "samples",
        Val("500"),
        Ints(1, MAX_SEQ_WINDOW),
        "",
        false,
        "a sensor datagram numbered more than this ahead of the last accepted `seq` is refused and counted (`seq_jump`), never adopted; a driver restart is taken only after `driver_timeout_ms` of silence",
    ),
    p(
        "mac_key_file",
        "",
        Opt("no MAC: the datagrams carry no tag"),
        Any,
        "a file of ≥ 64 hex digits, owned by the user running the process, no group/other read or write bits",
        false,
        "the shared key of the HMAC-SHA256 tag on every datagram, both directions (bridge and fake driver); a datagram without the right tag is dropped (`unauthenticated`); relative to the config file's folder",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[Section {
    id: "bridge",
    paths: &["bridge"],
    params: PARAMS,
    default: || to_value(&BridgeConfig::default()),
}];

impl BridgeConfig {
    /// Record every violated rule in `v` (keys relative to `[bridge]`), given the
    /// controller's command limit and the sample period.
    pub fn validate(&self, u_max_v: f64, sample_period_s: f64, v: &mut Scoped<'_>) {
        check_section(v, PARAMS, self);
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
        if self.command_timeout_us.is_finite() && self.command_timeout_us > 0.0 {
            v.check(
                "command_timeout_us",
                self.command_timeout_us < period_us,
                format!(
                    "must be in (0, the sample period {period_us} µs) (got {})",
                    self.command_timeout_us
                ),
            );
        }
        for (key, x) in [
            ("safe_command_v", self.safe_command_v),
            ("driver_safe_command_v", self.driver_safe_command_v),
        ] {
            if x.is_finite() {
                v.check(
                    key,
                    x.abs() <= u_max_v,
                    format!("must lie within ±controller.u_max_v = {u_max_v} (got {x})"),
                );
            }
        }
        validate_rt(&self.rt, &mut v.scope("rt"));
        validate_rt(&self.driver_rt, &mut v.scope("driver_rt"));
    }
}
