//! The controller process's settings: what `ehactl controller` takes from a closed-loop file,
//! checked and converted once, before anything runs.
//!
//! [`ControllerSettings::from_config`] builds them from a [`ClosedLoopConfig`]: the maths
//! and safety settings the controller's core needs ([`CoreSettings`]), the loop's timing
//! ([`LoopTiming`]: period, phase, pre-warm lead, budget, overrun policy, lockstep timeout,
//! all in integer nanoseconds), the real-time thread set-up and the injected overruns. It
//! allocates (the reference's parts) and is never called on the real-time path.

use std::path::Path;

use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::control::reference::{Reference, ReferenceError};
use crate::control::smc::SmcParams;
use crate::faults::{FaultKind, OverrunFaults};
use crate::observer::ObserverParams;
use crate::pipeline::MappingParams;
use crate::rt::{OverrunPolicy, RtConfig};
use crate::safety::{AxisLimits, SafetyConfig, SupervisorConfig};
use crate::wire::MAX_AXES;

/// Why a closed-loop config cannot drive the controller.
#[derive(Debug, thiserror::Error)]
pub enum ControllerSettingsError {
    /// The P1 rig (with an observer) is the only plant the loop drives.
    #[error("the controller needs the P1 rig with an [observer] section")]
    NoObserver,
    /// The reference could not be built.
    #[error("reference: {0}")]
    Reference(#[from] ReferenceError),
    /// A fault needs the wall clock, which lockstep does not have.
    #[error("fault `{0:?}` needs timer or triggered mode (lockstep has no clock)")]
    FaultNeedsClock(FaultKind),
    /// A `[[schedule]]` entry does not check (`load` refuses it first; this is a config
    /// changed after loading).
    #[error("{0}")]
    Schedule(String),
    /// An `[[axis]]` table does not check (`load` refuses it first).
    #[error(transparent)]
    Axis(#[from] crate::config::closed_loop::AxisConfigError),
}

/// What the controller's core needs: the pipelines' parameters, the reference, the input
/// validation and the state machine's thresholds. No clock, no OS.
#[derive(Clone, Debug)]
pub struct CoreSettings {
    /// Sample period `T_s` \[s\]; the reference is evaluated at `seq·T_s`.
    pub sample_period_s: f64,
    /// Axes in the loop (`run.axes`): a sensor frame with another `axis_count` is refused.
    pub axes: usize,
    /// Each axis's observer (slots at and above `axes` copy axis 0's, unused).
    pub observer: [ObserverParams; MAX_AXES],
    /// Each axis's sliding-mode controller (and its safe command).
    pub smc: [SmcParams; MAX_AXES],
    /// How each axis's estimates feed its controller.
    pub mapping: [MappingParams; MAX_AXES],
    /// The reference programme.
    pub reference: Reference,
    /// After a re-arm, the offset to the measured position fades out over this long \[s\]: a
    /// whole number of sample periods (`safety.rearm_blend_s` rounded to samples by
    /// [`crate::math::samples`], times the period), so the blend ends exactly at a sample.
    pub rearm_blend_s: f64,
    /// The input validation (`[safety]`).
    pub safety: SafetyConfig,
    /// The state machine's thresholds, in cycles.
    pub supervisor: SupervisorConfig,
    /// Per-axis limits on the measurement and the command.
    pub limits: [AxisLimits; MAX_AXES],
    /// A status frame every this many cycles (≥ 1) \[cycles\].
    pub status_every_cycles: u64,
    /// The recorder is lost after this long without an acknowledgement while journal frames
    /// are outstanding (`record.lost_after_s`) \[ns\].
    pub recorder_lost_after_ns: u64,
    /// The config's `[[schedule]]`, prepared, in order of `at_seq`.
    pub schedule: Vec<super::live::ParamChange>,
}

/// The loop's timing, in nanoseconds of `CLOCK_MONOTONIC`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopTiming {
    /// Who keeps time.
    pub mode: Mode,
    /// Sample period \[ns\].
    pub period_ns: u64,
    /// Timer mode: wake this long after each sample instant \[ns\].
    pub phase_ns: u64,
    /// Timer mode: the pre-warm lead before each deadline (0 = none) \[ns\].
    pub prewarm_ns: u64,
    /// A command later than sample time + this is a deadline miss \[ns\].
    pub budget_ns: u64,
    /// What the clock does after an overrun.
    pub overrun: OverrunPolicy,
    /// Lockstep: no sensor frame for this long ends the run in SafeHold \[ns\].
    pub lockstep_timeout_ns: u64,
    /// Lockstep: the longest wait for a recorder a whole queue behind (`record.wait_s`) \[ns\].
    pub record_wait_ns: u64,
}

impl LoopTiming {
    /// The status period of an idle loop: `status_every_cycles` periods \[ns\].
    pub fn status_period_ns(&self, status_every_cycles: u64) -> u64 {
        self.period_ns.saturating_mul(status_every_cycles.max(1))
    }
}

/// Everything `ehactl controller` takes from its config file.
#[derive(Clone, Debug)]
pub struct ControllerSettings {
    /// The core's settings.
    pub core: CoreSettings,
    /// The loop's timing.
    pub timing: LoopTiming,
    /// The real-time thread (`[realtime.controller]`), before the mode's adjustment.
    pub rt: RtConfig,
    /// Injected overruns (`[[faults]]` of kind `overrun`).
    pub overruns: OverrunFaults,
}

impl ControllerSettings {
    /// The settings of a controller running `cfg` in `mode`; `base_dir` resolves the
    /// reference's file paths. Refuses a config without an observer and, in lockstep, an
    /// injected overrun (lockstep has no clock).
    pub fn from_config(
        cfg: &ClosedLoopConfig,
        base_dir: &Path,
        mode: Mode,
    ) -> Result<Self, ControllerSettingsError> {
        let axes = cfg.axis_configs()?;
        let base = cfg
            .observer_params()
            .ok_or(ControllerSettingsError::NoObserver)?;
        let (mut observer, mut smc, mut mapping) = (
            [base; MAX_AXES],
            [cfg.controller; MAX_AXES],
            [cfg.mapping; MAX_AXES],
        );
        for (i, a) in axes.iter().enumerate() {
            observer[i] = a
                .observer_params()
                .ok_or(ControllerSettingsError::NoObserver)?;
            smc[i] = a.controller;
            mapping[i] = a.mapping;
        }
        if mode == Mode::Lockstep
            && let Some(f) = cfg.faults.iter().find(|f| f.kind == FaultKind::Overrun)
        {
            return Err(ControllerSettingsError::FaultNeedsClock(f.kind));
        }
        let rc = &cfg.realtime;
        let sc = &cfg.safety;
        let dt = cfg.run.sample_period_s;
        Ok(Self {
            core: CoreSettings {
                sample_period_s: dt,
                axes: axes.len(),
                observer,
                smc,
                mapping,
                reference: cfg.reference.build(base_dir)?,
                rearm_blend_s: crate::math::samples(sc.rearm_blend_s, dt) as f64 * dt,
                safety: cfg.safety,
                supervisor: SupervisorConfig {
                    stale_after_cycles: sc.stale_after_cycles,
                    overrun_trip_after: sc.overrun_trip_after,
                    auto_rearm_after_cycles: crate::math::samples(sc.auto_rearm_after_s, dt),
                },
                limits: sc.limits,
                status_every_cycles: u64::from(sc.status_every_cycles.max(1)),
                // Lockstep has no clock to miss: a recorder is called lost only when a wait
                // for it runs out (`record.wait_s`), never for being slow.
                recorder_lost_after_ns: match mode {
                    Mode::Lockstep => u64::MAX,
                    _ => (cfg.record.lost_after_s * 1e9) as u64,
                },
                schedule: super::live::prepared_schedule(cfg, base_dir)
                    .map_err(ControllerSettingsError::Schedule)?,
            },
            timing: LoopTiming {
                mode,
                period_ns: (dt * 1e9).round() as u64,
                phase_ns: (rc.phase_us * 1e3) as u64,
                prewarm_ns: (rc.prewarm_us * 1e3) as u64,
                budget_ns: (rc.deadline_budget_us * 1e3) as u64,
                overrun: rc.overrun,
                lockstep_timeout_ns: (rc.lockstep_timeout_s * 1e9) as u64,
                record_wait_ns: (cfg.record.wait_s * 1e9) as u64,
            },
            rt: rc.controller.clone(),
            overruns: OverrunFaults::new(&cfg.faults, dt),
        })
    }
}
