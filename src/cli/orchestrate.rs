//! `ehactl demo` and `ehactl soak`: plant and controller as two child processes over
//! iceoryx2 ([`crate::orchestrate::demo`], [`crate::orchestrate::soak`]).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::plan::Overrides;
use super::{
    CliError, RIG, check_fault, config_for_children, current_exe, fault_args, load_closed_loop,
    parse_duration, parse_fault, us,
};
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::orchestrate::children::Verdict;
use crate::orchestrate::demo::{self as run_demo, DemoOptions, DemoSummary};
use crate::orchestrate::soak::{self as run_soak, PROGRESS_EVERY, SoakOptions};
use crate::orchestrate::unique_prefix;

/// The demo's default rig time.
pub const DEMO_DURATION: &str = "10s";

/// The soak's default rig time.
pub const SOAK_DURATION: &str = "60s";

/// `ehactl demo` (also `ehactl` alone).
#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulated time, e.g. `10s`.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration, default_value = DEMO_DURATION)]
    pub duration: f64,
    /// Who keeps time.
    #[arg(long, value_enum, default_value_t = Mode::Timer)]
    pub mode: Mode,
    /// The run folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Inject a fault, `kind@at[:frames[:magnitude]]`, in the plant or the controller (see
    /// docs/reliability.md); repeatable.
    #[arg(long = "fault", value_parser = check_fault)]
    pub faults: Vec<String>,
    /// Do not record the run (no `ehactl record` beside it, no `record/` folder).
    #[arg(long)]
    pub no_record: bool,
}

/// `ehactl soak`.
#[derive(clap::Args, Debug)]
pub struct SoakArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Who keeps time: `lockstep` runs as fast as it can, `timer` in real time.
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Rig time, e.g. `1h` (lockstep) or `10min` (timer).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration, default_value = SOAK_DURATION)]
    pub duration: f64,
    /// The run folder.
    #[arg(long, default_value = "out/soak")]
    pub out: PathBuf,
    /// Inject a fault (as for `demo`); repeatable.
    #[arg(long = "fault", value_parser = check_fault)]
    pub faults: Vec<String>,
    /// No progress bar (e.g. in a log file).
    #[arg(long)]
    pub quiet: bool,
    /// Do not record the run (no `ehactl record` beside it, no `record/` folder).
    #[arg(long)]
    pub no_record: bool,
}

/// The config the children will run: the file's, with the flags they are given (`--mode`,
/// `--duration`, `--fault`) checked here by the config's rules (a usage error naming the
/// flag), and the run's unique prefix (`kind` names the run) checked as a config rule.
fn children_config(
    config: &Path,
    mode: Mode,
    duration_s: f64,
    faults: &[String],
    kind: &str,
) -> Result<ClosedLoopConfig, CliError> {
    let (mut cfg, _) = load_closed_loop(Some(config))?;
    let mut o = Overrides::new(&mut cfg);
    o.set("--mode", &format!("{mode:?}").to_lowercase(), |c| {
        c.realtime.mode = mode;
    })?;
    o.set("--duration", &format!("{duration_s}s"), |c| {
        c.run.duration_s = duration_s;
        c.run.transient_s = c.run.transient_s.min(0.5 * duration_s);
    })?;
    for f in faults {
        let spec = parse_fault(f).map_err(CliError::Usage)?;
        o.set("--fault", f, |c| c.faults.push(spec))?;
    }
    cfg.ipc.prefix = unique_prefix(&cfg.ipc.prefix, kind);
    crate::config::check_derived(
        config,
        &cfg,
        &format!(" (with the run's unique suffix, `{}`)", cfg.ipc.prefix),
    )?;
    Ok(cfg)
}

/// Run the demo and print its figures.
pub fn demo(a: &DemoArgs) -> Result<(), CliError> {
    let config = config_for_children(a.config.as_deref(), &a.out, RIG)?;
    let cfg = children_config(&config, a.mode, a.duration, &a.faults, "demo")?;
    let opts = DemoOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        sample_period_s: cfg.run.sample_period_s,
        out: a.out.clone(),
        prefix: cfg.ipc.prefix.clone(),
        child_args: fault_args(&a.faults),
        record: !a.no_record,
    };
    let exe = current_exe()?;
    println!(
        "demo: plant and controller over iceoryx2, {:?} mode, {} s of rig time, prefix {} …",
        a.mode, a.duration, opts.prefix
    );
    let s = run_demo::run(&exe, &opts, cfg.run.transient_s.min(0.5 * a.duration))?;
    print_verdict(&s.verdict, s.interrupted.as_deref());
    print_demo(&s, cfg.run.sample_period_s);
    println!(
        "wrote {}/{{summary.json, trace.csv, closed_loop.png, *.hgrm, wake_lateness_histogram.txt}}",
        a.out.display()
    );
    judged("demo", &s.verdict, s.interrupted.as_deref(), &a.out)
}

/// Print a run's verdict: the first lines of its printed summary.
pub fn print_verdict(v: &Verdict, interrupted: Option<&str>) {
    match interrupted {
        Some(sig) => println!("verdict: INTERRUPTED by {sig} (children stopped, controller first)"),
        None if v.ok => println!("verdict: ok"),
        None => println!("verdict: BAD"),
    }
    for r in &v.reasons {
        println!("  - {r}");
    }
}

