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

use super::procfs::{fmt_bytes, fmt_cpu_list, parse_cpu_list, status_kib};
use super::setup::{CAP_IPC_LOCK_BIT, set_fifo};
use super::{DMA_LATENCY_PATH, DmaLatencyGuard, RtConfig, RtConfigError, sys};

/// Exit status of `ehactl check-rt` when at least one check is [`Verdict::Bad`].
/// (0: fit for strict mode, possibly with warnings; 1: the check itself failed; 2: usage.)
pub const EXIT_UNFIT_FOR_STRICT: u8 = 3;

/// `CAP_SYS_NICE`: may raise scheduling priorities beyond `RLIMIT_RTPRIO`.
const CAP_SYS_NICE_BIT: u32 = 23;
/// `PF_KTHREAD` in `/proc/<pid>/stat` field 9: a kernel thread.
const PF_KTHREAD: u64 = 0x0020_0000;
/// A finite `RLIMIT_MEMLOCK` below this is too small for the controller (its address space
/// plus a 128 MiB margin and the prefault must fit under it, see `lock_all_memory`).
const MEMLOCK_WORKABLE_BYTES: u64 = 1024 * 1024 * 1024;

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
    /// `RLIMIT_MEMLOCK` [bytes].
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

// ------------------------------------------------------------------------------------------
// Parsing (pure)
// ------------------------------------------------------------------------------------------

/// The fields of `/proc/<pid>/task/<tid>/stat` the preflight needs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskStat {
    /// `comm` (field 2, without the parentheses).
    pub comm: String,
    /// `flags` (field 9).
    pub flags: u64,
    /// `rt_priority` (field 40).
    pub rt_priority: u32,
    /// `policy` (field 41).
    pub policy: u32,
}

/// Parses a `stat` line. `comm` may contain spaces and parentheses, so the fields are
/// counted from the *last* `)`.
pub fn parse_task_stat(text: &str) -> Option<TaskStat> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text.get(open + 1..close)?.to_owned();
    // After ")": field 3 (state) is index 0, so field n is index n − 3.
    let rest: Vec<&str> = text.get(close + 1..)?.split_whitespace().collect();
    Some(TaskStat {
        comm,
        flags: rest.get(9 - 3)?.parse().ok()?,
        rt_priority: rest.get(40 - 3)?.parse().ok()?,
        policy: rest.get(41 - 3)?.parse().ok()?,
    })
}

/// The value of a `Key:` line of a `/proc/.../status` file, trimmed.
pub fn status_field<'a>(status: &'a str, key: &str) -> Option<&'a str> {
    status
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(':'))
        .map(str::trim)
}

/// `Cpus_allowed_list` of a status file.
pub fn parse_cpus_allowed(status: &str) -> Option<Vec<usize>> {
    parse_cpu_list(status_field(status, "Cpus_allowed_list")?)
}

/// `CapEff` of a status file.
pub fn parse_cap_eff(status: &str) -> Option<u64> {
    u64::from_str_radix(status_field(status, "CapEff")?, 16).ok()
}

/// The value of `key=value` on a kernel command line (the last one wins, as in the kernel);
/// `Some("")` for a bare `key`.
pub fn cmdline_param<'a>(cmdline: &'a str, key: &str) -> Option<&'a str> {
    // Everything after a lone `--` goes to init, not the kernel.
    let kernel = cmdline.split(" -- ").next().unwrap_or(cmdline);
    kernel
        .split_whitespace()
        .filter_map(|w| match w.split_once('=') {
            Some((k, v)) if k == key => Some(v),
            None if w == key => Some(""),
            _ => None,
        })
        .next_back()
}

/// CPUs of an `isolcpus=` value: flags such as `domain,managed_irq,` before the list are
/// skipped (`isolcpus=managed_irq,domain,2-3`).
pub fn isolcpus_list(value: &str) -> Option<Vec<usize>> {
    let list: Vec<&str> = value
        .split(',')
        .filter(|p| p.starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    parse_cpu_list(&list.join(","))
}

/// A hex CPU mask such as `/proc/irq/default_smp_affinity` (`"3"`, `"ff,ffffffff"`).
pub fn parse_hex_mask(text: &str) -> Option<Vec<usize>> {
    let digits: String = text.trim().chars().filter(|c| *c != ',').collect();
    if digits.is_empty() {
        return None;
    }
    let mut cpus = Vec::new();
    for (i, c) in digits.chars().rev().enumerate() {
        let nibble = c.to_digit(16)?;
        for bit in 0..4 {
            if nibble & (1 << bit) != 0 {
                cpus.push(4 * i + bit);
            }
        }
    }
    Some(cpus)
}

/// The current mode of `/sys/kernel/debug/sched/preempt` (`"none voluntary (full) lazy"` →
/// `"full"`).
pub fn current_preempt_mode(text: &str) -> Option<&str> {
    text.split_whitespace()
        .find_map(|w| w.strip_prefix('(')?.strip_suffix(')'))
}

/// The preemption model a `uname -v` string names.
pub fn preemption_model(version: &str) -> &'static str {
    let has = |t: &str| version.split_whitespace().any(|w| w == t);
    if has("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if has("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if has("PREEMPT_LAZY") {
        "PREEMPT_LAZY"
    } else if has("PREEMPT") {
        "PREEMPT"
    } else {
        "none or voluntary"
    }
}

fn policy_name(policy: u32) -> &'static str {
    match policy {
        1 => "FIFO",
        2 => "RR",
        6 => "DEADLINE",
        _ => "other",
    }
}

fn cpus_of(text: &Option<String>) -> Vec<usize> {
    text.as_deref().and_then(parse_cpu_list).unwrap_or_default()
}

fn fmt_limit(v: Option<u64>, bytes: bool) -> String {
    match v {
        None => "unlimited".to_owned(),
        Some(n) if bytes => fmt_bytes(n),
        Some(n) => n.to_string(),
    }
}

// ------------------------------------------------------------------------------------------
// Judging (pure)
// ------------------------------------------------------------------------------------------

