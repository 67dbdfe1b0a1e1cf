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
    /// The floor could not be measured.
    #[error(transparent)]
    Floor(#[from] FloorError),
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
    /// The mode the loop ran in (`timer`, or `triggered`: its wake-up is then frame seen −
    /// sample time).
    pub mode: Mode,
    /// Sample → command against its floor, merged over the rounds (`null` when a round
    /// lacked a figure).
    pub end_to_end: Option<EndToEnd>,
    /// Each round's floor measurement and its sample → command.
    pub floor_runs: Vec<RoundFloor>,
}

/// The longest floor measurement of a round \[s\].
pub const FLOOR_S: f64 = 5.0;

/// A round's floor with the histograms merged over the rounds.
struct FloorHists {
    summary: RoundFloor,
    end_to_end: LatencyHistogram,
    compute: LatencyHistogram,
    round_trip: LatencyHistogram,
}

/// One round's floor ([`measure_floor`], right after the round's loop run) and its
/// sample → command figures.
#[derive(Clone, Debug, Serialize)]
pub struct RoundFloor {
    /// The floor measurement.
    pub floor: FloorRun,
    /// Sample → command against it.
    pub end_to_end: EndToEnd,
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
    mode: Mode,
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
        cfg.realtime.spin_us = cfg.realtime.spin_us.min(0.5e6 * cfg.run.sample_period_s);
        cfg.realtime.spin_lead_us = cfg.realtime.spin_lead_us.min(cfg.realtime.spin_us);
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
            mode: Mode::Timer,
        }
    }

    /// The same benchmark with the loop in `mode` (`timer`, the default, or `triggered`;
    /// lockstep has no clock to compare).
    pub fn with_mode(mut self, mode: Mode) -> Self {
        self.mode = mode;
        self
    }

    /// The loop's mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// What both sides run with (`duration_s` in all).
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Round `r`'s floor, right after its loop run (whose folder is `loop_dir`), for at most
    /// [`FLOOR_S`] of the round's `round_s`, and its sample → command read from the loop
    /// run's `end_to_end.hgrm` and `compute.hgrm`; `None` when the loop run wrote neither
    /// (the floor is then not measured).
    fn round_floor(
        &self,
        loop_dir: &Path,
        r: u32,
        round_s: f64,
    ) -> Result<Option<FloorHists>, BenchError> {
        let read = |name: &str| std::fs::read_to_string(loop_dir.join(name)).ok();
        let (Some(e2e), Some(compute)) = (read("end_to_end.hgrm"), read("compute.hgrm")) else {
            return Ok(None);
        };
        let (e2e, compute) = (read_hgrm(&e2e), read_hgrm(&compute));
        let mut ipc = self.cfg.ipc.clone();
        ipc.prefix = format!("{}-bench-floor-{}-{r}", ipc.prefix, std::process::id());
        let period_ns = (self.cfg.run.sample_period_s * 1e9).round() as u64;
        let rc = &self.cfg.realtime;
        let (floor, rtt) = measure_floor(
            &ipc,
            &rc.plant,
            &rc.controller,
            period_ns,
            round_s.min(FLOOR_S),
        )?;
        let end_to_end = EndToEnd::new(e2e.percentiles(), floor.round_trip, compute.percentiles());
        Ok(Some(FloorHists {
            summary: RoundFloor { floor, end_to_end },
            end_to_end: e2e,
            compute,
            round_trip: rtt,
        }))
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
        mut round_done: impl FnMut(u32, &LatencyComparison, &DemoSummary, Option<&RoundFloor>),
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
        let mut floor_runs: Vec<RoundFloor> = Vec::new();
        let (mut e2e_all, mut compute_all, mut rtt_all) = (
            LatencyHistogram::new(),
            LatencyHistogram::new(),
            LatencyHistogram::new(),
        );
        let mut every_round_floored = true;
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
                mode: self.mode,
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
            let floor = self.round_floor(&loop_dir, r, round_s)?;
            if let Some(sig) = signals.caught() {
                return Err(BenchError::Interrupted(sig));
            }
            round_done(r, &one, &run, floor.as_ref().map(|f| &f.summary));
            match floor {
                Some(f) => {
                    e2e_all.add(&f.end_to_end);
                    compute_all.add(&f.compute);
                    rtt_all.add(&f.round_trip);
                    floor_runs.push(f.summary);
                }
                None => every_round_floored = false,
            }
            cyc_all.add(&cyc);
            loop_all.add(&lp);
            rounds.push(one);
            loop_runs.push(run);
        }
        let summary = BenchSummary {
            mode: self.mode,
            end_to_end: every_round_floored.then(|| {
                EndToEnd::new(
                    e2e_all.percentiles(),
                    rtt_all.percentiles(),
                    compute_all.percentiles(),
                )
            }),
            floor_runs,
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

// ---- The triggered wake-up and the floor of sample → command --------------------------------

/// One iceoryx2 round trip on the loop's two CPUs with both ends already looking (the floor
/// under sample → command, before the compute): the pinging thread takes the plant's place
/// (its CPU and priority), sends a [`SensorFrame`](crate::wire::SensorFrame) on the grid of whole periods and spins,
/// at most [`FLOOR_ANSWER_BOUND_NS`], for the answer; the echoing thread takes the
/// controller's (CPU, priority), sleeps to [`floor_lead_ns`] before each sample instant,
/// spins for the frame (at most twice the lead from its wake-up) and answers it at once with a
/// [`CommandFrame`](crate::wire::CommandFrame) in a sample loaned before the frame came, as the loop does. Both threads
/// create their own node and ports on a prefix of their own (`{prefix}-floor`).
#[derive(Clone, Debug, Serialize)]
pub struct FloorRun {
    /// Round trips with the echo already looking when the frame came: the pinger's send →
    /// the echo's answer received \[ns\].
    pub round_trip: Percentiles,
    /// Frames the echo found already there at its first look (it woke after them): drained,
    /// not answered, so also counted in `unanswered`.
    pub echo_late: u64,
    /// Frames the pinger got no answer to within the bound.
    pub unanswered: u64,
    /// Frames the echo answered (its warm-up included).
    pub echo_answered: u64,
    /// Periods in which the echo saw no new frame within its spin.
    pub echo_missed: u64,
    /// The pinger's send − its sample instant \[ns\].
    pub ping_lateness: Percentiles,
    /// The echo's wake-up − the instant it slept to \[ns\].
    pub echo_lateness: Percentiles,
}

/// The pinger's bound on one round trip \[ns\]: a round trip that takes longer is counted as
/// unanswered (and the pinger, `SCHED_FIFO`, stops spinning).
pub const FLOOR_ANSWER_BOUND_NS: u64 = 100_000;

/// How long before each sample instant the echo of [`measure_floor`] starts looking: 200 µs,
/// at most a quarter of the period (it spins at most twice that, half the period) \[ns\].
pub fn floor_lead_ns(period_ns: u64) -> u64 {
    200_000.min(period_ns / 4)
}

/// What the echo of [`measure_floor`] counted.
#[derive(Clone, Copy, Debug, Default)]
struct EchoCounts {
    answered: u64,
    late: u64,
    missed: u64,
}

/// Why the floor could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum FloorError {
    /// A thread's iceoryx2 node or ports.
    #[error("floor measurement, {0}")]
    Ipc(String),
    /// A thread's real-time set-up (strict).
    #[error("floor measurement, real-time set-up: {0}")]
    Rt(#[from] rt::RtError),
    /// A thread panicked.
    #[error("floor measurement: a thread panicked")]
    Panicked,
}

/// Measure [`FloorRun`] (and return its round trips' histogram) for `duration_s` at `period_ns` with the processes' thread settings
/// (`ping`: the plant's, `echo`: the controller's) on the service prefix `ipc.prefix`.
pub fn measure_floor(
    ipc: &crate::ipc::services::IpcConfig,
    ping: &RtConfig,
    echo: &RtConfig,
    period_ns: u64,
    duration_s: f64,
) -> Result<(FloorRun, LatencyHistogram), FloorError> {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Barrier};
    let periods = crate::math::samples(duration_s, period_ns.max(1) as f64 * 1e-9);
    let stop = Arc::new(AtomicBool::new(false));
    let ready = Arc::new(Barrier::new(2));
    let echo_thread = {
        let (ipc, cfg, stop, ready) = (ipc.clone(), echo.clone(), stop.clone(), ready.clone());
        std::thread::spawn(move || floor_echo(&ipc, &cfg, period_ns, &stop, &ready))
    };
    // The pinger on a thread of its own too: its real-time set-up (CPU, SCHED_FIFO) must not
    // stay on the caller's thread.
    let ping_thread = {
        let (ipc, cfg, ready) = (ipc.clone(), ping.clone(), ready.clone());
        std::thread::spawn(move || floor_ping(&ipc, &cfg, period_ns, periods, &ready))
    };
    let pinged = ping_thread.join().map_err(|_| FloorError::Panicked);
    stop.store(true, Ordering::Relaxed);
    let (echo_lateness, echo) = echo_thread.join().map_err(|_| FloorError::Panicked)??;
    let (h, ping_lateness, unanswered) = pinged??;
    Ok((
        FloorRun {
            round_trip: h.percentiles(),
            echo_late: echo.late,
            unanswered,
            echo_answered: echo.answered,
            echo_missed: echo.missed,
            ping_lateness: ping_lateness.percentiles(),
            echo_lateness: echo_lateness.percentiles(),
        },
        h,
    ))
}

