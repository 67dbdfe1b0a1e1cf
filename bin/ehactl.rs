//! `ehactl`: the command-line entry point. Thin: parse, configure, call the library.
//!
//! With no arguments it runs the main job on the embedded default: `ehactl demo` — the
//! simulated P1 rig and the controller as two real processes over iceoryx2 for 10 s, in
//! timer mode, writing the run folder `out/demo`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};

use ehactl::config::closed_loop::ClosedLoopConfig;
use ehactl::config::manipulator::ManipulatorConfig;
use ehactl::config::observers::ObserverStudyConfig;
use ehactl::config::{self, EXIT_BAD_CONFIG, LoadError};
use ehactl::faults::FaultSpec;
use ehactl::observer::Form;
use ehactl::sim;

/// The embedded default of `sim closed-loop` (the rig the real-time loop will run).
const DEFAULT_RIG: (&str, &str) = ("config/rig.toml", include_str!("../config/rig.toml"));

/// The embedded default of `sim manipulator`.
const DEFAULT_MANIPULATOR: (&str, &str) = (
    "config/p3-two-link.toml",
    include_str!("../config/p3-two-link.toml"),
);
/// The embedded default of `udp-demo`: the rig plus `[bridge]` on loopback.
const DEFAULT_BRIDGE: (&str, &str) = ("config/bridge.toml", include_str!("../config/bridge.toml"));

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
    /// The real-time controller process (normally started by `demo`).
    Controller(ProcessArgs),
    /// The simulated-plant process (normally started by `demo`).
    Plant(ProcessArgs),
    /// The main job: plant and controller as two real processes over iceoryx2, tracking the
    /// default reference on the simulated P1 rig, with latency histograms.
    Demo(DemoArgs),
    /// A long run of plant and controller, watched for lost frames, bad commands, state
    /// changes and memory growth, with a progress bar.
    Soak(SoakArgs),
    /// Re-arm a controller in SafeHold (re-initialises the observers, starts the reference at
    /// the measured position).
    Rearm(OperatorArgs),
    /// Put a running controller into SafeHold (operator stop; only `rearm` leaves it).
    Stop(OperatorArgs),
    /// Print a running controller's state and counters.
    Status(OperatorArgs),
    /// The UDP bridge to a rig's driver, in the plant's place on iceoryx2 (docs/wire-udp.md).
    Bridge(BridgeArgs),
    /// The driver end of the UDP protocol around the simulated P1 rig (for the bridge).
    FakeDriver(FakeDriverArgs),
    /// The whole chain: controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver, three processes.
    UdpDemo(UdpDemoArgs),
    /// Benchmarks against the operating system's own baseline.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Parse and validate a config file; print the effective config or every error.
    CheckConfig {
        /// The file (an observer-study config).
        file: PathBuf,
    },
    /// Preflight: is this machine fit for the real-time controller? One line per check
    /// (ok / warn / bad with the reason). Exit status 0 when fit for `rt.strict = true`
    /// (warnings allowed), 3 when a check is bad (a real-time setup step would fail).
    CheckRt(CheckRtArgs),
    /// Print the wire contract as compiled: every frame's size, alignment, field offsets and
    /// iceoryx2 type name, the constants, and the services' names and QoS (for third-party
    /// mirrors such as the Python client).
    WireLayout {
        /// Machine-readable JSON instead of a table.
        #[arg(long)]
        json: bool,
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
    /// P3's ANDO, BSMC and OBSMC on its two-link or single-link arm.
    Manipulator(ManipulatorArgs),
}

#[derive(clap::Args)]
struct ManipulatorArgs {
    /// Config file; without it the embedded config/p3-two-link.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/manipulator")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct ProcessArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// `timer`, `triggered` or `lockstep` (default: the config's `realtime.mode`).
    #[arg(long)]
    mode: Option<ehactl::config::realtime::Mode>,
    /// iceoryx2 service prefix (default: the config's `ipc.prefix`).
    #[arg(long)]
    prefix: Option<String>,
    /// Simulated time, e.g. `10`, `10s`, `2min`, `1h` (default: the config's `run.duration_s`).
    #[arg(long, value_parser = parse_duration)]
    duration: Option<f64>,
    /// Inject a fault, `kind@at[:frames[:magnitude]]` (e.g. `nan@2s:10`, `stop@3s`,
    /// `overrun@2s:20:1500`); repeatable; added to the config's `[[faults]]`.
    #[arg(long = "fault", value_parser = parse_fault)]
    faults: Vec<FaultSpec>,
    /// Rows of the trace to keep (default: the whole run, at most 1 000 000; 0 = none).
    #[arg(long)]
    trace_rows: Option<usize>,
}

#[derive(clap::Args)]
struct OperatorArgs {
    /// iceoryx2 service prefix of the controller (default: the config's `ipc.prefix`).
    #[arg(long)]
    prefix: Option<String>,
    /// Config file (for `ipc`); without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// How long to wait for the controller [s].
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
}

