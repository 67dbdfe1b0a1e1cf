//! The absolute-deadline clock of the 1 kHz loop: `CLOCK_MONOTONIC` [`now_ns`] and
//! [`sleep_until_ns`], the [`Ticker`] that wakes on a fixed phase grid, the [`Tick`] it
//! returns, and the [`OverrunPolicy`] applied when a deadline is already past (the pure
//! arithmetic is [`next_deadline`]).
//!
//! The system calls themselves are in `sys`; this file only decides what to do with them.

use serde::{Deserialize, Serialize};

use super::sys;

/// `CLOCK_MONOTONIC` now \[ns\]: the time base of every deadline and frame timestamp.
pub fn now_ns() -> u64 {
    sys::monotonic_now_ns()
}

/// Sleep until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute, as [`Ticker::wait`] does).
pub fn sleep_until_ns(deadline_ns: u64) {
    sleep_until(deadline_ns);
}

/// Sleep until `CLOCK_MONOTONIC` reaches `deadline_ns` (absolute; retried on `EINTR`).
/// Returns at once if the deadline has passed. Never spins.
fn sleep_until(deadline_ns: u64) {
    loop {
        match sys::monotonic_sleep_until_ns(deadline_ns) {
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
    /// periods skipped; never returns a burst of immediate ticks. The default (docs/design.md §2).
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
    /// `woke_ns − deadline_ns` \[ns\]: the wake-up latency `cyclictest` measures.
    pub lateness_ns: i64,
    /// Deadlines skipped just before this one (by [`OverrunPolicy::SkipToNext`]).
    pub skipped: u64,
}

impl Tick {
    /// The rest of a [`Ticker::wait_lead`]: the last stretch to the deadline, spun rather
    /// than slept (a second sleep would add a second wake-up's lateness). Bounded by the lead:
    /// it returns at once when the deadline has passed, and never spins longer than the
    /// lead even if the clock misbehaves, so a `SCHED_FIFO` thread is never throttled by it.
    /// Returns when the cycle starts \[ns\].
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
        /// The phase given \[ns\].
        phase_ns: u64,
        /// The period given \[ns\].
        period_ns: u64,
    },
    /// `start_ns + phase_ns` does not fit in a u64.
    #[error("ticker start {start_ns} ns + phase does not fit in 64 bits")]
    StartOverflow {
        /// The start given \[ns\].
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

    /// The period \[ns\].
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
}
