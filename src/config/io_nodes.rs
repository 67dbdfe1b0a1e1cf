//! The settings of the I/O-side processes — the simulated plant, the UDP bridge and the fake
//! driver — each built from a validated [`ClosedLoopConfig`] by its `from_config`, so each
//! process sees only what it uses (and a test can build one by hand).
//!
//! The values are the config's, already checked by its `validate`; nothing is re-validated
//! here. What is refused is a config that cannot run this process at all
//! ([`IoSettingsError`]).

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::realtime::Mode;
use crate::faults::{FaultKind, FaultSpec};
use crate::model::p1::P1RigParams;
use crate::rt::{OverrunPolicy, RtConfig};

/// Why a config cannot run an I/O-side process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IoSettingsError {
    /// Only the P1 rig is simulated by the plant and the fake driver.
    #[error("the simulated rig is P1's; this config's plant is P2's cylinder")]
    NotP1,
    /// The bridge and the fake driver need a `[bridge]` section.
    #[error("the config has no [bridge] section")]
    NoBridgeSection,
    /// A fault needs the wall clock, which lockstep does not have.
    #[error("fault `{0:?}` needs timer or triggered mode (lockstep has no clock)")]
    FaultNeedsClock(FaultKind),
    /// An `[[axis]]` table does not check (`load` refuses it first; this is a config changed
    /// after loading).
    #[error("axis {0}'s [[axis]] table does not check (`ehactl check-config` tells why)")]
    Axis(usize),
}

impl From<crate::config::closed_loop::AxisConfigError> for IoSettingsError {
    fn from(e: crate::config::closed_loop::AxisConfigError) -> Self {
        Self::Axis(e.axis)
    }
}

/// `ehactl plant`: the simulated P1 rig on iceoryx2.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantSettings {
    /// Who keeps time.
    pub mode: Mode,
    /// Each axis's rig (`run.axes` of them, `[[axis]]` tables merged) and its noise seed
    /// (`run.seed` + axis).
    pub rigs: Vec<(P1RigParams, u64)>,
    /// `run.sample_period_s` \[s\].
    pub sample_period_s: f64,
    /// `[[faults]]` (the sensor-side ones apply; overruns are the controller's).
    pub faults: Vec<FaultSpec>,
    /// `realtime.watchdog_periods`: periods without a fresh command before the safe command
    /// latches (timer and triggered modes).
    pub watchdog_periods: u32,
    /// `realtime.plant_safe_command_v` \[V\].
    pub safe_command_v: f64,
    /// Each axis's `controller.u_max_v`: a command outside ±this counts as bad \[V\].
    pub u_max_v: Vec<f64>,
    /// `realtime.lockstep_timeout_s` \[s\].
    pub lockstep_timeout_s: f64,
    /// `realtime.overrun`: the plant's clock after an overrun.
    pub overrun: OverrunPolicy,
    /// The thread set-up in this mode (`[realtime.plant]`, SCHED_OTHER in lockstep).
    pub rt: RtConfig,
}

impl PlantSettings {
    /// The plant's settings in `mode`.
    pub fn from_config(cfg: &ClosedLoopConfig, mode: Mode) -> Result<Self, IoSettingsError> {
        if !matches!(cfg.plant, PlantConfig::P1(_)) {
            return Err(IoSettingsError::NotP1);
        }
        if mode == Mode::Lockstep
            && let Some(f) = cfg
                .faults
                .iter()
                .find(|f| f.kind.needs_clock() && f.kind != FaultKind::Overrun)
        {
            return Err(IoSettingsError::FaultNeedsClock(f.kind));
        }
        let axes = cfg.axis_configs()?;
        let mut rigs = Vec::with_capacity(axes.len());
        for a in &axes {
            let PlantConfig::P1(rig) = &a.plant else {
                return Err(IoSettingsError::NotP1);
            };
            rigs.push((*rig, a.run.seed));
        }
        let r = &cfg.realtime;
        Ok(Self {
            mode,
            rigs,
            sample_period_s: cfg.run.sample_period_s,
            faults: cfg.faults.clone(),
            watchdog_periods: r.watchdog_periods,
            safe_command_v: r.plant_safe_command_v,
            u_max_v: axes.iter().map(|a| a.controller.u_max_v).collect(),
            lockstep_timeout_s: r.lockstep_timeout_s,
            overrun: r.overrun,
            rt: mode.rt_config(&r.plant),
        })
    }
}

