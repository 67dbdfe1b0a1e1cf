//! `ehactl view`: a run's channels live over the Foxglove WebSocket protocol
//! (`docs/live-view.md`).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::Ordering;

use super::plan::Overrides;
use super::{CliError, Context, load_closed_loop, stop_flag};
use crate::view::live::{self, ViewSettings};
use crate::view::server::{MAX_CLIENTS, MAX_RATE_HZ};

/// `ehactl view`.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// iceoryx2 service prefix of the run to show (default: the config's `ipc.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// iceoryx2 root directory of the run (default: the config's `ipc.root_path`).
    #[arg(long)]
    pub ipc_root: Option<PathBuf>,
    /// Address to listen on (port 0: any free port; the address is printed).
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub listen: SocketAddr,
    /// Messages per second per channel, of message time (the newest of each 1/rate window).
    #[arg(long, allow_negative_numbers = true, default_value_t = 30.0, value_parser = parse_rate)]
    pub rate_hz: f64,
    /// Clients served at once; one more is refused (HTTP 503).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=MAX_CLIENTS as i64))]
    pub max_clients: u16,
    /// Config file (for `ipc`, and the queues `[record]` sizes); without it the embedded
    /// config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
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

/// Run the live view until SIGINT, SIGTERM or SIGHUP; exit 0 then.
pub fn view(a: &ViewArgs) -> Result<(), CliError> {
    let (mut cfg, _) = load_closed_loop(a.config.as_deref())?;
    let mut o = Overrides::new(&mut cfg);
    if let Some(p) = &a.prefix {
        o.set("--prefix", &format!("{p:?}"), |c| c.ipc.prefix = p.clone())?;
    }
    if let Some(root) = &a.ipc_root {
        let abs = std::path::absolute(root).context(format!("resolving {}", root.display()))?;
        let mut text = abs.display().to_string();
        if !text.ends_with('/') {
            text.push('/');
        }
        o.set("--ipc-root", &root.display(), |c| {
            c.ipc.root_path = Some(text)
        })?;
    }
    let settings = ViewSettings {
        ipc: cfg.run_ipc(),
        listen: a.listen,
        rate_hz: a.rate_hz,
        max_clients: usize::from(a.max_clients),
    };
    let stop = stop_flag()?;
    let report = live::serve(&settings, &stop, |addr| {
        println!(
            "listening on ws://{addr} (Foxglove WebSocket, prefix {}, {} Hz per channel)",
            settings.ipc.prefix, settings.rate_hz
        );
    })
    .context(format!("the live view of `{}`", settings.ipc.prefix))?;
    let s = report.stats;
    let stopped = stop.load(Ordering::Relaxed);
    println!(
        "view {}: {} frames published (cycle, telemetry, status, plant, events: {:?}), \
         {} messages sent, {} dropped for slow clients, {} thinned by the rate, \
         {} connections refused, {} clients closed for protocol errors",
        if stopped { "stopped" } else { "ended" },
        report.published.iter().sum::<u64>(),
        report.published,
        s.sent,
        s.dropped,
        s.decimated,
        s.refused,
        s.closed_for_errors
    );
    Ok(())
}
