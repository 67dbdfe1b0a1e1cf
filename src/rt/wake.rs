//! Learning that a frame arrived: the triggered controller's wake-up (docs/realtime.md,
//! "Learning that a frame arrived").
//!
//! iceoryx2's event wakes a thread that sleeps in `ppoll` on another CPU: the plant's notify is
//! a datagram, the kernel wakes the listener's CPU with an inter-processor interrupt, and on
//! this VM that cross-CPU wake-up costs more than a timer wake-up on the listener's own CPU
//! (p50 ≈ 70 µs against cyclictest's ≈ 33 µs). The frames themselves come on a clock, so the
//! controller can instead sleep on its own absolute timer to just before the frame is due and
//! then look at the subscriber (a read of shared memory, no system call) until it is there:
//!
//! 1. [`ArrivalPhase`] learns where in the period the frames arrive, from what the spin saw
//!    (pure: every instant is an argument). Nothing is assumed about the peer's clock; a
//!    plant on the machine-wide grid and a bridge whose datagrams arrive at some other phase
//!    are learnt the same way.
//! 2. [`Wake::wait`] sleeps (`clock_nanosleep(TIMER_ABSTIME)`, one sleep per period as
//!    cyclictest) to `spin_lead_ns` before the expected arrival, then polls `ready` — bounded
//!    by `spin_ns` from the moment it starts spinning, whatever the clock does — and falls back
//!    to the event (`fallback`, a `ppoll` on the listener) for the rest of the period when the
//!    bound passes. A `SCHED_FIFO` thread therefore spins at most `spin_ns` per period (the
//!    config keeps it at most half the period), far below this kernel's real-time throttling
//!    limit (950 ms per second).
//! 3. With `spin_ns = 0`, or before anything was learnt, it is the event alone.
//!
//! The wake-up's figures ([`WakeReport`]) go into the controller's summary.

use serde::Serialize;

use super::clock::{now_ns, sleep_until_ns};
use crate::metrics::latency::{LatencyHistogram, Percentiles};

/// How the triggered controller learns that a frame arrived (`[realtime] spin_us`,
/// `spin_lead_us`), in ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct SpinSettings {
    /// The longest spin per period (0: the event alone) \[ns\].
    pub spin_ns: u64,
    /// How long before the expected arrival the spin starts \[ns\].
    pub lead_ns: u64,
}

impl SpinSettings {
    /// The event alone: no spin.
    pub const EVENT_ONLY: Self = Self {
        spin_ns: 0,
        lead_ns: 0,
    };
}

/// How a frame was seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// It arrived while the spin was looking: `t` is its arrival, to the poll.
    Caught,
    /// It was already there at the first look (the wake-up was late, or the phase moved
    /// earlier): it arrived at or before `t`.
    AlreadyThere,
    /// It came after the spin's bound, through the event: it arrived at or before `t` (the
    /// event's wake-up).
    Late,
}

/// Where in the period the frames arrive, learnt from what was seen (pure).
///
/// The phase follows the earliest arrivals: a frame caught earlier than the phase moves it
/// there at once (a frame cannot be seen before it was published), a later one moves it an
/// eighth of the way (so a peer whose phase drifted later is followed within tens of
/// periods, and one late frame barely moves it); a frame already there at the first look
/// moves it one step earlier (it arrived before the spin: the phase may have moved earlier,
/// or the wake-up was late — either way a step earlier only costs spin); a frame that came
/// after the bound moves it half of the way to when the event woke the thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ArrivalPhase {
    period_ns: u64,
    step_ns: u64,
    phase_ns: Option<u64>,
}

impl ArrivalPhase {
    /// Nothing learnt yet; `step_ns` is the move after [`Seen::AlreadyThere`] (at most half a
    /// period).
    pub fn new(period_ns: u64, step_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            step_ns: step_ns.min(period_ns / 2),
            phase_ns: None,
        }
    }

    /// The phase learnt so far (arrival instant modulo the period) \[ns\].
    pub fn phase_ns(&self) -> Option<u64> {
        self.phase_ns
    }

    /// The first expected arrival strictly after `after_ns`, if a phase was learnt.
    pub fn next_after(&self, after_ns: u64) -> Option<u64> {
        let p = self.period_ns;
        let phase = self.phase_ns?;
        let base = after_ns - after_ns % p + phase;
        Some(if base > after_ns { base } else { base + p })
    }

    /// `x − phase` wrapped into [−P/2, P/2).
    fn offset(&self, t_ns: u64) -> Option<i64> {
        let p = self.period_ns as i64;
        let phase = self.phase_ns? as i64;
        let o = (t_ns % self.period_ns) as i64;
        Some((o - phase + p / 2).rem_euclid(p) - p / 2)
    }

    fn shift(&mut self, by_ns: i64) {
        if let Some(phase) = self.phase_ns {
            let p = self.period_ns as i64;
            self.phase_ns = Some((phase as i64 + by_ns).rem_euclid(p) as u64);
        }
    }

    /// Learn from a frame seen as `seen` at `t_ns`.
    pub fn observe(&mut self, seen: Seen, t_ns: u64) {
        let Some(d) = self.offset(t_ns) else {
            self.phase_ns = Some(t_ns % self.period_ns);
            return;
        };
        match seen {
            Seen::Caught if d < 0 => self.shift(d),
            Seen::Caught => self.shift(d / 8),
            Seen::AlreadyThere => self.shift(-(self.step_ns as i64)),
            Seen::Late => self.shift(d / 2),
        }
    }
}

