//! `[realtime]`: who keeps time ([`Mode`]) and how the processes' threads run.

use serde::{Deserialize, Serialize};

use super::Scoped;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use crate::rt::{OverrunPolicy, RtConfig};

/// Largest lockstep timeout, in s: an hour.
pub const MAX_LOCKSTEP_TIMEOUT_S: f64 = 3600.0;
/// Largest deadline budget, in µs: a second.
pub const MAX_DEADLINE_BUDGET_US: f64 = 1e6;
/// Largest stack a thread prefaults, in bytes: half the main thread's usual 8 MiB.
pub const MAX_PREFAULT_STACK_BYTES: u64 = 4 << 20;
/// Largest heap a thread prefaults, in bytes: 1 GiB.
pub const MAX_PREFAULT_HEAP_BYTES: u64 = 1 << 30;
/// Largest CPU number a thread may be pinned to (what a `cpu_set_t` can name; whether the CPU
/// exists is known only at start).
pub const MAX_CPU: u64 = 1023;
/// Largest watchdog, in periods.
pub const MAX_WATCHDOG_PERIODS: u64 = 1_000_000;

/// `[realtime]`'s keys (its tables `controller` and `plant` are [`RT_PARAMS`]).
pub const PARAMS: &[Param] = &[
    p(
        "mode",
        "",
        Val("\"timer\""),
        Any,
        "`timer`, `triggered`, `lockstep`",
        false,
        "who keeps time: the controller's own clock, the sensor frame's event, or the plant stepping sample by sample",
    ),
    p(
        "phase_us",
        "µs",
        Val("200.0"),
        Within(0.0, 1e6),
        "< the sample period",
        false,
        "timer mode: the controller wakes this long after each sample instant",
    ),
    p(
        "prewarm_us",
        "µs",
        Val("50.0"),
        Within(0.0, 1e6),
        "< the sample period",
        false,
        "timer mode: wake this long before each deadline to run the pipeline once on a throw-away copy and spin the rest of the lead to the deadline; 0 disables both",
    ),
    p(
        "spin_us",
        "µs",
        Val("250.0"),
        Within(0.0, 1e6),
        "≤ half the sample period (checked in triggered mode)",
        false,
        "triggered mode: the longest spin per period on the sensor subscriber, from `spin_lead_us` before the learnt arrival instant, before falling back to the `sensor_ready` event; 0 = the event alone (docs/realtime.md, \"Learning that a frame arrived\")",
    ),
    p(
        "spin_lead_us",
        "µs",
        Val("100.0"),
        Within(0.0, 1e6),
        "≤ `spin_us`",
        false,
        "triggered mode: sleep to this long before the learnt arrival instant, then spin",
    ),
    p(
        "deadline_budget_us",
        "µs",
        Val("500.0"),
        PositiveAtMost(MAX_DEADLINE_BUDGET_US),
        "≤ the sample period; > phase_us in timer mode",
        false,
        "a command later than sample time + budget counts as a deadline miss",
    ),
    p(
        "overrun",
        "",
        Val("\"skip_to_next\""),
        Any,
        "`skip_to_next`, `catch_up`",
        false,
        "after an overrun: re-anchor to the next period and count the skipped ones, or return at once for each missed deadline (not recommended)",
    ),
    p(
        "watchdog_periods",
        "periods",
        Val("3"),
        Ints(1, MAX_WATCHDOG_PERIODS),
        "",
        false,
        "the plant's command watchdog: periods without a fresh command from a Running controller before the safe command is latched (timer/triggered)",
    ),
    p(
        "plant_safe_command_v",
        "V",
        Val("0.0"),
        Within(-1e3, 1e3),
        "within ±controller.u_max_v",
        false,
        "the plant's safe command",
    ),
    p(
        "lockstep_timeout_s",
        "s",
        Val("10.0"),
        PositiveAtMost(MAX_LOCKSTEP_TIMEOUT_S),
        "",
        false,
        "lockstep: how long either side waits for the other; then the controller enters SafeHold(sensor_stale), writes its outputs and exits with status 4",
    ),
];

/// The keys of a thread's set-up (`[realtime.controller]`, `[realtime.plant]`, `[bridge.rt]`,
/// `[bridge.driver_rt]`); the defaults are [`RtConfig::default`]'s (the controller's).
pub const RT_PARAMS: &[Param] = &[
    p(
        "cpu",
        "",
        Val("1"),
        Ints(0, MAX_CPU),
        "or `\"none\"`; a CPU of the machine at start",
        false,
        "pin the thread (core_affinity)",
    ),
    p(
        "fifo_priority",
        "",
        Val("80"),
        Ints(1, 99),
        "or `\"none\"`",
        false,
        "SCHED_FIFO priority, read back after setting",
    ),
    p(
        "lock_memory",
        "",
        Val("true"),
        Any,
        "",
        false,
        "`mlockall(MCL_CURRENT | MCL_FUTURE)` after checking RLIMIT_MEMLOCK",
    ),
    p(
        "prefault_stack_bytes",
        "bytes",
        Val("262144"),
        Ints(0, MAX_PREFAULT_STACK_BYTES),
        "",
        false,
        "stack touched before the loop",
    ),
    p(
        "prefault_heap_bytes",
        "bytes",
        Val("8388608"),
        Ints(0, MAX_PREFAULT_HEAP_BYTES),
        "",
        false,
        "heap touched and kept before the loop",
    ),
    p(
        "hold_dma_latency",
        "",
        Val("true"),
        Any,
        "",
        false,
        "hold `/dev/cpu_dma_latency` at 0 while running, as cyclictest does",
    ),
    p(
        "strict",
        "",
        Val("false"),
        Any,
        "",
        false,
        "refuse to start when any set-up step fails (otherwise one warning per failure)",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "realtime",
        paths: &["realtime"],
        params: PARAMS,
        default: || to_value(&RealtimeConfig::default()),
    },
    Section {
        id: "rt",
        paths: &[
            "realtime.controller",
            "realtime.plant",
            "bridge.rt",
            "bridge.driver_rt",
        ],
        params: RT_PARAMS,
        default: || to_value(&RtConfig::default()),
    },
];

