//! `ehactl bench latency`: the loop's wake-up lateness beside cyclictest's
//! ([`crate::orchestrate::bench`]).

use std::path::PathBuf;

use super::{CliError, current_exe, load_closed_loop, parse_duration};
use crate::config::params::bounds::MAX_SAMPLE_PERIOD_S;
use crate::config::realtime::Mode;
use crate::orchestrate::bench::{self, Bench, BenchSummary, MIN_ROUND_S, RoundFloor};
use crate::orchestrate::scale::{self, Combination, Progress, ScaleOptions};

/// The benchmark's default duration of each side.
pub const DURATION: &str = "60s";

/// The highest loop rate the benchmark accepts \[Hz\].
pub const MAX_RATE_HZ: f64 = 20_000.0;

/// The most rounds the benchmark alternates (each side gets at least
/// [`MIN_ROUND_S`] a round, so more would only be refused by the duration).
pub const MAX_ROUNDS: i64 = 10_000;

/// The benchmarks.
#[derive(clap::Subcommand, Debug)]
pub enum BenchCommand {
    /// cyclictest, then the controller loop, same CPU/priority/interval; side by side.
    Latency(LatencyArgs),
    /// For each axis count and rate: wake-up lateness beside cyclictest, compute time, deadline
    /// misses and the lockstep speed; a table, scale.json and scale.png.
    Scale(ScaleArgs),
}

/// `ehactl bench latency`.
#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Duration of each side, e.g. `60s` (the range of `run.duration_s`).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration, default_value = DURATION)]
    pub duration: f64,
    /// Loop rate, in Hz, in [1, 20000].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1000.0, value_parser = parse_rate)]
    pub rate_hz: f64,
    /// Alternate the sides this many times (each round: cyclictest, then the loop, for
    /// duration / rounds each), so that both meet the same minutes of the VM's weather; the
    /// histograms are merged. 1 to 10000.
    #[arg(long, allow_negative_numbers = true, default_value_t = 6, value_parser = clap::value_parser!(u32).range(1..=MAX_ROUNDS))]
    pub rounds: u32,
    /// Output directory.
    #[arg(long, default_value = "out/bench-latency")]
    pub out: PathBuf,
    /// The loop's mode: `timer` (its wake-up is the sleep's lateness, as cyclictest's) or
    /// `triggered` (frame seen − sample time; `[realtime] spin_us`, `spin_lead_us`).
    #[arg(long, default_value = "timer", value_parser = parse_loop_mode)]
    pub mode: Mode,
}

/// A `--mode` of the latency benchmark: `timer` or `triggered` (lockstep keeps no time).
fn parse_loop_mode(s: &str) -> Result<Mode, String> {
    match s.trim() {
        "timer" => Ok(Mode::Timer),
        "triggered" => Ok(Mode::Triggered),
        _ => Err(format!("must be `timer` or `triggered` (got `{s}`)")),
    }
}

/// The lowest loop rate the benchmark accepts \[Hz\]: one over the longest sample period.
pub const MIN_RATE_HZ: f64 = 1.0 / MAX_SAMPLE_PERIOD_S;

/// A `--rate-hz` in [[`MIN_RATE_HZ`], [`MAX_RATE_HZ`]].
fn parse_rate(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(r) if (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&r) => Ok(r),
        _ => Err(format!(
            "must be in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz (got `{s}`)"
        )),
    }
}

/// Run a benchmark.
pub fn run(c: BenchCommand) -> Result<(), CliError> {
    match c {
        BenchCommand::Latency(a) => latency(&a),
        BenchCommand::Scale(a) => scale_bench(&a),
    }
}

/// Run the latency benchmark's rounds and print both sides.
fn latency(a: &LatencyArgs) -> Result<(), CliError> {
    let (cfg, _) = load_closed_loop(a.config.as_deref())?;
    if a.duration / f64::from(a.rounds) < MIN_ROUND_S {
        return Err(CliError::Usage(format!(
            "--duration {} s in --rounds {} leaves less than {MIN_ROUND_S} s per side and round",
            a.duration, a.rounds
        )));
    }
    let b = Bench::new(cfg, a.rate_hz, a.duration, a.rounds, a.out.clone()).with_mode(a.mode);
    let s = b.settings();
    println!(
        "{} rounds of cyclictest then the controller loop ({} mode) then the floor (one iceoryx2 round trip), {} s each side in all: CPU {}, SCHED_FIFO {}, interval {} µs, mlockall, the plant process beside both …",
        a.rounds,
        mode_name(a.mode),
        a.duration,
        s.cpu,
        s.priority,
        s.interval_us
    );
    let exe = current_exe()?;
    let summary = b.run(&exe, |r, one, run, floor| {
        println!(
            "  round {r}/{}: wake-up p50 {:.0}/{:.0} µs, p99 {:.0}/{:.0} µs (loop/cyclictest); compute p99 {:.2} µs{}",
            a.rounds,
            one.loop_.p50_ns as f64 / 1e3,
            one.cyclictest.p50_ns as f64 / 1e3,
            one.loop_.p99_ns as f64 / 1e3,
            one.cyclictest.p99_ns as f64 / 1e3,
            bench::compute_p99_ns(run) / 1e3,
            floor.map(round_floor_line).unwrap_or_default()
        );
    })?;
    let cmp = &summary.merged;
    println!("wake-up lateness [µs]       p50      p99    p99.9      max  samples");
    for (name, p) in [
        ("cyclictest", &cmp.cyclictest),
        ("controller loop", &cmp.loop_),
    ] {
        println!(
            "  {name:<18} {:>8} {:>8} {:>8} {:>8} {:>8}",
            p.p50_ns / 1000,
            p.p99_ns / 1000,
            p.p999_ns / 1000,
            p.max_ns / 1000,
            p.count
        );
    }
    let r = cmp.ratios;
    println!(
        "  ratio loop/cyclictest {:>6.2}× {:>7.2}× {:>7.2}× {:>7.2}×",
        r.p50, r.p99, r.p999, r.max
    );
    println!(
        "  compute time p99 {:.2} µs (worst of {} rounds); deadline misses {}",
        summary.compute_p99_ns_worst_round / 1e3,
        a.rounds,
        summary.deadline_misses()
    );
    print_end_to_end(&summary);
    println!("wrote {}", a.out.join("summary.json").display());
    Ok(())
}

