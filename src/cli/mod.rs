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
pub mod export;
#[cfg(feature = "lab")]
pub mod fleet;
#[cfg(feature = "lab")]
pub mod gateway;
pub mod nodes;
pub mod operator;
pub mod orchestrate;
pub mod param;
pub mod plan;
pub mod record;
pub mod replay;
pub mod sim;
pub mod view;

pub use error::{CliError, Context, EXIT_STATUSES, exit};

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::config::closed_loop::{self, ClosedLoopConfig};
use crate::config::params::{Param, Range, bounds};
use crate::config::realtime;
use crate::config::runtime::FAULT_PARAMS;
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
    /// A running controller's parameters: list, get, and change them while it runs
    /// (docs/parameters.md).
    #[command(subcommand)]
    Param(param::ParamCommand),
    /// The UDP bridge to a rig's driver, in the plant's place on iceoryx2 (docs/wire-udp.md).
    Bridge(bridge::BridgeArgs),
    /// The driver end of the UDP protocol around the simulated P1 rig (for the bridge).
    FakeDriver(bridge::FakeDriverArgs),
    /// The whole chain: controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver, three processes.
    UdpDemo(bridge::UdpDemoArgs),
    /// A recorded run's merged trace (the rows and columns of `demo`'s trace.csv), from the
    /// recording alone.
    Export(export::ExportArgs),
    /// Benchmarks against the operating system's own baseline.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Parse and validate a config file; print the effective config or every error.
    CheckConfig(check::CheckConfigArgs),
    /// Preflight: is this machine fit for the real-time controller? One line per check
    /// (ok / warn / bad with the reason). Exit status 0 when fit for `rt.strict = true`
    /// (warnings allowed), 3 when a check is bad (a real-time setup step would fail).
    CheckRt(check::CheckRtArgs),
    /// Record a run into MCAP files (a separate, non-real-time process beside the run), or
    /// repair a recording whose recorder was killed (`--repair FILE`).
    Record(record::RecordArgs),
    /// Print the wire contract as compiled: every frame's size, alignment, field offsets and
    /// iceoryx2 type name, the constants, and the services' names and QoS (for third-party
    /// mirrors such as the Python client).
    WireLayout(check::WireLayoutArgs),
    /// The controller's pipeline over a logged run: a foreign CSV log (`--csv`, its columns
    /// and units by `--columns`), our command against the recorded one (docs/replay.md).
    Replay(replay::ReplayArgs),
    /// A run's channels live over the Foxglove WebSocket protocol (docs/live-view.md), until
    /// SIGINT or SIGTERM.
    View(view::ViewArgs),
    /// One rig on the lab network over Zenoh: status, telemetry, queries, remote requests
    /// when enabled (docs/fleet.md), until SIGINT or SIGTERM. Feature `lab` (default).
    #[cfg(feature = "lab")]
    Gateway(gateway::GatewayArgs),
    /// Every rig on the lab network, live (docs/fleet.md); `fleet stop|rearm|param set RIG`.
    /// Feature `lab` (default).
    #[cfg(feature = "lab")]
    Fleet(fleet::FleetArgs),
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
        Command::Param(c) => param::run(&c),
        Command::Bridge(a) => bridge::bridge(&a),
        Command::FakeDriver(a) => bridge::fake_driver(&a),
        Command::UdpDemo(a) => bridge::udp_demo(&a),
        Command::Export(a) => export::export(&a),
        Command::Bench(c) => bench::run(c),
        Command::CheckConfig(a) => check::check_config(&a),
        Command::CheckRt(a) => check::check_rt(&a),
        Command::WireLayout(a) => check::wire_layout(&a),
        Command::Record(a) => record::record(&a),
        Command::Replay(a) => replay::run(&a),
        Command::View(a) => view::view(&a),
        #[cfg(feature = "lab")]
        Command::Gateway(a) => gateway::gateway(&a),
        #[cfg(feature = "lab")]
        Command::Fleet(a) => fleet::fleet(&a),
    }
}

/// `10`, `10s`, `250ms`, `2min`, `1h` → seconds, any number (the range is the caller's).
fn seconds(s: &str) -> Result<f64, String> {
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
    num.trim()
        .parse::<f64>()
        .map(|v| v * scale)
        .map_err(|_| format!("expected a duration like `10s`, `250ms`, `2min` or `1h`, got `{s}`"))
}

