//! Gathering (touches the OS): reading the machine into [`Facts`](super::Facts), and the
//! trials of `SCHED_FIFO`, `mlockall` and the latency request, each undone at once. The system
//! calls are `rt`'s `sys` wrappers.

use super::parsing::{parse_cap_eff, parse_cpus_allowed, parse_task_stat};
use super::{Facts, Irq, Limit, PF_KTHREAD, RtThread};
use crate::rt::procfs::{fmt_bytes, parse_cpu_list, status_kib};
use crate::rt::setup::set_fifo;
use crate::rt::{DMA_LATENCY_PATH, DmaLatencyGuard, sys};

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