/// Every check, in report order.
pub fn judge(f: &Facts, cpu: usize, priority: u8) -> Vec<Check> {
    let cmdline = f.cmdline.as_deref().unwrap_or("");
    vec![
        judge_preemption(
            f.realtime.as_deref(),
            f.kernel_version.as_deref(),
            f.kernel_release.as_deref(),
            f.preempt_dynamic.as_deref(),
        ),
        judge_cpu(cpu, f.online.as_deref(), f.allowed.as_deref()),
        judge_isolation(cpu, f.isolated.as_deref(), f.nohz_full.as_deref(), cmdline),
        judge_irqs(cpu, &f.irqs, f.default_irq_affinity.as_deref()),
        judge_governor(cpu, f.governor.as_deref()),
        judge_smt(
            cpu,
            f.smt_active.as_deref(),
            f.thread_siblings.as_deref(),
            &cpus_of(&f.isolated),
        ),
        judge_fifo(priority, f.rlimit_rtprio, f.cap_eff, f.euid, &f.fifo_trial),
        judge_mlock(f.rlimit_memlock, f.cap_eff, &f.mlock_trial),
        judge_dma_latency(&f.dma_trial),
        judge_throttling(f.rt_runtime_us.as_deref(), f.rt_period_us.as_deref()),
        judge_clocksource(
            f.clocksource.as_deref(),
            f.available_clocksources.as_deref(),
        ),
        judge_rt_threads(cpu, priority, &f.rt_threads),
    ]
}

/// PREEMPT_RT or not.
pub fn judge_preemption(
    realtime: Option<&str>,
    version: Option<&str>,
    release: Option<&str>,
    dynamic: Option<&str>,
) -> Check {
    let version = version.unwrap_or("").trim();
    let model = preemption_model(version);
    let rt = realtime.map(str::trim) == Some("1") || model == "PREEMPT_RT";
    let mut value = if rt {
        "PREEMPT_RT".to_owned()
    } else {
        match dynamic.and_then(current_preempt_mode) {
            Some(mode) => format!("{model} (current mode: {mode})"),
            None => model.to_owned(),
        }
    };
    value.push_str(&format!(
        "; kernel {} {version}",
        release.unwrap_or("?").trim()
    ));
    if rt {
        check(
            "kernel_preemption",
            Verdict::Ok,
            value,
            "a PREEMPT_RT kernel: interrupt handlers and most kernel code are preemptible, so \
             a SCHED_FIFO thread wakes within tens of µs"
                .to_owned(),
        )
    } else {
        check(
            "kernel_preemption",
            Verdict::Warn,
            value,
            "not PREEMPT_RT (/sys/kernel/realtime absent or 0): wake-up latency has \
             millisecond tails under load; install a PREEMPT_RT kernel for a rig (Debian: \
             linux-image-rt-amd64)"
                .to_owned(),
        )
    }
}

/// The chosen CPU exists and this process may run on it.
pub fn judge_cpu(cpu: usize, online: Option<&str>, allowed: Option<&[usize]>) -> Check {
    let online = online.and_then(parse_cpu_list);
    let value = format!(
        "CPU {cpu}; online {}; this process may run on {}",
        online.as_deref().map_or("?".to_owned(), fmt_cpu_list),
        allowed.map_or("?".to_owned(), fmt_cpu_list)
    );
    if online.as_ref().is_some_and(|o| !o.contains(&cpu)) {
        return check(
            "cpu",
            Verdict::Bad,
            value,
            format!("CPU {cpu} is not online: pinning fails; choose another with --cpu / rt.cpu"),
        );
    }
    if allowed.is_some_and(|a| !a.contains(&cpu)) {
        return check(
            "cpu",
            Verdict::Bad,
            value,
            format!(
                "CPU {cpu} is outside this process's affinity mask (taskset, a cgroup cpuset or \
                 the unit's CPUAffinity=): pinning fails"
            ),
        );
    }
    check(
        "cpu",
        Verdict::Ok,
        value,
        "online and allowed: the controller can pin its thread here".to_owned(),
    )
}

/// `isolcpus` / `nohz_full` / `rcu_nocbs` cover the CPU.
pub fn judge_isolation(
    cpu: usize,
    isolated: Option<&str>,
    nohz_full: Option<&str>,
    cmdline: &str,
) -> Check {
    // The sysfs file, else what the command line asked for.
    let isolated = isolated
        .and_then(parse_cpu_list)
        .or_else(|| cmdline_param(cmdline, "isolcpus").and_then(isolcpus_list))
        .unwrap_or_default();
    let nohz = nohz_full
        .map(str::trim)
        .filter(|s| *s != "(null)")
        .and_then(parse_cpu_list)
        .unwrap_or_default();
    let rcu = cmdline_param(cmdline, "rcu_nocbs")
        .and_then(parse_cpu_list)
        .unwrap_or_default();
    let value = format!(
        "isolated {}; nohz_full {}; rcu_nocbs {}",
        fmt_cpu_list(&isolated),
        fmt_cpu_list(&nohz),
        fmt_cpu_list(&rcu)
    );
    let missing: Vec<&str> = [
        ("isolcpus", isolated.contains(&cpu)),
        ("nohz_full", nohz.contains(&cpu)),
        ("rcu_nocbs", rcu.contains(&cpu)),
    ]
    .into_iter()
    .filter(|(_, has)| !has)
    .map(|(k, _)| k)
    .collect();
    if missing.is_empty() {
        check(
            "isolation",
            Verdict::Ok,
            value,
            format!("CPU {cpu} is kept free of other tasks, the scheduler tick and RCU callbacks"),
        )
    } else {
        check(
            "isolation",
            Verdict::Warn,
            value,
            format!(
                "CPU {cpu} lacks {}: other tasks, the tick or RCU callbacks run there and delay \
                 the loop; boot with isolcpus={cpu} nohz_full={cpu} rcu_nocbs={cpu}",
                missing.join(", ")
            ),
        )
    }
}