#[derive(clap::Args)]
struct SoakArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// `lockstep` or `timer` (or `triggered`).
    #[arg(long, default_value = "lockstep")]
    mode: ehactl::config::realtime::Mode,
    /// Rig time, e.g. `1h` (lockstep) or `10min` (timer).
    #[arg(long, value_parser = parse_duration, default_value = "60s")]
    duration: f64,
    /// The run folder.
    #[arg(long, default_value = "out/soak")]
    out: PathBuf,
    /// Inject a fault (as for `demo`); repeatable.
    #[arg(long = "fault", value_parser = check_fault)]
    faults: Vec<String>,
    /// No progress bar (e.g. in a log file).
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct CheckRtArgs {
    /// The CPU the controller would be pinned to (default: `rt.cpu`'s default).
    #[arg(long, default_value_t = ehactl::rt::RtConfig::default().cpu.unwrap_or(1))]
    cpu: usize,
    /// The SCHED_FIFO priority it would run at (default: `rt.fifo_priority`'s default).
    #[arg(long, default_value_t = ehactl::rt::RtConfig::default().fifo_priority.unwrap_or(80))]
    priority: u8,
    /// Machine-readable JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct BridgeArgs {
    /// Config file with a `[bridge]` section (e.g. config/bridge.toml).
    #[arg(long)]
    config: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// `timer`, `triggered` or `lockstep` (default: the config's `realtime.mode`).
    #[arg(long)]
    mode: Option<ehactl::config::realtime::Mode>,
    /// iceoryx2 service prefix (default: the config's `ipc.prefix`).
    #[arg(long)]
    prefix: Option<String>,
    /// Override `bridge.bind`.
    #[arg(long)]
    bridge_addr: Option<std::net::SocketAddr>,
    /// Override `bridge.driver`.
    #[arg(long)]
    driver_addr: Option<std::net::SocketAddr>,
}

#[derive(clap::Args)]
struct FakeDriverArgs {
    /// Config file with a `[bridge]` section (e.g. config/bridge.toml).
    #[arg(long)]
    config: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// `timer`, `triggered` or `lockstep` (default: the config's `realtime.mode`).
    #[arg(long)]
    mode: Option<ehactl::config::realtime::Mode>,
    /// Simulated time, e.g. `10s` (default: the config's `run.duration_s`).
    #[arg(long, value_parser = parse_duration)]
    duration: Option<f64>,
    /// Override `bridge.bind` (where the sensor datagrams go).
    #[arg(long)]
    bridge_addr: Option<std::net::SocketAddr>,
    /// Override `bridge.driver` (this process's own address).
    #[arg(long)]
    driver_addr: Option<std::net::SocketAddr>,
}

#[derive(clap::Args)]
struct UdpDemoArgs {
    /// Config file with a `[bridge]` section; without it the embedded config/bridge.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulated time, e.g. `10s`.
    #[arg(long, value_parser = parse_duration, default_value = "10s")]
    duration: f64,
    /// `timer` (default), `triggered` or `lockstep`.
    #[arg(long, default_value = "timer")]
    mode: ehactl::config::realtime::Mode,
    /// The run folder.
    #[arg(long, default_value = "out/udp-demo")]
    out: PathBuf,
    /// Run the fake driver in this network namespace (`ip netns exec`; root).
    #[arg(long)]
    driver_netns: Option<String>,
    /// Run the controller and the bridge in this network namespace (`ip netns exec`; root).
    #[arg(long)]
    bridge_netns: Option<String>,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// cyclictest, then the controller loop, same CPU/priority/interval; side by side.
    Latency(LatencyArgs),
}

#[derive(clap::Args)]
struct LatencyArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Duration of each side, e.g. `60s`.
    #[arg(long, value_parser = parse_duration, default_value = "60s")]
    duration: f64,
    /// Loop rate [Hz].
    #[arg(long, default_value_t = 1000.0)]
    rate_hz: f64,
    /// Alternate the sides this many times (each round: cyclictest, then the loop, for
    /// duration / rounds each), so that both meet the same minutes of the VM's weather; the
    /// histograms are merged.
    #[arg(long, default_value_t = 6)]
    rounds: u32,
    /// Output directory.
    #[arg(long, default_value = "out/bench-latency")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Simulated time, e.g. `10s`.
    #[arg(long, value_parser = parse_duration, default_value = "10s")]
    duration: f64,
    /// `timer` (default) or `lockstep`.
    #[arg(long, default_value = "timer")]
    mode: ehactl::config::realtime::Mode,
    /// The run folder.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Inject a fault, `kind@at[:frames[:magnitude]]`, in the plant or the controller (see
    /// docs/reliability.md); repeatable.
    #[arg(long = "fault", value_parser = check_fault)]
    faults: Vec<String>,
}

/// A `--fault` argument passed through to the children, checked here first.
fn check_fault(s: &str) -> Result<String, String> {
    parse_fault(s).map(|_| s.to_string())
}

/// `--fault` arguments for the children.
fn fault_args(faults: &[String]) -> Vec<String> {
    faults
        .iter()
        .flat_map(|f| ["--fault".to_string(), f.clone()])
        .collect()
}

/// `kind@at[:frames[:magnitude]]` → a fault, checked.
fn parse_fault(s: &str) -> Result<FaultSpec, String> {
    let f = FaultSpec::parse(s, parse_duration).map_err(|e| e.to_string())?;
    match f.problems().first() {
        Some((key, msg)) => Err(format!("{key} {msg}")),
        None => Ok(f),
    }
}