/// The declared ranges of a thread's set-up (keys relative to its table).
pub fn validate_rt(c: &RtConfig, v: &mut Scoped<'_>) {
    check_section(v, RT_PARAMS, c);
}

impl RealtimeConfig {
    /// Record every violated rule in `v` (keys relative to `[realtime]`), given the
    /// controller's command limit and the sample period the processes run at (`None` for a
    /// plant the real-time processes do not run, whose period the timing keys need not fit).
    pub fn validate(&self, sample_period_s: Option<f64>, u_max_v: f64, v: &mut Scoped<'_>) {
        check_section(v, PARAMS, self);
        let period_us = sample_period_s.map_or(f64::INFINITY, |t| t * 1e6);
        for (key, x) in [("phase_us", self.phase_us), ("prewarm_us", self.prewarm_us)] {
            if x.is_finite() && x >= 0.0 {
                v.check(
                    key,
                    x < period_us,
                    format!("must be < the sample period {period_us} µs (got {x})"),
                );
            }
        }
        // The spin matters only in triggered mode (a `--mode triggered` override is checked
        // again), so a faster timer-mode config need not shorten it.
        if self.mode == Mode::Triggered && self.spin_us.is_finite() && self.spin_us >= 0.0 {
            v.check(
                "spin_us",
                self.spin_us <= period_us / 2.0,
                format!(
                    "must be <= half the sample period, {} µs (got {}): a SCHED_FIFO thread that spins longer risks the kernel's real-time throttling",
                    period_us / 2.0,
                    self.spin_us
                ),
            );
            if self.spin_lead_us.is_finite() && self.spin_lead_us >= 0.0 {
                v.check(
                    "spin_lead_us",
                    self.spin_lead_us <= self.spin_us,
                    format!(
                        "must be <= spin_us = {} (got {})",
                        self.spin_us, self.spin_lead_us
                    ),
                );
            }
        }
        // A budget beyond the period counts no miss the plant did not already take (it holds
        // the last command after 90 % of the period); in timer mode no command is sent before
        // the phase, so a budget at or below it counts every command a miss.
        let b = self.deadline_budget_us;
        if b.is_finite() && b > 0.0 {
            v.check(
                "deadline_budget_us",
                b <= period_us,
                format!("must be <= the sample period {period_us} µs (got {b})"),
            );
            if self.mode == Mode::Timer && self.phase_us.is_finite() {
                v.check(
                    "deadline_budget_us",
                    b > self.phase_us,
                    format!(
                        "must be > phase_us = {} µs in timer mode: no command is sent before the phase (got {b})",
                        self.phase_us
                    ),
                );
            }
        }
        if self.plant_safe_command_v.is_finite() {
            v.check(
                "plant_safe_command_v",
                self.plant_safe_command_v.abs() <= u_max_v,
                format!(
                    "must lie within ±controller.u_max_v = {u_max_v} (got {})",
                    self.plant_safe_command_v
                ),
            );
        }
        validate_rt(&self.controller, &mut v.scope("controller"));
        validate_rt(&self.plant, &mut v.scope("plant"));
    }
}

/// Who keeps time (docs/design.md §2).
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
    /// Triggered mode: the longest spin per period on the sensor subscriber, starting
    /// `spin_lead_us` before the learnt arrival instant, before the `sensor_ready` event takes
    /// over; 0 = the event alone \[µs\]. Default 250. At most half the sample period.
    pub spin_us: f64,
    /// Triggered mode: sleep to this long before the learnt arrival instant, then spin
    /// \[µs\]. Default 100. At most `spin_us`.
    pub spin_lead_us: f64,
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
            spin_us: 250.0,
            spin_lead_us: 100.0,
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

impl RealtimeConfig {
    /// The triggered wake-up's settings in ns (whatever the mode: the controller uses them in
    /// triggered mode only).
    pub fn spin_settings(&self) -> crate::rt::wake::SpinSettings {
        let ns = |us: f64| (us.max(0.0) * 1e3).round() as u64;
        crate::rt::wake::SpinSettings {
            spin_ns: ns(self.spin_us),
            lead_ns: ns(self.spin_lead_us).min(ns(self.spin_us)),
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