/// No device interrupt is delivered to the CPU.
pub fn judge_irqs(cpu: usize, irqs: &[Irq], default_affinity: Option<&str>) -> Check {
    let on_cpu: Vec<u32> = irqs
        .iter()
        .filter(|i| i.cpus.contains(&cpu))
        .map(|i| i.irq)
        .collect();
    let default = default_affinity.and_then(parse_hex_mask);
    let default_has = default.as_ref().is_some_and(|d| d.contains(&cpu));
    let mut value = format!(
        "{} of {} IRQs may be delivered to CPU {cpu}",
        on_cpu.len(),
        irqs.len()
    );
    if !on_cpu.is_empty() {
        let shown: Vec<String> = on_cpu.iter().take(8).map(u32::to_string).collect();
        value.push_str(&format!(
            " ({}{})",
            shown.join(", "),
            if on_cpu.len() > 8 { ", …" } else { "" }
        ));
    }
    if let Some(d) = &default {
        value.push_str(&format!("; default affinity {}", fmt_cpu_list(d)));
    }
    if on_cpu.is_empty() && !default_has {
        check(
            "irq_affinity",
            Verdict::Ok,
            value,
            format!("device interrupts are handled on other CPUs than {cpu}"),
        )
    } else {
        check(
            "irq_affinity",
            Verdict::Warn,
            value,
            format!(
                "interrupt handlers (and on PREEMPT_RT their threads) can preempt the loop on \
                 CPU {cpu}: boot with irqaffinity=<other CPUs>, write /proc/irq/*/smp_affinity_list, \
                 and stop irqbalance from moving them back"
            ),
        )
    }
}

/// The frequency governor of the CPU.
pub fn judge_governor(cpu: usize, governor: Option<&str>) -> Check {
    match governor.map(str::trim) {
        Some("performance") => check(
            "cpu_governor",
            Verdict::Ok,
            "performance".to_owned(),
            "the CPU stays at its highest frequency: compute time does not depend on load"
                .to_owned(),
        ),
        Some(g) => check(
            "cpu_governor",
            Verdict::Warn,
            g.to_owned(),
            "frequency changes with load, and ramping up takes time: set `performance` \
             (cpupower frequency-set -g performance)"
                .to_owned(),
        ),
        None => check(
            "cpu_governor",
            Verdict::Warn,
            "no cpufreq interface".to_owned(),
            format!(
                "/sys/devices/system/cpu/cpu{cpu}/cpufreq is absent (a VM, or no frequency \
                 driver): the frequency cannot be checked from here; on a rig, fix it in the \
                 firmware or load the driver and set `performance`"
            ),
        ),
    }
}

/// SMT: a sibling hardware thread shares the core's execution units.
pub fn judge_smt(
    cpu: usize,
    active: Option<&str>,
    siblings: Option<&str>,
    isolated: &[usize],
) -> Check {
    let others: Vec<usize> = siblings
        .and_then(parse_cpu_list)
        .unwrap_or_default()
        .into_iter()
        .filter(|&c| c != cpu)
        .collect();
    match active.map(str::trim) {
        Some("0") => check(
            "smt",
            Verdict::Ok,
            "inactive".to_owned(),
            format!("CPU {cpu} has its core to itself"),
        ),
        Some("1") if others.is_empty() => check(
            "smt",
            Verdict::Ok,
            "active; CPU has no sibling".to_owned(),
            format!("CPU {cpu} has its core to itself"),
        ),
        Some("1") if others.iter().all(|c| isolated.contains(c)) => check(
            "smt",
            Verdict::Ok,
            format!("active; sibling {} isolated too", fmt_cpu_list(&others)),
            "keep nothing running on the sibling".to_owned(),
        ),
        Some("1") => check(
            "smt",
            Verdict::Warn,
            format!(
                "active; CPU {cpu} shares its core with {}",
                fmt_cpu_list(&others)
            ),
            "work on the sibling slows the loop: boot with nosmt, or isolate the sibling too"
                .to_owned(),
        ),
        other => check(
            "smt",
            Verdict::Warn,
            format!("unknown ({})", other.unwrap_or("smt/active unreadable")),
            "cannot tell whether the CPU shares its core".to_owned(),
        ),
    }
}

fn has_cap(cap_eff: Option<u64>, bit: u32) -> bool {
    cap_eff.is_some_and(|c| c & (1 << bit) != 0)
}

/// `SCHED_FIFO` at the priority is permitted (limit, capability, and the trial).
pub fn judge_fifo(
    priority: u8,
    rtprio: Option<Limit>,
    cap_eff: Option<u64>,
    euid: u32,
    trial: &Result<String, String>,
) -> Check {
    let nice = has_cap(cap_eff, CAP_SYS_NICE_BIT);
    let value = format!(
        "RLIMIT_RTPRIO {}; CAP_SYS_NICE {}; {}",
        rtprio.map_or("?".to_owned(), |l| fmt_limit(l.soft, false)),
        if nice { "yes" } else { "no" },
        if euid == 0 { "root" } else { "not root" }
    );
    let why = if euid == 0 || nice {
        "permitted by CAP_SYS_NICE".to_owned()
    } else {
        format!("permitted by RLIMIT_RTPRIO ≥ {priority}")
    };
    match trial {
        Ok(detail) => check(
            "sched_fifo",
            Verdict::Ok,
            value,
            format!("{why}; tried on a scratch thread: {detail}"),
        ),
        Err(e) => check(
            "sched_fifo",
            Verdict::Bad,
            value,
            format!(
                "tried SCHED_FIFO {priority} on a scratch thread: {e}. Grant LimitRTPRIO={priority} \
                 (systemd) or an rtprio line in /etc/security/limits.conf, or CAP_SYS_NICE"
            ),
        ),
    }
}

