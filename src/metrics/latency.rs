//! Latency histograms and loop counters (docs/design.md §6).
//!
//! Every figure is an HdrHistogram of nanoseconds created with fixed bounds (1 ns … 10 s, 3
//! significant digits), so recording never allocates; a value above the bound is recorded at
//! the bound and counted as an overflow. Outputs: percentiles for `summary.json` (p50, p90,
//! p99, p99.9, p99.99, max, count, in ns), the `.hgrm` percentile-distribution text that
//! HdrHistogram's plotters read (values in µs), and a cyclictest-style 1 µs text histogram.

use std::io::{self, Write};

use hdrhistogram::Histogram;
use serde::Serialize;

/// The largest value a histogram holds \[ns\] (10 s).
pub const MAX_NS: u64 = 10_000_000_000;

/// One latency figure.
#[derive(Clone, Debug)]
pub struct LatencyHistogram {
    h: Histogram<u64>,
    overflows: u64,
    negatives: u64,
}

/// The summary of a histogram, in ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Samples recorded.
    pub count: u64,
    /// Smallest \[ns\].
    pub min_ns: u64,
    /// Mean \[ns\].
    pub mean_ns: f64,
    /// Median \[ns\].
    pub p50_ns: u64,
    /// 90th percentile \[ns\].
    pub p90_ns: u64,
    /// 99th percentile \[ns\].
    pub p99_ns: u64,
    /// 99.9th percentile \[ns\].
    pub p999_ns: u64,
    /// 99.99th percentile \[ns\].
    pub p9999_ns: u64,
    /// Largest \[ns\].
    pub max_ns: u64,
    /// Values above the 10 s bound (recorded at the bound).
    pub overflows: u64,
    /// Negative values (recorded as 0), e.g. a wake-up before its deadline.
    pub negatives: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram, 1 ns … 10 s at 3 significant digits (allocates once, here).
    pub fn new() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, MAX_NS, 3).expect("fixed, valid bounds"),
            overflows: 0,
            negatives: 0,
        }
    }

    /// Record a value \[ns\]; never allocates. Negative values count as 0, values above the
    /// bound as the bound.
    #[inline]
    pub fn record(&mut self, ns: i64) {
        let v = if ns < 0 {
            self.negatives += 1;
            0
        } else if ns as u64 > MAX_NS {
            self.overflows += 1;
            MAX_NS
        } else {
            ns as u64
        };
        self.h.saturating_record(v);
    }

    /// Record `count` samples of one value \[ns\] (e.g. a histogram bucket read from a file).
    pub fn record_n(&mut self, ns: u64, count: u64) {
        if count > 0 {
            self.h.saturating_record_n(ns.min(MAX_NS), count);
        }
    }

    /// Read a cyclictest-style 1 µs histogram (`us count` lines, `#` comments) as written by
    /// `cyclictest -h` or [`LatencyHistogram::write_cyclictest_histogram`]; each bucket's samples
    /// are recorded at the bucket's lower edge, so both sides compare as floor(latency/1 µs).
    /// Overflows (the `# Histogram Overflows` line) are recorded at `max_us + 1`.
    pub fn from_cyclictest_histogram(text: &str) -> Self {
        let mut h = Self::new();
        let mut last_us = 0u64;
        for line in text.lines() {
            let l = line.trim();
            if let Some(rest) = l.strip_prefix("# Histogram Overflows:") {
                let n: u64 = rest
                    .split_whitespace()
                    .next()
                    .and_then(|x| x.parse().ok())
                    .unwrap_or(0);
                h.overflows += n;
                h.record_n((last_us + 1) * 1000, n);
                continue;
            }
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let mut it = l.split_whitespace();
            if let (Some(a), Some(b)) = (it.next(), it.next())
                && let (Ok(us), Ok(n)) = (a.parse::<u64>(), b.parse::<u64>())
            {
                last_us = last_us.max(us);
                h.record_n(us * 1000, n);
            }
        }
        h
    }

    /// Samples recorded.
    pub fn len(&self) -> u64 {
        self.h.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.h.is_empty()
    }

    /// Add another histogram's samples (e.g. merging two runs).
    pub fn add(&mut self, other: &LatencyHistogram) {
        let _ = self.h.add(&other.h);
        self.overflows += other.overflows;
        self.negatives += other.negatives;
    }

    /// The percentiles.
    pub fn percentiles(&self) -> Percentiles {
        let h = &self.h;
        if h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: h.len(),
            min_ns: h.min(),
            mean_ns: h.mean(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            p9999_ns: h.value_at_quantile(0.9999),
            max_ns: h.max(),
            overflows: self.overflows,
            negatives: self.negatives,
        }
    }

    /// The `.hgrm` percentile distribution (HdrHistogram's text format), values in µs.
    pub fn write_hgrm<W: Write>(&self, mut w: W) -> io::Result<()> {
        let h = &self.h;
        writeln!(
            w,
            "{:>12} {:>14} {:>10} {:>14}\n",
            "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
        )?;
        if !h.is_empty() {
            for v in h.iter_quantiles(5) {
                let q = v.quantile_iterated_to();
                let inv = if q < 1.0 {
                    format!("{:14.2}", 1.0 / (1.0 - q))
                } else {
                    String::new()
                };
                writeln!(
                    w,
                    "{:12.3} {:14.12} {:10} {}",
                    v.value_iterated_to() as f64 / 1e3,
                    q,
                    v.count_since_last_iteration(),
                    inv
                )?;
            }
        }
        let stdev = if h.is_empty() { 0.0 } else { h.stdev() / 1e3 };
        writeln!(
            w,
            "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]",
            h.mean() / 1e3,
            stdev
        )?;
        writeln!(
            w,
            "#[Max     = {:12.3}, Total count    = {:12}]",
            h.max() as f64 / 1e3,
            h.len()
        )?;
        writeln!(
            w,
            "#[Buckets = {:12}, SubBuckets     = {:12}]",
            h.buckets(),
            h.distinct_values()
        )?;
        Ok(())
    }

    /// A cyclictest-style histogram: one line `us count` per 1 µs bucket from 0 to `max_us`,
    /// then the overflow count, as `cyclictest -h` prints it.
    pub fn write_cyclictest_histogram<W: Write>(&self, mut w: W, max_us: u64) -> io::Result<()> {
        let mut counts = vec![0u64; max_us as usize + 1];
        let mut overflow = 0u64;
        for v in self.h.iter_recorded() {
            let us = v.value_iterated_to() / 1000;
            if us <= max_us {
                counts[us as usize] += v.count_at_value();
            } else {
                overflow += v.count_at_value();
            }
        }
        writeln!(w, "# Histogram (1 us buckets, values floor(latency/1 us))")?;
        for (us, c) in counts.iter().enumerate() {
            writeln!(w, "{us:06} {c:06}")?;
        }
        let p = self.percentiles();
        writeln!(w, "# Total: {:09}", p.count)?;
        writeln!(w, "# Min Latencies: {:05}", p.min_ns / 1000)?;
        writeln!(w, "# Avg Latencies: {:05}", (p.mean_ns / 1000.0) as u64)?;
        writeln!(w, "# Max Latencies: {:05}", p.max_ns / 1000)?;
        writeln!(w, "# Histogram Overflows: {overflow:05}")?;
        Ok(())
    }
}

