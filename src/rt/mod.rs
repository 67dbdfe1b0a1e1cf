//! Real-time plumbing of the controller's cycle thread (`DESIGN.md` §2, §6): CPU pinning,
//! `SCHED_FIFO`, locked and prefaulted memory, the PM-QoS request `cyclictest` also makes,
//! and the absolute-deadline clock of the 1 kHz loop.
//!
//! * [`setup_current_thread`] prepares the *calling* thread (affinity, scheduling policy) and
//!   the *process* (`mlockall`, malloc tuning, `/dev/cpu_dma_latency`). Every step's outcome is
//!   recorded in an [`RtReport`]; nothing is printed here — the caller prints
//!   [`RtReport::warnings`] and [`RtReport::summary`]. Keep the report (or its
//!   [`DmaLatencyGuard`]) alive for the whole run: dropping it releases the latency request.
//! * [`Ticker`] wakes on absolute `CLOCK_MONOTONIC` deadlines on a fixed phase grid
//!   (`clock_nanosleep(TIMER_ABSTIME)`), so compute time never accumulates as drift, and
//!   overruns follow an explicit [`OverrunPolicy`] (default: skip to the next period, never
//!   burst). The deadline arithmetic is the pure [`next_deadline`].
//!
//! Nothing here spins: this kernel throttles real-time threads (`sched_rt_runtime_us`), and a
//! spinning `SCHED_FIFO` thread is stopped for ~50 ms every second.
//!
//! Only this module and `ipc` touch the OS; every `unsafe` block carries a `// SAFETY:` note.

#![allow(unsafe_code)]

pub mod check;

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::os::unix::fs::FileExt as _;
use std::path::Path;

use serde::{Deserialize, Serialize};
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// The PM-QoS device that holds the CPUs out of deep idle states while it is open.
pub const DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// Size of `cpu_set_t` in CPUs: `core_affinity` indexes a fixed set of this size.
const CPU_SETSIZE: usize = 1024;

/// Stack kept free below the prefaulted region (frames of the caller, signal handlers).
const STACK_RESERVE_BYTES: usize = 64 * 1024;

/// One recursion level of the stack prefault.
const STACK_CHUNK_BYTES: usize = 16 * 1024;

/// Heap prefault allocation unit: below glibc's default mmap threshold (128 KiB), so the
/// chunks come from (and return to) the thread's malloc arena even without [`tune_malloc`].
const HEAP_CHUNK_BYTES: usize = 64 * 1024;

/// Head-room demanded above the current address space before locking under a finite
/// `RLIMIT_MEMLOCK`: one more glibc arena reservation (64 MiB) plus thread stacks and
/// shared-memory mappings created later (each of which is locked, and counted, under
/// `MCL_FUTURE`).
const MEMLOCK_MARGIN_BYTES: u64 = 128 * 1024 * 1024;

/// `CAP_IPC_LOCK`: a process holding it may lock memory beyond `RLIMIT_MEMLOCK`.
const CAP_IPC_LOCK_BIT: u32 = 14;

// ------------------------------------------------------------------------------------------
// Configuration
// ------------------------------------------------------------------------------------------

/// How the real-time thread and process are prepared (`[rt]` in the TOML presets).
///
/// `cpu` and `fifo_priority` accept an integer or the string `"none"` (also `false`, or
/// `null` in JSON): an omitted key takes the default, so `"none"` is how a file says "do not
/// pin" or "stay `SCHED_OTHER`".
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// CPU to pin the thread to; `None` leaves the affinity mask alone. Default `Some(1)`.
    #[serde(with = "int_or_none")]
    pub cpu: Option<usize>,
    /// `SCHED_FIFO` priority, 1..=99; `None` stays `SCHED_OTHER`. Default `Some(80)`, the
    /// priority `tools/rt-baseline.sh` gives `cyclictest`.
    #[serde(with = "int_or_none")]
    pub fifo_priority: Option<u8>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` (process-wide). Default `true`.
    pub lock_memory: bool,
    /// Stack touched below the caller's frame, so later calls do not fault [bytes].
    /// Default 256 KiB.
    pub prefault_stack_bytes: usize,
    /// Heap allocated, touched and freed (kept by malloc) so later allocations do not fault
    /// [bytes]. Default 8 MiB.
    pub prefault_heap_bytes: usize,
    /// Hold `/dev/cpu_dma_latency` at 0 µs while the report lives, as `cyclictest` does.
    /// Default `true`.
    pub hold_dma_latency: bool,
    /// Fail on the first step that does not succeed instead of reporting a warning.
    /// Default `false`.
    pub strict: bool,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            cpu: Some(1),
            fifo_priority: Some(80),
            lock_memory: true,
            prefault_stack_bytes: 256 * 1024,
            prefault_heap_bytes: 8 * 1024 * 1024,
            hold_dma_latency: true,
            strict: false,
        }
    }
}

/// Why an [`RtConfig`] is invalid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RtConfigError {
    /// `fifo_priority` outside `SCHED_FIFO`'s range.
    #[error("rt.fifo_priority = {0} is outside 1..=99")]
    FifoPriority(u8),
    /// `cpu` beyond what a `cpu_set_t` can name.
    #[error("rt.cpu = {0} is beyond the largest CPU number {max}", max = CPU_SETSIZE - 1)]
    Cpu(usize),
}

impl RtConfig {
    /// Static checks (no system calls); whether the CPU exists is only known at setup.
    pub fn validate(&self) -> Result<(), RtConfigError> {
        if let Some(p) = self.fifo_priority
            && !(1..=99).contains(&p)
        {
            return Err(RtConfigError::FifoPriority(p));
        }
        if let Some(c) = self.cpu
            && c >= CPU_SETSIZE
        {
            return Err(RtConfigError::Cpu(c));
        }
        Ok(())
    }
}

/// Serde for `Option<integer>` fields that must be able to say `None` in TOML.
mod int_or_none {
    use std::fmt;
    use std::marker::PhantomData;

    use serde::de::{self, Unexpected, Visitor};
    use serde::{Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer, T: Serialize>(v: &Option<T>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(x) => x.serialize(s),
            None => s.serialize_str("none"),
        }
    }

    pub fn deserialize<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
    where
        D: Deserializer<'de>,
        T: TryFrom<u64>,
    {
        d.deserialize_any(IntOrNone(PhantomData))
    }

    struct IntOrNone<T>(PhantomData<T>);

    impl<'de, T: TryFrom<u64>> Visitor<'de> for IntOrNone<T> {
        type Value = Option<T>;

        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a non-negative integer in range, or \"none\"")
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
            T::try_from(v)
                .map(Some)
                .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
            match u64::try_from(v) {
                Ok(u) => self.visit_u64(u),
                Err(_) => Err(E::invalid_value(Unexpected::Signed(v), &self)),
            }
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<Self::Value, E> {
            if v.eq_ignore_ascii_case("none") {
                Ok(None)
            } else {
                Err(E::invalid_value(Unexpected::Str(v), &self))
            }
        }

        fn visit_bool<E: de::Error>(self, v: bool) -> Result<Self::Value, E> {
            if v {
                Err(E::invalid_value(Unexpected::Bool(v), &self))
            } else {
                Ok(None)
            }
        }

        fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_some<D2: Deserializer<'de>>(self, d: D2) -> Result<Self::Value, D2::Error> {
            d.deserialize_any(self)
        }
    }
}

// ------------------------------------------------------------------------------------------
// Setup report
// ------------------------------------------------------------------------------------------

/// The names of the setup steps, as they appear in [`StepOutcome::name`].
pub mod step {
    /// Pinning the thread to [`super::RtConfig::cpu`].
    pub const AFFINITY: &str = "affinity";
    /// `SCHED_FIFO` at [`super::RtConfig::fifo_priority`], read back.
    pub const SCHED_FIFO: &str = "sched_fifo";
    /// The `RLIMIT_MEMLOCK` check and `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub const MLOCKALL: &str = "mlockall";
    /// Touching [`super::RtConfig::prefault_stack_bytes`] of stack.
    pub const PREFAULT_STACK: &str = "prefault_stack";
    /// Malloc tuning and touching [`super::RtConfig::prefault_heap_bytes`] of heap.
    pub const PREFAULT_HEAP: &str = "prefault_heap";
    /// Holding `/dev/cpu_dma_latency` at 0.
    pub const DMA_LATENCY: &str = "dma_latency";
}

