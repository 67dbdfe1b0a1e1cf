//! `ehactl gateway`: one rig on the lab network over Zenoh (`docs/fleet.md`), until SIGINT
//! or SIGTERM.

use std::path::{Path, PathBuf};

use super::plan::Overrides;
use super::{CliError, Context, load_closed_loop, parse_timeout, stop_flag};
use crate::config::{ConfigError, ConfigErrors, LoadError};
use crate::gateway::keys;
use crate::gateway::session::{self, ZenohConfigError};
use crate::gateway::shell::{self, GatewaySettings};

/// The highest status or telemetry rate \[Hz\].
pub const MAX_RATE_HZ: f64 = 1000.0;

/// `ehactl gateway`.
#[derive(clap::Args, Debug)]
pub struct GatewayArgs {
    /// iceoryx2 service prefix of the controller (default: the config's `ipc.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// The rig's name on the network: the `<rig>` of `lab/ehactl/<rig>/…` (letters, digits,
    /// `-`, `_`, `.`).
    #[arg(long)]
    pub rig: String,
    /// Zenoh config (JSON5; examples in config/zenoh/); without it Zenoh's defaults (peer,
    /// multicast scouting, no authentication).
    #[arg(long)]
    pub zenoh: Option<PathBuf>,
    /// Config file (for `ipc`); without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Status puts at least this often, and on every change \[Hz\].
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0, value_parser = parse_rate)]
    pub status_hz: f64,
    /// Telemetry decimated to this rate, of sample time \[Hz\].
    #[arg(long, allow_negative_numbers = true, default_value_t = 10.0, value_parser = parse_rate)]
    pub telemetry_hz: f64,
    /// No status frame from the controller for this long and the gateway says it is silent
    /// (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3.0, value_parser = parse_timeout)]
    pub silent_after_s: f64,
    /// Forward remote requests (stop, re-arm, parameter changes) to the controller. Refused
    /// (exit 78) unless the Zenoh config authenticates peers and enables access control.
    #[arg(long)]
    pub remote_ops: bool,
    /// How long a forwarded request waits for the controller (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 5.0, value_parser = parse_timeout)]
    pub timeout_s: f64,
    /// Where the rig's recordings are (`*.mcap`, and one level of sub-folders), for the
    /// `recordings` query.
    #[arg(long)]
    pub record_dir: Option<PathBuf>,
}

/// A rate in (0, [`MAX_RATE_HZ`]] Hz.
fn parse_rate(s: &str) -> Result<f64, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("expected a number of Hz, got `{s}`"))?;
    if x > 0.0 && x <= MAX_RATE_HZ {
        Ok(x)
    } else {
        Err(format!("must be in (0, {MAX_RATE_HZ}] Hz, got {s}"))
    }
}

/// The 1-based line of the first line of `file` that names `key`'s last part (1 if none).
fn line_of(file: &Path, key: &str) -> usize {
    let last = key.rsplit('.').next().unwrap_or(key);
    std::fs::read_to_string(file)
        .ok()
        .and_then(|t| {
            t.lines()
                .position(|l| l.contains(last) && !l.trim_start().starts_with("//"))
        })
        .map_or(1, |i| i + 1)
}

/// A Zenoh config's error as a config error (exit 78, file, line and key).
pub(super) fn zenoh_config_error(e: ZenohConfigError) -> CliError {
    let (file, key, message) = match e {
        ZenohConfigError::Invalid { file, message } => (file, String::new(), message),
        ZenohConfigError::Insecure { file, key, message } => (file, key.to_owned(), message),
    };
    let line = if key.is_empty() {
        1
    } else {
        line_of(&file, &key)
    };
    CliError::BadConfig(LoadError::Invalid(ConfigErrors(vec![ConfigError {
        file,
        line,
        column: 1,
        key,
        message: message.replace('\n', " "),
    }])))
}

/// Run the gateway until SIGINT or SIGTERM; exit 0 then, its counters printed as JSON.
pub fn gateway(a: &GatewayArgs) -> Result<(), CliError> {
    keys::check_name("--rig", &a.rig).map_err(|e| CliError::Usage(e.to_string()))?;
    let (mut cfg, _) = load_closed_loop(a.config.as_deref())?;
    let mut o = Overrides::new(&mut cfg);
    if let Some(p) = &a.prefix {
        o.set("--prefix", &format!("{p:?}"), |c| c.ipc.prefix = p.clone())?;
    }
    let zcfg = session::load(a.zenoh.as_deref()).map_err(zenoh_config_error)?;
    if a.remote_ops {
        session::check_secure(&zcfg, a.zenoh.as_deref()).map_err(zenoh_config_error)?;
    }
    let request_timeout = std::time::Duration::try_from_secs_f64(a.timeout_s)
        .map_err(|e| CliError::Usage(format!("--timeout-s {}: {e}", a.timeout_s)))?;
    let settings = GatewaySettings {
        ipc: cfg.run_ipc(),
        rig: a.rig.clone(),
        status_hz: a.status_hz,
        telemetry_hz: a.telemetry_hz,
        silent_after_s: a.silent_after_s,
        remote_ops: a.remote_ops,
        request_timeout,
        record_dir: a.record_dir.clone(),
    };
    let stop = stop_flag()?;
    let z = shell::open(zcfg).context(format!("the gateway of rig `{}`", a.rig))?;
    let zid = z.zid();
    let report = shell::run(&settings, &z, &stop, || {
        println!(
            "gateway: rig `{}` (prefix {}) on {}/{}/… as Zenoh peer {zid}, status at {} Hz and \
             on change, telemetry at {} Hz, remote operation {}",
            settings.rig,
            settings.ipc.prefix,
            keys::ROOT,
            settings.rig,
            settings.status_hz,
            settings.telemetry_hz,
            if settings.remote_ops { "on" } else { "off" }
        );
    })
    .context(format!("the gateway of rig `{}`", a.rig))?;
    // Closing tells the peers at once; a failure here changes nothing for the controller.
    let _ = zenoh::Wait::wait(z.close());
    println!("{}", serde_json::json!({ "gateway": report }));
    Ok(())
}