/// The loop's event counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LoopCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Cycles whose work ended after the next deadline.
    pub overruns: u64,
    /// Periods skipped by the overrun policy.
    pub skipped_periods: u64,
    /// Commands sent later than the sample time plus the deadline budget.
    pub deadline_misses: u64,
    /// Cycles without a new sensor frame.
    pub stale_cycles: u64,
    /// Frames rejected by validation.
    pub rejected_frames: u64,
    /// Sensor frames never seen (gaps in `seq`).
    pub lost_frames: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::new();
        for v in 1..=10_000i64 {
            h.record(v * 1000);
        }
        h.record(-5);
        h.record(20_000_000_000);
        let p = h.percentiles();
        assert_eq!(p.count, 10_002);
        assert!((p.p50_ns as f64 - 5.0e6).abs() < 0.01 * 5.0e6, "{p:?}");
        assert!((p.p99_ns as f64 - 9.9e6).abs() < 0.01 * 9.9e6);
        assert_eq!(p.negatives, 1);
        assert_eq!(p.overflows, 1);
        assert!(p.max_ns >= MAX_NS / 1001 * 1000);
    }

    #[test]
    fn a_cyclictest_histogram_reads_back() {
        let text = "# comment\n000000 000000\n000001 000010\n000019 000005\n# Histogram Overflows: 00002\n";
        let h = LatencyHistogram::from_cyclictest_histogram(text);
        let p = h.percentiles();
        assert_eq!(p.count, 17);
        assert_eq!(p.p50_ns / 1000, 1);
        assert!(p.max_ns >= 20_000 && p.max_ns < 20_100);
    }

    #[test]
    fn outputs_are_well_formed() {
        let mut h = LatencyHistogram::new();
        for v in [1500i64, 2500, 2600, 40_000, 3_000_000] {
            h.record(v);
        }
        let mut hgrm = Vec::new();
        h.write_hgrm(&mut hgrm).unwrap();
        let s = String::from_utf8(hgrm).unwrap();
        assert!(s.starts_with("       Value"));
        assert!(s.contains("#[Max     ="));
        let mut ct = Vec::new();
        h.write_cyclictest_histogram(&mut ct, 100).unwrap();
        let s = String::from_utf8(ct).unwrap();
        assert!(s.contains("000002 000002"), "{s}");
        assert!(s.contains("# Histogram Overflows: 00001"));
        assert_eq!(s.lines().filter(|l| !l.starts_with('#')).count(), 101);
    }
}