/// What one setup step did.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct StepOutcome {
    /// One of the [`step`] names.
    pub name: &'static str,
    /// Whether the step achieved what was asked.
    pub ok: bool,
    /// What was done, or why it failed and what would fix it.
    pub detail: String,
}

/// Why [`setup_current_thread`] refused to continue.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    /// With [`RtConfig::strict`], the first step that failed. Steps before it stay applied
    /// (the thread may already be pinned or `SCHED_FIFO`): treat this as fatal.
    #[error("real-time setup step `{step}` failed: {detail}")]
    Strict {
        /// The [`step`] name.
        step: &'static str,
        /// Why it failed.
        detail: String,
    },
}

/// The outcome of [`setup_current_thread`]. It owns the [`DmaLatencyGuard`]: keep it alive
/// for as long as the loop runs.
#[derive(Debug)]
#[must_use = "dropping the report releases the /dev/cpu_dma_latency request"]
pub struct RtReport {
    /// Every step that was attempted, in order (steps not asked for are absent).
    pub steps: Vec<StepOutcome>,
    pinned_cpu: Option<usize>,
    policy: String,
    priority: i32,
    memory_locked: bool,
    dma_latency: Option<DmaLatencyGuard>,
}

impl RtReport {
    fn new() -> Self {
        Self {
            steps: Vec::new(),
            pinned_cpu: None,
            policy: String::new(),
            priority: 0,
            memory_locked: false,
            dma_latency: None,
        }
    }

    /// Record a step; with `strict`, a failure becomes the error.
    fn record(
        &mut self,
        name: &'static str,
        result: Result<String, String>,
        strict: bool,
    ) -> Result<bool, RtError> {
        let (ok, detail) = match result {
            Ok(d) => (true, d),
            Err(d) => (false, d),
        };
        if !ok && strict {
            return Err(RtError::Strict { step: name, detail });
        }
        self.steps.push(StepOutcome { name, ok, detail });
        Ok(ok)
    }

    /// True when every attempted step succeeded.
    pub fn all_ok(&self) -> bool {
        self.steps.iter().all(|s| s.ok)
    }

    /// The outcome of the named [`step`], if it was attempted.
    pub fn step(&self, name: &str) -> Option<&StepOutcome> {
        self.steps.iter().find(|s| s.name == name)
    }

    /// One line per failed step, for the caller to print (`rt: <step> failed: <why>`).
    pub fn warnings(&self) -> Vec<String> {
        self.steps
            .iter()
            .filter(|s| !s.ok)
            .map(|s| format!("rt: {} failed: {}", s.name, s.detail))
            .collect()
    }

    /// One human line, e.g. "pinned to CPU 1, SCHED_FIFO 80, memory locked, DMA latency held
    /// at 0", followed by the failed steps if any.
    pub fn summary(&self) -> String {
        let mut parts = Vec::with_capacity(4);
        parts.push(match self.pinned_cpu {
            Some(c) => format!("pinned to CPU {c}"),
            None => "not pinned".to_owned(),
        });
        parts.push(format!("{} {}", self.policy, self.priority));
        parts.push(
            if self.memory_locked {
                "memory locked"
            } else {
                "memory not locked"
            }
            .to_owned(),
        );
        parts.push(match &self.dma_latency {
            Some(g) => format!("DMA latency held at {}", g.requested_us()),
            None => "DMA latency not held".to_owned(),
        });
        let mut line = parts.join(", ");
        let failed: Vec<&str> = self
            .steps
            .iter()
            .filter(|s| !s.ok)
            .map(|s| s.name)
            .collect();
        if !failed.is_empty() {
            line.push_str(&format!(" (failed: {}; see warnings)", failed.join(", ")));
        }
        line
    }

    /// The CPU the thread was pinned to (checked by reading the mask back).
    pub fn pinned_cpu(&self) -> Option<usize> {
        self.pinned_cpu
    }

    /// The thread's scheduling policy and priority as read back at the end of setup.
    pub fn policy(&self) -> (&str, i32) {
        (&self.policy, self.priority)
    }

    /// Whether `mlockall` succeeded.
    pub fn memory_locked(&self) -> bool {
        self.memory_locked
    }

    /// The held latency request, if any.
    pub fn dma_latency(&self) -> Option<&DmaLatencyGuard> {
        self.dma_latency.as_ref()
    }

    /// Take the latency request out of the report (to keep it while dropping the report).
    pub fn take_dma_latency(&mut self) -> Option<DmaLatencyGuard> {
        self.dma_latency.take()
    }
}

// ------------------------------------------------------------------------------------------
// Setup
// ------------------------------------------------------------------------------------------

/// Prepare the calling thread for the real-time loop, in this order: pin to `cpu`,
/// `SCHED_FIFO` at `fifo_priority` (read back), check `RLIMIT_MEMLOCK` then
/// `mlockall(MCL_CURRENT | MCL_FUTURE)`, prefault the stack, tune malloc and prefault the
/// heap, hold `/dev/cpu_dma_latency` at 0.
///
/// Affinity and policy apply to the calling thread only — call this *on* the RT thread,
/// before creating its iceoryx2 ports (so their mappings are locked and populated when
/// created, not in the first cycles). Threads it creates afterwards inherit both.
/// Memory locking, malloc tuning and the latency request are process-wide.
///
/// Failures are recorded in the report (see [`RtReport::warnings`]); with
/// [`RtConfig::strict`] the first one is returned as [`RtError::Strict`] instead.
pub fn setup_current_thread(cfg: &RtConfig) -> Result<RtReport, RtError> {
    let mut report = RtReport::new();

    if let Some(cpu) = cfg.cpu
        && report.record(step::AFFINITY, pin_current_thread(cpu), cfg.strict)?
    {
        report.pinned_cpu = Some(cpu);
    }
    if let Some(prio) = cfg.fifo_priority {
        report.record(step::SCHED_FIFO, set_fifo(prio), cfg.strict)?;
    }
    if cfg.lock_memory {
        let planned = cfg.prefault_stack_bytes as u64 + cfg.prefault_heap_bytes as u64;
        report.memory_locked =
            report.record(step::MLOCKALL, lock_all_memory(planned), cfg.strict)?;
    }
    if cfg.prefault_stack_bytes > 0 {
        report.record(
            step::PREFAULT_STACK,
            prefault_stack(cfg.prefault_stack_bytes),
            cfg.strict,
        )?;
    }
    if cfg.prefault_heap_bytes > 0 {
        report.record(
            step::PREFAULT_HEAP,
            prefault_heap(cfg.prefault_heap_bytes),
            cfg.strict,
        )?;
    }
    if cfg.hold_dma_latency {
        let result = match DmaLatencyGuard::request(0) {
            Ok(guard) => {
                let detail = match guard.system_target_us() {
                    Some(t) => {
                        format!("{DMA_LATENCY_PATH} held at 0 µs (system target now {t} µs)")
                    }
                    None => format!("{DMA_LATENCY_PATH} held at 0 µs"),
                };
                report.dma_latency = Some(guard);
                Ok(detail)
            }
            Err(e) => Err(format!(
                "{e}; the CPU may enter deep idle states (cyclictest holds it at 0, so compare \
                 with `rt-baseline.sh -D` instead)"
            )),
        };
        report.record(step::DMA_LATENCY, result, cfg.strict)?;
    }

    (report.policy, report.priority) = policy_of_current_thread();
    Ok(report)
}

/// The calling thread's scheduling policy name (`"SCHED_FIFO"`, `"SCHED_OTHER"`, …) and
/// static priority (0 for the normal policies), for reporting.
pub fn policy_of_current_thread() -> (String, i32) {
    let (policy, prio) = raw_policy_of_current_thread();
    let name = match policy {
        libc::SCHED_OTHER => "SCHED_OTHER".to_owned(),
        libc::SCHED_FIFO => "SCHED_FIFO".to_owned(),
        libc::SCHED_RR => "SCHED_RR".to_owned(),
        libc::SCHED_BATCH => "SCHED_BATCH".to_owned(),
        libc::SCHED_IDLE => "SCHED_IDLE".to_owned(),
        libc::SCHED_DEADLINE => "SCHED_DEADLINE".to_owned(),
        -1 => "unknown (pthread_getschedparam failed)".to_owned(),
        other => format!("policy {other}"),
    };
    (name, prio)
}

