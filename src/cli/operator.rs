//! `ehactl rearm`, `stop` and `status`: operator requests to a running controller over its
//! control and status services.

use std::path::PathBuf;
use std::time::Duration;

use super::{CliError, load_closed_loop, parse_timeout};
use crate::ipc::IpcConfig;
use crate::ipc::wire::ControlRequest;
use crate::process::operator;

/// How long an operator command waits for the controller by default \[s\].
pub const TIMEOUT_S: f64 = 5.0;

/// The shortest wait an operator command accepts \[s\] (the longest is an hour,
/// [`MAX_TIMEOUT_S`](crate::config::params::bounds::MAX_TIMEOUT_S)); a `--timeout-s` outside
/// is refused (usage), never raised or cut.
pub const MIN_TIMEOUT_S: f64 = 0.1;

/// Which controller, and how long to wait for it.
#[derive(clap::Args, Debug)]
pub struct OperatorArgs {
    /// iceoryx2 service prefix of the controller (default: the config's `ipc.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Config file (for `ipc`); without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How long to wait for the controller, in seconds (0.1 to 3600).
    #[arg(long, allow_negative_numbers = true, default_value_t = TIMEOUT_S, value_parser = parse_timeout)]
    pub timeout_s: f64,
}

impl OperatorArgs {
    /// The controller's `ipc` settings.
    pub(super) fn ipc(&self) -> Result<IpcConfig, CliError> {
        let (cfg, _) = load_closed_loop(self.config.as_deref())?;
        let mut ipc = cfg.ipc;
        if let Some(p) = &self.prefix {
            ipc.prefix = p.clone();
        }
        Ok(ipc)
    }
}

/// Send `request` (or, without one, only read the status) and print the controller's state.
pub fn run(a: &OperatorArgs, request: Option<ControlRequest>) -> Result<(), CliError> {
    let ipc = a.ipc()?;
    // In [0.1 s, 1 h] by `parse_timeout`: the conversion cannot fail; were it to, it is refused.
    let timeout = Duration::try_from_secs_f64(a.timeout_s)
        .map_err(|e| CliError::Usage(format!("--timeout-s {}: {e}", a.timeout_s)))?;
    let s = match request {
        None => operator::read_status(&ipc, timeout)?,
        Some(r) => operator::request(&ipc, r, timeout)?,
    };
    println!("{}: {}", ipc.prefix, operator::describe(&s));
    Ok(())
}
