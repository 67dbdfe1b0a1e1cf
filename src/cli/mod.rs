//! The `ehactl` command line: the arguments ([`Cli`], [`Command`]), the dispatch to one
//! module per family of commands, and the exit statuses ([`error`]).
//!
//! Commands parse and check their arguments, load their config, call the library and print;
//! what they compute lives in the modules below (`sim`, `process`, `bridge`, `orchestrate`,
//! `ipc`, `rt`). With no arguments `ehactl` runs the main job, `ehactl demo` with its
//! defaults.

pub mod bench;
pub mod bridge;
pub mod check;
pub mod error;
pub mod nodes;
pub mod operator;
pub mod orchestrate;
pub mod plan;
pub mod sim;

pub use error::{CliError, Context, EXIT_STATUSES, exit};

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::{self, LoadError};
use crate::faults::FaultSpec;

/// An embedded preset: its name in the source tree and its text.
#[derive(Clone, Copy, Debug)]
pub struct Preset {
    /// The path it is embedded from, relative to the crate root (for messages).
    pub name: &'static str,
    /// Its text.
    pub text: &'static str,
}

/// The embedded default of the closed loop and the real-time processes.
pub const RIG: Preset = Preset {
    name: "config/rig.toml",
    text: include_str!("../../config/rig.toml"),
};

/// The embedded default of `udp-demo`: the rig plus `[bridge]` on loopback.
pub const BRIDGE: Preset = Preset {
    name: "config/bridge.toml",
    text: include_str!("../../config/bridge.toml"),
};

/// The embedded default of `sim observers` and `sim observer-sweep`.
pub const OBSERVERS: Preset = Preset {
    name: "config/p1-tuned.toml",
    text: include_str!("../../config/p1-tuned.toml"),
};

/// The embedded default of `sim manipulator`.
pub const MANIPULATOR: Preset = Preset {
    name: "config/p3-two-link.toml",
    text: include_str!("../../config/p3-two-link.toml"),
};

/// The exit statuses as `--help` shows them, from [`EXIT_STATUSES`].
fn exit_status_help() -> String {
    let mut s = String::from("Exit status:\n");
    for (code, what) in EXIT_STATUSES {
        s.push_str(&format!("  {code:>3}  {what}\n"));
    }
    s
}