/// `mlockall` is permitted without risking a later abort.
pub fn judge_mlock(
    memlock: Option<Limit>,
    cap_eff: Option<u64>,
    trial: &Result<String, String>,
) -> Check {
    let cap = has_cap(cap_eff, CAP_IPC_LOCK_BIT);
    let soft = memlock.map(|l| l.soft);
    let value = format!(
        "RLIMIT_MEMLOCK {}; CAP_IPC_LOCK {}; mlockall(MCL_CURRENT): {}",
        soft.map_or("?".to_owned(), |s| fmt_limit(s, true)),
        if cap { "yes" } else { "no" },
        match trial {
            Ok(d) => d.clone(),
            Err(e) => format!("failed ({e})"),
        }
    );
    if let Err(e) = trial {
        return check(
            "memory_lock",
            Verdict::Bad,
            value,
            format!(
                "locking failed ({e}): set LimitMEMLOCK=infinity (systemd) or a memlock line in \
                 limits.conf, or grant CAP_IPC_LOCK"
            ),
        );
    }
    match soft {
        _ if cap => check(
            "memory_lock",
            Verdict::Ok,
            value,
            "CAP_IPC_LOCK: the limit is not enforced".to_owned(),
        ),
        Some(None) => check(
            "memory_lock",
            Verdict::Ok,
            value,
            "unlimited: mlockall(MCL_CURRENT | MCL_FUTURE) covers every later allocation"
                .to_owned(),
        ),
        Some(Some(n)) if n >= MEMLOCK_WORKABLE_BYTES => check(
            "memory_lock",
            Verdict::Warn,
            value,
            format!(
                "finite ({}): the controller locks only if its address space plus ~136 MiB fits \
                 under it; LimitMEMLOCK=infinity removes the doubt",
                fmt_bytes(n)
            ),
        ),
        _ => check(
            "memory_lock",
            Verdict::Bad,
            value,
            "too small for the controller's address space: it refuses to lock (a later \
             allocation over the limit would abort it); set LimitMEMLOCK=infinity or grant \
             CAP_IPC_LOCK"
                .to_owned(),
        ),
    }
}

/// `/dev/cpu_dma_latency` can be held at 0.
pub fn judge_dma_latency(trial: &Result<String, String>) -> Check {
    match trial {
        Ok(d) => check(
            "dma_latency",
            Verdict::Ok,
            d.clone(),
            "the controller can keep the CPUs out of deep idle states while it runs, as \
             cyclictest does"
                .to_owned(),
        ),
        Err(e) => check(
            "dma_latency",
            Verdict::Bad,
            e.clone(),
            format!(
                "{} is root-only by default: run the controller as root, or give its user write \
                 access with a udev rule; or set rt.hold_dma_latency = false and accept deep \
                 idle exits",
                DMA_LATENCY_PATH
            ),
        ),
    }
}

/// Real-time throttling (`sched_rt_runtime_us` of `sched_rt_period_us`).
pub fn judge_throttling(runtime: Option<&str>, period: Option<&str>) -> Check {
    let runtime = runtime.map(str::trim);
    let period: Option<i64> = period.and_then(|p| p.trim().parse().ok());
    let name = "rt_throttling";
    match (runtime.and_then(|r| r.parse::<i64>().ok()), period) {
        (Some(-1), _) => check(
            name,
            Verdict::Warn,
            "disabled (sched_rt_runtime_us = -1)".to_owned(),
            "nothing stops a runaway real-time thread from starving its CPU; acceptable only \
             on an isolated CPU that runs the controller alone"
                .to_owned(),
        ),
        (Some(0), _) => check(
            name,
            Verdict::Bad,
            "sched_rt_runtime_us = 0".to_owned(),
            "real-time threads get no CPU time at all".to_owned(),
        ),
        (Some(r), Some(p)) if p > 0 => {
            let value = format!("{r} of every {p} µs");
            if r * 10 >= p * 9 {
                check(
                    name,
                    Verdict::Ok,
                    value,
                    "a real-time thread that spins loses the CPU for the rest of each period; \
                     the controller sleeps every cycle and never spins under SCHED_FIFO \
                     (lockstep runs SCHED_OTHER), so this never engages"
                        .to_owned(),
                )
            } else {
                check(
                    name,
                    Verdict::Warn,
                    value,
                    "a small real-time budget can stop the loop mid-period; the default is \
                     950000 of 1000000 µs"
                        .to_owned(),
                )
            }
        }
        _ => check(
            name,
            Verdict::Warn,
            "unreadable".to_owned(),
            "/proc/sys/kernel/sched_rt_runtime_us or sched_rt_period_us could not be read"
                .to_owned(),
        ),
    }
}

/// The clock source behind `CLOCK_MONOTONIC`.
pub fn judge_clocksource(current: Option<&str>, available: Option<&str>) -> Check {
    let available = available.map(str::trim).unwrap_or("?");
    match current.map(str::trim) {
        Some("tsc") => check(
            "clocksource",
            Verdict::Ok,
            format!("tsc (available: {available})"),
            "the CPU's time-stamp counter: clock reads cost tens of ns, no system call".to_owned(),
        ),
        Some(c) => check(
            "clocksource",
            Verdict::Warn,
            format!("{c} (available: {available})"),
            if c == "kvm-clock" {
                "a VM's paravirtual clock: fine for development; a rig should run on bare metal \
                 with tsc"
                    .to_owned()
            } else {
                "slower or coarser than tsc; the kernel may have marked the TSC unstable (see \
                 `dmesg | grep -i clocksource`)"
                    .to_owned()
            },
        ),
        None => check(
            "clocksource",
            Verdict::Warn,
            "unreadable".to_owned(),
            "cannot tell which clock backs CLOCK_MONOTONIC".to_owned(),
        ),
    }
}