/// The echo of [`measure_floor`]; returns its wake-ups' lateness and its counts. It answers
/// only frames that came while it was looking.
fn floor_echo(
    ipc: &crate::ipc::services::IpcConfig,
    cfg: &RtConfig,
    period_ns: u64,
    stop: &std::sync::atomic::AtomicBool,
    ready: &std::sync::Barrier,
) -> Result<(LatencyHistogram, EchoCounts), FloorError> {
    use crate::ipc::services;
    use crate::wire::{CommandFrame, SensorFrame};
    let set_up = (|| {
        let report = rt::setup_current_thread(cfg)?;
        let e = |x: &dyn std::fmt::Display| FloorError::Ipc(format!("echo: {x}"));
        let node = services::create_node(ipc, "floor-echo").map_err(|x| e(&x))?;
        let sensor = services::sensor_subscriber(&node, ipc).map_err(|x| e(&x))?;
        let command = services::command_publisher(&node, ipc).map_err(|x| e(&x))?;
        Ok::<_, FloorError>((report, node, sensor, command))
    })();
    ready.wait();
    let (_report, _node, sensor, command) = set_up?;
    let lead = floor_lead_ns(period_ns);
    let mut ticker = rt::Ticker::aligned(period_ns, 0)
        .map_err(|x| FloorError::Ipc(format!("echo clock: {x}")))?;
    let mut answer = CommandFrame::zeroed();
    let mut lateness = LatencyHistogram::new();
    let mut loaned = None;
    let mut last_seq = 0;
    let mut counts = EchoCounts::default();
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        if loaned.is_none() {
            loaned = services::loan(&command, &answer).ok();
        }
        let t = ticker.wait_lead(lead);
        lateness.record(t.lateness_ns);
        let limit = t.woke_ns + 2 * lead;
        // Look until a frame newer than the last one answered comes (see `echo_look`).
        let f = echo_look(
            || {
                if services::has_samples(&sensor) {
                    services::receive_latest::<_, SensorFrame>(&sensor)
                        .ok()
                        .flatten()
                        .map(|f| (f.seq, f))
                } else {
                    None
                }
            },
            || rt::now_ns() >= limit,
            &mut last_seq,
            &mut counts,
        );
        let Some(f) = f else {
            counts.missed += 1;
            continue;
        };
        counts.answered += 1;
        answer.seq += 1;
        answer.sample_seq = f.seq;
        answer.t_sample_ns = f.t_sample_ns;
        let sent = match loaned.take() {
            Some(s) => services::send_loaned(s, &answer),
            None => services::send_copy(&command, &answer),
        };
        sent.map_err(|x| FloorError::Ipc(format!("echo send: {x}")))?;
    }
    Ok((lateness, counts))
}