/// `10`, `10s`, `250ms`, `2min`, `1h` → seconds.
fn parse_duration(s: &str) -> Result<f64, String> {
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

#[derive(clap::Args)]
struct ClosedLoopArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/closed-loop")]
    out: PathBuf,
    /// Override `run.duration_s`, e.g. `10s`.
    #[arg(long, value_parser = parse_duration)]
    duration: Option<f64>,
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
    let (mut cfg, base) = match load_closed_loop(args.config.as_deref()) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    if let Some(d) = args.duration {
        cfg.run.duration_s = d;
        cfg.run.transient_s = cfg.run.transient_s.min(0.5 * d);
    }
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

fn run_manipulator(args: &ManipulatorArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let loaded = match args.config.as_deref() {
        Some(p) => config::load::<ManipulatorConfig>(p).map(|(c, _)| c),
        None => {
            let (name, src) = DEFAULT_MANIPULATOR;
            config::from_str(Path::new(name), src).map_err(LoadError::Invalid)
        }
    };
    let cfg = match loaded {
        Ok(c) => c,
        Err(e) => return Ok(Err(BadConfig(e))),
    };
    let started = Instant::now();
    let r = sim::manipulator::run(&cfg);
    let compute_s = started.elapsed().as_secs_f64();
    sim::manipulator::write_outputs(&r, &args.out)
        .with_context(|| format!("writing the results into {}", args.out.display()))?;
    let s = &r.summary;
    println!(
        "simulated {} case(s) × {:.1} s on the {} arm in {:.3} s",
        s.cases.0.len(),
        s.duration_s,
        s.plant,
        compute_s
    );
    println!(
        "{:<30} {:>6} {:>11} {:>11} {:>13} {:>11} {:>12} {:>8}",
        "case",
        "law",
        "ISTE rad²s",
        "ISCT N²m²s",
        "TV(τ) N·m/s",
        "max settle",
        "|Δ̃| end kg",
        "frozen"
    );
    for (name, c) in &s.cases.0 {
        let settle = c
            .estimation
            .max_settle_time_after_change_s
            .map_or("-".to_string(), |x| format!("{x:.3} s"));
        let end = c
            .estimation
            .final_error_kg
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()));
        println!(
            "{name:<30} {:>6} {:>11.4e} {:>11.4e} {:>13.3} {:>11} {:>12.2e} {:>8}",
            format!("{:?}", c.law).to_lowercase(),
            c.iste_rad2_s,
            c.isct_n2m2_s,
            c.chattering_nm_per_s,
            settle,
            end,
            c.gain.frozen_samples
        );
    }
    if let Some(f) = &s.frequency {
        println!(
            "frequency study (L = {}, η = {}, μ = {}): max |d − d̂| after {} s [rad/s²]",
            f.ndo_gain_per_s, f.eta_per_s, f.mu_per_s, f.steady_from_s
        );
        println!(
            "{:>8} {:>10} {:>10} {:>10} {:>12}",
            "ω rad/s", "NDO", "ANDO", "theory", "|NDO−ANDO|"
        );
        for c in &f.cases {
            println!(
                "{:>8} {:>10.4} {:>10.4} {:>10.4} {:>12.2e}",
                c.omega_rad_s,
                c.ndo_max_error_rad_s2,
                c.ando_max_error_rad_s2,
                c.ndo_theory_rad_s2,
                c.max_ndo_ando_difference_rad_s2
            );
        }
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, payload.png, tracking.png{}}}",
        args.out.display(),
        if s.frequency.is_some() {
            ", frequency.csv, frequency.png, frequency_max_error.png"
        } else {
            ""
        }
    );
    Ok(Ok(()))
}

/// SIGINT/SIGTERM set this flag; the loops poll it at their cycle boundary.
fn stop_flag() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&stop))
            .context("installing the signal handlers")?;
    }
    Ok(stop)
}

/// The config of a process, with the command line's overrides applied.
fn process_config(a: &ProcessArgs) -> Result<(ClosedLoopConfig, PathBuf), BadConfig> {
    let (mut cfg, base) = load_closed_loop(a.config.as_deref())?;
    if let Some(m) = a.mode {
        cfg.realtime.mode = m;
    }
    if let Some(p) = &a.prefix {
        cfg.ipc.prefix = p.clone();
    }
    if let Some(d) = a.duration {
        cfg.run.duration_s = d;
    }
    cfg.faults.extend(a.faults.iter().copied());
    Ok((cfg, base))
}

/// Samples of a run: `k = 0 … round(duration/T_s)`, as `sim closed-loop` runs them.
fn samples_of(cfg: &ClosedLoopConfig) -> u64 {
    (cfg.run.duration_s / cfg.run.sample_period_s).round() as u64 + 1
}

