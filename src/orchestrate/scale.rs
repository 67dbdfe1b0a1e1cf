//! `ehactl bench scale`: what more axes and a faster loop cost.
//!
//! For every combination of an axis count (`run.axes`, 1..=[`MAX_AXES`]) and a loop rate
//! (1 Hz ..= [`MAX_RATE_HZ`]) ([`plan`]), the config is set to that many axes at that rate
//! ([`scaled_config`]: the sample period, whole RK4 sub-steps, the timer-mode timing inside
//! the period and the counts in periods kept in time) and measured as `ehactl bench latency`
//! measures one ([`crate::orchestrate::bench`]): in each of `rounds` rounds cyclictest runs on
//! the controller's CPU, priority and interval with the plant process beside it, then the
//! demo in timer mode for as long. Then a lockstep demo of the same combination gives the
//! loop's speed without a clock (samples per second of wall time).
//!
//! What each combination reports ([`CombinationResult`]): the wake-up lateness of the loop
//! and of cyclictest (histograms merged over the rounds), the compute time (frame taken →
//! command sent; the median of the rounds' p50 and the worst round's p99, the controller
//! keeps no histogram file of it to merge) as such and as a share of the period, per axis
//! (p50 / axes), the deadline misses and overruns, and the lockstep speed. Without
//! cyclictest the loop's side is still measured and the result says cyclictest was missing.
//!
//! The lockstep speed is the plant's answers over the time from its first answer to its
//! last (`plant_summary.json`'s `answered_span_s`), so the processes' start and end
//! (hundreds of ms on a shared VM, and varying by as much) drop out.
//!
//! Outputs ([`write_outputs`]): `scale.json` (every result and the settings), `scale.md` (the
//! table [`table`] gives) and `scale.png` (compute time against axes, one line per rate).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::realtime::Mode;
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::orchestrate::bench::{self, BenchError, Settings};
use crate::orchestrate::children::{Kid, as_child};
use crate::orchestrate::demo::{self, DemoError, DemoOptions, DemoSummary};
use crate::rt::{self, RtConfig, StopSignals};
use crate::telemetry::plot::{Panel, PlotError, Series, plot_panels};
use crate::wire::MAX_AXES;

/// The fastest loop the benchmark runs \[Hz\]: the 4 kHz the docs support (docs/realtime.md,
/// "Rates"); faster loops are not part of the design.
pub const MAX_RATE_HZ: f64 = 4000.0;

/// The default axis counts.
pub const DEFAULT_AXES: &[usize] = &[1, 2, 4, 8, 16];

/// The default rates \[Hz\].
pub const DEFAULT_RATES_HZ: &[f64] = &[1000.0, 2000.0, 4000.0];

/// The timer phase at most this share of the period (rig.toml: 200 µs of 1000; at 4 kHz
/// 125 µs, as config/rig-4khz.toml).
const PHASE_SHARE: f64 = 0.5;
/// The deadline budget at most this share of the period (at 4 kHz 200 µs, as
/// config/rig-4khz.toml: a miss is counted before the plant gives up on the command at 90 %).
const BUDGET_SHARE: f64 = 0.8;
/// The pre-warm lead at most this share of the period.
const PREWARM_SHARE: f64 = 0.25;

/// A list given to the benchmark that it cannot run.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// An empty list.
    #[error("--{0} needs at least one value")]
    Empty(&'static str),
    /// A value that is not a number.
    #[error("--{what}: `{value}` is not a number")]
    NotANumber {
        /// Which list.
        what: &'static str,
        /// The value.
        value: String,
    },
    /// An axis count outside 1..=MAX_AXES.
    #[error("--axes: {0} is outside 1..={MAX_AXES} (one loop runs at most {MAX_AXES} axes)")]
    Axes(u64),
    /// A rate outside (0, MAX_RATE_HZ].
    #[error(
        "--rates: {0} Hz is outside 1..={MAX_RATE_HZ} Hz (the docs support loops up to 4 kHz, docs/realtime.md \"Rates\")"
    )]
    Rate(f64),
}