/// The mode's name as `--mode` spells it.
fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Timer => "timer",
        Mode::Triggered => "triggered",
        Mode::Lockstep => "lockstep",
    }
}

/// A round's sample → command beside its floor, for the round's line.
fn round_floor_line(f: &RoundFloor) -> String {
    let e = &f.end_to_end;
    format!(
        "; end-to-end p50 {:.1}/{:.1} µs, p99 {:.1}/{:.1} µs (loop/floor)",
        e.end_to_end.p50_ns as f64 / 1e3,
        e.floor_p50_ns as f64 / 1e3,
        e.end_to_end.p99_ns as f64 / 1e3,
        e.floor_p99_ns as f64 / 1e3
    )
}

/// The merged sample → command table: the plant's end-to-end beside the floor (one iceoryx2
/// round trip with both ends looking, plus the loop's compute).
fn print_end_to_end(summary: &BenchSummary) {
    let Some(e) = &summary.end_to_end else {
        println!("  sample → command: no floor (a round lacked end_to_end.hgrm or compute.hgrm)");
        return;
    };
    let us = |ns: u64| ns as f64 / 1e3;
    println!("sample → command [µs]               p50      p99");
    for (name, p50, p99) in [
        (
            "end-to-end (plant)",
            e.end_to_end.p50_ns,
            e.end_to_end.p99_ns,
        ),
        (
            "floor: round trip",
            e.round_trip.p50_ns,
            e.round_trip.p99_ns,
        ),
        ("floor: + compute", e.floor_p50_ns, e.floor_p99_ns),
    ] {
        println!("  {name:<28} {:>8.1} {:>8.1}", us(p50), us(p99));
    }
    println!(
        "  ratio end-to-end/floor {:>12.2}× {:>7.2}×",
        e.ratio_p50, e.ratio_p99
    );
    let (pings, late, unanswered): (u64, u64, u64) =
        summary.floor_runs.iter().fold((0, 0, 0), |(n, l, u), f| {
            (
                n + f.floor.ping_lateness.count,
                l + f.floor.echo_late,
                u + f.floor.unanswered,
            )
        });
    if unanswered > 0 {
        println!(
            "  floor: {unanswered} of {pings} pings unanswered within {} µs ({late} of them the echo woke after)",
            bench::FLOOR_ANSWER_BOUND_NS / 1000
        );
    }
}

// ---- `ehactl bench scale` (crate::orchestrate::scale) ----

/// `bench scale`'s default duration of each side per combination (with its default lists,
/// rounds and lockstep samples the whole run took 6 min 24 s on the 2-core VM under heavy
/// load, most of it the lockstep runs starved by the neighbours).
pub const SCALE_DURATION: &str = "4s";

/// `bench scale`'s default rounds per combination.
pub const SCALE_ROUNDS: u32 = 2;

/// `bench scale`'s default samples of each long lockstep run.
pub const SCALE_LOCKSTEP_SAMPLES: u64 = 4000;

/// The most samples of a long lockstep run `--lockstep-samples` may ask for.
pub const MAX_LOCKSTEP_SAMPLES: u64 = 10_000_000;

/// `--axes`: axis counts, 1..=16.
#[derive(Clone, Debug)]
pub struct AxesList(pub Vec<usize>);

/// `--rates`: loop rates \[Hz\], 1..=4000.
#[derive(Clone, Debug)]
pub struct RatesList(pub Vec<f64>);

fn parse_axes_list(s: &str) -> Result<AxesList, String> {
    scale::parse_axes(s)
        .map(AxesList)
        .map_err(|e| e.to_string())
}

fn parse_rates_list(s: &str) -> Result<RatesList, String> {
    scale::parse_rates(s)
        .map(RatesList)
        .map_err(|e| e.to_string())
}

