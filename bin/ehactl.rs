//! `ehactl`: the command-line entry point. Thin: parse, configure, call the library.
//!
//! With no arguments it runs the main job on the embedded default: today the offline P1
//! observer comparison on `config/p1-tuned.toml`, writing into `out/observers`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};

use ehactl::config::closed_loop::ClosedLoopConfig;
use ehactl::config::observers::ObserverStudyConfig;
use ehactl::config::{self, EXIT_BAD_CONFIG, LoadError};
use ehactl::observer::Form;
use ehactl::sim;

/// The embedded default of `sim closed-loop` (the rig the real-time loop will run).
const DEFAULT_RIG: (&str, &str) = ("config/rig.toml", include_str!("../config/rig.toml"));

/// The embedded default of `sim observers`.
const DEFAULT_OBSERVERS: (&str, &str) = (
    "config/p1-tuned.toml",
    include_str!("../config/p1-tuned.toml"),
);

#[derive(Parser)]
#[command(
    name = "ehactl",
    version,
    about = "EHA test-rig control: observers, controllers, real-time loop"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Offline, deterministic simulations.
    #[command(subcommand)]
    Sim(SimCommand),
    /// Parse and validate a config file; print the effective config or every error.
    CheckConfig {
        /// The file (an observer-study config).
        file: PathBuf,
    },
}

#[derive(Subcommand)]
enum SimCommand {
    /// P1's HSMO, AHSMO and A+HSMO on one simulated rig trajectory.
    Observers(ObserversArgs),
    /// Sweep the A+HSMO's M(0) per channel (the evidence for p1-tuned.toml).
    ObserverSweep(ObserversArgs),
    /// The NDO-SMC closing the loop on the P1 rig (through the A+HSMO) or P2's cylinder.
    ClosedLoop(ClosedLoopArgs),
}

#[derive(clap::Args)]
struct ClosedLoopArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/closed-loop")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct ObserversArgs {
    /// Config file; without it the embedded config/p1-tuned.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/observers")]
    out: PathBuf,
    /// Override the config's observer reading.
    #[arg(long, value_parser = parse_form)]
    form: Option<Form>,
}

fn parse_form(s: &str) -> Result<Form, String> {
    match s {
        "differentiator" => Ok(Form::Differentiator),
        "model" => Ok(Form::Model),
        _ => Err(format!("expected `differentiator` or `model`, got `{s}`")),
    }
}

/// A config error is reported as it is and exits with [`EXIT_BAD_CONFIG`].
struct BadConfig(LoadError);

fn load_study(path: Option<&Path>) -> Result<(ObserverStudyConfig, String), BadConfig> {
    match path {
        Some(p) => config::load(p).map_err(BadConfig),
        None => {
            let (name, src) = DEFAULT_OBSERVERS;
            config::from_str(Path::new(name), src)
                .map(|c| (c, name.to_string()))
                .map_err(|e| BadConfig(LoadError::Invalid(e)))
        }
    }
}

fn study_config(args: &ObserversArgs) -> Result<ObserverStudyConfig, BadConfig> {
    let (mut cfg, _) = load_study(args.config.as_deref())?;
    if let Some(f) = args.form {
        cfg.observer.form = f;
    }
    Ok(cfg)
}

fn run_observers(args: &ObserversArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let cfg = match study_config(args) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let started = Instant::now();
    let result = sim::observers::run(&cfg);
    let compute_s = started.elapsed().as_secs_f64();
    sim::observers::write_outputs(&result, &args.out)
        .with_context(|| format!("writing the results into {}", args.out.display()))?;
    let total_s = started.elapsed().as_secs_f64();
    let s = &result.summary;
    println!(
        "simulated {:.1} s ({} samples, {:?} reading) in {:.3} s compute ({:.0}× real time), {:.3} s with outputs",
        s.duration_s,
        s.samples,
        s.form,
        compute_s,
        s.duration_s / compute_s,
        total_s
    );
    println!(
        "{:<6} {:>11} {:>11} {:>11} {:>11} {:>11}   (RMS after transient)",
        "", "y [m]", "ẏ [m/s]", "P_L [Pa]", "v_e [V]", "v̇_e [V/s]"
    );
    for (name, o) in [
        ("hsmo", &s.observers.hsmo),
        ("ahsmo", &s.observers.ahsmo),
        ("aplus", &s.observers.aplus),
    ] {
        let r = o.rms_after_transient;
        println!(
            "{name:<6} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e}",
            r.y_m, r.y_dot_m_s, r.p_l_pa, r.v_e_v, r.v_e_dot_v_s
        );
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, states.png, gains.png, disturbances.png}}",
        args.out.display()
    );
    Ok(Ok(()))
}

