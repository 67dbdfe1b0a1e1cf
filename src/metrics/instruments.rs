//! The controller loop's instruments: its latency histograms, their maxima and the timing and
//! publication counters, in one place.
//!
//! The loop's shell records into them (it owns the clock); the core reads them only to fill
//! the status frame. Recording runs on the real-time path and never allocates: the histograms
//! are allocated once, in [`LoopInstruments::new`].

use super::latency::{LatencyHistogram, Percentiles};

/// Histograms, maxima and counters of one controller run.
#[derive(Clone, Debug)]
pub struct LoopInstruments {
    /// Wake-up lateness \[ns\]: timer mode, actual wake − the instant slept to; triggered mode,
    /// wake − sample time.
    pub wake: LatencyHistogram,
    /// Compute time: frame taken → command sent \[ns\].
    pub compute: LatencyHistogram,
    /// Frame taken → validation and pipelines done (before the send) \[ns\].
    pub pipeline_step: LatencyHistogram,
    /// Frame taken → command and telemetry sent and the next command's sample loaned \[ns\].
    pub cycle_busy: LatencyHistogram,
    /// Command sent − sample timestamp \[ns\].
    pub sample_age: LatencyHistogram,
    /// Largest wake-up lateness, negative values as 0 \[ns\].
    pub wake_max_ns: u64,
    /// Largest compute time \[ns\].
    pub compute_max_ns: u64,
    /// The last cycle's compute time \[ns\].
    pub compute_last_ns: u64,
    /// Cycles whose command went out after the next period began (timer mode).
    pub overruns: u64,
    /// Periods skipped by the overrun policy.
    pub skipped_periods: u64,
    /// Commands later than the sample time plus the deadline budget.
    pub deadline_misses: u64,
    /// Command frames published (answers, announcements and the final `Stopped`).
    pub commands_sent: u64,
    /// Telemetry frames published.
    pub telemetry_sent: u64,
    /// Status frames published.
    pub status_sent: u64,
    /// iceoryx2 samples loaned (each allocates once in iceoryx2 0.10).
    pub loans: u64,
    /// Cycles given injected extra compute time.
    pub injected_overruns: u64,
}

impl Default for LoopInstruments {
    fn default() -> Self {
        Self::new()
    }
}

impl LoopInstruments {
    /// Empty histograms, zero counters (allocates the histograms; not on the real-time path).
    pub fn new() -> Self {
        Self {
            wake: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            pipeline_step: LatencyHistogram::new(),
            cycle_busy: LatencyHistogram::new(),
            sample_age: LatencyHistogram::new(),
            wake_max_ns: 0,
            compute_max_ns: 0,
            compute_last_ns: 0,
            overruns: 0,
            skipped_periods: 0,
            deadline_misses: 0,
            commands_sent: 0,
            telemetry_sent: 0,
            status_sent: 0,
            loans: 0,
            injected_overruns: 0,
        }
    }

    /// A wake-up `lateness_ns` late (negative: early) \[ns\]. Real-time path.
    #[inline]
    pub fn record_wake(&mut self, lateness_ns: i64) {
        self.wake.record(lateness_ns);
        self.wake_max_ns = self.wake_max_ns.max(lateness_ns.max(0) as u64);
    }

    /// The timings of a cycle that answered a frame: taken at `t_taken_ns`, pipelines done at
    /// `t_stepped_ns`, command sent at `t_sent_ns`, work done at `t_done_ns`, of a sample
    /// stamped `t_sample_ns` \[ns\]. Real-time path.
    #[inline]
    pub fn record_cycle(
        &mut self,
        t_sample_ns: u64,
        t_taken_ns: u64,
        t_stepped_ns: u64,
        t_sent_ns: u64,
        t_done_ns: u64,
    ) {
        let compute_ns = t_sent_ns.saturating_sub(t_taken_ns);
        self.compute.record(compute_ns as i64);
        self.compute_max_ns = self.compute_max_ns.max(compute_ns);
        self.compute_last_ns = compute_ns;
        self.pipeline_step
            .record(t_stepped_ns as i64 - t_taken_ns as i64);
        self.cycle_busy.record(t_done_ns as i64 - t_taken_ns as i64);
        self.sample_age
            .record(t_sent_ns as i64 - t_sample_ns as i64);
    }

    /// The percentiles of the five histograms, in the order wake, compute, pipeline step,
    /// cycle busy, sample age (allocation-free; for the summary).
    pub fn percentiles(&self) -> [Percentiles; 5] {
        [
            self.wake.percentiles(),
            self.compute.percentiles(),
            self.pipeline_step.percentiles(),
            self.cycle_busy.percentiles(),
            self.sample_age.percentiles(),
        ]
    }
}