/// `(policy, priority)` of the calling thread; `(-1, 0)` if it cannot be read.
fn raw_policy_of_current_thread() -> (libc::c_int, i32) {
    let mut policy: libc::c_int = 0;
    // SAFETY: `sched_param` is a plain C struct of integers, for which all-zero is valid.
    let mut param: libc::sched_param = unsafe { std::mem::zeroed() };
    // SAFETY: `pthread_self()` is the live calling thread; both out-pointers point to live,
    // writable locals of the right types.
    let rc = unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) };
    if rc != 0 {
        return (-1, 0);
    }
    (policy & !libc::SCHED_RESET_ON_FORK, param.sched_priority)
}

/// Pin the calling thread to `cpu` and check the mask reads back as exactly `{cpu}`.
fn pin_current_thread(cpu: usize) -> Result<String, String> {
    // The calling thread's current mask (not the machine's CPUs): read it before pinning.
    let allowed: Vec<usize> = core_affinity::get_core_ids()
        .ok_or("cannot read the thread's CPU mask (sched_getaffinity failed)")?
        .into_iter()
        .map(|c| c.id)
        .collect();
    let online = read_cpu_list("/sys/devices/system/cpu/online");
    if cpu >= CPU_SETSIZE || online.as_ref().is_some_and(|o| !o.contains(&cpu)) {
        return Err(match &online {
            Some(o) => format!(
                "CPU {cpu} does not exist (online CPUs: {})",
                fmt_cpu_list(o)
            ),
            None => format!("CPU {cpu} does not exist"),
        });
    }
    if !core_affinity::set_for_current(core_affinity::CoreId { id: cpu }) {
        let err = std::io::Error::last_os_error();
        return Err(format!(
            "sched_setaffinity to CPU {cpu} failed ({err}); this thread may only run on CPUs {} \
             (taskset or a cgroup cpuset?)",
            fmt_cpu_list(&allowed)
        ));
    }
    let now: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    if now != [cpu] {
        return Err(format!(
            "asked for CPU {cpu}, the mask reads back as {}",
            fmt_cpu_list(&now)
        ));
    }
    Ok(format!(
        "pinned to CPU {cpu} (allowed before: {})",
        fmt_cpu_list(&allowed)
    ))
}

/// `SCHED_FIFO` at `prio` through thread-priority, then read back.
fn set_fifo(prio: u8) -> Result<String, String> {
    if !(1..=99).contains(&prio) {
        return Err(format!("SCHED_FIFO priority {prio} is outside 1..=99"));
    }
    let value = ThreadPriorityValue::try_from(prio)
        .map_err(|e| format!("SCHED_FIFO priority {prio}: {e}"))?;
    let set = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    );
    let (policy, got) = raw_policy_of_current_thread();
    let (name, _) = policy_of_current_thread();
    match set {
        Err(thread_priority::Error::OS(libc::EPERM)) => {
            return Err(format!(
                "not permitted (EPERM): needs root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {prio} \
                 (systemd LimitRTPRIO={prio}), and an RT budget in the cgroup; the thread stays \
                 {name} {got}"
            ));
        }
        Err(e) => return Err(format!("{e}; the thread stays {name} {got}")),
        Ok(()) => {}
    }
    if policy != libc::SCHED_FIFO || got != i32::from(prio) {
        return Err(format!(
            "asked for SCHED_FIFO {prio}, the thread reports {name} {got}"
        ));
    }
    let throttle = match (
        read_trimmed("/proc/sys/kernel/sched_rt_runtime_us"),
        read_trimmed("/proc/sys/kernel/sched_rt_period_us"),
    ) {
        (Some(r), Some(p)) if r != "-1" => {
            format!("; RT throttling: {r} of every {p} µs, so never spin")
        }
        _ => String::new(),
    };
    Ok(format!("SCHED_FIFO {prio} (read back){throttle}"))
}

/// Check `RLIMIT_MEMLOCK`, then `mlockall(MCL_CURRENT | MCL_FUTURE)`.
///
/// Under a finite limit (and without `CAP_IPC_LOCK`) `mlockall` can succeed and a later
/// allocation or mapping then fails — which aborts a Rust process. The kernel counts the
/// whole address space (`VmSize`) against the limit, so locking is refused unless the limit
/// covers `VmSize` + the prefault sizes + [`MEMLOCK_MARGIN_BYTES`].
fn lock_all_memory(planned_bytes: u64) -> Result<String, String> {
    // SAFETY: `rlimit` is a plain C struct of integers, for which all-zero is valid.
    let mut lim: libc::rlimit = unsafe { std::mem::zeroed() };
    // SAFETY: `lim` is a live, writable `rlimit`; RLIMIT_MEMLOCK is a valid resource.
    if unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) } != 0 {
        let err = std::io::Error::last_os_error();
        return Err(format!(
            "getrlimit(RLIMIT_MEMLOCK) failed ({err}); not locking"
        ));
    }
    let has_cap = has_capability(CAP_IPC_LOCK_BIT);
    let limit = if lim.rlim_cur == libc::RLIM_INFINITY {
        "unlimited".to_owned()
    } else {
        fmt_bytes(lim.rlim_cur)
    };
    if lim.rlim_cur != libc::RLIM_INFINITY && !has_cap {
        let vm = status_kib("VmSize:").unwrap_or(0) * 1024;
        let need = vm + planned_bytes + MEMLOCK_MARGIN_BYTES;
        if lim.rlim_cur < need {
            return Err(format!(
                "refusing to lock: RLIMIT_MEMLOCK is {limit}, below the ~{} this process would \
                 need (address space {} + prefault {} + margin {}); with MCL_FUTURE a later \
                 allocation beyond the limit would abort. Raise it (systemd \
                 LimitMEMLOCK=infinity, `ulimit -l unlimited`) or grant CAP_IPC_LOCK",
                fmt_bytes(need),
                fmt_bytes(vm),
                fmt_bytes(planned_bytes),
                fmt_bytes(MEMLOCK_MARGIN_BYTES),
            ));
        }
    }
    // SAFETY: mlockall takes only flags and touches no memory of ours; the limit was
    // checked above so later allocations stay within it.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        let err = std::io::Error::last_os_error();
        return Err(format!("mlockall(MCL_CURRENT | MCL_FUTURE) failed: {err}"));
    }
    let locked = status_kib("VmLck:").map_or_else(|| "?".to_owned(), |k| fmt_bytes(k * 1024));
    let why = if has_cap {
        " (not enforced: CAP_IPC_LOCK)"
    } else {
        ""
    };
    Ok(format!(
        "mlockall(MCL_CURRENT | MCL_FUTURE): {locked} locked; RLIMIT_MEMLOCK {limit}{why}"
    ))
}

/// Touch `bytes` of stack below the caller, after checking the thread's stack has room.
fn prefault_stack(bytes: usize) -> Result<String, String> {
    let left = stack_left_bytes()
        .ok_or("cannot read the thread's stack bounds (pthread_getattr_np); not prefaulting")?;
    // Each recursion level also costs a frame header (return address, saved registers):
    // allow 1/64 on top of the buffers.
    if bytes.saturating_add(bytes / 64 + STACK_RESERVE_BYTES) > left {
        return Err(format!(
            "only {} of stack left below this frame, prefaulting {} (+ {} reserve) would \
             overflow it; spawn the RT thread with a larger stack_size",
            fmt_bytes(left as u64),
            fmt_bytes(bytes as u64),
            fmt_bytes(STACK_RESERVE_BYTES as u64),
        ));
    }
    touch_stack(bytes.div_ceil(STACK_CHUNK_BYTES));
    Ok(format!(
        "touched {} of stack ({} were left)",
        fmt_bytes(bytes as u64),
        fmt_bytes(left as u64)
    ))
}