/// One period of the echo of [`measure_floor`]: look (`take` returns the newest frame and its
/// `seq`, if any) until a frame newer than `last_seq` comes while looking, or `past_bound`.
/// A new frame already there at the first look came before the echo woke: it is drained
/// (`last_seq` moves past it, `counts.late`), not returned, and the look goes on for the
/// period's own frame. Answering it instead would leave the echo a period behind for good: it
/// would sleep through the next frame and find it there again at its next wake-up.
fn echo_look<F>(
    mut take: impl FnMut() -> Option<(u64, F)>,
    mut past_bound: impl FnMut() -> bool,
    last_seq: &mut u64,
    counts: &mut EchoCounts,
) -> Option<F> {
    let mut first = true;
    loop {
        if let Some((seq, f)) = take()
            && seq > *last_seq
        {
            *last_seq = seq;
            if !first {
                return Some(f);
            }
            counts.late += 1;
        }
        if past_bound() {
            return None;
        }
        first = false;
        std::hint::spin_loop();
    }
}

/// The pinger of [`measure_floor`]: `periods` frames; returns the round trips, the pinger's
/// lateness and how many frames no answer came to within the bound.
fn floor_ping(
    ipc: &crate::ipc::services::IpcConfig,
    cfg: &RtConfig,
    period_ns: u64,
    periods: u64,
    ready: &std::sync::Barrier,
) -> Result<(LatencyHistogram, LatencyHistogram, u64), FloorError> {
    use crate::ipc::services;
    use crate::wire::{CommandFrame, SensorFrame};
    let set_up = (|| {
        let report = rt::setup_current_thread(cfg)?;
        let e = |x: &dyn std::fmt::Display| FloorError::Ipc(format!("ping: {x}"));
        let node = services::create_node(ipc, "floor-ping").map_err(|x| e(&x))?;
        let sensor = services::sensor_publisher(&node, ipc).map_err(|x| e(&x))?;
        let command = services::command_subscriber(&node, ipc).map_err(|x| e(&x))?;
        Ok::<_, FloorError>((report, node, sensor, command))
    })();
    ready.wait();
    let (_report, _node, sensor, command) = set_up?;
    let mut ticker = rt::Ticker::aligned(period_ns, 0)
        .map_err(|x| FloorError::Ipc(format!("ping clock: {x}")))?;
    let (mut h, mut lateness) = (LatencyHistogram::new(), LatencyHistogram::new());
    let mut frame = SensorFrame::zeroed();
    let mut unanswered = 0;
    // The first periods connect the ports (iceoryx2 maps a new peer's memory at its first
    // send and receive): not counted.
    let warm_up = 20;
    for k in 0..periods + warm_up {
        if k < warm_up {
            let _ = services::update_connections(&sensor);
        }
        let tick = ticker.wait();
        frame.seq = k + 1;
        let t0 = rt::now_ns();
        let behind = t0 as i64 - tick.deadline_ns as i64;
        frame.t_sample_ns = t0;
        services::send_copy(&sensor, &frame)
            .map_err(|x| FloorError::Ipc(format!("ping send: {x}")))?;
        let got = loop {
            if let Ok(Some(c)) = services::receive_latest::<_, CommandFrame>(&command)
                && c.sample_seq == frame.seq
            {
                break Some(rt::now_ns());
            }
            if rt::now_ns() > t0 + FLOOR_ANSWER_BOUND_NS {
                break None;
            }
            std::hint::spin_loop();
        };
        if k < warm_up {
            continue;
        }
        lateness.record(behind);
        match got {
            Some(t1) => h.record(t1 as i64 - t0 as i64),
            None => unanswered += 1,
        }
    }
    Ok((h, lateness, unanswered))
}

