//! The two system calls of [`super::root`]: the effective user and whether it may write a
//! folder. As in `rt::sys`, every `unsafe` of this module is here, with its reason.

#![allow(unsafe_code)]

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::Path;

/// The effective user id of this process.
pub(super) fn euid() -> u32 {
    // SAFETY: geteuid takes no arguments and cannot fail.
    unsafe { libc::geteuid() }
}

/// Whether the running user may enter and create files in `dir` (faccessat with the
/// effective ids, as the kernel checks a later open).
pub(super) fn may_write(dir: &Path) -> bool {
    let Ok(c) = CString::new(dir.as_os_str().as_bytes()) else {
        return false;
    };
    // SAFETY: `c` is a NUL-terminated path that outlives the call; faccessat only reads it.
    unsafe {
        libc::faccessat(
            libc::AT_FDCWD,
            c.as_ptr(),
            libc::W_OK | libc::X_OK,
            libc::AT_EACCESS,
        ) == 0
    }
}

/// What [`wait_readable`] saw.
pub(super) enum Readable {
    /// The descriptor has data.
    Yes,
    /// The timeout passed.
    TimedOut,
    /// A signal interrupted the wait.
    Interrupted,
    /// ppoll failed otherwise (errno).
    Failed(i32),
}

/// Waits until `fd` is readable or `timeout` has passed: `ppoll`, whose timeout is an
/// hrtimer (nanosecond resolution, plus the thread's timer slack), unlike a socket's
/// `SO_RCVTIMEO`, which the kernel counts in scheduler ticks. Allocates nothing.
pub(super) fn wait_readable(
    fd: &iceoryx2::prelude::FileDescriptor,
    timeout: std::time::Duration,
) -> Readable {
    // SAFETY: the descriptor stays owned by the listener, which outlives this call; it is
    // only polled, never closed or read here.
    let raw = unsafe { fd.native_handle() };
    let mut pfd = libc::pollfd {
        fd: raw,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    // SAFETY: `pfd` and `ts` are valid for the call and the count is 1; no signal mask.
    let n = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    match n {
        0 => Readable::TimedOut,
        n if n > 0 => Readable::Yes,
        _ => match std::io::Error::last_os_error().raw_os_error() {
            Some(libc::EINTR) => Readable::Interrupted,
            e => Readable::Failed(e.unwrap_or(0)),
        },
    }
}