/// Other real-time threads that may run on the CPU.
pub fn judge_rt_threads(cpu: usize, priority: u8, threads: &[RtThread]) -> Check {
    let on_cpu: Vec<&RtThread> = threads
        .iter()
        .filter(|t| t.allowed.as_ref().is_none_or(|a| a.contains(&cpu)))
        .collect();
    let (kernel, user): (Vec<&RtThread>, Vec<&RtThread>) = on_cpu.iter().partition(|t| t.kernel);
    let describe = |ts: &[&RtThread]| -> String {
        let mut shown: Vec<String> = ts
            .iter()
            .take(6)
            .map(|t| {
                format!(
                    "{} ({}{} {})",
                    t.comm,
                    if t.kernel {
                        String::new()
                    } else {
                        format!("pid {}, ", t.pid)
                    },
                    policy_name(t.policy),
                    t.rt_priority
                )
            })
            .collect();
        if ts.len() > 6 {
            shown.push(format!("… {} more", ts.len() - 6));
        }
        shown.join(", ")
    };
    let mut value = format!(
        "{} user-space, {} kernel real-time threads may run on CPU {cpu}",
        user.len(),
        kernel.len()
    );
    if !user.is_empty() {
        value.push_str(&format!(": {}", describe(&user)));
    }
    if !kernel.is_empty() {
        value.push_str(&format!("; kernel: {}", describe(&kernel)));
    }
    if user.is_empty() {
        check(
            "rt_threads",
            Verdict::Ok,
            value,
            "no other program's real-time thread competes with the controller there (per-CPU \
             kernel threads such as migration/N are expected)"
                .to_owned(),
        )
    } else {
        let above = user
            .iter()
            .filter(|t| t.rt_priority >= u32::from(priority))
            .count();
        check(
            "rt_threads",
            Verdict::Warn,
            value,
            format!(
                "they compete for CPU {cpu} ({above} at priority ≥ {priority} would preempt or \
                 share with the controller): move them (taskset, CPUAffinity=) or run the \
                 controller elsewhere"
            ),
        )
    }
}

// ------------------------------------------------------------------------------------------
// Gathering (touches the OS)
// ------------------------------------------------------------------------------------------

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok()
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Option<Limit> {
    let lim = sys::getrlimit(resource).ok()?;
    let v = |x: libc::rlim_t| (x != libc::RLIM_INFINITY).then_some(x);
    Some(Limit {
        soft: v(lim.rlim_cur),
        hard: v(lim.rlim_max),
    })
}

/// `mlockall(MCL_CURRENT)`, then `munlockall()` at once: can this process lock its memory?
fn try_mlock() -> Result<String, String> {
    // MCL_FUTURE is not asked for, so later allocations are unaffected.
    sys::mlockall(libc::MCL_CURRENT).map_err(|e| e.to_string())?;
    let locked = status_kib("VmLck:");
    // Undoes the lock just taken.
    sys::munlockall();
    Ok(match locked {
        Some(k) => format!("ok, {} locked and released", fmt_bytes(k * 1024)),
        None => "ok, released".to_owned(),
    })
}

fn try_fifo(priority: u8) -> Result<String, String> {
    // A scratch thread: its policy ends with it.
    std::thread::Builder::new()
        .name("check-rt-fifo".to_owned())
        .spawn(move || set_fifo(priority))
        .map_err(|e| format!("cannot spawn a thread: {e}"))?
        .join()
        .unwrap_or_else(|_| Err("the scratch thread panicked".to_owned()))
}

fn try_dma_latency() -> Result<String, String> {
    let guard = DmaLatencyGuard::request(0).map_err(|e| e.to_string())?;
    let target = guard.system_target_us();
    drop(guard);
    Ok(match target {
        Some(t) => format!(
            "{} can be held at 0 µs (system target was {t} µs while held)",
            DMA_LATENCY_PATH
        ),
        None => format!("{} can be held at 0 µs", DMA_LATENCY_PATH),
    })
}

fn numeric_entries(dir: &str) -> Vec<u32> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<u32> = rd
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
        .collect();
    v.sort_unstable();
    v
}

/// Threads of other processes with a real-time policy.
fn scan_rt_threads() -> Vec<RtThread> {
    let me = std::process::id();
    let mut out = Vec::new();
    for pid in numeric_entries("/proc") {
        if pid == me {
            continue;
        }
        for tid in numeric_entries(&format!("/proc/{pid}/task")) {
            let base = format!("/proc/{pid}/task/{tid}");
            // Threads come and go while we look: skip what vanished.
            let Some(stat) = read(&format!("{base}/stat"))
                .as_deref()
                .and_then(parse_task_stat)
            else {
                continue;
            };
            if !matches!(stat.policy, 1 | 2 | 6) {
                continue;
            }
            out.push(RtThread {
                pid,
                tid,
                comm: stat.comm,
                policy: stat.policy,
                rt_priority: stat.rt_priority,
                kernel: stat.flags & PF_KTHREAD != 0,
                allowed: read(&format!("{base}/status"))
                    .as_deref()
                    .and_then(parse_cpus_allowed),
            });
        }
    }
    out
}

fn scan_irqs() -> Vec<Irq> {
    numeric_entries("/proc/irq")
        .into_iter()
        .filter_map(|irq| {
            let base = format!("/proc/irq/{irq}");
            let list = read(&format!("{base}/effective_affinity_list"))
                .filter(|s| !s.trim().is_empty())
                .or_else(|| read(&format!("{base}/smp_affinity_list")))?;
            Some(Irq {
                irq,
                cpus: parse_cpu_list(&list)?,
            })
        })
        .collect()
}

