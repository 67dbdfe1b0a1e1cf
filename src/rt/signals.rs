//! The signals that ask a process to stop (SIGINT, SIGTERM, SIGHUP): caught once per process
//! by an orchestrator ([`StopSignals`]), whose handler (signal-hook, async-signal-safe) only
//! stores the signal's number, which it polls between its waits; and by a real-time process
//! ([`stop_flag`]), whose loop reads the flag at its cycle boundary.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// The signals that stop a run, by number.
pub const STOP_SIGNALS: [i32; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// SIGKILL's number (for the exit status of a child killed after its grace).
pub const SIGKILL: i32 = libc::SIGKILL;

/// SIGTERM's number.
pub const SIGTERM: i32 = libc::SIGTERM;

static CAUGHT: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// The stop signals caught by this process: the number of the newest one, 0 before any.
#[derive(Clone, Copy, Debug)]
pub struct StopSignals(&'static AtomicUsize);

impl StopSignals {
    /// Catch SIGINT, SIGTERM and SIGHUP from now on (once per process; later calls share
    /// the first one's handlers).
    pub fn install() -> std::io::Result<Self> {
        if let Some(f) = CAUGHT.get() {
            return Ok(Self(f));
        }
        let flag = Arc::new(AtomicUsize::new(0));
        for sig in STOP_SIGNALS {
            signal_hook::flag::register_usize(sig, Arc::clone(&flag), sig as usize)?;
        }
        Ok(Self(CAUGHT.get_or_init(|| flag)))
    }

    /// The newest stop signal caught, if any.
    pub fn caught(&self) -> Option<i32> {
        match self.0.load(Ordering::Relaxed) {
            0 => None,
            n => i32::try_from(n).ok(),
        }
    }
}

/// A flag that SIGINT, SIGTERM and SIGHUP set from now on (the loops of the controller, the
/// plant, the bridge and the fake driver poll it at their cycle boundary). Not real-time.
pub fn stop_flag() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in STOP_SIGNALS {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    Ok(stop)
}

/// A signal's name (`SIGINT`), or `signal N`.
pub fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGHUP => "SIGHUP".into(),
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGKILL => "SIGKILL".into(),
        n => format!("signal {n}"),
    }
}
