//! `ehactl bench latency`: the loop's wake-up lateness beside cyclictest's
//! ([`crate::orchestrate::bench`]).

use std::path::PathBuf;

use super::{CliError, current_exe, load_closed_loop, parse_duration};
use crate::config::params::bounds::MAX_SAMPLE_PERIOD_S;
use crate::orchestrate::bench::{self, Bench, MIN_ROUND_S};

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
    let b = Bench::new(cfg, a.rate_hz, a.duration, a.rounds, a.out.clone());
    let s = b.settings();
    println!(
        "{} rounds of cyclictest then the controller loop, {} s each side in all: CPU {}, SCHED_FIFO {}, interval {} µs, mlockall, the plant process beside both …",
        a.rounds, a.duration, s.cpu, s.priority, s.interval_us
    );
    let exe = current_exe()?;
    let summary = b.run(&exe, |r, one, run| {
        println!(
            "  round {r}/{}: wake-up p50 {:.0}/{:.0} µs, p99 {:.0}/{:.0} µs (loop/cyclictest); compute p99 {:.2} µs",
            a.rounds,
            one.loop_.p50_ns as f64 / 1e3,
            one.cyclictest.p50_ns as f64 / 1e3,
            one.loop_.p99_ns as f64 / 1e3,
            one.cyclictest.p99_ns as f64 / 1e3,
            bench::compute_p99_ns(run) / 1e3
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
    println!("wrote {}", a.out.join("summary.json").display());
    Ok(())
}
