//! `ehactl bridge`, `fake-driver` and `udp-demo`: the UDP bridge to a rig's driver, the
//! driver end around the simulated rig, and the whole chain as three processes.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use super::plan::{self, Overrides};
use super::{
    BRIDGE, CliError, config_for_children, current_exe, load_closed_loop, parse_duration,
    stop_flag, us,
};
use crate::bridge::fake_driver::DriverEnd;
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::config::{ConfigError, ConfigErrors, LoadError};
use crate::orchestrate::udp_chain::{self, BRIDGE_READY, ChainOptions, DRIVER_READY};
use crate::orchestrate::unique_prefix;

/// `udp-demo`'s default rig time.
pub const UDP_DEMO_DURATION: &str = super::orchestrate::DEMO_DURATION;

/// `ehactl bridge`.
#[derive(clap::Args, Debug)]
pub struct BridgeArgs {
    /// Config file with a `[bridge]` section (e.g. config/bridge.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Output directory.
    #[arg(long, default_value = "out/bridge")]
    pub out: PathBuf,
    /// Who keeps time (default: the config's `realtime.mode`).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// iceoryx2 service prefix (default: the config's `ipc.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Override `bridge.bind`.
    #[arg(long)]
    pub bridge_addr: Option<SocketAddr>,
    /// Override `bridge.driver`.
    #[arg(long)]
    pub driver_addr: Option<SocketAddr>,
}

/// `ehactl fake-driver`.
#[derive(clap::Args, Debug)]
pub struct FakeDriverArgs {
    /// Config file with a `[bridge]` section (e.g. config/bridge.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Output directory.
    #[arg(long, default_value = "out/fake-driver")]
    pub out: PathBuf,
    /// Who keeps time (default: the config's `realtime.mode`).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Simulated time, e.g. `10s` (default: the config's `run.duration_s`).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration)]
    pub duration: Option<f64>,
    /// Override `bridge.bind` (where the sensor datagrams go).
    #[arg(long)]
    pub bridge_addr: Option<SocketAddr>,
    /// Override `bridge.driver` (this process's own address).
    #[arg(long)]
    pub driver_addr: Option<SocketAddr>,
}

/// `ehactl udp-demo`.
#[derive(clap::Args, Debug)]
pub struct UdpDemoArgs {
    /// Config file with a `[bridge]` section; without it the embedded config/bridge.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Simulated time, e.g. `10s`.
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration, default_value = UDP_DEMO_DURATION)]
    pub duration: f64,
    /// Who keeps time.
    #[arg(long, value_enum, default_value_t = Mode::Timer)]
    pub mode: Mode,
    /// The run folder.
    #[arg(long, default_value = "out/udp-demo")]
    pub out: PathBuf,
    /// Run the fake driver in this network namespace (`ip netns exec`; root).
    #[arg(long)]
    pub driver_netns: Option<String>,
    /// Run the controller and the bridge in this network namespace (`ip netns exec`; root).
    #[arg(long)]
    pub bridge_netns: Option<String>,
    /// Do not record the run (no `ehactl record` beside it, no `record/` folder).
    #[arg(long)]
    pub no_record: bool,
}

/// A closed-loop config that must have a `[bridge]` section (a bad config otherwise), with
/// the address overrides applied.
fn bridge_config(
    path: &Path,
    bind: Option<SocketAddr>,
    driver: Option<SocketAddr>,
) -> Result<ClosedLoopConfig, CliError> {
    let (mut cfg, base) = load_closed_loop(Some(path))?;
    // The MAC key file is relative to the config file's folder, as its check was.
    if let Some(f) = cfg.bridge.as_mut().and_then(|b| b.mac_key_file.as_mut()) {
        *f = base.join(&*f);
    }
    if cfg.bridge.is_none() {
        return Err(LoadError::Invalid(ConfigErrors(vec![ConfigError {
            file: path.to_path_buf(),
            line: 1,
            column: 1,
            key: "bridge".into(),
            message: "this command needs a [bridge] section (see config/bridge.toml)".into(),
        }]))
        .into());
    }
    let mut o = Overrides::new(&mut cfg);
    if let Some(a) = bind {
        o.set("--bridge-addr", &a, |c| {
            if let Some(b) = c.bridge.as_mut() {
                b.bind = a;
            }
        })?;
    }
    if let Some(a) = driver {
        o.set("--driver-addr", &a, |c| {
            if let Some(b) = c.bridge.as_mut() {
                b.driver = a;
            }
        })?;
    }
    Ok(cfg)
}

/// `--mode` applied to a loaded config (checked by its rules).
fn set_mode(o: &mut Overrides<'_, ClosedLoopConfig>, mode: Option<Mode>) -> Result<(), CliError> {
    match mode {
        Some(m) => o.set("--mode", &format!("{m:?}").to_lowercase(), |c| {
            c.realtime.mode = m;
        }),
        None => Ok(()),
    }
}

/// `--duration` applied to a loaded config (checked by its rules; the transient shrinks with
/// a shorter run, as for `sim closed-loop`).
fn set_duration(
    o: &mut Overrides<'_, ClosedLoopConfig>,
    duration_s: Option<f64>,
) -> Result<(), CliError> {
    match duration_s {
        Some(d) => o.set("--duration", &format!("{d}s"), |c| {
            c.run.duration_s = d;
            c.run.transient_s = c.run.transient_s.min(0.5 * d);
        }),
        None => Ok(()),
    }
}

