//! Judging (pure): [`Facts`](super::Facts) in, one [`Check`](super::Check) per aspect out,
//! each with what was found, the verdict, and what to change.

use super::parsing::{
    cmdline_param, current_preempt_mode, isolcpus_list, parse_hex_mask, preemption_model,
};
use super::{CAP_SYS_NICE_BIT, Check, Facts, Irq, Limit, RtThread, Verdict, check};
use crate::rt::DMA_LATENCY_PATH;
use crate::rt::procfs::{fmt_bytes, fmt_cpu_list, parse_cpu_list};
use crate::rt::setup::CAP_IPC_LOCK_BIT;

/// A finite `RLIMIT_MEMLOCK` below this is too small for the controller (its address space
/// plus a 128 MiB margin and the prefault must fit under it, see `lock_all_memory`).
const MEMLOCK_WORKABLE_BYTES: u64 = 1024 * 1024 * 1024;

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
