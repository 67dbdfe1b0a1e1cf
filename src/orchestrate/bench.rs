//! `ehactl bench latency`: the loop's wake-up lateness beside cyclictest's, measured in the
//! same run on the same CPU, priority, interval, memory locking and PM QoS (issue 4 item 7;
//! `tools/rt-baseline.sh` in the shared folder holds the reference settings).
//!
//! In each of `--rounds` rounds (default 6) cyclictest runs for duration / rounds (`-t1 -a CPU
//! -p PRIO --policy=fifo -m -i INTERVAL -q -h 20000`, its own `/dev/cpu_dma_latency` request)
//! while the plant process runs on its own CPU as it will during the loop, then the demo in
//! timer mode with the controller on that CPU and priority for as long. Both histograms are
//! read as 1 µs buckets (floor(latency/1 µs), as cyclictest reports), merged over the rounds
//! and compared at p50, p99, p99.9 and max; each round's comparison is kept too.
//!
//! Why rounds: on a shared VM the tail moves with the neighbours over minutes (cyclictest's own
//! p99 was 42–137 µs between 10 s rounds of one run). One long run of each side compares two
//! different stretches of that weather; alternating short rounds gives both sides the same.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

use crate::metrics::latency::{LatencyHistogram, Percentiles};

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// cyclictest is not installed.
    #[error("cyclictest not found on PATH: install Debian's rt-tests (`apt-get install rt-tests`)")]
    NoCyclictest,
    /// cyclictest failed.
    #[error("cyclictest failed ({status}): {stderr}")]
    Cyclictest {
        /// Its exit status.
        status: String,
        /// What it printed.
        stderr: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// The two sides and their ratios.
#[derive(Clone, Debug, Serialize)]
pub struct LatencyComparison {
    /// cyclictest's wake-up latency [ns, 1 µs resolution].
    pub cyclictest: Percentiles,
    /// The controller loop's wake-up lateness [ns, read back at 1 µs resolution].
    #[serde(rename = "loop")]
    pub loop_: Percentiles,
    /// loop / cyclictest at p50, p99, p99.9 and max (NaN where cyclictest's is 0).
    pub ratios: Ratios,
    /// The settings both ran with.
    pub settings: Settings,
}

/// Ratios loop / cyclictest.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Ratios {
    /// At the median.
    pub p50: f64,
    /// At p99.
    pub p99: f64,
    /// At p99.9.
    pub p999: f64,
    /// At the maximum.
    pub max: f64,
}

/// What both sides ran with.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    /// CPU.
    pub cpu: usize,
    /// SCHED_FIFO priority.
    pub priority: u8,
    /// Interval [µs].
    pub interval_us: u64,
    /// Duration of each side [s].
    pub duration_s: f64,
}

/// Run cyclictest for `duration_s` and return its histogram.
pub fn run_cyclictest(s: &Settings, out: &Path) -> Result<LatencyHistogram, BenchError> {
    let hist = out.join("cyclictest_histogram.txt");
    let o = Command::new("cyclictest")
        .args(["-t1", "-m", "-q", "--policy=fifo", "-h", "20000"])
        .arg(format!("-a{}", s.cpu))
        .arg(format!("-p{}", s.priority))
        .arg(format!("-i{}", s.interval_us))
        .arg(format!("-D{}", s.duration_s.ceil() as u64))
        .arg(format!("--histfile={}", hist.display()))
        .output()
        .map_err(|e| {
            if e.kind() == std::io::ErrorKind::NotFound {
                BenchError::NoCyclictest
            } else {
                BenchError::Io {
                    path: "cyclictest".into(),
                    source: e,
                }
            }
        })?;
    if !o.status.success() {
        return Err(BenchError::Cyclictest {
            status: o.status.to_string(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        });
    }
    let text = std::fs::read_to_string(&hist).map_err(|source| BenchError::Io {
        path: hist.clone(),
        source,
    })?;
    Ok(LatencyHistogram::from_cyclictest_histogram(&text))
}

/// Compare the two histograms.
pub fn compare(
    cyclictest: &LatencyHistogram,
    loop_: &LatencyHistogram,
    settings: Settings,
) -> LatencyComparison {
    let (c, l) = (cyclictest.percentiles(), loop_.percentiles());
    let r = |a: u64, b: u64| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    LatencyComparison {
        cyclictest: c,
        loop_: l,
        ratios: Ratios {
            p50: r(l.p50_ns, c.p50_ns),
            p99: r(l.p99_ns, c.p99_ns),
            p999: r(l.p999_ns, c.p999_ns),
            max: r(l.max_ns, c.max_ns),
        },
        settings,
    }
}