/// Run the bridge until the run ends or a signal stops it.
pub fn bridge(a: &BridgeArgs) -> Result<(), CliError> {
    let mut cfg = bridge_config(&a.config, a.bridge_addr, a.driver_addr)?;
    let mut o = Overrides::new(&mut cfg);
    set_mode(&mut o, a.mode)?;
    if let Some(p) = &a.prefix {
        o.set("--prefix", &format!("{p:?}"), |c| c.ipc.prefix = p.clone())?;
    }
    let stop = stop_flag()?;
    let mut bridge = plan::bridge(&cfg)?;
    for w in bridge.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let driver = cfg.bridge.as_ref().map(|b| b.driver);
    let summary = bridge.run(&cfg.run_ipc(), &stop, |addr| {
        eprintln!(
            "{BRIDGE_READY} {addr}, driver {}, iceoryx2 prefix {}",
            driver.map_or("-".into(), |d| d.to_string()),
            cfg.ipc.prefix
        );
    })?;
    bridge.write_outputs(&summary, &a.out)?;
    eprintln!(
        "bridge: {} forwarded, {} commands sent ({} held), {} dropped, watchdog trips {}",
        summary.forwarded,
        summary.commands_sent,
        summary.held_commands,
        summary.malformed.total(),
        summary.watchdog_trips
    );
    if summary.ended.is_lockstep_timeout() {
        let why = match summary.waited_for_seq {
            Some(k) => format!(
                "no command from the controller for sample {k} within realtime.lockstep_timeout_s = {} s",
                cfg.realtime.lockstep_timeout_s
            ),
            None => format!(
                "no sensor datagram from the driver within realtime.lockstep_timeout_s = {} s",
                cfg.realtime.lockstep_timeout_s
            ),
        };
        return Err(CliError::InputTimeout(format!(
            "bridge: lockstep: {why} (ended {:?}; outputs written to {})",
            summary.ended,
            a.out.display()
        )));
    }
    Ok(())
}

/// Run the fake driver for the run's samples or until a signal stops it.
pub fn fake_driver(a: &FakeDriverArgs) -> Result<(), CliError> {
    let mut cfg = bridge_config(&a.config, a.bridge_addr, a.driver_addr)?;
    let mut o = Overrides::new(&mut cfg);
    set_mode(&mut o, a.mode)?;
    set_duration(&mut o, a.duration)?;
    let stop = stop_flag()?;
    let mut driver = plan::fake_driver(&cfg)?;
    for w in driver.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let bridge = cfg.bridge.as_ref().map(|b| b.bind);
    let summary = driver.run(&stop, |addr| {
        eprintln!(
            "{DRIVER_READY} {addr} to the bridge at {}",
            bridge.map_or("-".into(), |b| b.to_string())
        );
    })?;
    driver.write_outputs(&summary, &a.out)?;
    eprintln!(
        "fake-driver: {} samples, {} late commands, round trip p50 {:.1} µs p99 {:.1} µs",
        summary.samples,
        summary.late_commands,
        summary.round_trip.p50_ns as f64 / 1e3,
        summary.round_trip.p99_ns as f64 / 1e3
    );
    if summary.ended == DriverEnd::NoCommand {
        return Err(CliError::InputTimeout(format!(
            "fake-driver: lockstep: no command datagram for sample {} from the bridge at {} within realtime.lockstep_timeout_s = {} s (ended no_command; outputs written to {})",
            summary.waited_for_seq.unwrap_or_default(),
            summary.bridge,
            cfg.realtime.lockstep_timeout_s,
            a.out.display()
        )));
    }
    Ok(())
}

/// Run the whole chain and print its figures.
pub fn udp_demo(a: &UdpDemoArgs) -> Result<(), CliError> {
    let config = config_for_children(a.config.as_deref(), &a.out, BRIDGE)?;
    let config = std::path::absolute(&config).unwrap_or(config);
    let mut cfg = bridge_config(&config, None, None)?;
    // The children get these as flags; refuse here what they would refuse.
    let mut o = Overrides::new(&mut cfg);
    set_mode(&mut o, Some(a.mode))?;
    set_duration(&mut o, Some(a.duration))?;
    cfg.ipc.prefix = unique_prefix(&cfg.ipc.prefix, "udp");
    crate::config::check_derived(
        &config,
        &cfg,
        &format!(" (with the run's unique suffix, `{}`)", cfg.ipc.prefix),
    )?;
    let opts = ChainOptions {
        config,
        mode: a.mode,
        duration_s: a.duration,
        sample_period_s: cfg.run.sample_period_s,
        out: a.out.clone(),
        prefix: cfg.ipc.prefix.clone(),
        driver_netns: a.driver_netns.clone(),
        bridge_netns: a.bridge_netns.clone(),
        record: !a.no_record,
    };
    let exe = current_exe()?;
    println!(
        "udp-demo: controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver, {:?} mode, {} s of rig time …",
        a.mode, a.duration
    );
    let s = udp_chain::run(&exe, &opts, cfg.run.transient_s.min(0.5 * a.duration))?;
    super::orchestrate::print_verdict(&s.verdict, s.interrupted.as_deref());
    let t = &s.tracking;
    println!(
        "ran {:.1} s of rig time in {:.2} s wall; tracking RMS error {:.3} mm, peak {:.3} mm ({} samples)",
        s.duration_s,
        s.wall_s,
        t.rms_error_m * 1e3,
        t.peak_error_m * 1e3,
        t.samples
    );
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
    super::orchestrate::judged("udp-demo", &s.verdict, s.interrupted.as_deref(), &a.out)
}