/// Parse `--axes`: comma-separated counts in 1..=[`MAX_AXES`], kept in the order given,
/// repeats dropped.
pub fn parse_axes(s: &str) -> Result<Vec<usize>, PlanError> {
    let mut out = Vec::new();
    for v in split(s, "axes")? {
        let n: u64 = v.parse().map_err(|_| PlanError::NotANumber {
            what: "axes",
            value: v.to_string(),
        })?;
        if n == 0 || n > MAX_AXES as u64 {
            return Err(PlanError::Axes(n));
        }
        if !out.contains(&(n as usize)) {
            out.push(n as usize);
        }
    }
    Ok(out)
}

/// Parse `--rates`: comma-separated rates \[Hz\] in 1..=[`MAX_RATE_HZ`], kept in the order
/// given, repeats dropped.
pub fn parse_rates(s: &str) -> Result<Vec<f64>, PlanError> {
    let mut out = Vec::new();
    for v in split(s, "rates")? {
        let r: f64 = v.parse().map_err(|_| PlanError::NotANumber {
            what: "rates",
            value: v.to_string(),
        })?;
        if !(1.0..=MAX_RATE_HZ).contains(&r) {
            return Err(PlanError::Rate(r));
        }
        if !out.contains(&r) {
            out.push(r);
        }
    }
    Ok(out)
}

/// The trimmed, non-empty items of a comma-separated list.
fn split<'a>(s: &'a str, what: &'static str) -> Result<Vec<&'a str>, PlanError> {
    let items: Vec<&str> = s
        .split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .collect();
    if items.is_empty() {
        return Err(PlanError::Empty(what));
    }
    Ok(items)
}

/// One measured combination: this many axes at this rate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Combination {
    /// Axes in the loop (`run.axes`).
    pub axes: usize,
    /// Loop rate \[Hz\].
    pub rate_hz: f64,
}

impl Combination {
    /// The sample period \[µs\].
    pub fn period_us(&self) -> f64 {
        1e6 / self.rate_hz
    }

    /// The run folder's name: `a{axes}-r{rate}`.
    pub fn dir_name(&self) -> String {
        format!("a{}-r{}", self.axes, self.rate_hz)
    }
}

/// Every combination, rate by rate (in the order given), each rate's axes in the order given.
pub fn plan(axes: &[usize], rates_hz: &[f64]) -> Vec<Combination> {
    rates_hz
        .iter()
        .flat_map(|&rate_hz| axes.iter().map(move |&axes| Combination { axes, rate_hz }))
        .collect()
}

