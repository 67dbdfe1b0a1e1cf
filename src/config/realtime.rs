//! `[realtime]`: who keeps time ([`Mode`]) and how the processes' threads run.

use serde::{Deserialize, Serialize};

use crate::rt::{OverrunPolicy, RtConfig};

/// Who keeps time (DESIGN §2).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// The controller wakes on its own absolute clock, a phase after each sample instant; the
    /// plant runs its own 1 kHz clock.
    #[default]
    Timer,
    /// The controller wakes on the sensor frame's event.
    Triggered,
    /// The plant publishes sample k and waits for command k; no wall clock.
    Lockstep,
}

/// `[realtime]`: how the two processes run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// `timer` (default), `triggered` or `lockstep`.
    pub mode: Mode,
    /// Timer mode: the controller wakes this long after each sample instant \[µs\]. Default 200
    /// (the plant's own wake-up is tens of µs late at p99 on this VM, hundreds at p99.9).
    pub phase_us: f64,
    /// Timer mode: wake this long before each deadline to run the pipeline once on a copy of
    /// its state (discarded), loan the command's sample and refresh the publishers, so code
    /// and data are in cache when the real cycle starts; what is left of the lead is spun to
    /// the deadline (bounded by the lead: one sleep per period, as cyclictest). 0 disables it
    /// (and the spin) \[µs\]. Default 50.
    pub prewarm_us: f64,
    /// A command later than sample time + this budget is a deadline miss \[µs\]. Default 500.
    pub deadline_budget_us: f64,
    /// What the controller's clock does after an overrun. Default `skip_to_next`.
    pub overrun: OverrunPolicy,
    /// The plant's command watchdog: periods without a fresh command before the safe command
    /// is latched (timer and triggered modes). Default 3.
    pub watchdog_periods: u32,
    /// The plant's safe command \[V\]. Default 0.
    pub plant_safe_command_v: f64,
    /// Lockstep: how long either side waits for the other before giving up \[s\]. Default 10.
    pub lockstep_timeout_s: f64,
    /// The controller's real-time thread (default CPU 1, SCHED_FIFO 80, memory locked).
    pub controller: RtConfig,
    /// The plant's thread (default CPU 0, SCHED_FIFO 70, memory locked). It sleeps between
    /// polls for the command, so FIFO is safe there.
    pub plant: RtConfig,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Timer,
            phase_us: 200.0,
            prewarm_us: 50.0,
            deadline_budget_us: 500.0,
            overrun: OverrunPolicy::default(),
            watchdog_periods: 3,
            plant_safe_command_v: 0.0,
            lockstep_timeout_s: 10.0,
            controller: RtConfig::default(),
            plant: RtConfig {
                cpu: Some(0),
                fifo_priority: Some(70),
                ..RtConfig::default()
            },
        }
    }
}

impl Mode {
    /// The thread setup a process uses in this mode: `cfg`, except that lockstep stays
    /// SCHED_OTHER — it polls for its peer, and this kernel throttles spinning SCHED_FIFO
    /// threads (`sched_rt_runtime_us`, notes/platform.md).
    pub fn rt_config(self, cfg: &RtConfig) -> RtConfig {
        let mut c = cfg.clone();
        if self == Mode::Lockstep {
            c.fifo_priority = None;
        }
        c
    }
}