fn run_sweep(args: &ObserversArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let cfg = match study_config(args) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let points = sim::sweep::sweep(&cfg, |done, total| {
        eprint!("\rsweep: {done}/{total} runs");
        if done == total {
            eprintln!();
        }
    });
    sim::sweep::write_sweep(&points, &args.out)
        .with_context(|| format!("writing the sweep into {}", args.out.display()))?;
    for c in ["y", "p_l", "v_e"] {
        let best = points.iter().filter(|p| p.channel == c).min_by(|a, b| {
            let key = |p: &sim::sweep::SweepPoint| match c {
                "y" => p.rms.y_dot_m_s,
                "p_l" => p.rms.p_l_pa,
                _ => p.rms.v_e_dot_v_s,
            };
            key(a).total_cmp(&key(b))
        });
        if let Some(b) = best {
            println!("{c:>4}: best M(0) = {:.3e}  (RMS {:?})", b.m0, b.rms);
        }
    }
    println!("wrote {}/{{sweep.csv, sweep.png}}", args.out.display());
    Ok(Ok(()))
}

fn load_closed_loop(path: Option<&Path>) -> Result<(ClosedLoopConfig, PathBuf), BadConfig> {
    match path {
        Some(p) => {
            let (cfg, _) = config::load(p).map_err(BadConfig)?;
            let dir = p.parent().map(Path::to_path_buf).unwrap_or_default();
            Ok((cfg, dir))
        }
        None => {
            let (name, src) = DEFAULT_RIG;
            config::from_str(Path::new(name), src)
                .map(|c| (c, PathBuf::from("config")))
                .map_err(|e| BadConfig(LoadError::Invalid(e)))
        }
    }
}

fn run_closed_loop(args: &ClosedLoopArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let (cfg, base) = match load_closed_loop(args.config.as_deref()) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let started = Instant::now();
    let r = sim::closed_loop::run(&cfg, &base).context("running the closed loop")?;
    let compute_s = started.elapsed().as_secs_f64();
    sim::closed_loop::write_outputs(&r, &args.out)
        .with_context(|| format!("writing the results into {}", args.out.display()))?;
    let s = &r.summary;
    let sim_s = s.duration_s * s.variants.0.len() as f64;
    println!(
        "simulated {} variant(s) × {:.1} s on the {} plant in {:.3} s ({:.0}× real time)",
        s.variants.0.len(),
        s.duration_s,
        s.plant,
        compute_s,
        sim_s / compute_s
    );
    println!(
        "{:<14} {:>12} {:>12} {:>10} {:>12} {:>12} {:>12}",
        "variant",
        "rms e [mm]",
        "peak e [mm]",
        "peak|u| V",
        "TV(u) [V/s]",
        "SSTE [mm²]",
        "SSCI [V²]"
    );
    for (name, v) in &s.variants.0 {
        let t = &v.tracking;
        println!(
            "{name:<14} {:>12.4} {:>12.4} {:>10.3} {:>12.2} {:>12.4e} {:>12.4e}",
            t.rms_error_m * 1e3,
            t.peak_error_m * 1e3,
            t.peak_abs_u_v,
            t.chattering_v_per_s,
            v.sste,
            v.ssci
        );
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, closed_loop.png}}",
        args.out.display()
    );
    Ok(Ok(()))
}

/// `check-config`: the kind of file is told by its sections.
fn check_config(file: &Path) -> Result<(), BadConfig> {
    let src = std::fs::read_to_string(file).map_err(|source| {
        BadConfig(LoadError::Read {
            path: file.to_path_buf(),
            source,
        })
    })?;
    let closed_loop = src
        .lines()
        .any(|l| l.trim_start().starts_with("[controller"));
    let printed = if closed_loop {
        let c: ClosedLoopConfig =
            config::from_str(file, &src).map_err(|e| BadConfig(LoadError::Invalid(e)))?;
        toml::to_string_pretty(&c)
    } else {
        let c: ObserverStudyConfig =
            config::from_str(file, &src).map_err(|e| BadConfig(LoadError::Invalid(e)))?;
        toml::to_string_pretty(&c)
    };
    match printed {
        Ok(s) => print!("{s}"),
        Err(e) => eprintln!("(cannot print the effective config: {e})"),
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let command = cli
        .command
        .unwrap_or(Command::Sim(SimCommand::Observers(ObserversArgs {
            config: None,
            out: PathBuf::from("out/observers"),
            form: None,
        })));
    let outcome = match &command {
        Command::Sim(SimCommand::Observers(a)) => run_observers(a),
        Command::Sim(SimCommand::ObserverSweep(a)) => run_sweep(a),
        Command::Sim(SimCommand::ClosedLoop(a)) => run_closed_loop(a),
        Command::CheckConfig { file } => Ok(check_config(file)),
    };
    match outcome {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(BadConfig(e))) => {
            eprintln!("error: bad configuration\n{e}");
            ExitCode::from(EXIT_BAD_CONFIG as u8)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
