//! Preparing the real-time thread and the process: [`setup_current_thread`] pins the thread,
//! makes it `SCHED_FIFO`, locks and prefaults memory, tunes malloc and holds
//! `/dev/cpu_dma_latency`, recording each step in an [`RtReport`]; [`RtConfig`] says which
//! steps to take (`[rt]` in the TOML presets).
//!
//! The system calls are in `sys`, the `/proc` and `/sys` reads in `procfs`.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::os::unix::fs::FileExt as _;
use std::path::Path;

use serde::{Deserialize, Serialize};
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

use super::procfs::{
    fmt_bytes, fmt_cpu_list, has_capability, read_cpu_list, read_trimmed, status_kib,
};
use super::sys::{self, STACK_CHUNK_BYTES};

/// The PM-QoS device that holds the CPUs out of deep idle states while it is open.
pub const DMA_LATENCY_PATH: &str = "/dev/cpu_dma_latency";

/// Size of `cpu_set_t` in CPUs: `core_affinity` indexes a fixed set of this size.
const CPU_SETSIZE: usize = 1024;

/// Stack kept free below the prefaulted region (frames of the caller, signal handlers).
const STACK_RESERVE_BYTES: usize = 64 * 1024;

/// Heap prefault allocation unit: below glibc's default mmap threshold (128 KiB), so the
/// chunks come from (and return to) the thread's malloc arena even without [`tune_malloc`].
const HEAP_CHUNK_BYTES: usize = 64 * 1024;

/// Head-room demanded above the current address space before locking under a finite
/// `RLIMIT_MEMLOCK`: one more glibc arena reservation (64 MiB) plus thread stacks and
/// shared-memory mappings created later (each of which is locked, and counted, under
/// `MCL_FUTURE`).
const MEMLOCK_MARGIN_BYTES: u64 = 128 * 1024 * 1024;

/// `CAP_IPC_LOCK`: a process holding it may lock memory beyond `RLIMIT_MEMLOCK`.
pub(super) const CAP_IPC_LOCK_BIT: u32 = 14;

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
    /// Stack touched below the caller's frame, so later calls do not fault \[bytes\].
    /// Default 256 KiB.
    pub prefault_stack_bytes: usize,
    /// Heap allocated, touched and freed (kept by malloc) so later allocations do not fault
    /// \[bytes\]. Default 8 MiB.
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
    let (policy, prio) = sys::raw_policy_of_current_thread();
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
pub(super) fn set_fifo(prio: u8) -> Result<String, String> {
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
    let (policy, got) = sys::raw_policy_of_current_thread();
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
    let lim = match sys::getrlimit(libc::RLIMIT_MEMLOCK) {
        Ok(lim) => lim,
        Err(err) => {
            return Err(format!(
                "getrlimit(RLIMIT_MEMLOCK) failed ({err}); not locking"
            ));
        }
    };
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
    // The limit was checked above, so later allocations stay within it.
    if let Err(err) = sys::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) {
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
    sys::touch_stack(bytes.div_ceil(STACK_CHUNK_BYTES));
    Ok(format!(
        "touched {} of stack ({} were left)",
        fmt_bytes(bytes as u64),
        fmt_bytes(left as u64)
    ))
}

/// Stack between the current frame and the lowest usable address of the calling thread.
fn stack_left_bytes() -> Option<usize> {
    let low = sys::current_thread_stack_low()?;
    let here = std::hint::black_box(0u8);
    let sp = std::ptr::addr_of!(here) as usize;
    sp.checked_sub(low)
}

/// Tune malloc so freed memory stays in the heap, then allocate, touch and free `bytes`.
fn prefault_heap(bytes: usize) -> Result<String, String> {
    let tuned = tune_malloc();
    let page = sys::page_size();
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
            // Once per process, through this OnceLock (see `sys::mallopt`).
            let trim = sys::mallopt(libc::M_TRIM_THRESHOLD, -1);
            let mmap = sys::mallopt(libc::M_MMAP_MAX, 0);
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
        /// The requested maximum latency \[µs\].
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

    /// The value this guard requested \[µs\].
    pub fn requested_us(&self) -> i32 {
        self.requested_us
    }

    /// The system-wide target now in force (the minimum over all requests) \[µs\], if the
    /// device can be read back.
    pub fn system_target_us(&self) -> Option<i32> {
        let mut b = [0u8; 4];
        self.file.read_exact_at(&mut b, 0).ok()?;
        Some(i32::from_ne_bytes(b))
    }
}

#[cfg(test)]
mod tests;
