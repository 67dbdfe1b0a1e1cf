//! The I/O side's command watchdog (docs/design.md §4).
//!
//! When it runs: once per period in whatever owns the hardware end of the loop (the simulated
//! plant, the UDP bridge), after that period's wait for the command. No fresh command — a new
//! command for this sample from a Running controller — for `periods` periods in a row latches
//! the safe command; the latch holds, and is reported in the sensor frames' status bits, until
//! a Running controller answers again. Pure: no I/O, no clock, no allocation.

/// Counts periods without a fresh command and latches the safe command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CommandWatchdog {
    periods: u32,
    missed: u32,
    latched: bool,
    trips: u64,
    latched_periods: u64,
}

impl CommandWatchdog {
    /// A watchdog that latches after `periods` periods without a fresh command (at least 1).
    /// Counted in periods of the I/O side, so the time a command may be missing is
    /// `periods × run.sample_period_s`: the default 3 is 3 ms at 1 kHz and 0.75 ms at 4 kHz
    /// (`config/rig-4khz.toml` sets 12).
    pub fn new(periods: u32) -> Self {
        Self {
            periods: periods.max(1),
            missed: 0,
            latched: false,
            trips: 0,
            latched_periods: 0,
        }
    }

    /// Account one period: `fresh` says whether a fresh command arrived in it. Returns whether
    /// the safe command applies to this period.
    pub fn period(&mut self, fresh: bool) -> bool {
        if fresh {
            self.missed = 0;
            self.latched = false;
        } else {
            self.missed = self.missed.saturating_add(1);
            if self.missed >= self.periods && !self.latched {
                self.latched = true;
                self.trips += 1;
            }
        }
        if self.latched {
            self.latched_periods += 1;
        }
        self.latched
    }

    /// Whether the safe command is latched now (flag it in the next sensor frame).
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// Times it latched.
    pub fn trips(&self) -> u64 {
        self.trips
    }

    /// Periods the safe command applied to.
    pub fn latched_periods(&self) -> u64 {
        self.latched_periods
    }

    /// Periods in a row without a fresh command, now.
    pub fn missed(&self) -> u32 {
        self.missed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latches_after_exactly_the_configured_periods_and_releases_on_a_fresh_command() {
        let mut w = CommandWatchdog::new(3);
        assert!(!w.period(true));
        assert!(!w.period(false));
        assert!(!w.period(false));
        assert!(w.period(false), "third period without a command latches");
        assert!(w.period(false) && w.latched());
        assert_eq!((w.trips(), w.latched_periods()), (1, 2));
        assert!(!w.period(true), "a fresh command releases the latch");
        assert!(!w.period(false));
        assert_eq!(w.trips(), 1);
    }

    #[test]
    fn zero_periods_means_one() {
        let mut w = CommandWatchdog::new(0);
        assert!(w.period(false));
    }
}