fn run_controller(a: &ProcessArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let (cfg, base) = match process_config(a) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let stop = stop_flag()?;
    let mode = cfg.realtime.mode;
    let rows = a
        .trace_rows
        .unwrap_or(samples_of(&cfg).min(1_000_000) as usize);
    let mut c = ehactl::process::controller::Controller::new(&cfg, &base, mode, rows)?;
    for w in c.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let summary = c.run(&cfg.ipc, &stop, u64::MAX)?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/controller"));
    c.write_outputs(&summary, &out)?;
    eprintln!(
        "controller: {} cycles, {} stale, {} rejected, {} lost; compute p99 {:.1} µs",
        summary.counters.cycles,
        summary.counters.stale_cycles,
        summary.counters.rejected_frames,
        summary.counters.lost_frames,
        summary.compute.p99_ns as f64 / 1e3
    );
    if summary.exit_code() != 0 {
        // Lockstep input timeout: outputs written, the run still failed.
        eprintln!("controller: ended {:?}", summary.ended);
        std::process::exit(i32::from(summary.exit_code()));
    }
    Ok(Ok(()))
}

fn run_plant(a: &ProcessArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let (cfg, _) = match process_config(a) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let stop = stop_flag()?;
    let samples = samples_of(&cfg);
    let rows = a.trace_rows.unwrap_or(samples.min(1_000_000) as usize);
    let mut p =
        ehactl::process::plant::Plant::new(&cfg, cfg.realtime.mode, samples)?.with_trace_rows(rows);
    for w in p.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let summary = p.run(&cfg.ipc, &stop)?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("out/plant"));
    p.write_outputs(&summary, &out)?;
    eprintln!(
        "plant: {} samples, {} late commands",
        summary.samples, summary.late_commands
    );
    Ok(Ok(()))
}

/// The config file two child processes load — the given one, or the embedded default written
/// into the run folder `out` — and its parsed, validated contents.
fn children_config(
    given: Option<&Path>,
    out: &Path,
) -> anyhow::Result<Result<(PathBuf, ClosedLoopConfig), BadConfig>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let config = match given {
        Some(p) => p.to_path_buf(),
        None => {
            let p = out.join("rig.toml");
            std::fs::write(&p, DEFAULT_RIG.1)
                .with_context(|| format!("writing {}", p.display()))?;
            p
        }
    };
    Ok(load_closed_loop(Some(&config)).map(|(cfg, _)| (config, cfg)))
}

/// A service prefix no other run uses: `{base}-{kind}-{pid}-{ns}`.
fn unique_prefix(base: &str, kind: &str) -> String {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
        % 1_000_000_000;
    format!("{base}-{kind}-{}-{ns}", std::process::id())
}

fn run_demo(a: &DemoArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let (config, cfg) = match children_config(a.config.as_deref(), &a.out)? {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let prefix = unique_prefix(&cfg.ipc.prefix, "demo");
    let opts = ehactl::orchestrate::demo::DemoOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        out: a.out.clone(),
        prefix,
        child_args: fault_args(&a.faults),
    };
    let exe = std::env::current_exe().context("finding this executable")?;
    println!(
        "demo: plant and controller over iceoryx2, {:?} mode, {} s of rig time …",
        a.mode, a.duration
    );
    let s = ehactl::orchestrate::demo::run(&exe, &opts, cfg.run.transient_s.min(0.5 * a.duration))?;
    print_demo(&s, cfg.run.sample_period_s);
    println!(
        "wrote {}/{{summary.json, trace.csv, closed_loop.png, *.hgrm, wake_lateness_histogram.txt}}",
        a.out.display()
    );
    Ok(Ok(()))
}

/// A closed-loop config that must have a `[bridge]` section (refused with exit 78 otherwise).
fn bridge_config(path: &Path) -> Result<ClosedLoopConfig, BadConfig> {
    let (cfg, _) = load_closed_loop(Some(path))?;
    if cfg.bridge.is_none() {
        return Err(BadConfig(LoadError::Invalid(config::ConfigErrors(vec![
            config::ConfigError {
                file: path.to_path_buf(),
                line: 1,
                column: 1,
                key: "bridge".into(),
                message: "this command needs a [bridge] section (see config/bridge.toml)".into(),
            },
        ]))));
    }
    Ok(cfg)
}

fn run_bridge(a: &BridgeArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let mut cfg = match bridge_config(&a.config) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    if let Some(m) = a.mode {
        cfg.realtime.mode = m;
    }
    if let Some(p) = &a.prefix {
        cfg.ipc.prefix = p.clone();
    }
    if let Some(b) = cfg.bridge.as_mut() {
        b.bind = a.bridge_addr.unwrap_or(b.bind);
        b.driver = a.driver_addr.unwrap_or(b.driver);
    }
    let stop = stop_flag()?;
    let mut bridge = ehactl::bridge::node::Bridge::new(&cfg, cfg.realtime.mode)?;
    for w in bridge.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let driver = cfg.bridge.as_ref().map(|b| b.driver);
    let summary = bridge.run(&cfg.ipc, &stop, |addr| {
        eprintln!(
            "{} {addr}, driver {}, iceoryx2 prefix {}",
            ehactl::orchestrate::udp_chain::BRIDGE_READY,
            driver.map_or("-".into(), |d| d.to_string()),
            cfg.ipc.prefix
        );
    })?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("out/bridge"));
    bridge.write_outputs(&summary, &out)?;
    eprintln!(
        "bridge: {} forwarded, {} commands sent ({} held), {} dropped, watchdog trips {}",
        summary.forwarded,
        summary.commands_sent,
        summary.held_commands,
        summary.malformed.total(),
        summary.watchdog_trips
    );
    Ok(Ok(()))
}