/// Stack between the current frame and the lowest usable address of the calling thread.
fn stack_left_bytes() -> Option<usize> {
    let mut attr = std::mem::MaybeUninit::<libc::pthread_attr_t>::uninit();
    // SAFETY: pthread_getattr_np initialises `attr` for the live calling thread; we only
    // read it if it returned 0.
    if unsafe { libc::pthread_getattr_np(libc::pthread_self(), attr.as_mut_ptr()) } != 0 {
        return None;
    }
    let mut low: *mut libc::c_void = std::ptr::null_mut();
    let mut size: libc::size_t = 0;
    // SAFETY: `attr` was initialised above; the out-pointers are live locals. The attribute
    // object is destroyed exactly once, after its last use.
    let rc = unsafe {
        let rc = libc::pthread_attr_getstack(attr.as_ptr(), &mut low, &mut size);
        libc::pthread_attr_destroy(attr.as_mut_ptr());
        rc
    };
    if rc != 0 {
        return None;
    }
    let here = std::hint::black_box(0u8);
    let sp = std::ptr::addr_of!(here) as usize;
    sp.checked_sub(low as usize)
}

/// Recursively touch `chunks` stack frames of [`STACK_CHUNK_BYTES`] each.
#[inline(never)]
fn touch_stack(chunks: usize) {
    let mut buf = [0u8; STACK_CHUNK_BYTES];
    let p = buf.as_mut_ptr();
    for i in (0..STACK_CHUNK_BYTES)
        .step_by(256)
        .chain([STACK_CHUNK_BYTES - 1])
    {
        // SAFETY: `i < STACK_CHUNK_BYTES`, so `p + i` is inside the live local `buf`; u8 has
        // no alignment requirement. Volatile so the optimiser keeps the writes.
        unsafe { p.add(i).write_volatile(1) };
    }
    if chunks > 1 {
        touch_stack(chunks - 1);
    }
    // Keeps `buf` alive across the recursive call (no tail call, no frame reuse).
    std::hint::black_box(&buf);
}

/// Tune malloc so freed memory stays in the heap, then allocate, touch and free `bytes`.
fn prefault_heap(bytes: usize) -> Result<String, String> {
    let tuned = tune_malloc();
    let page = page_size();
    let mut chunks: Vec<Box<[u8]>> = Vec::with_capacity(bytes.div_ceil(HEAP_CHUNK_BYTES));
    let mut left = bytes;
    while left > 0 {
        let n = left.min(HEAP_CHUNK_BYTES);
        // calloc may hand out untouched zero pages: write one byte per page.
        let mut c = vec![0u8; n].into_boxed_slice();
        for i in (0..n).step_by(page) {
            c[i] = 1;
        }
        chunks.push(std::hint::black_box(c));
        left -= n;
    }
    std::hint::black_box(&mut chunks);
    drop(chunks);
    match tuned {
        Ok(how) => Ok(format!(
            "touched and freed {} of heap; {how}, so it stays in this thread's malloc arena",
            fmt_bytes(bytes as u64)
        )),
        Err(why) => Err(format!(
            "touched {} of heap, but {why}: malloc may return it to the OS and later \
             allocations fault again",
            fmt_bytes(bytes as u64)
        )),
    }
}

/// glibc: `M_TRIM_THRESHOLD = -1` (never give the top of the heap back) and
/// `M_MMAP_MAX = 0` (serve large blocks from the heap, not from fresh `mmap`s that `free`
/// unmaps), as in the rt-tests/`cyclictest`-style RT applications. Process-wide and
/// permanent; memory use then only grows to its peak.
///
/// The same can be set without code by the launcher:
/// `GLIBC_TUNABLES=glibc.malloc.trim_threshold=18446744073709551615:glibc.malloc.mmap_max=0`.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_malloc() -> Result<&'static str, String> {
    static RESULT: std::sync::OnceLock<Result<&'static str, String>> = std::sync::OnceLock::new();
    RESULT
        .get_or_init(|| {
            // SAFETY: mallopt stores one integer in glibc's malloc parameters under the main
            // arena's lock (initialising malloc first if needed; any other thread was itself
            // created with malloc, so no concurrent first-time initialisation is possible).
            // Other threads read these word-sized settings without that lock, which glibc
            // documents as `MT-Unsafe const:mallopt`: a benign race (they see the old or the
            // new value), done once per process through this OnceLock.
            let trim = unsafe { libc::mallopt(libc::M_TRIM_THRESHOLD, -1) };
            // SAFETY: as above.
            let mmap = unsafe { libc::mallopt(libc::M_MMAP_MAX, 0) };
            if trim == 1 && mmap == 1 {
                Ok("malloc trimming and mmap disabled (mallopt)")
            } else {
                Err(format!(
                    "mallopt failed (M_TRIM_THRESHOLD: {trim}, M_MMAP_MAX: {mmap})"
                ))
            }
        })
        .clone()
}

/// Not glibc: no portable way to stop `free` trimming the heap.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_malloc() -> Result<&'static str, String> {
    Err("malloc tuning needs glibc's mallopt".to_owned())
}

fn page_size() -> usize {
    // SAFETY: sysconf only reads a system constant.
    let p = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    usize::try_from(p).ok().filter(|&p| p > 0).unwrap_or(4096)
}

// ------------------------------------------------------------------------------------------
// /dev/cpu_dma_latency
// ------------------------------------------------------------------------------------------

/// An open PM-QoS request on `/dev/cpu_dma_latency`: while it lives the CPUs avoid idle
/// states whose exit latency exceeds the requested value (0 µs = poll idle, as `cyclictest`
/// holds it; on this VM that halves the median wake-up latency). Dropping it closes the file,
/// which releases the request.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    file: File,
    requested_us: i32,
}

/// Why a [`DmaLatencyGuard`] could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum DmaLatencyError {
    /// The device could not be opened (absent, or not root: it is `crw------- root`).
    #[error("cannot open {DMA_LATENCY_PATH}: {0}")]
    Open(#[source] std::io::Error),
    /// The request was not accepted.
    #[error("cannot write {value_us} to {DMA_LATENCY_PATH}: {source}")]
    Write {
        /// The requested maximum latency [µs].
        value_us: i32,
        /// The underlying I/O error.
        source: std::io::Error,
    },
}

impl DmaLatencyGuard {
    /// Open the device and write `max_latency_us` as a 4-byte native-endian integer.
    pub fn request(max_latency_us: i32) -> Result<Self, DmaLatencyError> {
        Self::request_at(Path::new(DMA_LATENCY_PATH), max_latency_us)
    }

    fn request_at(path: &Path, max_latency_us: i32) -> Result<Self, DmaLatencyError> {
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .map_err(DmaLatencyError::Open)?;
        file.write_all(&max_latency_us.to_ne_bytes())
            .map_err(|source| DmaLatencyError::Write {
                value_us: max_latency_us,
                source,
            })?;
        Ok(Self {
            file,
            requested_us: max_latency_us,
        })
    }

    /// The value this guard requested [µs].
    pub fn requested_us(&self) -> i32 {
        self.requested_us
    }

    /// The system-wide target now in force (the minimum over all requests) [µs], if the
    /// device can be read back.
    pub fn system_target_us(&self) -> Option<i32> {
        let mut b = [0u8; 4];
        self.file.read_exact_at(&mut b, 0).ok()?;
        Some(i32::from_ne_bytes(b))
    }
}

// ------------------------------------------------------------------------------------------
// The clock
// ------------------------------------------------------------------------------------------

/// Ask process `pid` to end: SIGTERM (the controller and the plant then publish their safe
/// command, write their outputs and exit 0). Returns whether the signal was delivered.
pub fn terminate(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill(2) only sends a signal; it reads no memory of ours.
    unsafe { libc::kill(pid, libc::SIGTERM) == 0 }
}

/// Resident memory of process `pid` [bytes] (`VmRSS` of `/proc/{pid}/status`), or `None`
/// when it is gone or the file cannot be read.
pub fn rss_bytes(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// `CLOCK_MONOTONIC` now [ns]: the time base of every deadline and frame timestamp.
pub fn now_ns() -> u64 {
    // SAFETY: `timespec` is a plain C struct of integers, for which all-zero is valid.
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    // SAFETY: `ts` is a live, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// Sleep until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, as [`Ticker::wait`] does).
pub fn sleep_until_ns(deadline_ns: u64) {
    sleep_until(deadline_ns);
}

/// Sleep until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute; retried on `EINTR`).
/// Returns at once if the deadline has passed. Never spins.
fn sleep_until(deadline_ns: u64) {
    // SAFETY: as in `now_ns`.
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    ts.tv_sec = (deadline_ns / NS_PER_S) as libc::time_t;
    ts.tv_nsec = (deadline_ns % NS_PER_S) as _;
    loop {
        // SAFETY: `ts` is a valid, normalised timespec that outlives the call; the remaining
        // time pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        match rc {
            0 => return,
            libc::EINTR => continue,
            _ => {
                // Cannot happen for a valid timespec; fall back to a relative sleep rather
                // than return early every cycle (which would turn the loop into a spin).
                let now = now_ns();
                if deadline_ns > now {
                    std::thread::sleep(std::time::Duration::from_nanos(deadline_ns - now));
                }
                return;
            }
        }
    }
}

/// What to do when a deadline is already a period or more in the past.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Re-anchor to the next deadline at or after now on the same phase grid and count the
    /// periods skipped; never returns a burst of immediate ticks. The default (DESIGN.md §2).
    #[default]
    SkipToNext,
    /// Return once for every missed deadline, immediately, until caught up. Not recommended
    /// for a control loop: after a stall of n periods it runs n cycles back to back on stale
    /// data.
    CatchUp,
}

