//! Real-time plumbing of the controller's cycle thread (docs/design.md §2, §6): CPU pinning,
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
//! Sleeping and spinning: [`Ticker::wait`] and [`sleep_until_ns`] only sleep. The controller's
//! timer loop does spin, boundedly: it sleeps once per period with [`Ticker::wait_lead`], to the
//! pre-warm lead (`prewarm_us`) before the deadline, does its pre-warm work, and then spins
//! what is left of the lead with [`Tick::finish_lead`] — never longer than the lead, even if
//! the clock misbehaves. Nothing spins without such a bound: this kernel throttles real-time
//! threads (`sched_rt_runtime_us`), and a `SCHED_FIFO` thread that keeps spinning is stopped
//! for ~50 ms every second.
//!
//! * [`wake::Wake`]: the triggered controller's wake-up — one absolute sleep to just before
//!   the learnt arrival instant, a spin on the subscriber bounded by `spin_us`, the event after
//!   the bound.
//! * [`handoff::Handoff`] hands a boxed value (a prepared parameter change) to the real-time
//!   thread and back without a lock, an allocation or a free on that thread.
//!
//! Only this module and `ipc` touch the OS; every `unsafe` block of this module is in `sys`
//! (the system calls) or `handoff` (the boxes moved by atomic swaps), each with a `// SAFETY:`
//! note.

// `setup`: the thread and process setup, its configuration and report; `clock`: the clock
// and the ticker; `procfs`: the `/proc` and `/sys` readers; `sys`: the system calls (every
// `unsafe` block of rt, each with its `// SAFETY:` note); `signals`: the stop signals an
// orchestrating process catches; `check`: `ehactl check-rt`.
pub mod check;
mod clock;
pub mod handoff;
mod procfs;
mod setup;
mod signals;
mod sys;
pub mod wake;

pub use clock::{OverrunPolicy, Tick, Ticker, TickerError, next_deadline, now_ns, sleep_until_ns};
pub use procfs::rss_bytes;
pub use setup::{
    DMA_LATENCY_PATH, DmaLatencyError, DmaLatencyGuard, RtConfig, RtConfigError, RtError, RtReport,
    StepOutcome, policy_of_current_thread, setup_current_thread, step,
};
pub use signals::{SIGKILL, SIGTERM, STOP_SIGNALS, StopSignals, signal_name, stop_flag};
pub use sys::{die_with_parent, process_cpu_ns, send_signal, terminate};
