//! Parsing the kernel's text (pure): `/proc/<pid>/task/<tid>/stat`, `/proc/self/status`,
//! the kernel command line, hex CPU masks and the preemption model.

use crate::rt::procfs::parse_cpu_list;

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
