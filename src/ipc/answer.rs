//! Waiting for the answer to one frame: the plant and the bridge wait for the controller's
//! command for sample k, the fake driver for the bridge's command datagram. The policy — how
//! long to spin, when to read the clock, when to yield or sleep, when to give up — is written
//! once here; what "an answer" is, and the clock, are the caller's.
//!
//! No iceoryx2 and no clock of its own: the caller supplies a `poll` closure (receive, decide
//! whether it is the answer), a `clock` (`CLOCK_MONOTONIC` in the processes, a counter in
//! tests) and an `idle` hook run at every clock check (the plant and the bridge refresh their
//! publisher's connections there, so a controller that attached late still gets the frame).
//! The only system calls made here are the pauses of [`Pause`]; the loop allocates nothing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What a spinning wait does at each clock check, once the deadline has not passed yet.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pause {
    /// `sched_yield`: let others run (lockstep runs SCHED_OTHER, and its peer may share the
    /// CPU).
    Yield,
    /// Sleep this long \[ns\] (under SCHED_FIFO a spinning thread is throttled by the kernel).
    SleepNs(u64),
}

/// How to wait for the answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitPolicy {
    /// Poll without blocking (`poll(0)`), checking the stop flag after every poll; every
    /// `check_every` polls read the clock and give up past the deadline; once `busy_ns` have
    /// passed since the wait began, each check also runs `idle` and pauses. (`idle` refreshes
    /// the publisher's connections, a scan of the service's state: run at every check of a busy
    /// spin, every few µs, it slowed the plant enough to lose samples.)
    Spin {
        /// Polls between clock checks (at least 1).
        check_every: u32,
        /// What to do at a clock check.
        pause: Pause,
        /// How long from the start of the wait the checks do not pause (a busy spin: the
        /// answer usually comes within it, and a pause's wake-up would add its own lateness
        /// to the answer's) \[ns\].
        busy_ns: u64,
    },
    /// Read the clock and the stop flag first, then let the poll block for the time left, in
    /// slices of at most `slice_ns` so a stop request is seen (`poll(ns)` must return within
    /// `ns`). For a socket with a receive timeout.
    Block {
        /// The longest single blocking poll \[ns\].
        slice_ns: u64,
    },
}

impl WaitPolicy {
    /// The plant's and the bridge's spin: in lockstep, yield every 512 polls (no clock keeps
    /// the pace, the peer may need the CPU); on a clock of `period_ns`, spin without pausing
    /// for [`answer_busy_ns`] then sleep 10 µs every 64 polls.
    pub const fn spin(lockstep: bool, period_ns: u64) -> Self {
        if lockstep {
            WaitPolicy::Spin {
                check_every: 512,
                pause: Pause::Yield,
                busy_ns: 0,
            }
        } else {
            WaitPolicy::Spin {
                check_every: 64,
                pause: Pause::SleepNs(10_000),
                busy_ns: answer_busy_ns(period_ns),
            }
        }
    }

    /// The fake driver's blocking receive, in slices of at most 100 ms.
    pub const BLOCK_100_MS: Self = WaitPolicy::Block {
        slice_ns: 100_000_000,
    };
}

/// How long a peer on a clock of `period_ns` spins for an answer without pausing: a quarter
/// of the period, at most 250 µs \[ns\]. A `SCHED_FIFO` thread so keeps at least three
/// quarters of each period for others on its CPU, and the answers that come within it (the
/// controller's wake-up plus its compute, tens of µs at p99 here) are seen at the next poll
/// rather than a sleep's wake-up later.
pub const fn answer_busy_ns(period_ns: u64) -> u64 {
    let q = period_ns / 4;
    if q < 250_000 { q } else { 250_000 }
}

/// The pace of a polling loop: every `check_every`-th poll a check is due (the caller reads
/// its clock, then [`Pacer::pause`]s), the others spin once. [`wait_for_answer`] paces with it,
/// and so does the lockstep controller while it waits for a frame between its own duties.
#[derive(Clone, Copy, Debug)]
pub struct Pacer {
    check_every: u32,
    pause: Pause,
    polls: u32,
}