fn run_fake_driver(a: &FakeDriverArgs) -> anyhow::Result<Result<(), BadConfig>> {
    let mut cfg = match bridge_config(&a.config) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    if let Some(m) = a.mode {
        cfg.realtime.mode = m;
    }
    if let Some(d) = a.duration {
        cfg.run.duration_s = d;
    }
    if let Some(b) = cfg.bridge.as_mut() {
        b.bind = a.bridge_addr.unwrap_or(b.bind);
        b.driver = a.driver_addr.unwrap_or(b.driver);
    }
    let stop = stop_flag()?;
    let mut driver =
        ehactl::bridge::fake_driver::FakeDriver::new(&cfg, cfg.realtime.mode, samples_of(&cfg))?;
    for w in driver.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let bridge = cfg.bridge.as_ref().map(|b| b.bind);
    let summary = driver.run(&stop, |addr| {
        eprintln!(
            "{} {addr} to the bridge at {}",
            ehactl::orchestrate::udp_chain::DRIVER_READY,
            bridge.map_or("-".into(), |b| b.to_string())
        );
    })?;
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out/fake-driver"));
    driver.write_outputs(&summary, &out)?;
    eprintln!(
        "fake-driver: {} samples, {} late commands, round trip p50 {:.1} µs p99 {:.1} µs",
        summary.samples,
        summary.late_commands,
        summary.round_trip.p50_ns as f64 / 1e3,
        summary.round_trip.p99_ns as f64 / 1e3
    );
    Ok(Ok(()))
}

fn run_udp_demo(a: &UdpDemoArgs) -> anyhow::Result<Result<(), BadConfig>> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let config = match &a.config {
        Some(p) => p.clone(),
        None => {
            let p = a.out.join("bridge.toml");
            std::fs::write(&p, DEFAULT_BRIDGE.1)
                .with_context(|| format!("writing {}", p.display()))?;
            p
        }
    };
    let config = std::path::absolute(&config).unwrap_or(config);
    let cfg = match bridge_config(&config) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let prefix = unique_prefix(&cfg.ipc.prefix, "udp");
    let opts = ehactl::orchestrate::udp_chain::ChainOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        out: a.out.clone(),
        prefix,
        driver_netns: a.driver_netns.clone(),
        bridge_netns: a.bridge_netns.clone(),
    };
    let exe = std::env::current_exe().context("finding this executable")?;
    println!(
        "udp-demo: controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver, {:?} mode, {} s of rig time …",
        a.mode, a.duration
    );
    let s = ehactl::orchestrate::udp_chain::run(
        &exe,
        &opts,
        cfg.run.transient_s.min(0.5 * a.duration),
    )?;
    let t = &s.tracking;
    println!(
        "ran {:.1} s of rig time in {:.2} s wall; tracking RMS error {:.3} mm, peak {:.3} mm ({} samples)",
        s.duration_s,
        s.wall_s,
        t.rms_error_m * 1e3,
        t.peak_error_m * 1e3,
        t.samples
    );
    let us = |v: &serde_json::Value| {
        v.as_f64()
            .map_or("-".to_string(), |x| format!("{:.1}", x / 1e3))
    };
    println!("latency [µs]             p50      p99    p99.9      max");
    for (name, v) in [
        ("UDP round trip", &s.driver["round_trip"]),
        ("sensor hop", &s.bridge["sensor_hop"]),
        ("bridge turnaround", &s.bridge["turnaround"]),
        ("command hop", &s.driver["command_hop"]),
        ("controller sample age", &s.controller["sample_age"]),
    ] {
        println!(
            "  {name:<21} {:>8} {:>8} {:>8} {:>8}",
            us(&v["p50_ns"]),
            us(&v["p99_ns"]),
            us(&v["p999_ns"]),
            us(&v["max_ns"])
        );
    }
    println!(
        "driver: {} samples, {} late commands; bridge: {} forwarded, {} held, {} dropped",
        s.driver["samples"],
        s.driver["late_commands"],
        s.bridge["forwarded"],
        s.bridge["held_commands"],
        s.bridge["malformed"]
            .as_object()
            .map_or(0, |m| m.values().filter_map(|v| v.as_u64()).sum::<u64>())
    );
    println!(
        "wrote {}/{{summary.json, trace.csv, closed_loop.png, round_trip.hgrm, turnaround.hgrm, …}}",
        a.out.display()
    );
    Ok(Ok(()))
}

