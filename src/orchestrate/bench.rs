//! `ehactl bench latency`: the loop's wake-up lateness beside cyclictest's, measured in the
//! same run on the same CPU, priority, interval, memory locking and PM QoS.
//!
//! In each of `--rounds` rounds ([`Bench::run`]) cyclictest runs for duration / rounds (`-t1 -a CPU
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

use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::realtime::Mode;
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::orchestrate::children::{Kid, as_child};
use crate::orchestrate::demo::{self, DemoError, DemoOptions, DemoSummary};
use crate::rt::{self, RtConfig, StopSignals};

/// The shortest side of one round \[s\]: duration / rounds must leave at least this.
pub const MIN_ROUND_S: f64 = 2.0;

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
    /// The plant beside cyclictest could not be started.
    #[error("cannot start the plant beside cyclictest: {0}")]
    Plant(std::io::Error),
    /// The loop's side (a demo run) failed.
    #[error(transparent)]
    Loop(#[from] DemoError),
    /// The effective config could not be written as TOML.
    #[error("writing the effective config: {0}")]
    Toml(#[from] toml::ser::Error),
    /// The summary could not be written as JSON.
    #[error("writing the summary: {0}")]
    Json(#[from] serde_json::Error),
    /// A stop signal (its number) ended the rounds.
    #[error("interrupted by {}", rt::signal_name(*.0))]
    Interrupted(i32),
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
    /// Interval \[µs\].
    pub interval_us: u64,
    /// Duration of each side \[s\].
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

/// `summary.json` of the benchmark: the comparison of the merged histograms, each round's,
/// and each round's loop run.
#[derive(Clone, Debug, Serialize)]
pub struct BenchSummary {
    /// Both sides merged over the rounds.
    #[serde(flatten)]
    pub merged: LatencyComparison,
    /// Each round's comparison.
    pub rounds: Vec<LatencyComparison>,
    /// The worst round's compute-time p99 \[ns\] (NaN when no round reported one).
    pub compute_p99_ns_worst_round: f64,
    /// Each round's loop run (the demo's summary).
    pub loop_runs: Vec<DemoSummary>,
}

impl BenchSummary {
    /// The controller's deadline misses over every round.
    pub fn deadline_misses(&self) -> u64 {
        self.loop_runs
            .iter()
            .filter_map(|d| d.controller["counters"]["deadline_misses"].as_u64())
            .sum()
    }
}

/// A round's compute-time p99 \[ns\] from its loop run (NaN when missing).
pub fn compute_p99_ns(run: &DemoSummary) -> f64 {
    run.controller["compute"]["p99_ns"]
        .as_f64()
        .unwrap_or(f64::NAN)
}

/// The benchmark, ready to run: the effective config at the loop rate and the settings both
/// sides share.
#[derive(Clone, Debug)]
pub struct Bench {
    cfg: ClosedLoopConfig,
    settings: Settings,
    rounds: u32,
    out: PathBuf,
}

impl Bench {
    /// The benchmark of `cfg` at `rate_hz` for `duration_s` per side in all, alternated in
    /// `rounds` rounds, writing into `out`. The sample period becomes 1 / `rate_hz`, with
    /// whole RK4 sub-steps per period and the timer phase at most half a period; CPU and
    /// priority are the controller's (`[realtime.controller]`, else its defaults).
    pub fn new(
        mut cfg: ClosedLoopConfig,
        rate_hz: f64,
        duration_s: f64,
        rounds: u32,
        out: PathBuf,
    ) -> Self {
        cfg.run.sample_period_s = 1.0 / rate_hz;
        if let PlantConfig::P1(p) = &mut cfg.plant {
            // Keep whole RK4 sub-steps per period.
            let n = (cfg.run.sample_period_s / p.substep_s).round().max(1.0);
            p.substep_s = cfg.run.sample_period_s / n;
        }
        cfg.realtime.phase_us = cfg.realtime.phase_us.min(0.5e6 * cfg.run.sample_period_s);
        let (rc, default) = (&cfg.realtime.controller, RtConfig::default());
        let settings = Settings {
            cpu: rc.cpu.or(default.cpu).unwrap_or_default(),
            priority: rc
                .fifo_priority
                .or(default.fifo_priority)
                .unwrap_or_default(),
            interval_us: (cfg.run.sample_period_s * 1e6).round() as u64,
            duration_s,
        };
        Self {
            cfg,
            settings,
            rounds: rounds.max(1),
            out,
        }
    }

    /// What both sides run with (`duration_s` in all).
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The rounds.
    pub fn rounds(&self) -> u32 {
        self.rounds
    }

    /// Run the rounds with `exe` (this ehactl), calling `round_done(r, comparison, loop_run)`
    /// after each, and write `bench.toml` (the effective config), `round-{r}/` and
    /// `summary.json` into the output folder. A stop signal (SIGINT, SIGTERM, SIGHUP) ends
    /// the rounds: the round's children are stopped (the controller first), the round's
    /// folder keeps what they wrote, and the error names the signal.
    pub fn run(
        &self,
        exe: &Path,
        mut round_done: impl FnMut(u32, &LatencyComparison, &DemoSummary),
    ) -> Result<BenchSummary, BenchError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| BenchError::Io { path, source }
        };
        std::fs::create_dir_all(&self.out).map_err(io(&self.out))?;
        let config = self.out.join("bench.toml");
        std::fs::write(&config, toml::to_string_pretty(&self.cfg)?).map_err(io(&config))?;
        let signals =
            StopSignals::install().map_err(|e| BenchError::Loop(DemoError::Signals(e)))?;
        let round_s = (self.settings.duration_s / f64::from(self.rounds)).round();
        let prefix = &self.cfg.ipc.prefix;
        let pid = std::process::id();
        let (mut cyc_all, mut loop_all) = (LatencyHistogram::new(), LatencyHistogram::new());
        let mut rounds = Vec::new();
        let mut loop_runs = Vec::new();
        for r in 1..=self.rounds {
            let dir = self.out.join(format!("round-{r}"));
            let round_settings = Settings {
                duration_s: round_s,
                ..self.settings.clone()
            };
            // The same conditions for both sides: the plant process runs on its CPU during
            // cyclictest too (publishing, and waiting for commands that never come).
            let plant_dir = dir.join("cyclictest_plant");
            std::fs::create_dir_all(&plant_dir).map_err(io(&plant_dir))?;
            let log = |name: &str| {
                let p = plant_dir.join(name);
                std::fs::File::create(&p).map_err(io(&p))
            };
            let mut cmd = Command::new(exe);
            let plant = as_child(&mut cmd)
                .args(["plant", "--mode", "timer", "--prefix"])
                .arg(format!("{prefix}-bench-cyc-{pid}-{r}"))
                .arg("--config")
                .arg(&config)
                .arg("--out")
                .arg(&plant_dir)
                .arg("--duration")
                .arg(format!("{}", round_s + 2.0))
                .stdout(log("plant.log")?)
                .stderr(log("plant.err")?)
                .spawn()
                .map_err(BenchError::Plant)?;
            let mut plant = Kid::new(plant, "plant", &plant_dir, "plant_summary.json");
            let cyc = run_cyclictest(&round_settings, &dir);
            // SIGTERM (the plant writes its outputs), SIGKILL only after the grace.
            plant.stop();
            if let Some(sig) = signals.caught() {
                return Err(BenchError::Interrupted(sig));
            }
            let cyc = cyc?;
            let loop_dir = dir.join("loop");
            let opts = DemoOptions {
                config: config.clone(),
                mode: Mode::Timer,
                duration_s: round_s,
                sample_period_s: self.cfg.run.sample_period_s,
                out: loop_dir.clone(),
                prefix: format!("{prefix}-bench-{pid}-{r}"),
                child_args: Vec::new(),
                record: false,
            };
            let run = demo::run(exe, &opts, 0.0)?;
            if let Some(sig) = signals.caught() {
                return Err(BenchError::Interrupted(sig));
            }
            let hist = loop_dir.join("wake_lateness_histogram.txt");
            let text = std::fs::read_to_string(&hist).map_err(io(&hist))?;
            let lp = LatencyHistogram::from_cyclictest_histogram(&text);
            let one = compare(&cyc, &lp, round_settings);
            round_done(r, &one, &run);
            cyc_all.add(&cyc);
            loop_all.add(&lp);
            rounds.push(one);
            loop_runs.push(run);
        }
        let summary = BenchSummary {
            merged: compare(&cyc_all, &loop_all, self.settings.clone()),
            rounds,
            compute_p99_ns_worst_round: loop_runs
                .iter()
                .map(compute_p99_ns)
                .fold(f64::NAN, f64::max),
            loop_runs,
        };
        let p = self.out.join("summary.json");
        std::fs::write(&p, serde_json::to_string_pretty(&summary)? + "\n").map_err(io(&p))?;
        Ok(summary)
    }
}
