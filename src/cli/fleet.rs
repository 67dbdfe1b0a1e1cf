//! `ehactl fleet`: every rig on the lab network (`docs/fleet.md`), and the remote requests
//! `fleet stop RIG`, `fleet rearm RIG`, `fleet param set RIG key=value…`.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

use super::gateway::zenoh_config_error;
use super::{CliError, Context, parse_timeout, stop_flag};
use crate::fleet::shell::{self, RemoteError, Watcher};
use crate::fleet::table::{HEADER, line};
use crate::fleet::tui;
use crate::gateway::keys::{self, Op};
use crate::gateway::payload::RemoteRequest;
use crate::gateway::session;
use crate::process::param_client::who;
use crate::rt;

/// `ehactl fleet`.
#[derive(clap::Args, Debug)]
pub struct FleetArgs {
    /// A remote request instead of the view.
    #[command(subcommand)]
    pub action: Option<FleetAction>,
    /// Zenoh config (JSON5; config/zenoh/fleet.json5 watches, fleet-operator.json5 may
    /// operate); without it Zenoh's defaults.
    #[arg(long, global = true)]
    pub zenoh: Option<PathBuf>,
    /// Print the table once as JSON, after listening for `--wait-s`, and exit.
    #[arg(long)]
    pub json: bool,
    /// With `--json`: one JSON document per line every `--every-s`, until SIGINT or SIGTERM.
    #[arg(long, requires = "json")]
    pub follow: bool,
    /// A rig is stale after this long without a status (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 3.0, value_parser = parse_timeout)]
    pub stale_after_s: f64,
    /// `--json`: how long to listen before printing (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 2.0, value_parser = parse_timeout)]
    pub wait_s: f64,
    /// The view's refresh (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0, value_parser = parse_timeout)]
    pub every_s: f64,
}

/// A remote request.
#[derive(clap::Subcommand, Debug)]
pub enum FleetAction {
    /// SafeHold(operator_stop) on RIG; prints the state it reached.
    Stop(RemoteArgs),
    /// Re-arm RIG.
    Rearm(RemoteArgs),
    /// Parameter changes on RIG.
    #[command(subcommand)]
    Param(ParamAction),
}

/// `fleet param …`.
#[derive(clap::Subcommand, Debug)]
pub enum ParamAction {
    /// Change `[axis.]key=value` pairs on RIG as one atomic change.
    Set(ParamSetArgs),
}

/// Which rig, and how long to wait.
#[derive(clap::Args, Debug)]
pub struct RemoteArgs {
    /// The rig's name.
    pub rig: String,
    /// How long to wait to hear the rig, and then for its answer (0.1 to 3600 s).
    #[arg(long, allow_negative_numbers = true, default_value_t = 5.0, value_parser = parse_timeout)]
    pub timeout_s: f64,
    /// Print the answer as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `fleet param set`.
#[derive(clap::Args, Debug)]
pub struct ParamSetArgs {
    /// Which rig.
    #[command(flatten)]
    pub target: RemoteArgs,
    /// `[axis.]key=value` (a TOML value), all taken together.
    #[arg(required = true)]
    pub assignments: Vec<String>,
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

/// Run `ehactl fleet …`.
pub fn fleet(a: &FleetArgs) -> Result<(), CliError> {
    let zcfg = session::load(a.zenoh.as_deref()).map_err(zenoh_config_error)?;
    let user = session::user(&zcfg);
    match &a.action {
        None => view(a, zcfg),
        Some(FleetAction::Stop(r)) => request(zcfg, user, r, Op::Stop, Vec::new()),
        Some(FleetAction::Rearm(r)) => request(zcfg, user, r, Op::Rearm, Vec::new()),
        Some(FleetAction::Param(ParamAction::Set(p))) => {
            for s in &p.assignments {
                if !s.contains('=') {
                    return Err(CliError::Usage(format!(
                        "`{s}`: expected `[axis.]key=value`"
                    )));
                }
            }
            request(zcfg, user, &p.target, Op::Param, p.assignments.clone())
        }
    }
}

fn view(a: &FleetArgs, zcfg: zenoh::Config) -> Result<(), CliError> {
    let stop = stop_flag()?;
    let z = session::open(zcfg).context("the fleet view")?;
    let mut w = Watcher::new(&z, secs(a.stale_after_s)).context("the fleet view")?;
    w.query(&z, Duration::from_millis(500));
    let every = secs(a.every_s);
    if a.json && !a.follow {
        w.pump(secs(a.wait_s));
        println!("{}", w.fleet().json(rt::now_ns()));
    } else if a.json {
        while !stop.load(Ordering::Relaxed) {
            w.pump(every);
            println!("{}", w.fleet().json(rt::now_ns()));
        }
    } else if std::io::stdout().is_terminal() {
        tui::run(&mut w, every, &stop).context("the fleet view")?;
    } else {
        while !stop.load(Ordering::Relaxed) {
            w.pump(every);
            println!("{HEADER}");
            for r in w.fleet().rows(rt::now_ns()) {
                println!("{}", line(&r));
            }
            println!();
        }
    }
    let _ = zenoh::Wait::wait(z.close());
    Ok(())
}

fn request(
    zcfg: zenoh::Config,
    user: Option<String>,
    r: &RemoteArgs,
    op: Op,
    assignments: Vec<String>,
) -> Result<(), CliError> {
    keys::check_name("RIG", &r.rig).map_err(|e| CliError::Usage(e.to_string()))?;
    // Without credentials the request goes out as `anonymous`, which no gateway's rules allow.
    let user = user.unwrap_or_else(|| "anonymous".to_owned());
    keys::check_name("transport.auth.usrpwd.user", &user)
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let z = session::open(zcfg).context("the fleet's session")?;
    let req = RemoteRequest {
        who: who(),
        assignments,
    };
    let result = shell::remote(&z, &r.rig, &user, op, &req, secs(r.timeout_s));
    let _ = zenoh::Wait::wait(z.close());
    match result {
        Ok(ans) => {
            if r.json {
                println!("{}", serde_json::to_string(&ans).unwrap_or_default());
            } else {
                println!(
                    "{}: {} by {}: {}; state {}, fault {}",
                    ans.rig,
                    ans.op,
                    ans.user,
                    ans.message,
                    ans.state_name.as_deref().unwrap_or("?"),
                    ans.fault_name.as_deref().unwrap_or("?")
                );
            }
            Ok(())
        }
        Err(RemoteError::Refused(ans)) => {
            if r.json {
                println!("{}", serde_json::to_string(&ans).unwrap_or_default());
            }
            Err(CliError::Refused(RemoteError::Refused(ans).to_string()))
        }
        Err(e @ RemoteError::NoAnswer { .. }) => Err(CliError::Refused(e.to_string())),
        Err(e) => Err(CliError::Runtime(Box::new(e))),
    }
}