fn run_bench_latency(a: &LatencyArgs) -> anyhow::Result<Result<(), BadConfig>> {
    use ehactl::orchestrate::bench;
    let (mut cfg, _) = match load_closed_loop(a.config.as_deref()) {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    anyhow::ensure!(
        a.rate_hz > 0.0 && a.rate_hz <= 20_000.0,
        "--rate-hz must be in (0, 20000]"
    );
    anyhow::ensure!(
        a.rounds >= 1 && a.duration / f64::from(a.rounds) >= 2.0,
        "--rounds must be at least 1 and leave at least 2 s per side and round"
    );
    cfg.run.sample_period_s = 1.0 / a.rate_hz;
    if let ehactl::config::closed_loop::PlantConfig::P1(p) = &mut cfg.plant {
        // Keep whole RK4 sub-steps per period.
        let n = (cfg.run.sample_period_s / p.substep_s).round().max(1.0);
        p.substep_s = cfg.run.sample_period_s / n;
    }
    cfg.realtime.phase_us = cfg.realtime.phase_us.min(0.5e6 * cfg.run.sample_period_s);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let settings = bench::Settings {
        cpu: cfg.realtime.controller.cpu.unwrap_or(1),
        priority: cfg.realtime.controller.fifo_priority.unwrap_or(80),
        interval_us: (cfg.run.sample_period_s * 1e6).round() as u64,
        duration_s: a.duration,
    };
    println!(
        "{} rounds of cyclictest then the controller loop, {} s each side in all: CPU {}, SCHED_FIFO {}, interval {} µs, mlockall, the plant process beside both …",
        a.rounds, a.duration, settings.cpu, settings.priority, settings.interval_us
    );
    let config = a.out.join("bench.toml");
    std::fs::write(
        &config,
        toml::to_string_pretty(&cfg).context("writing the effective config")?,
    )?;
    let round_s = (a.duration / f64::from(a.rounds)).round();
    let exe = std::env::current_exe().context("finding this executable")?;
    let (mut cyc_all, mut loop_all) = (
        ehactl::metrics::latency::LatencyHistogram::new(),
        ehactl::metrics::latency::LatencyHistogram::new(),
    );
    let mut rounds = Vec::new();
    let mut demos = Vec::new();
    for r in 1..=a.rounds {
        let dir = a.out.join(format!("round-{r}"));
        let round_settings = bench::Settings {
            duration_s: round_s,
            ..settings.clone()
        };
        // The same conditions for both sides: the plant process runs on its CPU during
        // cyclictest too (publishing, and waiting for commands that never come).
        let plant_dir = dir.join("cyclictest_plant");
        std::fs::create_dir_all(&plant_dir)?;
        let mut plant = std::process::Command::new(&exe)
            .args(["plant", "--mode", "timer", "--prefix"])
            .arg(format!(
                "{}-bench-cyc-{}-{r}",
                cfg.ipc.prefix,
                std::process::id()
            ))
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(&plant_dir)
            .arg("--duration")
            .arg(format!("{}", round_s + 2.0))
            .stdout(std::fs::File::create(plant_dir.join("plant.log"))?)
            .stderr(std::fs::File::create(plant_dir.join("plant.err"))?)
            .spawn()
            .context("starting the plant beside cyclictest")?;
        let cyc = bench::run_cyclictest(&round_settings, &dir);
        let _ = plant.kill();
        let _ = plant.wait();
        let cyc = cyc?;
        let loop_dir = dir.join("loop");
        let opts = ehactl::orchestrate::demo::DemoOptions {
            config: config.clone(),
            mode: ehactl::config::realtime::Mode::Timer,
            duration_s: round_s,
            out: loop_dir.clone(),
            prefix: format!("{}-bench-{}-{r}", cfg.ipc.prefix, std::process::id()),
            child_args: Vec::new(),
        };
        let demo = ehactl::orchestrate::demo::run(&exe, &opts, 0.0)?;
        let text = std::fs::read_to_string(loop_dir.join("wake_lateness_histogram.txt"))
            .context("reading the loop's histogram")?;
        let lp = ehactl::metrics::latency::LatencyHistogram::from_cyclictest_histogram(&text);
        let one = bench::compare(&cyc, &lp, round_settings);
        println!(
            "  round {r}/{}: wake-up p50 {:.0}/{:.0} µs, p99 {:.0}/{:.0} µs (loop/cyclictest); compute p99 {:.2} µs",
            a.rounds,
            one.loop_.p50_ns as f64 / 1e3,
            one.cyclictest.p50_ns as f64 / 1e3,
            one.loop_.p99_ns as f64 / 1e3,
            one.cyclictest.p99_ns as f64 / 1e3,
            demo.controller["compute"]["p99_ns"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / 1e3
        );
        cyc_all.add(&cyc);
        loop_all.add(&lp);
        rounds.push(one);
        demos.push(demo);
    }
    let cmp = bench::compare(&cyc_all, &loop_all, settings);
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
    let compute_p99: Vec<f64> = demos
        .iter()
        .filter_map(|d| d.controller["compute"]["p99_ns"].as_f64())
        .collect();
    let worst = compute_p99.iter().copied().fold(f64::NAN, f64::max);
    let misses: u64 = demos
        .iter()
        .filter_map(|d| d.controller["counters"]["deadline_misses"].as_u64())
        .sum();
    println!(
        "  compute time p99 {:.2} µs (worst of {} rounds); deadline misses {misses}",
        worst / 1e3,
        a.rounds
    );
    let mut v = serde_json::to_value(&cmp)?;
    v["rounds"] = serde_json::to_value(&rounds)?;
    v["compute_p99_ns_worst_round"] = serde_json::to_value(worst)?;
    v["loop_runs"] = serde_json::to_value(&demos)?;
    let p = a.out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&v)? + "\n")?;
    println!("wrote {}", p.display());
    Ok(Ok(()))
}

