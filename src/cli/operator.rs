//! `ehactl rearm`, `stop` and `status`: operator requests to a running controller over its
//! control and status services.

use std::path::PathBuf;
use std::time::Duration;

use super::{CliError, load_closed_loop};
use crate::ipc::IpcConfig;
use crate::ipc::wire::ControlRequest;
use crate::process::operator;

/// How long an operator command waits for the controller by default \[s\].
pub const TIMEOUT_S: f64 = 5.0;

/// The shortest wait an operator command accepts \[s\]; shorter ones are raised to it.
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
    /// How long to wait for the controller, in seconds.
    #[arg(long, default_value_t = TIMEOUT_S)]
    pub timeout_s: f64,
}

impl OperatorArgs {
    /// The controller's `ipc` settings.
    fn ipc(&self) -> Result<IpcConfig, CliError> {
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
    let timeout = Duration::from_secs_f64(a.timeout_s.max(MIN_TIMEOUT_S));
    let s = match request {
        None => operator::read_status(&ipc, timeout)?,
        Some(r) => operator::request(&ipc, r, timeout)?,
    };
    println!("{}: {}", ipc.prefix, operator::describe(&s));
    Ok(())
}
