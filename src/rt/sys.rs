//! The system calls of [`crate::rt`]: every `unsafe` block of the module is in this file, so
//! there is one place to review them. Each wrapper is safe to call, does one call (or one
//! tightly coupled pair), and leaves the decisions — retries, fallbacks, what a failure means
//! — to its caller in `setup`, `clock` or `check`.
//!
//! Every `unsafe` block carries a `// SAFETY:` note saying why it is sound; the clippy lint
//! below refuses one without.

#![allow(unsafe_code)]
#![deny(clippy::undocumented_unsafe_blocks)]

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// One recursion level of the stack prefault ([`touch_stack`]).
pub(super) const STACK_CHUNK_BYTES: usize = 16 * 1024;

// ------------------------------------------------------------------------------------------
// The clock
// ------------------------------------------------------------------------------------------

/// `clock_gettime(CLOCK_MONOTONIC)` [ns].
#[inline]
pub(super) fn monotonic_now_ns() -> u64 {
    // SAFETY: `timespec` is a plain C struct of integers, for which all-zero is valid.
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    // SAFETY: `ts` is a live, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// CPU time this process has used, all threads (`CLOCK_PROCESS_CPUTIME_ID`) \[ns\].
pub fn process_cpu_ns() -> u64 {
    // SAFETY: `timespec` is a plain C struct of integers, for which all-zero is valid.
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    // SAFETY: `ts` is a live, writable timespec; the process CPU clock exists on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// One `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to `deadline_ns`; returns its result
/// (0, or an error number such as `EINTR`). The caller retries.
#[inline]
pub(super) fn monotonic_sleep_until_ns(deadline_ns: u64) -> libc::c_int {
    // SAFETY: as in `monotonic_now_ns`.
    let mut ts: libc::timespec = unsafe { std::mem::zeroed() };
    ts.tv_sec = (deadline_ns / NS_PER_S) as libc::time_t;
    ts.tv_nsec = (deadline_ns % NS_PER_S) as _;
    // SAFETY: `ts` is a valid, normalised timespec that outlives the call; the remaining
    // time pointer may be null with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    }
}

// ------------------------------------------------------------------------------------------
// Processes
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

/// Send signal `sig` to process `pid`. Returns whether it was delivered.
pub fn send_signal(pid: u32, sig: libc::c_int) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    // SAFETY: kill(2) only sends a signal; it reads no memory of ours.
    unsafe { libc::kill(pid, sig) == 0 }
}

/// Make the child `cmd` will start end with SIGTERM (a signal it handles: it writes its
/// outputs) when the thread that spawns it ends: `prctl(PR_SET_PDEATHSIG, SIGTERM)` between
/// fork and exec. The death signal follows the parent *thread*, not the process, so spawn from
/// the thread that lives for the whole run (the orchestrator's main thread). A parent that
/// died between the fork and the prctl would never send it: the hook then checks that the
/// parent is still this process and ends the child at once (status 143) if not.
pub fn die_with_parent(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt as _;
    // SAFETY: getpid takes no arguments and cannot fail.
    let parent = unsafe { libc::getpid() };
    let hook = move || -> std::io::Result<()> {
        // SAFETY: prctl(PR_SET_PDEATHSIG) only stores a signal number in the calling process;
        // getppid cannot fail; _exit ends the child without running anything of the parent's
        // copied state. All three are async-signal-safe, as the forked child requires.
        unsafe {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                libc::_exit(128 + libc::SIGTERM);
            }
        }
        Ok(())
    };
    // SAFETY: the hook runs in the forked child before exec; it allocates nothing, takes no
    // lock and calls only the async-signal-safe functions above (io::Error::last_os_error
    // only reads errno into an integer).
    unsafe { cmd.pre_exec(hook) };
}

/// The effective user id of the process.
pub(super) fn geteuid() -> libc::uid_t {
    // SAFETY: geteuid takes no arguments and cannot fail.
    unsafe { libc::geteuid() }
}

// ------------------------------------------------------------------------------------------
// Scheduling
// ------------------------------------------------------------------------------------------

/// `(policy, priority)` of the calling thread; `(-1, 0)` if it cannot be read.
pub(super) fn raw_policy_of_current_thread() -> (libc::c_int, i32) {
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

// ------------------------------------------------------------------------------------------
// Memory
// ------------------------------------------------------------------------------------------

/// `getrlimit(resource)`; the OS error (read at once) if it fails.
pub(super) fn getrlimit(resource: libc::__rlimit_resource_t) -> std::io::Result<libc::rlimit> {
    // SAFETY: `rlimit` is a plain C struct of integers, for which all-zero is valid.
    let mut lim: libc::rlimit = unsafe { std::mem::zeroed() };
    // SAFETY: `lim` is a live, writable `rlimit`; `resource` is one of libc's constants.
    if unsafe { libc::getrlimit(resource, &mut lim) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(lim)
}

/// `mlockall(flags)`; the OS error (read at once) if it fails.
///
/// Sound whatever the flags; whether locking is *wise* (a later allocation beyond a finite
/// `RLIMIT_MEMLOCK` under `MCL_FUTURE` aborts the process) is the caller's to check.
pub(super) fn mlockall(flags: libc::c_int) -> std::io::Result<()> {
    // SAFETY: mlockall only changes whether our pages may be swapped (and, with MCL_FUTURE,
    // those of later mappings); it takes only flags and reads or writes no memory of ours.
    if unsafe { libc::mlockall(flags) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// `munlockall()`: undoes [`mlockall`].
pub(super) fn munlockall() {
    // SAFETY: as for `mlockall`: only the pages' lock state changes.
    unsafe { libc::munlockall() };
}

/// The lowest usable address of the calling thread's stack, or `None` if it cannot be read.
pub(super) fn current_thread_stack_low() -> Option<usize> {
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
    Some(low as usize)
}

/// Recursively touch `chunks` stack frames of [`STACK_CHUNK_BYTES`] each.
#[inline(never)]
pub(super) fn touch_stack(chunks: usize) {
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

/// glibc's `mallopt(param, value)`; returns its result (1 on success).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
pub(super) fn mallopt(param: libc::c_int, value: libc::c_int) -> libc::c_int {
    // SAFETY: mallopt stores one integer in glibc's malloc parameters under the main arena's
    // lock (initialising malloc first if needed; any other thread was itself created with
    // malloc, so no concurrent first-time initialisation is possible). Other threads read
    // these word-sized settings without that lock, which glibc documents as
    // `MT-Unsafe const:mallopt`: a benign race (they see the old or the new value). The one
    // caller, `setup::tune_malloc`, does it once per process through a OnceLock.
    unsafe { libc::mallopt(param, value) }
}

/// The page size [bytes]; 4096 if it cannot be read.
pub(super) fn page_size() -> usize {
    // SAFETY: sysconf only reads a system constant.
    let p = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    usize::try_from(p).ok().filter(|&p| p > 0).unwrap_or(4096)
}