/// `ehactl bench scale`.
#[derive(clap::Args, Debug)]
pub struct ScaleArgs {
    /// Config file; without it the embedded config/rig.toml. Each combination runs it with
    /// run.axes and run.sample_period_s set, and the timing keys fitted to the period.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Axis counts, comma-separated, each in 1..=16.
    #[arg(long, value_parser = parse_axes_list, default_value = "1,2,4,8,16")]
    pub axes: AxesList,
    /// Loop rates in Hz, comma-separated, each in 1..=4000 (the docs support up to 4 kHz).
    #[arg(long, value_parser = parse_rates_list, default_value = "1000,2000,4000")]
    pub rates: RatesList,
    /// Each side's time per combination (cyclictest, the timer-mode loop), in all rounds,
    /// e.g. `4s`; 0 skips the timer part (lockstep speed only).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration_or_zero, default_value = SCALE_DURATION)]
    pub duration: f64,
    /// Alternate the sides this many times per combination (1 to 10000).
    #[arg(long, allow_negative_numbers = true, default_value_t = SCALE_ROUNDS, value_parser = clap::value_parser!(u32).range(1..=MAX_ROUNDS))]
    pub rounds: u32,
    /// Samples of the lockstep run that measures the loop's speed (0 skips it).
    #[arg(long, allow_negative_numbers = true, default_value_t = SCALE_LOCKSTEP_SAMPLES, value_parser = clap::value_parser!(u64).range(0..=MAX_LOCKSTEP_SAMPLES))]
    pub lockstep_samples: u64,
    /// Output directory.
    #[arg(long, default_value = "out/bench-scale")]
    pub out: PathBuf,
}

/// A `--duration` of `bench scale`: 0, or one [`parse_duration`] accepts.
fn parse_duration_or_zero(s: &str) -> Result<f64, String> {
    if super::seconds(s).ok() == Some(0.0) {
        return Ok(0.0);
    }
    parse_duration(s)
}

/// Run every combination and print the table.
fn scale_bench(a: &ScaleArgs) -> Result<(), CliError> {
    let (cfg, _) = load_closed_loop(a.config.as_deref())?;
    if a.duration > 0.0 && a.duration / f64::from(a.rounds) < MIN_ROUND_S {
        return Err(CliError::Usage(format!(
            "--duration {} s in --rounds {} leaves less than {MIN_ROUND_S} s per side and round",
            a.duration, a.rounds
        )));
    }
    if a.duration == 0.0 && a.lockstep_samples == 0 {
        return Err(CliError::Usage(
            "--duration 0 and --lockstep-samples 0 leave nothing to measure".into(),
        ));
    }
    let combinations = scale::plan(&a.axes.0, &a.rates.0);
    let opts = ScaleOptions {
        combinations,
        duration_s: a.duration,
        rounds: a.rounds,
        lockstep_samples: a.lockstep_samples,
        out: a.out.clone(),
    };
    let exe = current_exe()?;
    let mut current: Option<(usize, usize, Combination)> = None;
    let summary = scale::run(&exe, &cfg, &opts, |p| match p {
        Progress::Combination { i, n, c } => {
            current = Some((i, n, c));
            eprintln!(
                "combination {i}/{n}: {} axes at {} Hz ({} µs)",
                c.axes,
                c.rate_hz,
                c.period_us()
            );
        }
        Progress::Round { r, of } => {
            if let Some((i, n, _)) = current {
                eprintln!("  combination {i}/{n}, round {r}/{of}: cyclictest, then the loop");
            }
        }
        Progress::NoCyclictest => eprintln!(
            "  cyclictest not found on PATH (install Debian's rt-tests): the loop's side only"
        ),
        Progress::Lockstep => eprintln!("  lockstep speed: {} samples", a.lockstep_samples),
        Progress::Done(r) => {
            eprintln!(
                "  done: compute p50 {:.2} µs, p99 {:.2} µs ({:.1} % of the period), deadline misses {}",
                r.compute_p50_ns / 1e3,
                r.compute_p99_ns / 1e3,
                r.compute_p99_pct,
                r.deadline_misses
            );
            for reason in &r.timer_reasons {
                eprintln!("  warning: {reason}");
            }
        }
    })
    .map_err(scale_error)?;
    print!("{}", scale::table(&summary));
    if !summary.cyclictest_found {
        eprintln!("warning: cyclictest was missing; only the loop's side was measured");
    }
    println!(
        "wrote {}, scale.md and scale.png",
        a.out.join("scale.json").display()
    );
    Ok(())
}

/// A failed `bench scale` as the CLI reports it: a combination the config cannot run is a
/// usage error (the lists do not fit the config), a stop signal ends with 128 + its number.
fn scale_error(e: scale::ScaleError) -> CliError {
    match e {
        scale::ScaleError::Config { .. } => CliError::Usage(e.to_string()),
        scale::ScaleError::Interrupted(signal) => CliError::Interrupted {
            signal,
            what: format!("bench scale: {e}"),
        },
        e => CliError::Runtime(Box::new(e)),
    }
}