/// The controller's `ipc` settings for an operator command.
fn operator_ipc(a: &OperatorArgs) -> Result<ehactl::ipc::IpcConfig, BadConfig> {
    let (cfg, _) = load_closed_loop(a.config.as_deref())?;
    let mut ipc = cfg.ipc;
    if let Some(p) = &a.prefix {
        ipc.prefix = p.clone();
    }
    Ok(ipc)
}

fn run_operator(
    a: &OperatorArgs,
    request: Option<ehactl::ipc::wire::ControlRequest>,
) -> anyhow::Result<Result<(), BadConfig>> {
    use ehactl::process::operator;
    let ipc = match operator_ipc(a) {
        Ok(i) => i,
        Err(e) => return Ok(Err(e)),
    };
    let timeout = std::time::Duration::from_secs_f64(a.timeout_s.max(0.1));
    let s = match request {
        None => operator::read_status(&ipc, timeout)?,
        Some(r) => operator::request(&ipc, r, timeout)?,
    };
    println!("{}: {}", ipc.prefix, operator::describe(&s));
    Ok(Ok(()))
}

fn run_soak(a: &SoakArgs) -> anyhow::Result<Result<(), BadConfig>> {
    use ehactl::orchestrate::soak;
    use std::io::Write as _;
    let (config, cfg) = match children_config(a.config.as_deref(), &a.out)? {
        Ok(c) => c,
        Err(e) => return Ok(Err(e)),
    };
    let opts = soak::SoakOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        sample_period_s: cfg.run.sample_period_s,
        out: a.out.clone(),
        prefix: unique_prefix(&cfg.ipc.prefix, "soak"),
        fault_args: fault_args(&a.faults),
    };
    let exe = std::env::current_exe().context("finding this executable")?;
    eprintln!(
        "soak: {:?} mode, {} s of rig time, run folder {}",
        a.mode,
        a.duration,
        a.out.display()
    );
    let mut last_print = Instant::now();
    let s = soak::run(&exe, &opts, |p| {
        if a.quiet || last_print.elapsed().as_millis() < 250 {
            return;
        }
        last_print = Instant::now();
        let frac = (p.rig_s / p.total_s).clamp(0.0, 1.0);
        let width = 30;
        let done = (frac * width as f64).round() as usize;
        let eta = if frac > 0.01 {
            format!("{:.0} s", p.wall_s * (1.0 - frac) / frac)
        } else {
            "?".into()
        };
        let (state, lost, rej) = p.status.map_or(("-", 0, 0), |s| {
            (soak::state_name(&s), s.lost_frames, s.rejected_frames)
        });
        let mb = |b: Option<u64>| b.map_or("-".into(), |b| format!("{:.1}", b as f64 / 1048576.0));
        eprint!(
            "\r[{}{}] {:5.1} %  rig {:.0}/{:.0} s  wall {:.0} s  ETA {}  {}  lost {}  rejected {}  RSS ctl {} MiB plant {} MiB   ",
            "#".repeat(done),
            ".".repeat(width - done),
            100.0 * frac,
            p.rig_s,
            p.total_s,
            p.wall_s,
            eta,
            state,
            lost,
            rej,
            mb(p.rss.0),
            mb(p.rss.1)
        );
        let _ = std::io::stderr().flush();
    })?;
    if !a.quiet {
        eprintln!();
    }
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
    Ok(Ok(()))
}