/// `cfg` with `axes` axes at `rate_hz`: `run.axes` and `run.sample_period_s` set, the plant's
/// sub-step the longest one no longer than `cfg`'s that divides the period, the timer phase,
/// the pre-warm lead and the deadline budget at most half, a quarter and 80 % of the period,
/// and the counts in periods (the plant's watchdog, `[safety]`'s counts) scaled by the ratio
/// of the periods so they keep `cfg`'s meaning in time (as config/rig-4khz.toml does by hand).
/// `[[axis]]` tables beyond `axes` are dropped.
pub fn scaled_config(cfg: &ClosedLoopConfig, c: Combination) -> ClosedLoopConfig {
    let mut cfg = cfg.clone();
    let (t0, t) = (cfg.run.sample_period_s, 1.0 / c.rate_hz);
    cfg.run.axes = c.axes as u32;
    cfg.axis.truncate(c.axes);
    cfg.run.sample_period_s = t;
    if let PlantConfig::P1(p) = &mut cfg.plant {
        let n = (t / p.substep_s - 1e-9).ceil().max(1.0);
        p.substep_s = t / n;
    }
    let t_us = t * 1e6;
    let rtc = &mut cfg.realtime;
    rtc.phase_us = rtc.phase_us.min(PHASE_SHARE * t_us);
    rtc.prewarm_us = rtc.prewarm_us.min(PREWARM_SHARE * t_us);
    rtc.deadline_budget_us = rtc.deadline_budget_us.min(BUDGET_SHARE * t_us);
    let k = t0 / t;
    let scale32 = |n: u32| ((f64::from(n) * k).round().max(1.0)).min(f64::from(u32::MAX)) as u32;
    rtc.watchdog_periods = scale32(rtc.watchdog_periods);
    let s = &mut cfg.safety;
    s.stale_after_cycles = scale32(s.stale_after_cycles);
    s.trip_after = scale32(s.trip_after);
    s.overrun_trip_after = scale32(s.overrun_trip_after);
    s.status_every_cycles = scale32(s.status_every_cycles);
    if s.frozen_after_frames > 0 {
        s.frozen_after_frames = scale32(s.frozen_after_frames);
    }
    s.max_seq_jump = ((s.max_seq_jump as f64 * k).round().max(1.0)) as u64;
    cfg
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum ScaleError {
    /// A combination's config is not valid (the first violated rule).
    #[error("{axes} axes at {rate_hz} Hz: the config is not valid: {key}: {message}")]
    Config {
        /// Axes.
        axes: usize,
        /// Rate \[Hz\].
        rate_hz: f64,
        /// The key.
        key: String,
        /// Why.
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// cyclictest (or the plant beside it) failed.
    #[error(transparent)]
    Cyclictest(#[from] BenchError),
    /// A demo run failed.
    #[error(transparent)]
    Loop(#[from] DemoError),
    /// The config could not be written as TOML.
    #[error("writing a combination's config: {0}")]
    Toml(#[from] toml::ser::Error),
    /// The results could not be written as JSON.
    #[error("writing scale.json: {0}")]
    Json(#[from] serde_json::Error),
    /// The plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A stop signal (its number) ended the run.
    #[error("interrupted by {}", rt::signal_name(*.0))]
    Interrupted(i32),
}

/// The lockstep speed of a combination.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct LockstepSpeed {
    /// Samples of the long run.
    pub samples: u64,
    /// Wall time of the run \[s\] (start and end of the processes included).
    pub wall_s: f64,
    /// Answers after the first per second of the plant's `answered_span_s` (NaN with fewer
    /// than two answers).
    pub samples_per_s: f64,
    /// `samples_per_s` × the sample period: how many times faster than real time.
    pub times_real_time: f64,
    /// The lockstep run was judged good.
    pub ok: bool,
}

/// What one combination measured.
#[derive(Clone, Debug, Serialize)]
pub struct CombinationResult {
    /// Axes.
    pub axes: usize,
    /// Rate \[Hz\].
    pub rate_hz: f64,
    /// Sample period \[µs\].
    pub period_us: f64,
    /// Timer phase, pre-warm lead and deadline budget the loop ran with \[µs\].
    pub phase_us: f64,
    /// Pre-warm lead \[µs\].
    pub prewarm_us: f64,
    /// Deadline budget \[µs\].
    pub deadline_budget_us: f64,
    /// The loop's wake-up lateness, merged over the rounds \[ns, 1 µs resolution\].
    pub loop_wake: Percentiles,
    /// cyclictest's, merged over the rounds (`None`: cyclictest was missing).
    pub cyclictest_wake: Option<Percentiles>,
    /// Compute time p50: the median of the rounds' \[ns\].
    pub compute_p50_ns: f64,
    /// Compute time p99: the worst round's \[ns\].
    pub compute_p99_ns: f64,
    /// `compute_p50_ns` as a share of the period \[%\].
    pub compute_p50_pct: f64,
    /// `compute_p99_ns` as a share of the period \[%\].
    pub compute_p99_pct: f64,
    /// `compute_p50_ns` / axes \[ns\].
    pub compute_p50_per_axis_ns: f64,
    /// Deadline misses over the rounds.
    pub deadline_misses: u64,
    /// Overruns over the rounds.
    pub overruns: u64,
    /// Controller cycles over the rounds.
    pub cycles: u64,
    /// Every timer round was judged good.
    pub timer_ok: bool,
    /// What the judge said of the rounds that were not (one line each).
    pub timer_reasons: Vec<String>,
    /// The lockstep speed (`None` when not measured).
    pub lockstep: Option<LockstepSpeed>,
}

/// `scale.json`.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleSummary {
    /// The controller's CPU and priority, cyclictest's too \[the interval is each rate's\].
    pub cpu: usize,
    /// SCHED_FIFO priority.
    pub priority: u8,
    /// Each side's time per combination, in all rounds \[s\].
    pub duration_s: f64,
    /// Rounds per combination.
    pub rounds: u32,
    /// Samples of each long lockstep run (0: not measured).
    pub lockstep_samples: u64,
    /// Whether cyclictest was found.
    pub cyclictest_found: bool,
    /// Every combination's result, in the order run.
    pub results: Vec<CombinationResult>,
}

/// The benchmark's settings.
#[derive(Clone, Debug)]
pub struct ScaleOptions {
    /// The combinations, in the order they run.
    pub combinations: Vec<Combination>,
    /// Each side's time per combination, in all rounds \[s\] (0: no timer part).
    pub duration_s: f64,
    /// Rounds per combination (at least 1).
    pub rounds: u32,
    /// Samples of each long lockstep run (0: no lockstep part).
    pub lockstep_samples: u64,
    /// Output folder.
    pub out: PathBuf,
}

/// What the run tells its caller as it goes.
#[derive(Clone, Copy, Debug)]
pub enum Progress<'a> {
    /// Combination `i` of `n` (from 1) starts.
    Combination {
        /// Which.
        i: usize,
        /// Of how many.
        n: usize,
        /// The combination.
        c: Combination,
    },
    /// A timer round of the current combination starts.
    Round {
        /// Which (from 1).
        r: u32,
        /// Of how many.
        of: u32,
    },
    /// cyclictest is not installed: the loop's side only from now on.
    NoCyclictest,
    /// The lockstep runs start.
    Lockstep,
    /// Combination done.
    Done(&'a CombinationResult),
}

/// Run every combination of `opts` on `base` with `exe` (this ehactl), telling `progress`
/// as it goes, and write [`write_outputs`]' files into `opts.out` (each combination's run
/// folders in `{out}/{a…-r…}/`). A stop signal ends the run: the children are stopped and
/// the error names the signal.
pub fn run(
    exe: &Path,
    base: &ClosedLoopConfig,
    opts: &ScaleOptions,
    mut progress: impl FnMut(Progress<'_>),
) -> Result<ScaleSummary, ScaleError> {
    // Every combination's config is checked before anything runs.
    let cfgs = opts
        .combinations
        .iter()
        .map(|&c| {
            let cfg = scaled_config(base, c);
            match crate::config::violations(&cfg).into_iter().next() {
                None => Ok((c, cfg)),
                Some((key, message)) => Err(ScaleError::Config {
                    axes: c.axes,
                    rate_hz: c.rate_hz,
                    key,
                    message,
                }),
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    mkdir(&opts.out)?;
    let signals = StopSignals::install().map_err(|e| ScaleError::Loop(DemoError::Signals(e)))?;
    let (rc, default) = (&base.realtime.controller, RtConfig::default());
    let cpu = rc.cpu.or(default.cpu).unwrap_or_default();
    let priority = rc
        .fifo_priority
        .or(default.fifo_priority)
        .unwrap_or_default();
    let mut cyclictest_found = true;
    let mut results = Vec::new();
    let n = cfgs.len();
    for (i, (c, cfg)) in cfgs.into_iter().enumerate() {
        progress(Progress::Combination { i: i + 1, n, c });
        let dir = opts.out.join(c.dir_name());
        mkdir(&dir)?;
        let config = dir.join("scale.toml");
        write(&config, toml::to_string_pretty(&cfg)?)?;
        let run = Combo {
            exe,
            cfg: &cfg,
            config: &config,
            dir: &dir,
            c,
            cpu,
            priority,
            signals,
        };
        let r = run.measure(opts, &mut cyclictest_found, &mut progress)?;
        progress(Progress::Done(&r));
        results.push(r);
    }
    let summary = ScaleSummary {
        cpu,
        priority,
        duration_s: opts.duration_s,
        rounds: opts.rounds.max(1),
        lockstep_samples: opts.lockstep_samples,
        cyclictest_found,
        results,
    };
    write_outputs(&summary, &opts.out)?;
    Ok(summary)
}

/// One combination's run.
struct Combo<'a> {
    exe: &'a Path,
    cfg: &'a ClosedLoopConfig,
    config: &'a Path,
    dir: &'a Path,
    c: Combination,
    cpu: usize,
    priority: u8,
    signals: StopSignals,
}

impl Combo<'_> {
    /// The timer rounds, then the lockstep runs.
    fn measure(
        &self,
        opts: &ScaleOptions,
        cyclictest_found: &mut bool,
        progress: &mut impl FnMut(Progress<'_>),
    ) -> Result<CombinationResult, ScaleError> {
        let rounds = opts.rounds.max(1);
        let round_s = opts.duration_s / f64::from(rounds);
        let (mut cyc_all, mut loop_all) = (LatencyHistogram::new(), LatencyHistogram::new());
        let mut runs: Vec<DemoSummary> = Vec::new();
        if opts.duration_s > 0.0 {
            for r in 1..=rounds {
                progress(Progress::Round { r, of: rounds });
                let rdir = self.dir.join(format!("round-{r}"));
                if *cyclictest_found {
                    match self.cyclictest(&rdir, round_s, r) {
                        Ok(h) => cyc_all.add(&h),
                        Err(ScaleError::Cyclictest(BenchError::NoCyclictest)) => {
                            *cyclictest_found = false;
                            progress(Progress::NoCyclictest);
                        }
                        Err(e) => return Err(e),
                    }
                }
                let loop_dir = rdir.join("loop");
                let run = self.demo(Mode::Timer, round_s, &loop_dir, &format!("t{r}"))?;
                let hist = loop_dir.join("wake_lateness_histogram.txt");
                let text = std::fs::read_to_string(&hist).map_err(|source| ScaleError::Io {
                    path: hist.clone(),
                    source,
                })?;
                loop_all.add(&LatencyHistogram::from_cyclictest_histogram(&text));
                runs.push(run);
            }
        }
        let lockstep = match opts.lockstep_samples {
            0 => None,
            samples => {
                progress(Progress::Lockstep);
                Some(self.lockstep(samples)?)
            }
        };
        let counter = |name: &str| -> u64 {
            runs.iter()
                .filter_map(|d| d.controller["counters"][name].as_u64())
                .sum()
        };
        let compute = |p: &str| -> Vec<f64> {
            runs.iter()
                .filter_map(|d| d.controller["compute"][p].as_f64())
                .collect()
        };
        let compute_p50_ns = median(compute("p50_ns"));
        let compute_p99_ns = compute("p99_ns").into_iter().fold(f64::NAN, f64::max);
        let period_ns = self.c.period_us() * 1e3;
        let timer_reasons: Vec<String> = runs
            .iter()
            .enumerate()
            .flat_map(|(i, d)| {
                d.verdict
                    .reasons
                    .iter()
                    .map(move |s| format!("round {}: {s}", i + 1))
            })
            .collect();
        Ok(CombinationResult {
            axes: self.c.axes,
            rate_hz: self.c.rate_hz,
            period_us: self.c.period_us(),
            phase_us: self.cfg.realtime.phase_us,
            prewarm_us: self.cfg.realtime.prewarm_us,
            deadline_budget_us: self.cfg.realtime.deadline_budget_us,
            loop_wake: loop_all.percentiles(),
            cyclictest_wake: (!cyc_all.is_empty()).then(|| cyc_all.percentiles()),
            compute_p50_ns,
            compute_p99_ns,
            compute_p50_pct: 100.0 * compute_p50_ns / period_ns,
            compute_p99_pct: 100.0 * compute_p99_ns / period_ns,
            compute_p50_per_axis_ns: compute_p50_ns / self.c.axes as f64,
            deadline_misses: counter("deadline_misses"),
            overruns: counter("overruns"),
            cycles: counter("cycles"),
            timer_ok: !runs.is_empty() && runs.iter().all(|d| d.verdict.ok),
            timer_reasons,
            lockstep,
        })
    }

    /// One demo of this combination in `mode` for `duration_s` into `out`.
    fn demo(
        &self,
        mode: Mode,
        duration_s: f64,
        out: &Path,
        tag: &str,
    ) -> Result<DemoSummary, ScaleError> {
        let opts = DemoOptions {
            config: self.config.to_path_buf(),
            mode,
            duration_s,
            sample_period_s: self.cfg.run.sample_period_s,
            out: out.to_path_buf(),
            prefix: format!(
                "{}-scale-{}-{}-{tag}",
                self.cfg.ipc.prefix,
                std::process::id(),
                self.c.dir_name()
            ),
            child_args: Vec::new(),
            record: false,
        };
        let run = demo::run(self.exe, &opts, 0.0)?;
        match self.signals.caught() {
            Some(sig) => Err(ScaleError::Interrupted(sig)),
            None => Ok(run),
        }
    }

    /// cyclictest for `round_s` at this rate on the controller's CPU and priority, with the
    /// plant process beside it on its own CPU, as during the loop (publishing, and waiting
    /// for commands that never come); its histogram.
    fn cyclictest(
        &self,
        rdir: &Path,
        round_s: f64,
        r: u32,
    ) -> Result<LatencyHistogram, ScaleError> {
        let plant_dir = rdir.join("cyclictest_plant");
        mkdir(&plant_dir)?;
        let log = |name: &str| {
            let p = plant_dir.join(name);
            std::fs::File::create(&p).map_err(|source| ScaleError::Io { path: p, source })
        };
        let settings = Settings {
            cpu: self.cpu,
            priority: self.priority,
            interval_us: self.c.period_us().round() as u64,
            duration_s: round_s,
        };
        let mut cmd = Command::new(self.exe);
        let plant = as_child(&mut cmd)
            .args(["plant", "--mode", "timer", "--prefix"])
            .arg(format!(
                "{}-scale-cyc-{}-{}-{r}",
                self.cfg.ipc.prefix,
                std::process::id(),
                self.c.dir_name()
            ))
            .arg("--config")
            .arg(self.config)
            .arg("--out")
            .arg(&plant_dir)
            .arg("--duration")
            .arg(format!("{}", round_s.ceil() + 2.0))
            .stdout(log("plant.log")?)
            .stderr(log("plant.err")?)
            .spawn()
            .map_err(|e| ScaleError::Cyclictest(BenchError::Plant(e)))?;
        let mut plant = Kid::new(plant, "plant", &plant_dir, "plant_summary.json");
        let cyc = bench::run_cyclictest(&settings, rdir);
        // SIGTERM (the plant writes its outputs), SIGKILL only after the grace.
        plant.stop();
        if let Some(sig) = self.signals.caught() {
            return Err(ScaleError::Interrupted(sig));
        }
        Ok(cyc?)
    }

    /// The lockstep speed: a run of `samples` samples, its answers over the plant's
    /// `answered_span_s` (first answer to last: the loop's own pace, without the processes'
    /// start-up, which on a loaded machine varies more than a short run lasts).
    fn lockstep(&self, samples: u64) -> Result<LockstepSpeed, ScaleError> {
        let t = self.cfg.run.sample_period_s;
        let run = self.demo(
            Mode::Lockstep,
            samples as f64 * t,
            &self.dir.join("lockstep"),
            "l",
        )?;
        let answers = run.plant["end_to_end"]["count"].as_u64().unwrap_or(0);
        let span_s = run.plant["answered_span_s"].as_f64().unwrap_or(0.0);
        let samples_per_s = if answers > 1 && span_s > 0.0 {
            (answers - 1) as f64 / span_s
        } else {
            f64::NAN
        };
        Ok(LockstepSpeed {
            samples: run.plant["samples"].as_u64().unwrap_or(0),
            wall_s: run.wall_s,
            samples_per_s,
            times_real_time: samples_per_s * t,
            ok: run.verdict.ok,
        })
    }
}

/// The median of `v` (NaN when empty).
fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn mkdir(p: &Path) -> Result<(), ScaleError> {
    std::fs::create_dir_all(p).map_err(|source| ScaleError::Io {
        path: p.to_path_buf(),
        source,
    })
}

fn write(p: &Path, text: String) -> Result<(), ScaleError> {
    std::fs::write(p, text).map_err(|source| ScaleError::Io {
        path: p.to_path_buf(),
        source,
    })
}

/// A latency \[ns\] in µs, whole.
fn us(ns: u64) -> String {
    format!("{}", ns / 1000)
}

/// A time \[ns\] in µs with two decimals, `-` if not finite.
fn us2(ns: f64) -> String {
    if ns.is_finite() {
        format!("{:.2}", ns / 1e3)
    } else {
        "-".into()
    }
}

/// A share with one decimal, `-` if not finite.
fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "-".into()
    }
}

/// The results as a Markdown table: one row per combination.
pub fn table(s: &ScaleSummary) -> String {
    let mut t = String::from(
        "| axes | rate [Hz] | wake p50 loop / cyclictest [µs] | wake p99 loop / cyclictest [µs] \
         | compute p50 [µs] | compute p99 [µs] | p50 / p99 of period [%] | p50 per axis [µs] \
         | deadline misses | lockstep [samples/s] | lockstep [× real time] |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in &s.results {
        let (c50, c99) = r
            .cyclictest_wake
            .map_or(("-".into(), "-".into()), |c| (us(c.p50_ns), us(c.p99_ns)));
        let (ls, lx) = r.lockstep.map_or(("-".into(), "-".into()), |l| {
            if l.samples_per_s.is_finite() {
                (
                    format!("{:.0}", l.samples_per_s),
                    format!("{:.1}", l.times_real_time),
                )
            } else {
                ("-".into(), "-".into())
            }
        });
        let timer = r.loop_wake.count > 0;
        let w = |p: u64| if timer { us(p) } else { "-".into() };
        t.push_str(&format!(
            "| {} | {} | {} / {c50} | {} / {c99} | {} | {} | {} / {} | {} | {} | {ls} | {lx} |\n",
            r.axes,
            r.rate_hz,
            w(r.loop_wake.p50_ns),
            w(r.loop_wake.p99_ns),
            us2(r.compute_p50_ns),
            us2(r.compute_p99_ns),
            pct(r.compute_p50_pct),
            pct(r.compute_p99_pct),
            us2(r.compute_p50_per_axis_ns),
            if timer {
                r.deadline_misses.to_string()
            } else {
                "-".into()
            },
        ));
    }
    if !s.cyclictest_found {
        t.push_str(
            "\ncyclictest was not found (Debian's rt-tests): the cyclictest columns are empty.\n",
        );
    }
    t
}

/// Write `scale.json`, `scale.md` and `scale.png` into `out`. The plot has two panels,
/// compute time p50 per axis count and compute time p99 as a share of the period, one line
/// per rate; a summary without a timer part has no compute times and gets no plot.
pub fn write_outputs(s: &ScaleSummary, out: &Path) -> Result<(), ScaleError> {
    mkdir(out)?;
    write(
        &out.join("scale.json"),
        serde_json::to_string_pretty(s)? + "\n",
    )?;
    let mut md = format!(
        "{} s per side and combination in {} rounds, CPU {}, SCHED_FIFO {}; compute p50 is the \
         rounds' median, p99 the worst round's.\n\n",
        s.duration_s, s.rounds, s.cpu, s.priority
    );
    md.push_str(&table(s));
    write(&out.join("scale.md"), md)?;
    if s.results.iter().any(|r| r.compute_p50_ns.is_finite()) {
        plot(s, &out.join("scale.png"))?;
    }
    Ok(())
}

/// `scale.png`: compute p50 [µs] and compute p99 [% of the period] against axes, one line per
/// rate.
fn plot(s: &ScaleSummary, path: &Path) -> Result<(), ScaleError> {
    let mut rates: Vec<f64> = Vec::new();
    for r in &s.results {
        if !rates.contains(&r.rate_hz) {
            rates.push(r.rate_hz);
        }
    }
    struct Line {
        name: String,
        axes: Vec<f64>,
        p50_us: Vec<f64>,
        p99_pct: Vec<f64>,
    }
    let lines: Vec<Line> = rates
        .iter()
        .map(|&rate| {
            let mut rs: Vec<&CombinationResult> =
                s.results.iter().filter(|r| r.rate_hz == rate).collect();
            rs.sort_by_key(|r| r.axes);
            Line {
                name: format!("{rate} Hz"),
                axes: rs.iter().map(|r| r.axes as f64).collect(),
                p50_us: rs.iter().map(|r| r.compute_p50_ns / 1e3).collect(),
                p99_pct: rs.iter().map(|r| r.compute_p99_pct).collect(),
            }
        })
        .collect();
    let series = |f: fn(&Line) -> &[f64]| -> Vec<Series<'_>> {
        lines
            .iter()
            .map(|l| Series {
                name: &l.name,
                t_s: &l.axes,
                values: f(l),
            })
            .collect()
    };
    let panels = [
        Panel {
            title: "compute time p50 (frame taken → command sent)",
            y_label: "µs",
            series: series(|l| &l.p50_us),
            log_y: false,
        },
        Panel {
            title: "compute time p99 as a share of the period (goal: < 25 % at 16 axes, 4 kHz)",
            y_label: "% of the period",
            series: series(|l| &l.p99_pct),
            log_y: false,
        },
    ];
    plot_panels(
        path,
        "ehactl bench scale: cost against axes, one line per rate",
        "axes in the loop",
        &panels,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_parse_in_order_without_repeats() {
        assert_eq!(parse_axes("1,2, 4,2,16").unwrap(), vec![1, 2, 4, 16]);
        assert_eq!(parse_rates("4000,1000,1000").unwrap(), vec![4000.0, 1000.0]);
        assert_eq!(parse_rates("2500.5").unwrap(), vec![2500.5]);
    }

    #[test]
    fn bad_lists_are_refused_with_the_reason() {
        assert_eq!(parse_axes("0"), Err(PlanError::Axes(0)));
        assert_eq!(parse_axes("1,17"), Err(PlanError::Axes(17)));
        assert_eq!(parse_axes(" , "), Err(PlanError::Empty("axes")));
        assert!(matches!(
            parse_axes("two"),
            Err(PlanError::NotANumber { what: "axes", .. })
        ));
        assert!(matches!(
            parse_axes("-1"),
            Err(PlanError::NotANumber { .. })
        ));
        assert_eq!(parse_rates("0"), Err(PlanError::Rate(0.0)));
        assert_eq!(parse_rates("1000,5000"), Err(PlanError::Rate(5000.0)));
        assert!(
            PlanError::Rate(5000.0).to_string().contains("4 kHz"),
            "says the docs' limit"
        );
        assert!(matches!(
            parse_rates("nan"),
            Err(PlanError::Rate(r)) if r.is_nan()
        ));
        assert_eq!(parse_rates(""), Err(PlanError::Empty("rates")));
    }

    #[test]
    fn the_plan_runs_rate_by_rate_then_axes() {
        let p = plan(&[1, 16], &[1000.0, 4000.0]);
        let got: Vec<(usize, f64)> = p.iter().map(|c| (c.axes, c.rate_hz)).collect();
        assert_eq!(
            got,
            vec![(1, 1000.0), (16, 1000.0), (1, 4000.0), (16, 4000.0)]
        );
        assert_eq!(p[3].dir_name(), "a16-r4000");
        assert_eq!(p[3].period_us(), 250.0);
        assert!(plan(&[], &[1000.0]).is_empty());
    }

    fn rig() -> ClosedLoopConfig {
        crate::config::from_str(
            Path::new("config/rig.toml"),
            include_str!("../../config/rig.toml"),
        )
        .unwrap()
    }

    #[test]
    fn a_scaled_rig_is_valid_at_every_default_combination() {
        for c in plan(DEFAULT_AXES, DEFAULT_RATES_HZ) {
            let cfg = scaled_config(&rig(), c);
            assert_eq!(cfg.axes(), c.axes);
            assert_eq!(cfg.run.sample_period_s, 1.0 / c.rate_hz);
            assert_eq!(
                crate::config::violations(&cfg),
                vec![],
                "{} axes at {} Hz",
                c.axes,
                c.rate_hz
            );
        }
    }

    #[test]
    fn timing_fits_the_period_and_counts_keep_their_time() {
        let base = rig();
        let cfg = scaled_config(
            &base,
            Combination {
                axes: 16,
                rate_hz: 4000.0,
            },
        );
        let rtc = &cfg.realtime;
        // config/rig-4khz.toml's choices.
        assert_eq!(rtc.phase_us, 125.0);
        assert_eq!(rtc.prewarm_us, 50.0);
        assert_eq!(rtc.deadline_budget_us, 200.0);
        assert_eq!(rtc.watchdog_periods, 4 * base.realtime.watchdog_periods);
        assert_eq!(
            cfg.safety.status_every_cycles,
            4 * base.safety.status_every_cycles
        );
        assert_eq!(
            cfg.safety.stale_after_cycles,
            4 * base.safety.stale_after_cycles
        );
        if let PlantConfig::P1(p) = &cfg.plant {
            // 0.1 ms does not divide 250 µs: 3 sub-steps, none longer than asked.
            assert!((p.substep_s - 250e-6 / 3.0).abs() < 1e-15);
        }
        // At the base's own rate nothing but the axes changes.
        let same = scaled_config(
            &base,
            Combination {
                axes: 1,
                rate_hz: 1000.0,
            },
        );
        assert_eq!(same, base);
    }
}