/// `ehactl`'s arguments.
#[derive(Parser)]
#[command(
    name = "ehactl",
    version,
    about = "EHA test-rig control: observers, controllers, real-time loop",
    after_help = exit_status_help()
)]
pub struct Cli {
    /// The command; without one, `demo` with its defaults.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The commands.
#[derive(Subcommand)]
pub enum Command {
    /// Offline, deterministic simulations.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// The real-time controller process (normally started by `demo`).
    Controller(nodes::ControllerArgs),
    /// The simulated-plant process (normally started by `demo`).
    Plant(nodes::PlantArgs),
    /// The main job: plant and controller as two real processes over iceoryx2, tracking the
    /// default reference on the simulated P1 rig, with latency histograms.
    Demo(orchestrate::DemoArgs),
    /// A long run of plant and controller, watched for lost frames, bad commands, state
    /// changes and memory growth, with a progress bar.
    Soak(orchestrate::SoakArgs),
    /// Re-arm a controller in SafeHold (re-initialises the observers, starts the reference at
    /// the measured position).
    Rearm(operator::OperatorArgs),
    /// Put a running controller into SafeHold (operator stop; only `rearm` leaves it).
    Stop(operator::OperatorArgs),
    /// Print a running controller's state and counters.
    Status(operator::OperatorArgs),
    /// The UDP bridge to a rig's driver, in the plant's place on iceoryx2 (docs/wire-udp.md).
    Bridge(bridge::BridgeArgs),
    /// The driver end of the UDP protocol around the simulated P1 rig (for the bridge).
    FakeDriver(bridge::FakeDriverArgs),
    /// The whole chain: controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver, three processes.
    UdpDemo(bridge::UdpDemoArgs),
    /// Benchmarks against the operating system's own baseline.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Parse and validate a config file; print the effective config or every error.
    CheckConfig(check::CheckConfigArgs),
    /// Preflight: is this machine fit for the real-time controller? One line per check
    /// (ok / warn / bad with the reason). Exit status 0 when fit for `rt.strict = true`
    /// (warnings allowed), 3 when a check is bad (a real-time setup step would fail).
    CheckRt(check::CheckRtArgs),
    /// Print the wire contract as compiled: every frame's size, alignment, field offsets and
    /// iceoryx2 type name, the constants, and the services' names and QoS (for third-party
    /// mirrors such as the Python client).
    WireLayout(check::WireLayoutArgs),
}

/// Run `ehactl` on this process's arguments and return its exit status: clap's own for
/// `--help` and `--version` (0), [`exit::USAGE`] for arguments it refuses, else the
/// command's ([`CliError::exit_code`]).
pub fn main() -> ExitCode {
    let cli = match parse(std::env::args_os()) {
        Ok(cli) => cli,
        Err(e) => {
            // Help and version go to stdout with status 0; a refused argument to stderr.
            let _ = e.print();
            return ExitCode::from(if e.use_stderr() {
                exit::USAGE
            } else {
                exit::SUCCESS
            });
        }
    };
    match run(cli.command.expect("parse supplies the default command")) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // An unfit machine's report is the output; anything else is said on stderr.
            if !matches!(e, CliError::Unfit { .. }) {
                eprintln!("{}", e.report());
            }
            ExitCode::from(e.exit_code())
        }
    }
}

/// Parse the arguments; without a command, those of `ehactl demo` with its defaults.
pub fn parse<I, T>(args: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let mut cli = Cli::try_parse_from(args)?;
    if cli.command.is_none() {
        let m = Cli::command().try_get_matches_from(["ehactl", "demo"])?;
        cli = Cli::from_arg_matches(&m)?;
    }
    Ok(cli)
}

/// Run one command.
pub fn run(command: Command) -> Result<(), CliError> {
    match command {
        Command::Sim(c) => sim::run(c),
        Command::Controller(a) => nodes::controller(&a),
        Command::Plant(a) => nodes::plant(&a),
        Command::Demo(a) => orchestrate::demo(&a),
        Command::Soak(a) => orchestrate::soak(&a),
        Command::Rearm(a) => operator::run(&a, Some(crate::ipc::wire::ControlRequest::Rearm)),
        Command::Stop(a) => operator::run(&a, Some(crate::ipc::wire::ControlRequest::Stop)),
        Command::Status(a) => operator::run(&a, None),
        Command::Bridge(a) => bridge::bridge(&a),
        Command::FakeDriver(a) => bridge::fake_driver(&a),
        Command::UdpDemo(a) => bridge::udp_demo(&a),
        Command::Bench(c) => bench::run(c),
        Command::CheckConfig(a) => check::check_config(&a),
        Command::CheckRt(a) => check::check_rt(&a),
        Command::WireLayout(a) => check::wire_layout(&a),
    }
}

/// `10`, `10s`, `250ms`, `2min`, `1h` → seconds (a `--duration` argument).
pub fn parse_duration(s: &str) -> Result<f64, String> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("ms") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix("min") {
        (n, 60.0)
    } else if let Some(n) = s.strip_suffix('h') {
        (n, 3600.0)
    } else if let Some(n) = s.strip_suffix('s') {
        (n, 1.0)
    } else {
        (s, 1.0)
    };
    match num.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(v * scale),
        _ => Err(format!(
            "expected a positive duration like `10s`, `2min` or `1h`, got `{s}`"
        )),
    }
}

