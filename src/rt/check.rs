//! `ehactl check-rt`: is this machine fit to run the controller's real-time loop?
//!
//! A preflight for rig engineers. Each [`Check`] is one line, marked [`Verdict::Ok`],
//! [`Verdict::Warn`] (the loop runs, but its latency cannot be trusted as a rig's) or
//! [`Verdict::Bad`] (a step of [`super::setup_current_thread`] would fail, so the controller
//! refuses to run with `rt.strict = true`); the report is fit for strict mode when nothing is
//! bad, and `ehactl check-rt` then exits 0, else [`EXIT_UNFIT_FOR_STRICT`].
//!
//! What is looked at: the kernel's preemption model (`/sys/kernel/realtime`, `uname -v`), the
//! chosen CPU (online, allowed), its isolation (`isolcpus`, `nohz_full`, `rcu_nocbs`), the
//! interrupts that may land on it, its frequency governor, SMT, whether `SCHED_FIFO`,
//! `mlockall` and `/dev/cpu_dma_latency` are permitted (limits, capabilities — and each is
//! *tried*: a scratch thread goes `SCHED_FIFO` and exits, `mlockall(MCL_CURRENT)` is undone at
//! once, the latency request is released), real-time throttling, the clock source, and other
//! real-time threads that may run on the chosen CPU.
//!
//! The split: [`gather`] reads the machine into [`Facts`] (this module and `ipc` are the only
//! ones that touch the OS; its system calls are the safe wrappers of `rt`'s `sys`), and
//! [`judge`] turns facts into checks. Judging and parsing are pure functions, tested on sample
//! text.

use serde::Serialize;

use super::{RtConfig, RtConfigError};

// `gathering`: reading the machine and the trials; `judging`: the `judge_*` functions;
// `parsing`: the kernel's text formats. This file: the report types, the `Facts` and `run`.
mod gathering;
mod judging;
mod parsing;

pub use gathering::gather;
pub use judging::{
    judge, judge_clocksource, judge_cpu, judge_dma_latency, judge_fifo, judge_governor, judge_irqs,
    judge_isolation, judge_mlock, judge_preemption, judge_rt_threads, judge_smt, judge_throttling,
};
pub use parsing::{
    TaskStat, cmdline_param, current_preempt_mode, isolcpus_list, parse_cap_eff,
    parse_cpus_allowed, parse_hex_mask, parse_task_stat, preemption_model, status_field,
};

/// Exit status of `ehactl check-rt` when at least one check is [`Verdict::Bad`].
/// (0: fit for strict mode, possibly with warnings; 1: the check itself failed; 2: usage.)
pub const EXIT_UNFIT_FOR_STRICT: u8 = 3;

/// `CAP_SYS_NICE`: may raise scheduling priorities beyond `RLIMIT_RTPRIO`.
const CAP_SYS_NICE_BIT: u32 = 23;
/// `PF_KTHREAD` in `/proc/<pid>/stat` field 9: a kernel thread.
const PF_KTHREAD: u64 = 0x0020_0000;

/// How one check came out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// As a rig needs it.
    Ok,
    /// The loop runs, but latency is not what a rig should trust.
    Warn,
    /// A real-time setup step would fail: unfit for `rt.strict = true`.
    Bad,
}

impl Verdict {
    /// `ok`, `warn` or `bad`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Verdict::Ok => "ok",
            Verdict::Warn => "warn",
            Verdict::Bad => "bad",
        }
    }
}

/// One line of the report.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Check {
    /// Stable key (`kernel_preemption`, `cpu`, `isolation`, …).
    pub name: &'static str,
    /// The judgement.
    pub verdict: Verdict,
    /// What was found.
    pub value: String,
    /// Why it is judged so, and what to change.
    pub reason: String,
}

fn check(name: &'static str, verdict: Verdict, value: String, reason: String) -> Check {
    Check {
        name,
        verdict,
        value,
        reason,
    }
}

/// Checks per verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// [`Verdict::Ok`] lines.
    pub ok: usize,
    /// [`Verdict::Warn`] lines.
    pub warn: usize,
    /// [`Verdict::Bad`] lines.
    pub bad: usize,
}

/// The whole preflight.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CheckReport {
    /// The CPU the controller would be pinned to.
    pub cpu: usize,
    /// The `SCHED_FIFO` priority it would run at.
    pub priority: u8,
    /// True when no check is [`Verdict::Bad`].
    pub fit_for_strict: bool,
    /// Checks per verdict.
    pub counts: Counts,
    /// Every check, in a fixed order.
    pub checks: Vec<Check>,
}

impl CheckReport {
    /// A report of `checks` for `cpu` at `priority`.
    pub fn new(cpu: usize, priority: u8, checks: Vec<Check>) -> Self {
        let mut counts = Counts::default();
        for c in &checks {
            match c.verdict {
                Verdict::Ok => counts.ok += 1,
                Verdict::Warn => counts.warn += 1,
                Verdict::Bad => counts.bad += 1,
            }
        }
        Self {
            cpu,
            priority,
            fit_for_strict: counts.bad == 0,
            counts,
            checks,
        }
    }

    /// The process exit status: 0 when fit for strict mode, else [`EXIT_UNFIT_FOR_STRICT`].
    pub fn exit_code(&self) -> u8 {
        if self.fit_for_strict {
            0
        } else {
            EXIT_UNFIT_FOR_STRICT
        }
    }