/// Read back an `.hgrm` file written by [`LatencyHistogram::write_hgrm`] (values in µs, each
/// line's count since the previous line), as a histogram at those values: the percentiles
/// come back to the file's resolution.
pub fn read_hgrm(text: &str) -> LatencyHistogram {
    let mut h = LatencyHistogram::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        if let (Some(v), Some(_q), Some(n)) = (it.next(), it.next(), it.next())
            && let (Ok(us), Ok(n)) = (v.parse::<f64>(), n.parse::<u64>())
        {
            h.record_n((us * 1e3).round() as u64, n);
        }
    }
    h
}

/// Sample → command in one round, beside its floor: the plant's end-to-end (sample
/// published → command received), the controller's sample age (command sent − sample time),
/// compute, and the floor's round trip (`floor_*` = round trip + compute, at p50 and p99).
#[derive(Clone, Debug, Serialize)]
pub struct EndToEnd {
    /// The plant's end-to-end \[ns\].
    pub end_to_end: Percentiles,
    /// The floor's round trip \[ns\].
    pub round_trip: Percentiles,
    /// The loop's compute time (frame taken → command sent) \[ns\].
    pub compute: Percentiles,
    /// Round trip p50 + compute p50 \[ns\].
    pub floor_p50_ns: u64,
    /// Round trip p99 + compute p99 \[ns\].
    pub floor_p99_ns: u64,
    /// End-to-end / floor at p50 and p99.
    pub ratio_p50: f64,
    /// See `ratio_p50`.
    pub ratio_p99: f64,
}