/// The deadline to sleep to after `prev_deadline_ns`, and how many grid deadlines were
/// skipped on the way, given the time `now_ns` (pure: no clock).
///
/// The candidate is `prev + period`. If it is in the future or late by less than one
/// period, it is returned (a late one makes the wait return at once). If it is late by a
/// period or more, [`OverrunPolicy::SkipToNext`] returns `candidate + n·period`, the first
/// grid deadline `≥ now`, with `skipped = n`; [`OverrunPolicy::CatchUp`] returns the
/// candidate anyway. Integer arithmetic on the grid: no drift, the phase is kept.
pub fn next_deadline(
    prev_deadline_ns: u64,
    period_ns: u64,
    now_ns: u64,
    policy: OverrunPolicy,
) -> (u64, u64) {
    resolve(prev_deadline_ns + period_ns, period_ns, now_ns, policy)
}

/// [`next_deadline`] given the candidate deadline itself.
fn resolve(candidate_ns: u64, period_ns: u64, now_ns: u64, policy: OverrunPolicy) -> (u64, u64) {
    match policy {
        OverrunPolicy::CatchUp => (candidate_ns, 0),
        OverrunPolicy::SkipToNext => {
            let late = now_ns.saturating_sub(candidate_ns);
            if late < period_ns {
                (candidate_ns, 0)
            } else {
                let n = late.div_ceil(period_ns);
                (candidate_ns + n * period_ns, n)
            }
        }
    }
}

/// One wake-up of a [`Ticker`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Period number: `deadline_ns = start_ns + phase_ns + index·period_ns`.
    pub index: u64,
    /// The absolute deadline slept to [ns, `CLOCK_MONOTONIC`].
    pub deadline_ns: u64,
    /// When the thread was running again [ns, `CLOCK_MONOTONIC`].
    pub woke_ns: u64,
    /// `woke_ns − deadline_ns` [ns]: the wake-up latency `cyclictest` measures.
    pub lateness_ns: i64,
    /// Deadlines skipped just before this one (by [`OverrunPolicy::SkipToNext`]).
    pub skipped: u64,
}

impl Tick {
    /// The rest of a [`Ticker::wait_lead`]: the last stretch to the deadline, spun rather
    /// than slept (a second sleep would add a second wake-up's lateness). Bounded by the lead:
    /// it returns at once when the deadline has passed, and never spins longer than the
    /// lead even if the clock misbehaves, so a `SCHED_FIFO` thread is never throttled by it.
    /// Returns when the cycle starts [ns].
    pub fn finish_lead(&self, lead_ns: u64) -> u64 {
        let limit = self.woke_ns.saturating_add(lead_ns);
        loop {
            let now = now_ns();
            if now >= self.deadline_ns || now >= limit {
                return now;
            }
            std::hint::spin_loop();
        }
    }
}

/// Why a [`Ticker`] could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TickerError {
    /// A zero period.
    #[error("ticker period must be > 0 ns")]
    ZeroPeriod,
    /// The phase must be an offset within one period.
    #[error("ticker phase {phase_ns} ns must be below the period {period_ns} ns")]
    PhaseNotBelowPeriod {
        /// The phase given [ns].
        phase_ns: u64,
        /// The period given [ns].
        period_ns: u64,
    },
    /// `start_ns + phase_ns` does not fit in a u64.
    #[error("ticker start {start_ns} ns + phase does not fit in 64 bits")]
    StartOverflow {
        /// The start given [ns].
        start_ns: u64,
    },
}

/// A periodic clock on absolute deadlines `start_ns + phase_ns + k·period_ns` (`k` = 0, 1,
/// …), slept to with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`.
///
/// Unlike sleeping for a period after the work (which drifts by the work's duration, and by
/// 2–4 % per cycle with `std::thread::sleep` here), the deadlines do not depend on when the
/// work ended. A wake-up that is itself late is returned as it is, with its full lateness
/// (that is the figure the latency histograms and the `cyclictest` comparison want); if the
/// *next* deadline is then a period or more in the past, the [`OverrunPolicy`] decides
/// (see [`next_deadline`]).
#[derive(Clone, Debug)]
pub struct Ticker {
    period_ns: u64,
    first_deadline_ns: u64,
    next_index: u64,
    policy: OverrunPolicy,
}

impl Ticker {
    /// Deadlines at `start_ns + phase_ns + k·period_ns`; the first `wait` targets `k = 0`.
    /// Policy [`OverrunPolicy::SkipToNext`].
    pub fn new(period_ns: u64, phase_ns: u64, start_ns: u64) -> Result<Self, TickerError> {
        if period_ns == 0 {
            return Err(TickerError::ZeroPeriod);
        }
        if phase_ns >= period_ns {
            return Err(TickerError::PhaseNotBelowPeriod {
                phase_ns,
                period_ns,
            });
        }
        let first_deadline_ns = start_ns
            .checked_add(phase_ns)
            .ok_or(TickerError::StartOverflow { start_ns })?;
        Ok(Self {
            period_ns,
            first_deadline_ns,
            next_index: 0,
            policy: OverrunPolicy::default(),
        })
    }

    /// A ticker on the host-wide grid of whole periods of `CLOCK_MONOTONIC` (`start` = the
    /// next multiple of `period_ns` after now), so two processes on one machine share the
    /// sample instants and this one wakes `phase_ns` after each.
    pub fn aligned(period_ns: u64, phase_ns: u64) -> Result<Self, TickerError> {
        if period_ns == 0 {
            return Err(TickerError::ZeroPeriod);
        }
        Self::new(period_ns, phase_ns, (now_ns() / period_ns + 1) * period_ns)
    }

    /// The same ticker with another overrun policy.
    pub fn with_overrun_policy(mut self, policy: OverrunPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// The period [ns].
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The overrun policy.
    pub fn overrun_policy(&self) -> OverrunPolicy {
        self.policy
    }

    /// The deadline the next [`Ticker::wait`] targets before the overrun policy applies.
    pub fn next_deadline_ns(&self) -> u64 {
        self.deadline_of(self.next_index)
    }

    fn deadline_of(&self, index: u64) -> u64 {
        self.first_deadline_ns + index * self.period_ns
    }

    /// Decide the next tick given the time now (pure: the state transition of `wait`).
    /// Returns `(index, deadline_ns, skipped)`.
    fn plan(&mut self, now_ns: u64) -> (u64, u64, u64) {
        let candidate = self.deadline_of(self.next_index);
        let (deadline, skipped) = resolve(candidate, self.period_ns, now_ns, self.policy);
        let index = self.next_index + skipped;
        debug_assert_eq!(deadline, self.deadline_of(index));
        self.next_index = index + 1;
        (index, deadline, skipped)
    }

    /// Wake `lead_ns` before the next deadline, for work that should run just before it (the
    /// controller's pre-warm); then call [`Tick::finish_lead`]. The returned tick's
    /// `deadline_ns` is the period's deadline; `woke_ns` and `lateness_ns` are the wake-up's,
    /// against the early target `deadline_ns − lead_ns`: the latency `cyclictest` measures, one
    /// sleep per period as in `cyclictest`. A lead at or above the period is clamped below it.
    pub fn wait_lead(&mut self, lead_ns: u64) -> Tick {
        let lead = lead_ns.min(self.period_ns.saturating_sub(1));
        let (index, deadline_ns, skipped) = self.plan(now_ns().saturating_add(lead));
        let target = deadline_ns.saturating_sub(lead);
        sleep_until(target);
        let woke_ns = now_ns();
        Tick {
            index,
            deadline_ns,
            woke_ns,
            lateness_ns: woke_ns.wrapping_sub(target) as i64,
            skipped,
        }
    }

    /// Sleep until the next deadline and report the wake-up.
    pub fn wait(&mut self) -> Tick {
        let (index, deadline_ns, skipped) = self.plan(now_ns());
        sleep_until(deadline_ns);
        let woke_ns = now_ns();
        Tick {
            index,
            deadline_ns,
            woke_ns,
            // Two's-complement difference: exact for |difference| < 2^63 ns (292 years).
            lateness_ns: woke_ns.wrapping_sub(deadline_ns) as i64,
            skipped,
        }
    }
}

// ------------------------------------------------------------------------------------------
// Small helpers: procfs, formatting
// ------------------------------------------------------------------------------------------

fn read_trimmed(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

/// A `kB` field of `/proc/self/status` (e.g. `"VmSize:"`) [KiB].
fn status_kib(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line[field.len()..].split_whitespace().next()?.parse().ok()
}

/// Whether the process holds capability `bit` in its effective set.
fn has_capability(bit: u32) -> bool {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return false;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|caps| caps & (1 << bit) != 0)
}

/// A kernel CPU list file such as `/sys/devices/system/cpu/online` (`"0-3,5"`).
fn read_cpu_list(path: &str) -> Option<Vec<usize>> {
    parse_cpu_list(&std::fs::read_to_string(path).ok()?)
}

fn parse_cpu_list(s: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    for part in s.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => cpus.extend(a.parse::<usize>().ok()?..=b.parse::<usize>().ok()?),
            None => cpus.push(part.parse().ok()?),
        }
    }
    Some(cpus)
}

