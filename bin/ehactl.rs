//! `ehactl`: the command-line entry point. Thin: parse, configure, call the library.
//!
//! With no arguments it runs the main job on the embedded default: today the offline P1
//! observer comparison on `config/p1-tuned.toml`, writing into `out/observers`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};

use ehactl::config::observers::ObserverStudyConfig;
use ehactl::config::{self, EXIT_BAD_CONFIG, LoadError};
use ehactl::observer::Form;
use ehactl::sim;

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
        Command::CheckConfig { file } => match config::load::<ObserverStudyConfig>(file) {
            Ok((cfg, _)) => {
                match toml::to_string_pretty(&cfg) {
                    Ok(s) => print!("{s}"),
                    Err(e) => eprintln!("(cannot print the effective config: {e})"),
                }
                Ok(Ok(()))
            }
            Err(e) => Ok(Err(BadConfig(e))),
        },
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