impl EndToEnd {
    /// The comparison of `end_to_end` with the floor `round_trip` + `compute`.
    pub fn new(end_to_end: Percentiles, round_trip: Percentiles, compute: Percentiles) -> Self {
        let floor_p50_ns = round_trip.p50_ns + compute.p50_ns;
        let floor_p99_ns = round_trip.p99_ns + compute.p99_ns;
        let r = |a: u64, b: u64| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        Self {
            ratio_p50: r(end_to_end.p50_ns, floor_p50_ns),
            ratio_p99: r(end_to_end.p99_ns, floor_p99_ns),
            end_to_end,
            round_trip,
            compute,
            floor_p50_ns,
            floor_p99_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames `seq` offered one per look in the order given (`None`: nothing there).
    fn looks(offers: &[Option<u64>]) -> impl FnMut() -> Option<(u64, u64)> + '_ {
        let mut it = offers.iter();
        move || it.next().copied().flatten().map(|s| (s, s))
    }

    #[test]
    fn the_echo_drains_a_frame_it_woke_after_and_answers_the_one_that_comes_while_looking() {
        let (mut last, mut counts) = (4, EchoCounts::default());
        // Frame 5 is there at the first look (the echo woke late); frame 6 comes later.
        let offers = [Some(5), None, None, Some(6)];
        let mut n = 0;
        let got = echo_look(
            looks(&offers),
            || {
                n += 1;
                n > 10
            },
            &mut last,
            &mut counts,
        );
        assert_eq!(got, Some(6));
        assert_eq!((last, counts.late), (6, 1));
        // The next period starts in step: nothing there at the first look, frame 7 comes.
        let offers = [None, Some(7)];
        let got = echo_look(looks(&offers), || false, &mut last, &mut counts);
        assert_eq!(got, Some(7));
        assert_eq!(counts.late, 1);
    }

    #[test]
    fn the_echo_skips_frames_seen_before_and_gives_up_at_its_bound() {
        let (mut last, mut counts) = (6, EchoCounts::default());
        let offers = [None, Some(6), Some(5), None];
        let mut n = 0;
        let got = echo_look(
            looks(&offers),
            || {
                n += 1;
                n >= 4
            },
            &mut last,
            &mut counts,
        );
        assert_eq!(got, None);
        assert_eq!((last, counts.late), (6, 0));
    }
}