/// `[0, 1, 2, 5]` → `"0-2,5"`.
fn fmt_cpu_list(cpus: &[usize]) -> String {
    if cpus.is_empty() {
        return "none".to_owned();
    }
    let mut out = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}-{}", cpus[i], cpus[j])
        } else {
            cpus[i].to_string()
        });
        i = j + 1;
    }
    out.join(",")
}

fn fmt_bytes(b: u64) -> String {
    const KIB: u64 = 1024;
    const MIB: u64 = 1024 * KIB;
    const GIB: u64 = 1024 * MIB;
    if b >= GIB && b.is_multiple_of(GIB) {
        format!("{} GiB", b / GIB)
    } else if b >= MIB {
        if b.is_multiple_of(MIB) {
            format!("{} MiB", b / MIB)
        } else {
            format!("{:.1} MiB", b as f64 / MIB as f64)
        }
    } else if b >= KIB && b.is_multiple_of(KIB) {
        format!("{} KiB", b / KIB)
    } else {
        format!("{b} B")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000; // 1 ms

    // ---- next_deadline: pure, no wall clock ----------------------------------------------

    #[test]
    fn on_time_returns_the_next_grid_deadline() {
        for policy in [OverrunPolicy::SkipToNext, OverrunPolicy::CatchUp] {
            // Woken early in the period, just before, and exactly at the candidate.
            for now in [10_000_000, 10_500_000, 10_999_999, 11_000_000] {
                assert_eq!(next_deadline(10_000_000, P, now, policy), (11_000_000, 0));
            }
        }
    }

    #[test]
    fn slightly_late_returns_the_late_deadline_without_skipping() {
        for policy in [OverrunPolicy::SkipToNext, OverrunPolicy::CatchUp] {
            for late in [1, 20_000, 300_000, P - 1] {
                assert_eq!(next_deadline(10 * P, P, 11 * P + late, policy), (11 * P, 0));
            }
        }
    }

    #[test]
    fn one_period_late_skips_one() {
        assert_eq!(
            next_deadline(10 * P, P, 12 * P, OverrunPolicy::SkipToNext),
            (12 * P, 1)
        );
        assert_eq!(
            next_deadline(10 * P, P, 12 * P, OverrunPolicy::CatchUp),
            (11 * P, 0)
        );
    }

    #[test]
    fn one_and_a_half_periods_late_skips_to_the_next_future_deadline() {
        // Candidate 11P is 1.5P late; 12P is 0.5P late; 13P is the next future one.
        let now = 11 * P + 3 * P / 2;
        assert_eq!(
            next_deadline(10 * P, P, now, OverrunPolicy::SkipToNext),
            (13 * P, 2)
        );
        assert_eq!(
            next_deadline(10 * P, P, now, OverrunPolicy::CatchUp),
            (11 * P, 0)
        );
    }

    #[test]
    fn ten_periods_late() {
        let s = OverrunPolicy::SkipToNext;
        assert_eq!(next_deadline(10 * P, P, 21 * P, s), (21 * P, 10));
        assert_eq!(next_deadline(10 * P, P, 21 * P + 300_000, s), (22 * P, 11));
        assert_eq!(next_deadline(10 * P, P, 21 * P - 1, s), (21 * P, 10));
        assert_eq!(
            next_deadline(10 * P, P, 21 * P + 300_000, OverrunPolicy::CatchUp),
            (11 * P, 0)
        );
    }

    #[test]
    fn skipping_keeps_the_phase_and_never_lands_in_the_past() {
        let phase = 250_000;
        let prev = 7 * P + phase;
        for late_ns in (0..40 * P).step_by(37_123) {
            let now = prev + P + late_ns;
            let (d, skipped) = next_deadline(prev, P, now, OverrunPolicy::SkipToNext);
            assert_eq!(d % P, phase, "off the phase grid");
            assert_eq!(d, prev + (1 + skipped) * P);
            if skipped > 0 {
                assert!(d >= now, "re-anchored into the past");
                assert!(d - now < P, "skipped one too many");
            } else {
                assert!(now < d + P);
            }
        }
    }

    #[test]
    fn no_drift_over_a_million_periods() {
        let start = 123_456_789;
        let period = 1_000_003; // not a round number
        for policy in [OverrunPolicy::SkipToNext, OverrunPolicy::CatchUp] {
            let mut d = start;
            for k in 0..1_000_000u64 {
                // Wake a pseudo-random 0..0.9 periods late: no skip ever.
                let now = d + (k * 7919 % 9) * period / 10;
                let (next, skipped) = next_deadline(d, period, now, policy);
                assert_eq!(skipped, 0);
                d = next;
            }
            assert_eq!(d, start + 1_000_000 * period);
        }
    }

    #[test]
    fn skips_are_accounted_over_a_million_periods() {
        let start = 5 * P;
        let mut d = start;
        let (mut ticks, mut skipped_total) = (0u64, 0u64);
        let mut state = 0x2545_f491_4f6c_dd1du64;
        while d < start + 1_000_000 * P {
            // xorshift: mostly on time, sometimes up to 30 periods late.
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let late = if state.is_multiple_of(50) {
                state % (30 * P)
            } else {
                state % (P / 2)
            };
            let (next, skipped) = next_deadline(d, P, d + P + late, OverrunPolicy::SkipToNext);
            ticks += 1;
            skipped_total += skipped;
            d = next;
        }
        assert!(skipped_total > 0);
        assert_eq!(d, start + (ticks + skipped_total) * P);
    }

    // ---- Ticker state machine driven by a synthetic clock --------------------------------

    #[test]
    fn ticker_indices_and_deadlines_follow_the_grid() {
        let mut t = Ticker::new(P, 200_000, 50 * P).unwrap();
        assert_eq!(t.next_deadline_ns(), 50 * P + 200_000);
        let (i0, d0, s0) = t.plan(49 * P);
        assert_eq!((i0, d0, s0), (0, 50 * P + 200_000, 0));
        let (i1, d1, s1) = t.plan(d0 + 30_000);
        assert_eq!((i1, d1, s1), (1, d0 + P, 0));
        // A 15.3-period stall: the next call re-anchors once, no burst.
        let (i2, d2, s2) = t.plan(d1 + 15 * P + 300_000);
        assert_eq!((i2, d2, s2), (17, d0 + 17 * P, 15));
        let (i3, d3, s3) = t.plan(d2 + 10_000);
        assert_eq!((i3, d3, s3), (18, d0 + 18 * P, 0));
    }

    #[test]
    fn ticker_started_in_the_past_skips_to_the_present() {
        let mut t = Ticker::new(P, 0, 0).unwrap();
        let (i, d, s) = t.plan(1_000 * P + 1);
        assert_eq!((i, d, s), (1_001, 1_001 * P, 1_001));
    }

    #[test]
    fn catch_up_bursts_and_skip_does_not() {
        let stall_end = 10 * P + 5 * P + 100; // woke 5 periods after deadline 10P
        let run = |policy| {
            let mut t = Ticker::new(P, 0, 10 * P)
                .unwrap()
                .with_overrun_policy(policy);
            t.plan(10 * P); // tick 0 at 10P
            // Count the ticks due immediately at the end of the stall.
            let mut immediate = 0;
            loop {
                let (_, d, _) = t.plan(stall_end);
                if d > stall_end {
                    break;
                }
                immediate += 1;
            }
            immediate
        };
        assert_eq!(run(OverrunPolicy::CatchUp), 5);
        assert_eq!(run(OverrunPolicy::SkipToNext), 0);
    }

    #[test]
    fn ticker_rejects_bad_arguments() {
        assert_eq!(Ticker::new(0, 0, 0).unwrap_err(), TickerError::ZeroPeriod);
        assert_eq!(
            Ticker::new(P, P, 0).unwrap_err(),
            TickerError::PhaseNotBelowPeriod {
                phase_ns: P,
                period_ns: P
            }
        );
        assert!(matches!(
            Ticker::new(P, 1, u64::MAX),
            Err(TickerError::StartOverflow { .. })
        ));
        assert_eq!(Ticker::aligned(0, 0).unwrap_err(), TickerError::ZeroPeriod);
    }

    // ---- Real clock: ordering and arithmetic only, never durations -----------------------

    #[test]
    fn now_ns_is_monotonic() {
        let mut prev = now_ns();
        for _ in 0..1000 {
            let t = now_ns();
            assert!(t >= prev);
            prev = t;
        }
    }

    #[test]
    fn a_lead_wakes_before_the_deadline_and_the_cycle_starts_at_it() {
        const LEAD: u64 = 200_000;
        let mut t = Ticker::aligned(P, 300_000).unwrap();
        let first = t.next_deadline_ns();
        let mut prev: Option<Tick> = None;
        for _ in 0..50 {
            let tick = t.wait_lead(LEAD);
            // The deadline stays the period's; the wake-up is measured against the early
            // target and is never before it.
            assert_eq!(tick.deadline_ns, first + tick.index * P);
            assert!(tick.woke_ns >= tick.deadline_ns - LEAD, "{tick:?}");
            assert_eq!(
                tick.lateness_ns as u64,
                tick.woke_ns - (tick.deadline_ns - LEAD)
            );
            let start = tick.finish_lead(LEAD);
            // Not before the deadline, unless the spin hit its bound (the lead).
            assert!(
                start >= tick.deadline_ns || start >= tick.woke_ns + LEAD,
                "{tick:?} {start}"
            );
            if let Some(p) = prev {
                assert_eq!(tick.index, p.index + 1 + tick.skipped);
            }
            prev = Some(tick);
        }
        // A lead of a whole period or more is clamped below it (no skipped period by itself).
        let mut t = Ticker::aligned(P, 0).unwrap();
        let tick = t.wait_lead(5 * P);
        assert!(tick.woke_ns + P > tick.deadline_ns, "{tick:?}");
    }

    #[test]
    fn ticker_smoke_50_ticks_at_1_ms() {
        for policy in [OverrunPolicy::SkipToNext, OverrunPolicy::CatchUp] {
            let mut t = Ticker::aligned(P, 100_000)
                .unwrap()
                .with_overrun_policy(policy);
            let first = t.next_deadline_ns();
            assert_eq!(first % P, 100_000);
            let mut prev: Option<Tick> = None;
            for _ in 0..50 {
                let tick = t.wait();
                assert!(tick.woke_ns >= tick.deadline_ns, "{tick:?}");
                assert!(tick.lateness_ns >= 0);
                assert_eq!(tick.lateness_ns as u64, tick.woke_ns - tick.deadline_ns);
                assert_eq!(tick.deadline_ns, first + tick.index * P);
                match prev {
                    None => assert_eq!(tick.index, tick.skipped),
                    Some(p) => {
                        // Exactly one period apart, unless this VM stalled ≥ 1 ms and the
                        // skip policy (counted) re-anchored.
                        assert_eq!(tick.index, p.index + 1 + tick.skipped);
                        assert_eq!(tick.deadline_ns - p.deadline_ns, (1 + tick.skipped) * P);
                        assert!(tick.woke_ns >= p.woke_ns);
                    }
                }
                if policy == OverrunPolicy::CatchUp {
                    assert_eq!(tick.skipped, 0);
                }
                prev = Some(tick);
            }
        }
    }

    // ---- Configuration ---------------------------------------------------------------------

    #[test]
    fn config_defaults_and_toml() {
        let d = RtConfig::default();
        assert_eq!(d.cpu, Some(1));
        assert_eq!(d.fifo_priority, Some(80));
        assert!(d.lock_memory && d.hold_dma_latency && !d.strict);
        assert_eq!(d.prefault_stack_bytes, 256 * 1024);
        assert_eq!(d.prefault_heap_bytes, 8 * 1024 * 1024);
        assert_eq!(d.validate(), Ok(()));

        let empty: RtConfig = toml::from_str("").unwrap();
        assert_eq!(empty, d);
        let c: RtConfig =
            toml::from_str("cpu = \"none\"\nfifo_priority = false\nstrict = true").unwrap();
        assert_eq!((c.cpu, c.fifo_priority, c.strict), (None, None, true));
        let c: RtConfig = toml::from_str("cpu = 0\nfifo_priority = 49").unwrap();
        assert_eq!((c.cpu, c.fifo_priority), (Some(0), Some(49)));

        // Round trips, also with None.
        for cfg in [
            d.clone(),
            RtConfig {
                cpu: None,
                fifo_priority: None,
                ..d.clone()
            },
        ] {
            let text = toml::to_string(&cfg).unwrap();
            assert_eq!(toml::from_str::<RtConfig>(&text).unwrap(), cfg, "{text}");
        }

        assert!(
            toml::from_str::<RtConfig>("cpus = 1").is_err(),
            "unknown key accepted"
        );
        assert!(toml::from_str::<RtConfig>("fifo_priority = 300").is_err());
        assert!(toml::from_str::<RtConfig>("cpu = -1").is_err());
        assert!(toml::from_str::<RtConfig>("cpu = \"first\"").is_err());
        assert!(toml::from_str::<RtConfig>("cpu = true").is_err());

        let bad = RtConfig {
            fifo_priority: Some(0),
            ..d.clone()
        };
        assert_eq!(bad.validate(), Err(RtConfigError::FifoPriority(0)));
        let bad = RtConfig {
            cpu: Some(4096),
            ..d
        };
        assert_eq!(bad.validate(), Err(RtConfigError::Cpu(4096)));
    }

    // ---- Setup: error paths (need no privilege) ------------------------------------------

    /// Nothing: every step off.
    fn nothing() -> RtConfig {
        RtConfig {
            cpu: None,
            fifo_priority: None,
            lock_memory: false,
            prefault_stack_bytes: 0,
            prefault_heap_bytes: 0,
            hold_dma_latency: false,
            strict: false,
        }
    }

    /// Run `f` on a fresh thread (its affinity and policy end with it).
    fn on_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
        std::thread::spawn(f).join().unwrap()
    }

    #[test]
    fn nothing_requested_is_all_ok() {
        let r = on_thread(|| setup_current_thread(&nothing()).unwrap());
        assert!(r.steps.is_empty() && r.all_ok() && r.warnings().is_empty());
        assert!(
            r.summary().starts_with("not pinned, SCHED_"),
            "{}",
            r.summary()
        );
        assert!(
            r.summary()
                .ends_with("memory not locked, DMA latency not held")
        );
    }

    #[test]
    fn missing_cpu_is_reported_not_fatal() {
        let cfg = RtConfig {
            cpu: Some(999),
            ..nothing()
        };
        let r = on_thread(move || setup_current_thread(&cfg).unwrap());
        let s = r.step(step::AFFINITY).unwrap();
        assert!(!s.ok);
        assert!(s.detail.contains("CPU 999 does not exist"), "{}", s.detail);
        assert_eq!(r.pinned_cpu(), None);
        let w = r.warnings();
        assert_eq!(w.len(), 1);
        assert!(w[0].starts_with("rt: affinity failed: CPU 999"), "{}", w[0]);
        assert!(r.summary().contains("not pinned") && r.summary().contains("failed: affinity"));
    }

    #[test]
    fn strict_returns_the_first_failure() {
        let cfg = RtConfig {
            cpu: Some(999),
            fifo_priority: Some(0),
            strict: true,
            ..nothing()
        };
        let e = on_thread(move || setup_current_thread(&cfg).unwrap_err());
        let RtError::Strict {
            step: failed_step,
            detail,
        } = &e;
        assert_eq!(*failed_step, step::AFFINITY);
        assert!(detail.contains("999"));
        assert!(
            e.to_string()
                .starts_with("real-time setup step `affinity` failed")
        );
    }

    #[test]
    fn out_of_range_priority_is_a_failure_and_leaves_the_policy() {
        for prio in [0u8, 100, 255] {
            let cfg = RtConfig {
                fifo_priority: Some(prio),
                ..nothing()
            };
            let (r, before) = on_thread(move || {
                let before = policy_of_current_thread();
                (setup_current_thread(&cfg).unwrap(), before)
            });
            let s = r.step(step::SCHED_FIFO).unwrap();
            assert!(!s.ok && s.detail.contains("outside 1..=99"), "{}", s.detail);
            assert_eq!(r.policy(), (before.0.as_str(), before.1));
        }
    }

    #[test]
    fn stack_prefault_checks_the_room_left() {
        let cfg = RtConfig {
            prefault_stack_bytes: 1024 * 1024,
            ..nothing()
        };
        let r = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(move || setup_current_thread(&cfg).unwrap())
            .unwrap()
            .join()
            .unwrap();
        let s = r.step(step::PREFAULT_STACK).unwrap();
        assert!(
            !s.ok && s.detail.contains("larger stack_size"),
            "{}",
            s.detail
        );

        let cfg = RtConfig {
            prefault_stack_bytes: 256 * 1024,
            ..nothing()
        };
        let r = std::thread::Builder::new()
            .stack_size(1024 * 1024)
            .spawn(move || setup_current_thread(&cfg).unwrap())
            .unwrap()
            .join()
            .unwrap();
        assert!(r.all_ok(), "{:?}", r.steps);

        // The largest prefault the check allows must not overflow the stack.
        let r = std::thread::Builder::new()
            .stack_size(2 * 1024 * 1024)
            .spawn(|| {
                let left = stack_left_bytes().unwrap();
                let max = (left - STACK_RESERVE_BYTES) / 65 * 64 - 4096;
                let cfg = RtConfig {
                    prefault_stack_bytes: max,
                    ..nothing()
                };
                setup_current_thread(&cfg).unwrap()
            })
            .unwrap()
            .join()
            .unwrap();
        assert!(r.all_ok(), "{:?}", r.steps);
    }

    #[test]
    fn heap_prefault_runs() {
        let cfg = RtConfig {
            prefault_heap_bytes: 1024 * 1024 + 123,
            ..nothing()
        };
        let r = on_thread(move || setup_current_thread(&cfg).unwrap());
        let s = r.step(step::PREFAULT_HEAP).unwrap();
        assert!(s.detail.contains("1.0 MiB"), "{}", s.detail);
        if cfg!(target_env = "gnu") {
            assert!(s.ok, "{}", s.detail);
        }
    }

    #[test]
    fn helpers() {
        assert_eq!(parse_cpu_list("0-1\n"), Some(vec![0, 1]));
        assert_eq!(parse_cpu_list("0,2-4,7"), Some(vec![0, 2, 3, 4, 7]));
        assert_eq!(parse_cpu_list("x"), None);
        assert_eq!(fmt_cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(fmt_cpu_list(&[]), "none");
        assert_eq!(fmt_bytes(8 * 1024 * 1024), "8 MiB");
        assert_eq!(fmt_bytes(256 * 1024), "256 KiB");
        assert_eq!(fmt_bytes(1000), "1000 B");
        assert!(status_kib("VmSize:").is_some_and(|k| k > 0));
        assert!(DmaLatencyGuard::request_at(Path::new("/nonexistent/dma"), 0).is_err());
    }

    // ---- Setup: the real thing (skips what is not permitted) -----------------------------

    /// The last CPU this thread may run on (CPU 1 on the 2-core VM).
    fn some_allowed_cpu() -> usize {
        core_affinity::get_core_ids().unwrap().last().unwrap().id
    }

    #[test]
    fn fifo_setup_in_a_spawned_thread() {
        let main_before = policy_of_current_thread();
        let cpu = some_allowed_cpu();
        let cfg = RtConfig {
            cpu: Some(cpu),
            fifo_priority: Some(80),
            prefault_stack_bytes: 64 * 1024,
            hold_dma_latency: true,
            ..nothing()
        };
        let (r, inside) = on_thread(move || {
            let r = setup_current_thread(&cfg).unwrap();
            (r, policy_of_current_thread())
        });
        println!("fifo_setup_in_a_spawned_thread: {}", r.summary());
        assert_eq!(r.pinned_cpu(), Some(cpu), "{:?}", r.steps);
        let fifo = r.step(step::SCHED_FIFO).unwrap();
        if fifo.ok {
            assert_eq!(inside, ("SCHED_FIFO".to_owned(), 80));
            assert_eq!(r.policy(), ("SCHED_FIFO", 80));
            assert!(
                r.summary()
                    .starts_with(&format!("pinned to CPU {cpu}, SCHED_FIFO 80"))
            );
        } else {
            println!(
                "note: SCHED_FIFO not permitted here, skipped: {}",
                fifo.detail
            );
            assert_eq!(inside, main_before);
        }
        match r.dma_latency() {
            Some(g) => {
                assert_eq!(g.requested_us(), 0);
                assert_eq!(g.system_target_us(), Some(0));
            }
            None => println!("note: {}", r.warnings().join("; ")),
        }
        // The test thread itself never changed.
        assert_eq!(policy_of_current_thread(), main_before);
    }

    const CHILD_ENV: &str = "EHACTL_RT_SETUP_CHILD";

    /// The full default setup, `mlockall` included, in a child process (`mlockall` and
    /// malloc tuning are process-wide and permanent): re-runs this test binary on
    /// [`child_full_setup`] only.
    #[test]
    fn full_setup_in_a_child_process() {
        let module = module_path!()
            .split_once("::")
            .map_or(module_path!(), |(_, m)| m);
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                &format!("{module}::child_full_setup"),
                "--exact",
                "--nocapture",
            ])
            .args(["--test-threads", "1"])
            .env(CHILD_ENV, "1")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        println!("{stdout}");
        assert!(
            out.status.success(),
            "child failed: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains("child summary:"),
            "the child test did not run: {stdout}"
        );
    }

    /// Only does something when started by [`full_setup_in_a_child_process`].
    #[test]
    fn child_full_setup() {
        if std::env::var_os(CHILD_ENV).is_none() {
            return;
        }
        let cpu = some_allowed_cpu();
        let cfg = RtConfig {
            cpu: Some(cpu),
            ..RtConfig::default()
        };
        let r = std::thread::spawn(move || {
            let r = setup_current_thread(&cfg).unwrap();
            // A few real ticks under whatever policy we got (sleeps; never spins).
            let mut t = Ticker::aligned(P, 0).unwrap();
            let ticks: Vec<Tick> = (0..20).map(|_| t.wait()).collect();
            for w in ticks.windows(2) {
                assert_eq!(w[1].deadline_ns - w[0].deadline_ns, (1 + w[1].skipped) * P);
            }
            // Allocations after mlockall still work (the limit was checked).
            let v = vec![1u8; 32 * 1024 * 1024];
            assert_eq!(std::hint::black_box(&v)[12345], 1);
            r
        })
        .join()
        .unwrap();
        for s in &r.steps {
            println!("child step {}: ok={} {}", s.name, s.ok, s.detail);
        }
        for w in r.warnings() {
            println!("child warning: {w}");
        }
        println!("child summary: {}", r.summary());
        assert_eq!(r.pinned_cpu(), Some(cpu));
        assert!(r.step(step::PREFAULT_STACK).unwrap().ok);
        if r.memory_locked() {
            assert!(status_kib("VmLck:").is_some_and(|k| k > 0));
        }
    }
}