/// What one [`Wake::wait`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Woke {
    /// When the thread knew (a frame there, or the period's wait over) \[ns\].
    pub at_ns: u64,
    /// How the frame was seen; `None`: no frame this period (a stale cycle).
    pub seen: Option<Seen>,
}

/// The counts and figures of the triggered wake-up (`controller_summary.json`'s
/// `triggered_wake`).
#[derive(Clone, Debug, Serialize)]
pub struct WakeReport {
    /// The settings \[ns\].
    pub settings: SpinSettings,
    /// Frames caught by the spin.
    pub caught: u64,
    /// Frames already there at the spin's first look.
    pub already_there: u64,
    /// Frames that came after the spin's bound (through the event), or before any phase was
    /// learnt.
    pub late: u64,
    /// Periods with no frame (stale cycles).
    pub none: u64,
    /// The sleep before each spin: actual wake − the instant slept to (the figure cyclictest
    /// reports) \[ns\].
    pub sleep_lateness: Percentiles,
    /// How long each spin ran \[ns\].
    pub spin: Percentiles,
    /// The arrival phase learnt at the end (arrival instant modulo the period) \[ns\].
    pub phase_ns: Option<u64>,
}

/// The triggered controller's wake-up: the learnt phase, the last frame's arrival and the
/// histograms (allocated once, in [`Wake::new`]).
#[derive(Clone, Debug)]
pub struct Wake {
    settings: SpinSettings,
    period_ns: u64,
    phase: ArrivalPhase,
    /// The arrival the last wait expected (or, before any was expected, when the first frame
    /// came): the next one is expected a period later, however late this one was seen.
    last_due_ns: Option<u64>,
    counts: [u64; 4],
    sleep_lateness: LatencyHistogram,
    spin: LatencyHistogram,
}

impl Wake {
    /// A wake-up for frames every `period_ns` (allocates the histograms; not real-time). The
    /// spin is clamped to half the period and the lead to the spin.
    pub fn new(settings: SpinSettings, period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        let spin_ns = settings.spin_ns.min(period_ns / 2);
        let settings = SpinSettings {
            spin_ns,
            lead_ns: settings.lead_ns.min(spin_ns),
        };
        Self {
            settings,
            period_ns,
            phase: ArrivalPhase::new(period_ns, settings.lead_ns.max(period_ns / 64)),
            last_due_ns: None,
            counts: [0; 4],
            sleep_lateness: LatencyHistogram::new(),
            spin: LatencyHistogram::new(),
        }
    }

    /// The settings.
    pub fn settings(&self) -> SpinSettings {
        self.settings
    }

    /// The phase learnt so far.
    pub fn phase(&self) -> &ArrivalPhase {
        &self.phase
    }

    /// Wait for the next frame: `ready()` says whether one is there without taking it (a
    /// look at the subscriber), `fallback(timeout)` blocks at most `timeout` for the event
    /// (and consumes what it found). Spins at most the configured bound; without a spin, or
    /// before a phase is learnt, it waits on the event for one period. Real-time path: no
    /// allocation; system calls: one absolute sleep and, after the bound, the fallback's.
    pub fn wait(
        &mut self,
        mut ready: impl FnMut() -> bool,
        mut fallback: impl FnMut(core::time::Duration),
    ) -> Woke {
        let p = self.period_ns;
        let start = now_ns();
        let expected = match (self.settings.spin_ns, self.last_due_ns) {
            (0, _) | (_, None) => None,
            // The learnt arrival nearest to a period after the last one expected; never one
            // more than half a period in the past (after a stall, the newest frame is the
            // one to take).
            (_, Some(last)) => self
                .phase
                .next_after((last + p / 2).max(start.saturating_sub(p / 2))),
        };
        let (seen, end_ns) = match expected {
            None => (None, start + p),
            Some(due) => {
                let target = due.saturating_sub(self.settings.lead_ns);
                if target > start {
                    sleep_until_ns(target);
                    let woke = now_ns();
                    self.sleep_lateness.record(woke as i64 - target as i64);
                }
                let spin_start = now_ns();
                let limit = spin_start.saturating_add(self.settings.spin_ns);
                let seen = spin(&mut ready, limit);
                let t = now_ns();
                self.spin.record(t as i64 - spin_start as i64);
                // The event until the next period's spin would start.
                (seen, target + p)
            }
        };
        let seen = seen.or_else(|| {
            // The event for the rest of the period (each wake-up checked: a notification of
            // an earlier frame may still be pending).
            loop {
                if ready() {
                    return Some(Seen::Late);
                }
                let now = now_ns();
                if now >= end_ns {
                    return None;
                }
                fallback(core::time::Duration::from_nanos(end_ns - now));
            }
        });
        let at_ns = now_ns();
        self.counts[match seen {
            Some(Seen::Caught) => 0,
            Some(Seen::AlreadyThere) => 1,
            Some(Seen::Late) => 2,
            None => 3,
        }] += 1;
        if let Some(s) = seen {
            self.phase.observe(s, at_ns);
        }
        self.last_due_ns = match (expected, seen) {
            (Some(due), _) => Some(due),
            (None, Some(_)) => Some(at_ns),
            (None, None) => self.last_due_ns,
        };
        Woke { at_ns, seen }
    }