/// `kind@at[:frames[:magnitude]]` → a fault, checked (a `--fault` argument).
pub fn parse_fault(s: &str) -> Result<FaultSpec, String> {
    let f = FaultSpec::parse(s, parse_duration).map_err(|e| e.to_string())?;
    match f.problems().first() {
        Some((key, msg)) => Err(format!("{key} {msg}")),
        None => Ok(f),
    }
}

/// A `--fault` argument passed through to child processes, checked here first.
pub fn check_fault(s: &str) -> Result<String, String> {
    parse_fault(s).map(|_| s.to_string())
}

/// `--fault` arguments for child processes.
pub fn fault_args(faults: &[String]) -> Vec<String> {
    faults
        .iter()
        .flat_map(|f| ["--fault".to_string(), f.clone()])
        .collect()
}

/// A config of type `T` from `path`, or from the embedded `preset` without one.
pub fn load_or<T>(path: Option<&Path>, preset: Preset) -> Result<T, CliError>
where
    T: serde::de::DeserializeOwned + serde::Serialize + config::Validate,
{
    Ok(match path {
        Some(p) => config::load(p)?.0,
        None => config::from_str(Path::new(preset.name), preset.text).map_err(LoadError::from)?,
    })
}

/// A closed-loop config from `path` (or the embedded [`RIG`]) and the folder its relative
/// paths start from.
pub fn load_closed_loop(path: Option<&Path>) -> Result<(ClosedLoopConfig, PathBuf), CliError> {
    let cfg = load_or(path, RIG)?;
    let base = match path {
        Some(p) => p.parent().map(Path::to_path_buf).unwrap_or_default(),
        None => PathBuf::from("config"),
    };
    Ok((cfg, base))
}

/// The config file child processes load: `given`, or the embedded `preset` written into the
/// run folder `out` (created either way) under its own file name.
pub fn config_for_children(
    given: Option<&Path>,
    out: &Path,
    preset: Preset,
) -> Result<PathBuf, CliError> {
    std::fs::create_dir_all(out).context(format!("creating {}", out.display()))?;
    Ok(match given {
        Some(p) => p.to_path_buf(),
        None => {
            let name = Path::new(preset.name).file_name().unwrap_or_default();
            let p = out.join(name);
            std::fs::write(&p, preset.text).context(format!("writing {}", p.display()))?;
            p
        }
    })
}

/// SIGINT and SIGTERM set the returned flag; the loops poll it at their cycle boundary.
pub fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>, CliError> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&stop))
            .context("installing the signal handlers")?;
    }
    Ok(stop)
}

/// This executable, for the child processes of the orchestrating commands.
pub fn current_exe() -> Result<PathBuf, CliError> {
    std::env::current_exe().context("finding this executable")
}

/// Samples of a run: `k = 0 … round(duration/T_s)`, as `sim closed-loop` runs them.
pub fn samples_of(cfg: &ClosedLoopConfig) -> u64 {
    (cfg.run.duration_s / cfg.run.sample_period_s).round() as u64 + 1
}

/// A latency figure \[ns\] of a child's JSON summary in µs with one decimal, `-` if missing.
pub fn us(v: &serde_json::Value) -> String {
    v.as_f64()
        .map_or("-".to_string(), |x| format!("{:.1}", x / 1e3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_take_a_unit() {
        assert_eq!(parse_duration("10"), Ok(10.0));
        assert_eq!(parse_duration("250ms"), Ok(0.25));
        assert_eq!(parse_duration("2min"), Ok(120.0));
        assert_eq!(parse_duration("1h"), Ok(3600.0));
        assert!(parse_duration("-1s").is_err());
        assert!(parse_duration("soon").is_err());
    }

    #[test]
    fn no_command_is_the_demo_with_its_defaults() {
        let cli = parse(["ehactl"]).unwrap();
        let Some(Command::Demo(a)) = cli.command else {
            panic!("not the demo");
        };
        let b = match parse(["ehactl", "demo"]).unwrap().command {
            Some(Command::Demo(b)) => b,
            _ => unreachable!(),
        };
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }
}