fn print_demo(s: &ehactl::orchestrate::demo::DemoSummary, ts: f64) {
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
    let us = |v: &serde_json::Value| {
        v.as_f64()
            .map_or("-".to_string(), |x| format!("{:.1}", x / 1e3))
    };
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
fn check_config(file: &Path) -> Result<(), BadConfig> {
    let src = std::fs::read_to_string(file).map_err(|source| {
        BadConfig(LoadError::Read {
            path: file.to_path_buf(),
            source,
        })
    })?;
    let manipulator = src.lines().any(|l| {
        let l = l.split('#').next().unwrap_or("").replace(' ', "");
        l == "kind=\"two_link\"" || l == "kind=\"single_link\""
    });
    let closed_loop = src
        .lines()
        .any(|l| l.trim_start().starts_with("[controller"));
    let printed = if manipulator {
        let c: ManipulatorConfig =
            config::from_str(file, &src).map_err(|e| BadConfig(LoadError::Invalid(e)))?;
        toml::to_string_pretty(&c)
    } else if closed_loop {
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

/// `check-rt`: the report, and its exit status.
fn check_rt(a: &CheckRtArgs) -> anyhow::Result<u8> {
    let report = ehactl::rt::check::run(a.cpu, a.priority)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(report.exit_code())
}

/// The services of one run as JSON: suffix, kind, payload type and the QoS both sides request.
fn services_table() -> serde_json::Value {
    use ehactl::ipc::services::{
        CONTROL, EVENT, Endpoint, LATEST_VALUE, PubSubQos, STATUS, telemetry_qos,
    };
    let pubsub = |q: PubSubQos| {
        serde_json::json!({
            "history_size": q.history_size,
            "subscriber_max_buffer_size": q.subscriber_buffer,
            "enable_safe_overflow": q.safe_overflow,
            "max_publishers": q.max_publishers,
            "max_subscribers": q.max_subscribers,
            "max_nodes": q.max_nodes,
            "publisher_max_loaned_samples": q.publisher_max_loans,
        })
    };
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    // Every service has no user header: `()`, as iceoryx2 records it.
    let header = TypeDetail::new::<()>(TypeVariant::FixedSize);
    let user_header = serde_json::json!({
        "type_name": header.type_name().to_string(),
        "size": header.size(),
        "align": header.alignment(),
    });
    let telemetry_buffer = ehactl::ipc::IpcConfig::default().telemetry_buffer;
    let services: Vec<serde_json::Value> = Endpoint::ALL
        .iter()
        .map(|&e| {
            let (kind, payload, qos) = match e {
                Endpoint::Sensor => ("publish_subscribe", "SensorFrame", pubsub(LATEST_VALUE)),
                Endpoint::Command => ("publish_subscribe", "CommandFrame", pubsub(LATEST_VALUE)),
                Endpoint::Telemetry => (
                    "publish_subscribe",
                    "TelemetryFrame",
                    pubsub(telemetry_qos(telemetry_buffer)),
                ),
                Endpoint::Status => ("publish_subscribe", "StatusFrame", pubsub(STATUS)),
                Endpoint::Control => ("publish_subscribe", "ControlFrame", pubsub(CONTROL)),
                Endpoint::SensorReady | Endpoint::CommandReady => (
                    "event",
                    "",
                    serde_json::json!({
                        "max_notifiers": EVENT.max_notifiers,
                        "max_listeners": EVENT.max_listeners,
                        "max_nodes": EVENT.max_nodes,
                    }),
                ),
            };
            serde_json::json!({"suffix": e.suffix(), "kind": kind, "payload": payload, "qos": qos})
        })
        .collect();
    serde_json::json!({
        "default_prefix": ehactl::ipc::IpcConfig::default().prefix,
        "user_header": user_header,
        "services": services,
    })
}

fn wire_layout(json: bool) -> anyhow::Result<Result<(), BadConfig>> {
    let wire = ehactl::ipc::wire::layout_table();
    if json {
        let v = serde_json::json!({"wire": wire, "services": services_table()});
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(Ok(()));
    }
    println!(
        "layout version {}, {} axis slots, native byte order",
        wire.layout_version, wire.max_axes
    );
    for t in &wire.types {
        println!(
            "\n{} — type name {}, size {}, align {}",
            t.name, t.type_name, t.size, t.align
        );
        for f in &t.fields {
            println!(
                "  {:>4}  {:>4}  {:<16} {}",
                f.offset, f.size, f.kind, f.name
            );
        }
    }
    println!();
    for (name, bit) in &wire.status_bits {
        println!("{name} = {bit:#x}");
    }
    let mut states: Vec<_> = wire.controller_states.iter().collect();
    states.sort_by_key(|(_, v)| **v);
    for (name, v) in states {
        println!("controller state {v} = {name}");
    }
    let s = services_table();
    println!();
    for e in s["services"].as_array().into_iter().flatten() {
        println!(
            "{{prefix}}/{:<14} {:<17} {:<15} {}",
            e["suffix"].as_str().unwrap_or(""),
            e["kind"].as_str().unwrap_or(""),
            e["payload"].as_str().unwrap_or(""),
            e["qos"]
        );
    }
    Ok(Ok(()))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let command = cli.command.unwrap_or(Command::Demo(DemoArgs {
        config: None,
        duration: 10.0,
        mode: ehactl::config::realtime::Mode::Timer,
        out: PathBuf::from("out/demo"),
        faults: Vec::new(),
    }));
    let outcome = match &command {
        Command::Sim(SimCommand::Observers(a)) => run_observers(a),
        Command::Sim(SimCommand::ObserverSweep(a)) => run_sweep(a),
        Command::Sim(SimCommand::ClosedLoop(a)) => run_closed_loop(a),
        Command::Sim(SimCommand::Manipulator(a)) => run_manipulator(a),
        Command::Controller(a) => run_controller(a),
        Command::Plant(a) => run_plant(a),
        Command::Demo(a) => run_demo(a),
        Command::Bridge(a) => run_bridge(a),
        Command::FakeDriver(a) => run_fake_driver(a),
        Command::UdpDemo(a) => run_udp_demo(a),
        Command::Bench(BenchCommand::Latency(a)) => run_bench_latency(a),
        Command::CheckConfig { file } => Ok(check_config(file)),
        Command::Soak(a) => run_soak(a),
        Command::Rearm(a) => run_operator(a, Some(ehactl::ipc::wire::ControlRequest::Rearm)),
        Command::Stop(a) => run_operator(a, Some(ehactl::ipc::wire::ControlRequest::Stop)),
        Command::Status(a) => run_operator(a, None),
        Command::WireLayout { json } => wire_layout(*json),
        // Its own exit status: 0 fit for strict mode, 3 unfit.
        Command::CheckRt(a) => {
            return check_rt(a).map_or_else(
                |e| {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                },
                ExitCode::from,
            );
        }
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