    /// The report as text, one line per check and a verdict line.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "ehactl check-rt: can CPU {} run the controller at SCHED_FIFO {}?\n",
            self.cpu, self.priority
        );
        for c in &self.checks {
            s.push_str(&format!(
                "  {:<4}  {:<17} {}\n        {:<17} {}\n",
                c.verdict.as_str(),
                c.name,
                c.value,
                "",
                c.reason
            ));
        }
        let Counts { ok, warn, bad } = self.counts;
        s.push_str(&if self.fit_for_strict {
            format!("verdict: fit for strict mode ({ok} ok, {warn} warn)\n")
        } else {
            format!(
                "verdict: UNFIT for strict mode ({bad} bad, {warn} warn, {ok} ok); exit status {EXIT_UNFIT_FOR_STRICT}\n"
            )
        });
        s
    }
}

/// Why the preflight could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CheckRtError {
    /// The CPU or priority asked for is not one the controller could be configured with.
    #[error(transparent)]
    Options(#[from] RtConfigError),
}

// ------------------------------------------------------------------------------------------
// Facts
// ------------------------------------------------------------------------------------------

/// A resource limit, soft and hard; `None` is `RLIM_INFINITY`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limit {
    /// The limit in force.
    pub soft: Option<u64>,
    /// The ceiling an unprivileged process may raise it to.
    pub hard: Option<u64>,
}

/// A thread with a real-time policy, from `/proc/<pid>/task/<tid>/`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RtThread {
    /// Process id.
    pub pid: u32,
    /// Thread id.
    pub tid: u32,
    /// `comm`.
    pub comm: String,
    /// `SCHED_FIFO` (1), `SCHED_RR` (2) or `SCHED_DEADLINE` (6).
    pub policy: u32,
    /// Static real-time priority.
    pub rt_priority: u32,
    /// A kernel thread (`PF_KTHREAD`).
    pub kernel: bool,
    /// CPUs it may run on (`Cpus_allowed_list`); `None` if unreadable.
    pub allowed: Option<Vec<usize>>,
}

/// One interrupt's affinity, from `/proc/irq/<n>/`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Irq {
    /// The IRQ number.
    pub irq: u32,
    /// CPUs it is delivered to (`effective_affinity_list`, else `smp_affinity_list`).
    pub cpus: Vec<usize>,
}

/// Everything [`judge`] looks at, as read from the machine (raw text where the kernel gives
/// text). `None` means the file or value could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Facts {
    /// `/sys/kernel/realtime` (`1` on PREEMPT_RT kernels; absent elsewhere).
    pub realtime: Option<String>,
    /// `/proc/sys/kernel/version`, i.e. `uname -v`.
    pub kernel_version: Option<String>,
    /// `/proc/sys/kernel/osrelease`, i.e. `uname -r`.
    pub kernel_release: Option<String>,
    /// `/sys/kernel/debug/sched/preempt` (PREEMPT_DYNAMIC's current mode; needs debugfs).
    pub preempt_dynamic: Option<String>,
    /// `/proc/cmdline`.
    pub cmdline: Option<String>,
    /// `/sys/devices/system/cpu/online`.
    pub online: Option<String>,
    /// The CPUs this process may run on (`sched_getaffinity`).
    pub allowed: Option<Vec<usize>>,
    /// `/sys/devices/system/cpu/isolated`.
    pub isolated: Option<String>,
    /// `/sys/devices/system/cpu/nohz_full`.
    pub nohz_full: Option<String>,
    /// The chosen CPU's interrupts.
    pub irqs: Vec<Irq>,
    /// `/proc/irq/default_smp_affinity` (a hex mask).
    pub default_irq_affinity: Option<String>,
    /// `/sys/devices/system/cpu/cpu<N>/cpufreq/scaling_governor`.
    pub governor: Option<String>,
    /// `/sys/devices/system/cpu/smt/active`.
    pub smt_active: Option<String>,
    /// `/sys/devices/system/cpu/cpu<N>/topology/thread_siblings_list`.
    pub thread_siblings: Option<String>,
    /// `RLIMIT_RTPRIO`.
    pub rlimit_rtprio: Option<Limit>,
    /// `RLIMIT_MEMLOCK` \[bytes\].
    pub rlimit_memlock: Option<Limit>,
    /// `CapEff` of `/proc/self/status`.
    pub cap_eff: Option<u64>,
    /// Effective user id.
    pub euid: u32,
    /// Trying `SCHED_FIFO` at the priority on a scratch thread.
    pub fifo_trial: Result<String, String>,
    /// Trying `mlockall(MCL_CURRENT)` (undone at once).
    pub mlock_trial: Result<String, String>,
    /// Trying to hold `/dev/cpu_dma_latency` at 0 (released at once).
    pub dma_trial: Result<String, String>,
    /// `/proc/sys/kernel/sched_rt_runtime_us`.
    pub rt_runtime_us: Option<String>,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub rt_period_us: Option<String>,
    /// `.../clocksource0/current_clocksource`.
    pub clocksource: Option<String>,
    /// `.../clocksource0/available_clocksource`.
    pub available_clocksources: Option<String>,
    /// Threads of other processes with a real-time policy.
    pub rt_threads: Vec<RtThread>,
}

/// The preflight for the controller on `cpu` at `SCHED_FIFO` `priority`.
pub fn run(cpu: usize, priority: u8) -> Result<CheckReport, CheckRtError> {
    RtConfig {
        cpu: Some(cpu),
        fifo_priority: Some(priority),
        ..RtConfig::default()
    }
    .validate()?;
    let facts = gather(cpu, priority);
    Ok(CheckReport::new(
        cpu,
        priority,
        judge(&facts, cpu, priority),
    ))
}

#[cfg(test)]
mod tests;