/// `ehactl bridge`: iceoryx2 on one side, the driver's UDP on the other.
#[derive(Clone, Debug, PartialEq)]
pub struct BridgeSettings {
    /// Who keeps time (the driver does; the mode sets how long to wait for the controller).
    pub mode: Mode,
    /// `bridge.bind`: the bridge's UDP address.
    pub bind: SocketAddr,
    /// `bridge.driver`: the only accepted source, and where commands go.
    pub driver: SocketAddr,
    /// `bridge.command_timeout_us` (timer, triggered) \[µs\].
    pub command_timeout_us: f64,
    /// `bridge.watchdog_periods`.
    pub watchdog_periods: u32,
    /// `bridge.safe_command_v` \[V\].
    pub safe_command_v: f64,
    /// `bridge.driver_timeout_ms`: silence counted as one loss of the driver \[ms\].
    pub driver_timeout_ms: f64,
    /// `realtime.lockstep_timeout_s` \[s\].
    pub lockstep_timeout_s: f64,
    /// `bridge.seq_window` \[samples\].
    pub seq_window: u64,
    /// `bridge.mac_key_file`: the MAC's key, if enabled.
    pub mac_key_file: Option<PathBuf>,
    /// `run.sample_period_s` \[s\]: timer and triggered modes confirm an end of run by
    /// [`BridgeSettings::END_CONFIRM_PERIODS`] periods of the driver's silence.
    pub sample_period_s: f64,
    /// The thread set-up in this mode (`[bridge.rt]`, SCHED_OTHER in lockstep).
    pub rt: RtConfig,
}

impl BridgeSettings {
    /// The bridge's settings in `mode`.
    pub fn from_config(cfg: &ClosedLoopConfig, mode: Mode) -> Result<Self, IoSettingsError> {
        let b = cfg
            .bridge
            .as_ref()
            .ok_or(IoSettingsError::NoBridgeSection)?;
        Ok(Self {
            mode,
            bind: b.bind,
            driver: b.driver,
            command_timeout_us: b.command_timeout_us,
            watchdog_periods: b.watchdog_periods,
            safe_command_v: b.safe_command_v,
            driver_timeout_ms: b.driver_timeout_ms,
            lockstep_timeout_s: cfg.realtime.lockstep_timeout_s,
            seq_window: b.seq_window,
            mac_key_file: b.mac_key_file.clone(),
            sample_period_s: cfg.run.sample_period_s,
            rt: mode.rt_config(&b.rt),
        })
    }

    /// How long to wait for the controller's command after a sensor datagram \[ns\]: the
    /// lockstep timeout, or `command_timeout_us`.
    pub fn command_wait_ns(&self) -> u64 {
        if self.mode == Mode::Lockstep {
            (self.lockstep_timeout_s * 1e9) as u64
        } else {
            (self.command_timeout_us * 1e3) as u64
        }
    }

    /// `driver_timeout_ms` \[ns\].
    pub fn driver_timeout_ns(&self) -> u64 {
        (self.driver_timeout_ms * 1e6) as u64
    }

    /// Sample periods of the driver's silence that confirm a sensor datagram flagged end of
    /// run in timer and triggered modes (the driver's next sample would have come within one).
    pub const END_CONFIRM_PERIODS: f64 = 5.0;

    /// How long a datagram flagged end of run is held before it is taken as the driver's last
    /// (timer and triggered modes) \[ns\].
    pub fn end_confirm_ns(&self) -> u64 {
        (Self::END_CONFIRM_PERIODS * self.sample_period_s * 1e9) as u64
    }
}

/// `ehactl fake-driver`: the driver end of the UDP protocol around the simulated P1 rig.
#[derive(Clone, Debug, PartialEq)]
pub struct FakeDriverSettings {
    /// Who keeps time.
    pub mode: Mode,
    /// The rig.
    pub rig: P1RigParams,
    /// `run.sample_period_s` \[s\].
    pub sample_period_s: f64,
    /// `run.seed`.
    pub seed: u64,
    /// `bridge.driver`: the fake driver's own UDP address.
    pub bind: SocketAddr,
    /// `bridge.bind`: the bridge, its only accepted source.
    pub bridge: SocketAddr,
    /// `bridge.driver_watchdog_periods`.
    pub watchdog_periods: u32,
    /// `bridge.driver_safe_command_v` \[V\].
    pub safe_command_v: f64,
    /// `realtime.lockstep_timeout_s` \[s\].
    pub lockstep_timeout_s: f64,
    /// `realtime.overrun`: its clock after an overrun.
    pub overrun: OverrunPolicy,
    /// `bridge.mac_key_file`: the MAC's key, if enabled.
    pub mac_key_file: Option<PathBuf>,
    /// The thread set-up in this mode (`[bridge.driver_rt]`, SCHED_OTHER in lockstep).
    pub rt: RtConfig,
}

impl FakeDriverSettings {
    /// The fake driver's settings in `mode`.
    pub fn from_config(cfg: &ClosedLoopConfig, mode: Mode) -> Result<Self, IoSettingsError> {
        let PlantConfig::P1(rig) = &cfg.plant else {
            return Err(IoSettingsError::NotP1);
        };
        let b = cfg
            .bridge
            .as_ref()
            .ok_or(IoSettingsError::NoBridgeSection)?;
        Ok(Self {
            mode,
            rig: *rig,
            sample_period_s: cfg.run.sample_period_s,
            seed: cfg.run.seed,
            bind: b.driver,
            bridge: b.bind,
            watchdog_periods: b.driver_watchdog_periods,
            safe_command_v: b.driver_safe_command_v,
            lockstep_timeout_s: cfg.realtime.lockstep_timeout_s,
            overrun: cfg.realtime.overrun,
            mac_key_file: b.mac_key_file.clone(),
            rt: mode.rt_config(&b.driver_rt),
        })
    }
}