/// Reads the machine, and tries `SCHED_FIFO` at `priority`, `mlockall` and the latency
/// request (each undone at once).
pub fn gather(cpu: usize, priority: u8) -> Facts {
    let trimmed = |p: &str| read(p).map(|s| s.trim().to_owned());
    let status = read("/proc/self/status").unwrap_or_default();
    let fifo_trial = try_fifo(priority);
    Facts {
        realtime: trimmed("/sys/kernel/realtime"),
        kernel_version: trimmed("/proc/sys/kernel/version"),
        kernel_release: trimmed("/proc/sys/kernel/osrelease"),
        preempt_dynamic: trimmed("/sys/kernel/debug/sched/preempt"),
        cmdline: trimmed("/proc/cmdline"),
        online: trimmed("/sys/devices/system/cpu/online"),
        allowed: core_affinity::get_core_ids().map(|ids| ids.into_iter().map(|c| c.id).collect()),
        isolated: trimmed("/sys/devices/system/cpu/isolated"),
        nohz_full: trimmed("/sys/devices/system/cpu/nohz_full"),
        irqs: scan_irqs(),
        default_irq_affinity: trimmed("/proc/irq/default_smp_affinity"),
        governor: trimmed(&format!(
            "/sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor"
        )),
        smt_active: trimmed("/sys/devices/system/cpu/smt/active"),
        thread_siblings: trimmed(&format!(
            "/sys/devices/system/cpu/cpu{cpu}/topology/thread_siblings_list"
        )),
        rlimit_rtprio: rlimit(libc::RLIMIT_RTPRIO),
        rlimit_memlock: rlimit(libc::RLIMIT_MEMLOCK),
        cap_eff: parse_cap_eff(&status),
        euid: sys::geteuid(),
        fifo_trial,
        mlock_trial: try_mlock(),
        dma_trial: try_dma_latency(),
        rt_runtime_us: trimmed("/proc/sys/kernel/sched_rt_runtime_us"),
        rt_period_us: trimmed("/proc/sys/kernel/sched_rt_period_us"),
        clocksource: trimmed("/sys/devices/system/clocksource/clocksource0/current_clocksource"),
        available_clocksources: trimmed(
            "/sys/devices/system/clocksource/clocksource0/available_clocksource",
        ),
        rt_threads: scan_rt_threads(),
    }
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
mod tests {
    use super::*;

    const STAT_KTHREAD: &str = "21 (migration/1) S 2 0 0 0 -1 69238848 0 0 0 0 0 3 0 0 -100 0 \
        1 0 3 0 0 18446744073709551615 0 0 0 0 0 0 0 2147483647 0 0 0 0 17 1 99 1 0 0 0 0 0 0 \
        0 0 0 0 0";
    const STAT_USER_FIFO: &str = "4242 (my (odd) rt) S 1 4242 4242 0 -1 4194560 100 0 0 0 5 \
        2 0 0 -51 0 3 0 500 10000000 300 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 17 0 50 1 \
        0 0 0 0 0 0 0 0 0 0 0";
    const STATUS: &str = "Name:\tcat\nUmask:\t0022\nCapEff:\t000001fffeffffff\n\
        Cpus_allowed:\t3\nCpus_allowed_list:\t0-1\nMems_allowed_list:\t0\n";

    fn ok_trial() -> Result<String, String> {
        Ok("fine".to_owned())
    }

    #[test]
    fn task_stat_is_parsed_from_the_last_parenthesis() {
        let k = parse_task_stat(STAT_KTHREAD).unwrap();
        assert_eq!(k.comm, "migration/1");
        assert_eq!((k.policy, k.rt_priority), (1, 99));
        assert_ne!(k.flags & PF_KTHREAD, 0);
        let u = parse_task_stat(STAT_USER_FIFO).unwrap();
        assert_eq!(u.comm, "my (odd) rt");
        assert_eq!((u.policy, u.rt_priority), (1, 50));
        assert_eq!(u.flags & PF_KTHREAD, 0);
        assert_eq!(parse_task_stat("12 (short) S 1 2"), None);
        assert_eq!(parse_task_stat(""), None);
    }

    #[test]
    fn status_fields() {
        assert_eq!(parse_cpus_allowed(STATUS), Some(vec![0, 1]));
        assert_eq!(parse_cap_eff(STATUS), Some(0x1fffeffffff));
        assert_eq!(status_field(STATUS, "Cpus_allowed"), Some("3"));
        assert_eq!(status_field(STATUS, "Nope"), None);
    }

    #[test]
    fn kernel_command_line() {
        let c = "BOOT_IMAGE=/vmlinuz root=/dev/sda1 isolcpus=managed_irq,domain,2-3 \
                 nohz_full=2-3 rcu_nocbs=2-3 quiet -- --init-arg rcu_nocbs=9";
        assert_eq!(
            cmdline_param(c, "rcu_nocbs"),
            Some("2-3"),
            "init args ignored"
        );
        assert_eq!(cmdline_param(c, "quiet"), Some(""));
        assert_eq!(cmdline_param(c, "irqaffinity"), None);
        assert_eq!(
            isolcpus_list(cmdline_param(c, "isolcpus").unwrap()),
            Some(vec![2, 3])
        );
        assert_eq!(
            cmdline_param("a=1 a=2", "a"),
            Some("2"),
            "the last one wins"
        );
    }

    #[test]
    fn hex_masks_and_preempt_modes() {
        assert_eq!(parse_hex_mask("3\n"), Some(vec![0, 1]));
        assert_eq!(parse_hex_mask("1,00000000"), Some(vec![32]));
        assert_eq!(parse_hex_mask("a"), Some(vec![1, 3]));
        assert_eq!(parse_hex_mask("xyz"), None);
        assert_eq!(
            current_preempt_mode("none voluntary (full) lazy"),
            Some("full")
        );
        assert_eq!(current_preempt_mode("none voluntary full"), None);
        assert_eq!(
            preemption_model("#1 SMP PREEMPT_RT Debian 6.1.119-1"),
            "PREEMPT_RT"
        );
        assert_eq!(
            preemption_model("#1 SMP PREEMPT_DYNAMIC @0"),
            "PREEMPT_DYNAMIC"
        );
        assert_eq!(preemption_model("#1 SMP PREEMPT Tue Jan 1"), "PREEMPT");
        assert_eq!(preemption_model("#1 SMP Tue Jan 1"), "none or voluntary");
    }

    #[test]
    fn preemption() {
        let rt = judge_preemption(
            Some("1"),
            Some("#1 SMP PREEMPT_RT"),
            Some("6.12.0-rt"),
            None,
        );
        assert_eq!(rt.verdict, Verdict::Ok);
        assert!(rt.value.starts_with("PREEMPT_RT"));
        let by_flag = judge_preemption(Some("1\n"), Some("#1 SMP"), None, None);
        assert_eq!(
            by_flag.verdict,
            Verdict::Ok,
            "/sys/kernel/realtime alone decides"
        );
        let dynamic = judge_preemption(
            None,
            Some("#1 SMP PREEMPT_DYNAMIC @0"),
            Some("6.18.0"),
            Some("none voluntary (full) lazy"),
        );
        assert_eq!(dynamic.verdict, Verdict::Warn);
        assert!(
            dynamic
                .value
                .contains("PREEMPT_DYNAMIC (current mode: full)"),
            "{}",
            dynamic.value
        );
        assert!(dynamic.reason.contains("PREEMPT_RT"));
    }

    #[test]
    fn cpu_presence_and_affinity() {
        assert_eq!(
            judge_cpu(1, Some("0-3"), Some(&[0, 1, 2, 3])).verdict,
            Verdict::Ok
        );
        let missing = judge_cpu(7, Some("0-3"), Some(&[0, 1, 2, 3]));
        assert_eq!(missing.verdict, Verdict::Bad);
        assert!(missing.reason.contains("not online"));
        let masked = judge_cpu(1, Some("0-3"), Some(&[0]));
        assert_eq!(masked.verdict, Verdict::Bad);
        assert!(masked.reason.contains("affinity mask"));
        assert_eq!(
            judge_cpu(1, None, None).verdict,
            Verdict::Ok,
            "unknown is not bad"
        );
    }

    #[test]
    fn isolation() {
        let full = judge_isolation(2, Some("2-3"), Some("2-3"), "rcu_nocbs=2-3");
        assert_eq!(full.verdict, Verdict::Ok, "{full:?}");
        let none = judge_isolation(1, Some(""), None, "quiet");
        assert_eq!(none.verdict, Verdict::Warn);
        assert!(
            none.reason.contains("isolcpus, nohz_full, rcu_nocbs"),
            "{}",
            none.reason
        );
        assert!(none.reason.contains("isolcpus=1 nohz_full=1 rcu_nocbs=1"));
        assert_eq!(none.value, "isolated none; nohz_full none; rcu_nocbs none");
        let from_cmdline = judge_isolation(2, None, Some("2"), "isolcpus=domain,2 rcu_nocbs=2");
        assert_eq!(from_cmdline.verdict, Verdict::Ok, "{from_cmdline:?}");
        let partial = judge_isolation(2, Some("2"), Some("(null)"), "");
        assert_eq!(partial.verdict, Verdict::Warn);
        assert!(
            partial.reason.contains("lacks nohz_full, rcu_nocbs"),
            "{}",
            partial.reason
        );
    }

    #[test]
    fn irqs() {
        let irqs = [
            Irq {
                irq: 4,
                cpus: vec![0],
            },
            Irq {
                irq: 11,
                cpus: vec![1],
            },
        ];
        let w = judge_irqs(1, &irqs, Some("1"));
        assert_eq!(w.verdict, Verdict::Warn);
        assert!(
            w.value
                .starts_with("1 of 2 IRQs may be delivered to CPU 1 (11)"),
            "{}",
            w.value
        );
        let ok = judge_irqs(2, &irqs, Some("3"));
        assert_eq!(ok.verdict, Verdict::Ok, "{ok:?}");
        assert_eq!(
            judge_irqs(0, &[], Some("1")).verdict,
            Verdict::Warn,
            "new IRQs default to CPU 0"
        );
    }

    #[test]
    fn governor_and_smt() {
        assert_eq!(
            judge_governor(1, Some("performance\n")).verdict,
            Verdict::Ok
        );
        assert_eq!(judge_governor(1, Some("powersave")).verdict, Verdict::Warn);
        let none = judge_governor(1, None);
        assert_eq!(
            (none.verdict, none.value.as_str()),
            (Verdict::Warn, "no cpufreq interface")
        );

        assert_eq!(judge_smt(1, Some("0"), None, &[]).verdict, Verdict::Ok);
        let shared = judge_smt(1, Some("1"), Some("1,5"), &[1]);
        assert_eq!(shared.verdict, Verdict::Warn);
        assert!(
            shared.value.contains("shares its core with 5"),
            "{}",
            shared.value
        );
        assert_eq!(
            judge_smt(1, Some("1"), Some("1,5"), &[1, 5]).verdict,
            Verdict::Ok
        );
        assert_eq!(judge_smt(1, Some("1"), Some("1"), &[]).verdict, Verdict::Ok);
        assert_eq!(judge_smt(1, None, None, &[]).verdict, Verdict::Warn);
    }

    #[test]
    fn fifo_permission() {
        let user = Limit {
            soft: Some(0),
            hard: Some(0),
        };
        let denied = judge_fifo(80, Some(user), Some(0), 1000, &Err("EPERM".to_owned()));
        assert_eq!(denied.verdict, Verdict::Bad);
        assert!(
            denied
                .value
                .contains("RLIMIT_RTPRIO 0; CAP_SYS_NICE no; not root")
        );
        assert!(
            denied.reason.contains("LimitRTPRIO=80"),
            "{}",
            denied.reason
        );
        let granted = judge_fifo(
            80,
            Some(Limit {
                soft: Some(90),
                hard: Some(90),
            }),
            Some(0),
            1000,
            &ok_trial(),
        );
        assert_eq!(granted.verdict, Verdict::Ok);
        assert!(granted.reason.contains("RLIMIT_RTPRIO ≥ 80"));
        let root = judge_fifo(80, Some(user), Some(1 << CAP_SYS_NICE_BIT), 0, &ok_trial());
        assert_eq!(root.verdict, Verdict::Ok);
        assert!(root.value.contains("CAP_SYS_NICE yes; root"));
    }

    #[test]
    fn memory_lock() {
        let finite = |n| {
            Some(Limit {
                soft: Some(n),
                hard: Some(n),
            })
        };
        let small = judge_mlock(finite(8 << 20), Some(0), &ok_trial());
        assert_eq!(small.verdict, Verdict::Bad, "{small:?}");
        assert!(
            small
                .value
                .starts_with("RLIMIT_MEMLOCK 8 MiB; CAP_IPC_LOCK no")
        );
        assert_eq!(
            judge_mlock(finite(8 << 20), Some(1 << CAP_IPC_LOCK_BIT), &ok_trial()).verdict,
            Verdict::Ok,
            "CAP_IPC_LOCK lifts the limit"
        );
        assert_eq!(
            judge_mlock(finite(4 << 30), Some(0), &ok_trial()).verdict,
            Verdict::Warn
        );
        let unlimited = Some(Limit {
            soft: None,
            hard: None,
        });
        assert_eq!(
            judge_mlock(unlimited, Some(0), &ok_trial()).verdict,
            Verdict::Ok
        );
        let failed = judge_mlock(unlimited, Some(0), &Err("ENOMEM".to_owned()));
        assert_eq!(failed.verdict, Verdict::Bad);
        assert!(failed.reason.contains("LimitMEMLOCK=infinity"));
    }

    #[test]
    fn dma_throttling_clocksource() {
        assert_eq!(judge_dma_latency(&ok_trial()).verdict, Verdict::Ok);
        assert_eq!(
            judge_dma_latency(&Err("permission denied".to_owned())).verdict,
            Verdict::Bad
        );
        let t = judge_throttling(Some("950000\n"), Some("1000000\n"));
        assert_eq!(
            (t.verdict, t.value.as_str()),
            (Verdict::Ok, "950000 of every 1000000 µs")
        );
        assert_eq!(
            judge_throttling(Some("-1"), Some("1000000")).verdict,
            Verdict::Warn
        );
        assert_eq!(
            judge_throttling(Some("0"), Some("1000000")).verdict,
            Verdict::Bad
        );
        assert_eq!(
            judge_throttling(Some("500000"), Some("1000000")).verdict,
            Verdict::Warn
        );
        assert_eq!(judge_throttling(None, None).verdict, Verdict::Warn);
        assert_eq!(
            judge_clocksource(Some("tsc\n"), Some("tsc hpet")).verdict,
            Verdict::Ok
        );
        let kvm = judge_clocksource(Some("kvm-clock"), Some("kvm-clock tsc"));
        assert_eq!(kvm.verdict, Verdict::Warn);
        assert!(kvm.reason.contains("bare metal"));
        assert_eq!(judge_clocksource(Some("hpet"), None).verdict, Verdict::Warn);
    }

    #[test]
    fn rt_threads() {
        let thread = |comm: &str, kernel: bool, prio: u32, allowed: Option<Vec<usize>>| RtThread {
            pid: 10,
            tid: 10,
            comm: comm.to_owned(),
            policy: 1,
            rt_priority: prio,
            kernel,
            allowed,
        };
        let kernel_only = [
            thread("migration/0", true, 99, Some(vec![0])),
            thread("migration/1", true, 99, Some(vec![1])),
        ];
        let c = judge_rt_threads(1, 80, &kernel_only);
        assert_eq!(c.verdict, Verdict::Ok);
        assert!(c.value.contains("0 user-space, 1 kernel"), "{}", c.value);
        assert!(c.value.contains("migration/1 (FIFO 99)"), "{}", c.value);
        let busy = [
            thread("audio", false, 85, Some(vec![0, 1])),
            thread("pinned-elsewhere", false, 90, Some(vec![0])),
            thread("unknown-mask", false, 10, None),
        ];
        let c = judge_rt_threads(1, 80, &busy);
        assert_eq!(c.verdict, Verdict::Warn);
        assert!(c.value.starts_with("2 user-space, 0 kernel"), "{}", c.value);
        assert!(c.value.contains("audio (pid 10, FIFO 85)"));
        assert!(!c.value.contains("pinned-elsewhere"));
        assert!(c.reason.contains("1 at priority ≥ 80"), "{}", c.reason);
    }

    /// A whole report from sample facts: a stock VM kernel that is fine for strict mode
    /// except that nothing may hold the latency device.
    #[test]
    fn report_from_sample_facts() {
        let facts = Facts {
            realtime: None,
            kernel_version: Some("#1 SMP PREEMPT_DYNAMIC @0".into()),
            kernel_release: Some("6.18.0".into()),
            preempt_dynamic: None,
            cmdline: Some("console=ttyS0 quiet".into()),
            online: Some("0-1".into()),
            allowed: Some(vec![0, 1]),
            isolated: Some(String::new()),
            nohz_full: None,
            irqs: vec![Irq {
                irq: 4,
                cpus: vec![0],
            }],
            default_irq_affinity: Some("3".into()),
            governor: None,
            smt_active: Some("0".into()),
            thread_siblings: Some("1".into()),
            rlimit_rtprio: Some(Limit {
                soft: Some(0),
                hard: Some(0),
            }),
            rlimit_memlock: Some(Limit {
                soft: None,
                hard: None,
            }),
            cap_eff: Some(0),
            euid: 1000,
            fifo_trial: ok_trial(),
            mlock_trial: ok_trial(),
            dma_trial: Err("cannot open /dev/cpu_dma_latency: Permission denied".into()),
            rt_runtime_us: Some("950000".into()),
            rt_period_us: Some("1000000".into()),
            clocksource: Some("tsc".into()),
            available_clocksources: Some("tsc kvm-clock".into()),
            rt_threads: vec![],
        };
        let r = CheckReport::new(1, 80, judge(&facts, 1, 80));
        let names: Vec<&str> = r.checks.iter().map(|c| c.name).collect();
        assert_eq!(
            names,
            [
                "kernel_preemption",
                "cpu",
                "isolation",
                "irq_affinity",
                "cpu_governor",
                "smt",
                "sched_fifo",
                "memory_lock",
                "dma_latency",
                "rt_throttling",
                "clocksource",
                "rt_threads"
            ]
        );
        assert_eq!(
            r.counts,
            Counts {
                ok: 7,
                warn: 4,
                bad: 1
            }
        );
        assert!(!r.fit_for_strict);
        assert_eq!(r.exit_code(), EXIT_UNFIT_FOR_STRICT);
        let text = r.to_text();
        assert!(text.contains("  bad   dma_latency"), "{text}");
        assert!(
            text.contains("verdict: UNFIT for strict mode (1 bad, 4 warn, 7 ok); exit status 3")
        );
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["checks"][8]["verdict"], "bad");
        assert_eq!(json["fit_for_strict"], false);

        let fine = CheckReport::new(1, 80, vec![]);
        assert!(fine.fit_for_strict);
        assert_eq!(fine.exit_code(), 0);
    }

    #[test]
    fn bad_options_are_refused_before_touching_anything() {
        assert_eq!(
            run(1, 0).unwrap_err(),
            CheckRtError::Options(RtConfigError::FifoPriority(0))
        );
        assert!(matches!(
            run(5000, 80),
            Err(CheckRtError::Options(RtConfigError::Cpu(5000)))
        ));
    }
}