/// How an orchestrating command ends once its run folder `out` is written: interrupted →
/// 128 + the signal's number, a bad verdict → [`crate::cli::exit::BAD_VERDICT`], else 0.
pub fn judged(
    what: &str,
    v: &Verdict,
    interrupted: Option<&str>,
    out: &std::path::Path,
) -> Result<(), CliError> {
    if let Some(name) = interrupted {
        let signal = crate::rt::STOP_SIGNALS
            .into_iter()
            .find(|&s| crate::rt::signal_name(s) == name)
            .unwrap_or(crate::rt::SIGTERM);
        return Err(CliError::Interrupted {
            signal,
            what: format!(
                "{what}: interrupted by {name}; what there was is written to {}",
                out.display()
            ),
        });
    }
    if !v.ok {
        return Err(CliError::BadVerdict(format!(
            "{what}: the run's verdict is bad: {}; outputs written to {}",
            v.reasons.join("; "),
            out.display()
        )));
    }
    Ok(())
}

fn print_demo(s: &DemoSummary, ts: f64) {
    let t = &s.tracking;
    println!(
        "ran {:.1} s of rig time in {:.2} s wall ({:.0}× real time)",
        s.duration_s,
        s.wall_s,
        s.duration_s / s.wall_s
    );
    println!(
        "tracking: RMS error {:.3} mm, peak {:.3} mm, |u| ≤ {:.2} V; observer ŷ RMS error {:.2} µm ({} samples)",
        t.rms_error_m * 1e3,
        t.peak_error_m * 1e3,
        t.peak_abs_u_v,
        t.observer_rms_y_m * 1e6,
        t.samples
    );
    let c = &s.controller;
    println!(
        "latency [µs]      p50      p99    p99.9      max   (period {:.0} µs)",
        ts * 1e6
    );
    for (name, v) in [
        ("wake-up", &c["wake_lateness"]),
        ("compute", &c["compute"]),
        ("cycle busy", &c["cycle_busy"]),
        ("sample age", &c["sample_age"]),
        ("end to end", &s.plant["end_to_end"]),
    ] {
        println!(
            "  {name:<12} {:>8} {:>8} {:>8} {:>8}",
            us(&v["p50_ns"]),
            us(&v["p99_ns"]),
            us(&v["p999_ns"]),
            us(&v["max_ns"])
        );
    }
    let k = &c["counters"];
    println!(
        "cycles {}, deadline misses {}, overruns {}, skipped periods {}, stale {}, lost frames {}",
        k["cycles"],
        k["deadline_misses"],
        k["overruns"],
        k["skipped_periods"],
        k["stale_cycles"],
        k["lost_frames"]
    );
    if let Some(rt) = c["rt"].as_array() {
        for l in rt {
            println!("real-time setup: {}", l.as_str().unwrap_or(""));
        }
    }
}

/// `check-config`: the kind of file is told by its sections.
/// Run the soak with a progress bar on stderr and print its verdicts.
pub fn soak(a: &SoakArgs) -> Result<(), CliError> {
    let config = config_for_children(a.config.as_deref(), &a.out, RIG)?;
    let cfg = children_config(&config, a.mode, a.duration, &a.faults, "soak")?;
    let opts = SoakOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        sample_period_s: cfg.run.sample_period_s,
        out: a.out.clone(),
        prefix: cfg.ipc.prefix.clone(),
        fault_args: fault_args(&a.faults),
        record: !a.no_record,
    };
    let exe = current_exe()?;
    eprintln!(
        "soak: {:?} mode, {} s of rig time, run folder {}",
        a.mode,
        a.duration,
        a.out.display()
    );
    let mut last_print = Instant::now();
    let s = run_soak::run(&exe, &opts, |p| {
        if a.quiet || last_print.elapsed() < PROGRESS_EVERY {
            return;
        }
        last_print = Instant::now();
        eprint!("\r{}   ", p.line());
        let _ = std::io::stderr().flush();
    })?;
    if !a.quiet {
        eprintln!();
    }
    print_verdict(&s.verdict, s.interrupted.as_deref());
    let mib = |b: u64| b as f64 / 1048576.0;
    println!(
        "soak: {} samples in {:.1} s wall ({:.0}x real time), {} commands",
        s.samples,
        s.wall_s,
        s.duration_s / s.wall_s,
        s.commands
    );
    println!(
        "  lost frames {}, late commands {}, non-finite inputs {}, bad commands {}, state changes {}, safe holds {} (last fault {})",
        s.lost_frames,
        s.late_commands,
        s.non_finite_inputs,
        s.bad_commands,
        s.state_changes,
        s.safe_holds,
        s.fault.name()
    );
    for (who, m) in [
        ("controller", &s.controller_memory),
        ("plant", &s.plant_memory),
    ] {
        println!(
            "  {who} RSS after warm-up {:.2} MiB, max after {:.2} MiB, growth {:.1} KiB: {}",
            mib(m.after_warmup_bytes),
            mib(m.max_after_warmup_bytes),
            m.growth_bytes as f64 / 1024.0,
            if m.grew { "GREW" } else { "flat" }
        );
    }
    println!(
        "  {}; wrote {}/soak_summary.json",
        if s.anything_lost {
            "SOMETHING WAS LOST"
        } else {
            "nothing lost"
        },
        a.out.display()
    );
    judged("soak", &s.verdict, s.interrupted.as_deref(), &a.out)
}