    /// The figures so far (after the loop).
    pub fn report(&self) -> WakeReport {
        let [caught, already_there, late, none] = self.counts;
        WakeReport {
            settings: self.settings,
            caught,
            already_there,
            late,
            none,
            sleep_lateness: self.sleep_lateness.percentiles(),
            spin: self.spin.percentiles(),
            phase_ns: self.phase.phase_ns(),
        }
    }
}

/// Poll `ready` until it says yes or the clock reaches `limit_ns` (at least one look).
/// Bounded by the limit, read every poll. Real-time path.
#[inline]
fn spin(ready: &mut impl FnMut() -> bool, limit_ns: u64) -> Option<Seen> {
    if ready() {
        return Some(Seen::AlreadyThere);
    }
    loop {
        if ready() {
            return Some(Seen::Caught);
        }
        if now_ns() >= limit_ns {
            return None;
        }
        core::hint::spin_loop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000;

    #[test]
    fn the_first_frame_sets_the_phase_and_the_next_arrival_is_a_period_later() {
        let mut a = ArrivalPhase::new(P, 40_000);
        assert_eq!(a.next_after(5 * P), None);
        a.observe(Seen::Late, 7 * P + 30_000);
        assert_eq!(a.phase_ns(), Some(30_000));
        assert_eq!(a.next_after(7 * P + 30_000), Some(8 * P + 30_000));
        assert_eq!(a.next_after(7 * P + 29_999), Some(7 * P + 30_000));
    }

    #[test]
    fn an_earlier_catch_moves_the_phase_at_once_a_later_one_an_eighth() {
        let mut a = ArrivalPhase::new(P, 40_000);
        a.observe(Seen::Late, 30_000);
        a.observe(Seen::Caught, P + 10_000);
        assert_eq!(a.phase_ns(), Some(10_000));
        a.observe(Seen::Caught, 2 * P + 90_000);
        assert_eq!(a.phase_ns(), Some(20_000));
    }

    #[test]
    fn a_frame_already_there_steps_the_phase_earlier_across_the_period_boundary() {
        let mut a = ArrivalPhase::new(P, 40_000);
        a.observe(Seen::Late, 10_000);
        a.observe(Seen::AlreadyThere, P + 500_000);
        assert_eq!(a.phase_ns(), Some(P - 30_000));
        // Offsets wrap: a catch just after the boundary is later than P − 30 µs, by 40 µs.
        a.observe(Seen::Caught, 3 * P + 10_000);
        assert_eq!(a.phase_ns(), Some(P - 25_000));
    }

    #[test]
    fn a_late_frame_moves_the_phase_half_way() {
        let mut a = ArrivalPhase::new(P, 40_000);
        a.observe(Seen::Late, 100_000);
        a.observe(Seen::Late, P + 300_000);
        assert_eq!(a.phase_ns(), Some(200_000));
    }

    #[test]
    fn the_step_is_at_most_half_a_period() {
        let mut a = ArrivalPhase::new(P, 10 * P);
        a.observe(Seen::Late, 0);
        a.observe(Seen::AlreadyThere, P);
        assert_eq!(a.phase_ns(), Some(P / 2));
    }

    #[test]
    fn a_spin_that_never_sees_a_frame_ends_at_its_bound() {
        let start = now_ns();
        let limit = start + 200_000;
        let mut looks = 0u64;
        let r = spin(
            &mut || {
                looks += 1;
                false
            },
            limit,
        );
        assert_eq!(r, None);
        assert!(now_ns() >= limit);
        assert!(looks >= 2);
    }
}