impl Pacer {
    /// A check every `check_every` polls (at least 1), pausing as `pause` says.
    pub const fn new(check_every: u32, pause: Pause) -> Self {
        Self {
            check_every: if check_every == 0 { 1 } else { check_every },
            pause,
            polls: 0,
        }
    }

    /// The pace of the lockstep [`WaitPolicy::spin`] (no busy window: it pauses at every
    /// check).
    pub const fn lockstep() -> Self {
        match WaitPolicy::spin(true, 0) {
            WaitPolicy::Spin {
                check_every, pause, ..
            } => Self::new(check_every, pause),
            WaitPolicy::Block { .. } => Self::new(1, Pause::Yield),
        }
    }

    /// One poll done: true when a check is due; otherwise it spins once. Real-time path.
    #[inline]
    pub fn due(&mut self) -> bool {
        self.polls = self.polls.wrapping_add(1);
        if self.polls.is_multiple_of(self.check_every) {
            true
        } else {
            std::hint::spin_loop();
            false
        }
    }

    /// Yield or sleep, as the pause says (a system call). Real-time path.
    #[inline]
    pub fn pause(&self) {
        match self.pause {
            Pause::Yield => std::thread::yield_now(),
            Pause::SleepNs(ns) => std::thread::sleep(Duration::from_nanos(ns)),
        }
    }
}

/// How a wait ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Waited<T> {
    /// The poll returned the answer.
    Answer(T),
    /// The deadline passed without one.
    GaveUp,
    /// The stop flag was set.
    Stopped,
}

