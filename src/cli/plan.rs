//! What the commands do with a loaded config before their loops start: the command line's
//! overrides, applied one at a time and each followed by the config's own rules
//! ([`Overrides`]), and the processes built from the result ([`controller`], [`plant`],
//! [`bridge`], [`fake_driver`]). The commands call exactly these, so a config that
//! `check-config` accepts is one they prepare (`tests/config_corpus.rs` holds them to it).

use std::fmt::Display;
use std::path::Path;

use super::{CliError, Context, samples_of};
use crate::bridge::fake_driver::FakeDriver;
use crate::bridge::node::Bridge;
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::{self, Validate};
use crate::process::controller::{CONTROLLER_COLS, Controller};
use crate::process::plant::Plant;
use crate::telemetry::records::{MAX_TRACE_BYTES, trace_bytes};

/// The most trace rows a process keeps unless `--trace-rows` says otherwise.
pub const MAX_TRACE_ROWS: u64 = crate::orchestrate::children::TRACE_ROWS_CAP;

/// A loaded (valid) config that the command line's flags change one at a time.
pub struct Overrides<'a, T> {
    cfg: &'a mut T,
}

impl<'a, T: Validate> Overrides<'a, T> {
    /// Overrides of `cfg`, which was loaded and validated.
    pub fn new(cfg: &'a mut T) -> Self {
        Self { cfg }
    }

    /// Apply the override `flag value` by `set`, then the config's rules: a rule it breaks
    /// is a usage error (exit 64) that names the flag, its value and every broken key.
    pub fn set(
        &mut self,
        flag: &str,
        value: &dyn Display,
        set: impl FnOnce(&mut T),
    ) -> Result<(), CliError> {
        set(self.cfg);
        let broken = config::violations(&*self.cfg);
        if broken.is_empty() {
            return Ok(());
        }
        let list: Vec<String> = broken
            .iter()
            .map(|(key, message)| format!("`{key}` {message}"))
            .collect();
        Err(CliError::Usage(format!(
            "{flag} {value}: the config with it breaks its rules: {}",
            list.join("; ")
        )))
    }
}

/// The most trace rows `--trace-rows` may ask for: 5e6 rows of the controller's 13 columns are
/// 520 MB, under [`MAX_TRACE_BYTES`] (checked at compile time).
pub const TRACE_ROWS_LIMIT: u64 = 5_000_000;

const _: () = assert!(trace_bytes(TRACE_ROWS_LIMIT, CONTROLLER_COLS.len()) <= MAX_TRACE_BYTES);
const _: () = assert!(MAX_TRACE_ROWS <= TRACE_ROWS_LIMIT);

/// `--trace-rows`, else the whole run of `cfg` up to [`MAX_TRACE_ROWS`]; at most
/// [`TRACE_ROWS_LIMIT`] either way, so the conversion is exact.
pub fn trace_rows(cfg: &ClosedLoopConfig, given: Option<u64>) -> usize {
    let rows = given
        .unwrap_or(samples_of(cfg).min(MAX_TRACE_ROWS))
        .min(TRACE_ROWS_LIMIT);
    usize::try_from(rows).unwrap_or(0)
}

/// The iceoryx2 settings every port constructor checks (`IpcConfig::validate`).
fn services(cfg: &ClosedLoopConfig) -> Result<(), CliError> {
    cfg.ipc.validate().context("the iceoryx2 settings")
}

/// What `ehactl controller` builds before its loop: [`Controller::new`] in the config's
/// `realtime.mode`, `base` resolving the reference's files.
pub fn controller(
    cfg: &ClosedLoopConfig,
    base: &Path,
    given_rows: Option<u64>,
) -> Result<Controller, CliError> {
    services(cfg)?;
    Ok(Controller::new(
        cfg,
        base,
        cfg.realtime.mode,
        trace_rows(cfg, given_rows),
    )?)
}

/// What `ehactl plant` builds before its loop: [`Plant::new`] for the run's samples.
pub fn plant(cfg: &ClosedLoopConfig, given_rows: Option<u64>) -> Result<Plant, CliError> {
    services(cfg)?;
    Ok(Plant::new(cfg, cfg.realtime.mode, samples_of(cfg))?
        .with_trace_rows(trace_rows(cfg, given_rows)))
}

/// What `ehactl bridge` builds before its loop: [`Bridge::new`].
pub fn bridge(cfg: &ClosedLoopConfig) -> Result<Bridge, CliError> {
    services(cfg)?;
    Ok(Bridge::new(cfg, cfg.realtime.mode)?)
}

/// What `ehactl fake-driver` builds before its loop: [`FakeDriver::new`] for the run's
/// samples.
pub fn fake_driver(cfg: &ClosedLoopConfig) -> Result<FakeDriver, CliError> {
    Ok(FakeDriver::new(cfg, cfg.realtime.mode, samples_of(cfg))?)
}