/// The declaration of `key` in `params` (a command-line option of the same quantity applies
/// its range).
pub fn declared(params: &'static [Param], key: &str) -> &'static Param {
    params
        .iter()
        .find(|p| p.key == key)
        .unwrap_or_else(|| panic!("`{key}` is declared"))
}

/// `x` in the declared range of `section.key`, else the range's message naming the key.
fn in_declared(x: f64, section: &str, p: &Param) -> Result<f64, String> {
    p.range
        .check_in(x, p.unit)
        .map(|()| x)
        .map_err(|m| format!("{m}, as `{section}.{}`", p.key))
}

/// A run's length: `10`, `10s`, `250ms`, `2min`, `1h` → seconds, in the range of
/// `run.duration_s` (a `--duration` argument of every command; the config key and the option
/// are the same quantity with one range).
pub fn parse_duration(s: &str) -> Result<f64, String> {
    in_declared(
        seconds(s)?,
        "run",
        declared(closed_loop::RUN_PARAMS, "duration_s"),
    )
}

/// A fault's time (the `at` of `--fault`), in the range of `faults.at_s`.
fn parse_fault_time(s: &str) -> Result<f64, String> {
    in_declared(seconds(s)?, "faults", declared(FAULT_PARAMS, "at_s"))
}

/// A wait of an operator command in seconds, in [`operator::MIN_TIMEOUT_S`,
/// `MAX_TIMEOUT_S`] (an hour, the bound of every timeout).
pub fn parse_timeout(s: &str) -> Result<f64, String> {
    let x = seconds(s)?;
    Range::Within(operator::MIN_TIMEOUT_S, bounds::MAX_TIMEOUT_S)
        .check_in(x, "s")
        .map(|()| x)
}

/// An integer option in the declared range of `rt.key` (the key's message, naming it).
fn declared_int<T: TryFrom<i64>>(s: &str, key: &str) -> Result<T, String> {
    let p = declared(realtime::RT_PARAMS, key);
    let i: i64 = s.trim().parse().map_err(|_| {
        format!(
            "must be an integer in {} (got `{s}`), as `rt.{key}`",
            p.range.text()
        )
    })?;
    p.range
        .check_int(i)
        .map_err(|m| format!("{m}, as `rt.{key}`"))?;
    T::try_from(i).map_err(|_| format!("`{s}` does not fit"))
}

/// A CPU number (`check-rt --cpu`), in the range of `rt.cpu`.
pub fn parse_cpu(s: &str) -> Result<usize, String> {
    declared_int(s, "cpu")
}

/// A SCHED_FIFO priority (`check-rt --priority`), in the range of `rt.fifo_priority`.
pub fn parse_priority(s: &str) -> Result<u8, String> {
    declared_int(s, "fifo_priority")
}

/// `kind@at[:frames[:magnitude]]` → a fault, checked by the ranges of `[[faults]]` (a
/// `--fault` argument).
pub fn parse_fault(s: &str) -> Result<FaultSpec, String> {
    let f = FaultSpec::parse(s, parse_fault_time).map_err(|e| e.to_string())?;
    let frames = declared(FAULT_PARAMS, "frames");
    if let Err(m) = frames
        .range
        .check_int(i64::try_from(f.frames).unwrap_or(i64::MAX))
    {
        return Err(format!("frames {m}"));
    }
    in_declared(f.magnitude, "faults", declared(FAULT_PARAMS, "magnitude"))?;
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

/// A refusal of a value a config file gave (read from `path`, or the embedded `preset`),
/// positioned like a validation error: exit [`exit::BAD_CONFIG`] with the file, line and
/// `key`.
pub fn config_refusal(path: Option<&Path>, preset: Preset, key: &str, message: String) -> CliError {
    let (file, src) = match path {
        Some(p) => (
            p.to_path_buf(),
            std::fs::read_to_string(p).unwrap_or_default(),
        ),
        None => (PathBuf::from(preset.name), preset.text.to_string()),
    };
    let mut v = config::Validator::new();
    v.check(key, false, message);
    let errors = match v.finish(&file, &src) {
        Err(e) => e,
        Ok(()) => config::ConfigErrors(Vec::new()),
    };
    CliError::BadConfig(LoadError::Invalid(errors))
}

/// A run over the memory limit of the offline simulations: a usage error naming `--duration`
/// when the command line set the duration, else a config error at `run.duration_s`.
pub fn over_budget(
    e: &crate::sim::budget::OverBudget,
    duration: Option<f64>,
    path: Option<&Path>,
    preset: Preset,
) -> CliError {
    match duration {
        Some(d) => CliError::Usage(format!("--duration {d} s: {e}")),
        None => config_refusal(path, preset, "run.duration_s", e.to_string()),
    }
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

/// SIGINT, SIGTERM and SIGHUP set the returned flag; the loops poll it at their cycle
/// boundary (a closed terminal stops a process as Ctrl-C does: safe command, outputs).
pub fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>, CliError> {
    crate::rt::stop_flag().context("installing the signal handlers")
}

/// This executable, for the child processes of the orchestrating commands.
pub fn current_exe() -> Result<PathBuf, CliError> {
    std::env::current_exe().context("finding this executable")
}

/// Samples of a run: `k = 0 … round(duration/T_s)`, as `sim closed-loop` runs them (at most
/// 2.6e12 for a config inside its declared ranges, so the cast is exact).
pub fn samples_of(cfg: &ClosedLoopConfig) -> u64 {
    crate::sim::budget::steps(cfg.run.duration_s, cfg.run.sample_period_s) + 1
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
        assert_eq!(parse_duration("720h"), Ok(2_592_000.0));
        for bad in ["-1s", "0", "nan", "inf", "1e300s", "720.001h", "1e300h"] {
            let e = parse_duration(bad).unwrap_err();
            assert!(e.contains("must be in (0, 2.592e6] s"), "{bad}: {e}");
            assert!(e.contains("`run.duration_s`"), "{bad}: {e}");
        }
        assert!(parse_duration("soon").is_err());
        assert_eq!(parse_timeout("5"), Ok(5.0));
        for bad in ["0.05", "nan", "3601", "1e300"] {
            assert!(
                parse_timeout(bad).unwrap_err().contains("[0.1, 3600] s"),
                "{bad}"
            );
        }
        assert!(
            parse_fault("nan@1e300s")
                .unwrap_err()
                .contains("`faults.at_s`")
        );
        assert!(
            parse_fault("nan@1s:1e12")
                .unwrap_err()
                .contains("1..=1000000000")
        );
        assert!(
            parse_fault("spike@1s:1:1e300")
                .unwrap_err()
                .contains("`faults.magnitude`")
        );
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
