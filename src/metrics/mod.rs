//! Figures of merit for the offline studies: RMS errors (P1 Tables 4–5 form), convergence
//! times and gain trajectories. Later: SSTE/SSCI (P2 eqs. 40–41), ISTE/ISCT (P3 eq. 46) and
//! the latency histograms ([`latency`]).

use serde::Serialize;

pub mod instruments;
pub mod latency;

/// Running root-mean-square of a signal; non-finite samples are counted apart, not summed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rms {
    sum_sq: f64,
    n: u64,
    non_finite: u64,
}

impl Rms {
    /// Add one sample.
    #[inline]
    pub fn push(&mut self, x: f64) {
        if x.is_finite() {
            self.sum_sq += x * x;
            self.n += 1;
        } else {
            self.non_finite += 1;
        }
    }

    /// The RMS of the finite samples (NaN when there were none).
    pub fn value(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }

    /// How many samples were non-finite.
    pub fn non_finite(&self) -> u64 {
        self.non_finite
    }
}

/// Running mean.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Mean {
    sum: f64,
    n: u64,
}

impl Mean {
    /// Add one sample (non-finite ones are skipped).
    #[inline]
    pub fn push(&mut self, x: f64) {
        if x.is_finite() {
            self.sum += x;
            self.n += 1;
        }
    }

    /// The mean (NaN when empty).
    pub fn value(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
}

/// The first time a signal's error enters a tolerance and stays there for `hold_samples`
/// periods: fed once per sample, converged at the run's start once `hold_samples` further
/// samples are within the tolerance. The hold counts whole samples
/// (`math::samples(hold_s, T_s)`), not the difference of two float times, which for a hold of
/// `N` periods can fall an ulp short of `N·T_s` and take one sample more.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConvergenceClock {
    tolerance: f64,
    hold_samples: u64,
    /// The run in progress: its start time and the samples after it.
    run: Option<(f64, u64)>,
    converged_at: Option<f64>,
}

impl ConvergenceClock {
    /// A clock for `|error| ≤ tolerance` held for `hold_samples` periods.
    pub fn new(tolerance: f64, hold_samples: u64) -> Self {
        Self {
            tolerance,
            hold_samples,
            run: None,
            converged_at: None,
        }
    }

    /// Feed the error of the next sample, taken at `t_s`.
    #[inline]
    pub fn push(&mut self, t_s: f64, error: f64) {
        if self.converged_at.is_some() {
            return;
        }
        if error.abs() <= self.tolerance {
            let (start, held) = match self.run {
                Some((start, n)) => (start, n + 1),
                None => (t_s, 0),
            };
            self.run = Some((start, held));
            if held >= self.hold_samples {
                self.converged_at = Some(start);
            }
        } else {
            self.run = None;
        }
    }

    /// The convergence time, if reached.
    pub fn converged_at(&self) -> Option<f64> {
        self.converged_at
    }
}

/// A gain's trajectory summarised: start, middle, end and the mean slope over the last half.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GainTrajectory {
    /// `M` at t = 0.
    pub start: f64,
    /// `M` at half the duration.
    pub middle: f64,
    /// `M` at the end.
    pub end: f64,
    /// `(end − middle)/(T/2)` [M-units/s].
    pub last_half_slope_per_s: f64,
}

impl GainTrajectory {
    /// From the three samples and the run's duration.
    pub fn new(start: f64, middle: f64, end: f64, duration_s: f64) -> Self {
        Self {
            start,
            middle,
            end,
            last_half_slope_per_s: (end - middle) / (0.5 * duration_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_and_mean() {
        let mut r = Rms::default();
        let mut m = Mean::default();
        for x in [3.0, -4.0, f64::NAN] {
            r.push(x);
            m.push(x);
        }
        assert!((r.value() - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(r.non_finite(), 1);
        assert_eq!(m.value(), -0.5);
        assert!(Rms::default().value().is_nan());
    }

    #[test]
    fn convergence_needs_the_hold() {
        // Samples every 0.1 s, a hold of 4 periods: the run from 0.4 s holds at 0.8 s.
        let mut c = ConvergenceClock::new(1.0, 4);
        for (t, e) in [
            (0.0, 5.0),
            (0.1, 0.5),
            (0.2, 0.5),
            (0.3, 2.0),
            (0.4, 0.2),
            (0.5, 0.1),
            (0.6, 0.1),
            (0.7, 0.1),
            (0.8, 0.1),
            (0.9, 3.0),
        ] {
            c.push(t, e);
        }
        assert_eq!(c.converged_at(), Some(0.4));
        let mut short = ConvergenceClock::new(1.0, 4);
        for (k, e) in [0.0, 0.0, 0.0, 0.0, 2.0].into_iter().enumerate() {
            short.push(k as f64 * 0.1, e);
        }
        assert_eq!(short.converged_at(), None);
        let mut never = ConvergenceClock::new(1.0, 4);
        never.push(0.0, 0.0);
        assert_eq!(never.converged_at(), None);
    }
}