/// Wait for the answer until `give_up_ns` (on `clock`'s scale) or `stop`, as `policy` says.
/// `poll(block_ns)` looks once (blocking at most `block_ns`; 0 under [`WaitPolicy::Spin`])
/// and returns `Some` when it has the answer; its error ends the wait at once.
///
/// Real-time path: no allocation; the only system calls are the policy's pauses (and whatever
/// `poll`, `clock` and `idle` make).
pub fn wait_for_answer<T, E>(
    policy: WaitPolicy,
    give_up_ns: u64,
    stop: &AtomicBool,
    mut clock: impl FnMut() -> u64,
    mut poll: impl FnMut(u64) -> Result<Option<T>, E>,
    mut idle: impl FnMut(),
) -> Result<Waited<T>, E> {
    match policy {
        WaitPolicy::Spin {
            check_every,
            pause,
            busy_ns,
        } => {
            let mut pacer = Pacer::new(check_every, pause);
            let busy_until = if busy_ns == 0 {
                0
            } else {
                clock().saturating_add(busy_ns)
            };
            loop {
                if let Some(a) = poll(0)? {
                    return Ok(Waited::Answer(a));
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(Waited::Stopped);
                }
                if pacer.due() {
                    let now = clock();
                    if now > give_up_ns {
                        return Ok(Waited::GaveUp);
                    }
                    if now >= busy_until {
                        idle();
                        pacer.pause();
                    }
                }
            }
        }
        WaitPolicy::Block { slice_ns } => loop {
            let now = clock();
            if stop.load(Ordering::Relaxed) {
                return Ok(Waited::Stopped);
            }
            if now >= give_up_ns {
                return Ok(Waited::GaveUp);
            }
            if let Some(a) = poll((give_up_ns - now).min(slice_ns))? {
                return Ok(Waited::Answer(a));
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    /// A clock that advances 1 ns per reading.
    fn ticking() -> impl FnMut() -> u64 {
        let mut t = 0;
        move || {
            t += 1;
            t
        }
    }

    #[test]
    fn spin_returns_the_answer_and_reads_the_clock_only_every_check() {
        let stop = AtomicBool::new(false);
        let reads = Cell::new(0u32);
        let polls = Cell::new(0u32);
        let r: Result<_, ()> = wait_for_answer(
            WaitPolicy::Spin {
                check_every: 4,
                pause: Pause::Yield,
                busy_ns: 0,
            },
            u64::MAX,
            &stop,
            || {
                reads.set(reads.get() + 1);
                0
            },
            |block_ns| {
                assert_eq!(block_ns, 0);
                polls.set(polls.get() + 1);
                Ok((polls.get() == 10).then_some(7))
            },
            || {},
        );
        assert_eq!(r, Ok(Waited::Answer(7)));
        assert_eq!(reads.get(), 2, "after polls 4 and 8");
    }

    #[test]
    fn spin_gives_up_past_the_deadline_and_runs_idle_before_each_pause() {
        let stop = AtomicBool::new(false);
        let idles = Cell::new(0u32);
        let r: Result<Waited<()>, ()> = wait_for_answer(
            WaitPolicy::spin(true, 1_000_000),
            3,
            &stop,
            ticking(),
            |_| Ok(None),
            || idles.set(idles.get() + 1),
        );
        assert_eq!(r, Ok(Waited::GaveUp));
        assert_eq!(idles.get(), 3, "clock 1, 2, 3 are not past 3; 4 is");
    }

    #[test]
    fn a_busy_window_checks_the_clock_but_runs_idle_and_pauses_only_after_it() {
        let stop = AtomicBool::new(false);
        let t = Cell::new(0u64);
        let idles = Cell::new(0u32);
        // The clock advances 10 ns per reading; the window is 35 ns from the first reading.
        let r: Result<Waited<()>, ()> = wait_for_answer(
            WaitPolicy::Spin {
                check_every: 1,
                pause: Pause::SleepNs(0),
                busy_ns: 35,
            },
            100,
            &stop,
            || {
                t.set(t.get() + 10);
                t.get()
            },
            |_| Ok(None),
            || idles.set(idles.get() + 1),
        );
        assert_eq!(r, Ok(Waited::GaveUp));
        // Readings 10 (start), 20..=40 checks in the window (no idle), 50..=100 checks after
        // it (6 idles, each before a pause), 110 gives up.
        assert_eq!(idles.get(), 6);
        assert_eq!(
            WaitPolicy::spin(false, 1_000_000),
            WaitPolicy::Spin {
                check_every: 64,
                pause: Pause::SleepNs(10_000),
                busy_ns: 250_000
            }
        );
        assert_eq!(answer_busy_ns(250_000), 62_500);
        assert_eq!(answer_busy_ns(10_000_000), 250_000);
    }

    #[test]
    fn stop_and_poll_errors_end_the_wait() {
        let stop = AtomicBool::new(true);
        let r: Result<Waited<()>, ()> = wait_for_answer(
            WaitPolicy::spin(false, 1_000_000),
            u64::MAX,
            &stop,
            ticking(),
            |_| Ok(None),
            || {},
        );
        assert_eq!(r, Ok(Waited::Stopped));
        let go = AtomicBool::new(false);
        let r: Result<Waited<()>, &str> = wait_for_answer(
            WaitPolicy::spin(false, 1_000_000),
            u64::MAX,
            &go,
            ticking(),
            |_| Err("x"),
            || {},
        );
        assert_eq!(r, Err("x"));
    }

    #[test]
    fn block_hands_the_poll_the_time_left_in_slices() {
        let stop = AtomicBool::new(false);
        let mut asked = Vec::new();
        let t = Cell::new(0u64);
        let r: Result<Waited<()>, ()> = wait_for_answer(
            WaitPolicy::Block { slice_ns: 40 },
            100,
            &stop,
            || t.get(),
            |ns| {
                asked.push(ns);
                t.set(t.get() + ns); // the poll blocked for all it was given
                Ok(None)
            },
            || {},
        );
        assert_eq!(r, Ok(Waited::GaveUp));
        assert_eq!(asked, [40, 40, 20]);
        let r: Result<_, ()> = wait_for_answer(
            WaitPolicy::BLOCK_100_MS,
            100,
            &stop,
            || 0,
            |_| Ok(Some(1)),
            || {},
        );
        assert_eq!(r, Ok(Waited::Answer(1)));
    }
}
