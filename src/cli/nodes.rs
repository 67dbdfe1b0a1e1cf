//! `ehactl controller` and `ehactl plant`: one real-time process each (normally children of
//! `demo`, `soak` or `bench`).

use std::path::PathBuf;

pub use super::plan::MAX_TRACE_ROWS;
pub use super::plan::TRACE_ROWS_LIMIT;
use super::plan::{self, Overrides};
use super::{CliError, Context, load_closed_loop, parse_duration, parse_fault, stop_flag};
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::faults::FaultSpec;
use crate::process::controller::CONTROLLER_COLS;
use crate::process::controller::params::{self, ParamShared, ParamStart};
use crate::telemetry::records::{MAX_TRACE_BYTES, trace_bytes};

fn trace_rows_help() -> String {
    format!(
        "Rows of the trace to keep, 0..={TRACE_ROWS_LIMIT} (default: the whole run, at most {MAX_TRACE_ROWS}; 0 = none)"
    )
}

/// A `--trace-rows`: an integer in `0..=`[`TRACE_ROWS_LIMIT`], the message saying the memory
/// the limit stands for.
pub fn parse_trace_rows(s: &str) -> Result<u64, String> {
    let limit = format!(
        "must be an integer in 0..={TRACE_ROWS_LIMIT} (the trace buffer is {} bytes a row, at most {} bytes)",
        CONTROLLER_COLS.len() * 8,
        MAX_TRACE_BYTES
    );
    match s.trim().parse::<u64>() {
        Ok(r) if r <= TRACE_ROWS_LIMIT => Ok(r),
        Ok(r) => Err(format!(
            "{limit}; {r} rows would need {} bytes",
            trace_bytes(r, CONTROLLER_COLS.len())
        )),
        Err(_) => Err(format!("{limit} (got `{s}`)")),
    }
}

/// What the controller and the plant share.
#[derive(clap::Args, Debug)]
pub struct ProcessArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Who keeps time (default: the config's `realtime.mode`).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// iceoryx2 service prefix (default: the config's `ipc.prefix`).
    #[arg(long)]
    pub prefix: Option<String>,
    /// Simulated time, e.g. `10`, `10s`, `2min`, `1h` (default: the config's `run.duration_s`).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration)]
    pub duration: Option<f64>,
    /// Inject a fault, `kind@at[:frames[:magnitude]]` (e.g. `nan@2s:10`, `stop@3s`,
    /// `overrun@2s:20:1500`); repeatable; added to the config's `[[faults]]`.
    #[arg(long = "fault", value_parser = parse_fault)]
    pub faults: Vec<FaultSpec>,
    /// Rows of the trace to keep.
    #[arg(long, allow_negative_numbers = true, help = trace_rows_help(), value_parser = parse_trace_rows)]
    pub trace_rows: Option<u64>,
}

impl ProcessArgs {
    /// The config, with the command line's overrides applied (each checked by the config's
    /// rules: one that breaks a rule is a usage error naming its flag), and its base folder.
    pub fn load(&self) -> Result<(ClosedLoopConfig, PathBuf), CliError> {
        let (mut cfg, base) = load_closed_loop(self.config.as_deref())?;
        let mut o = Overrides::new(&mut cfg);
        if let Some(m) = self.mode {
            o.set("--mode", &format!("{m:?}").to_lowercase(), |c| {
                c.realtime.mode = m;
            })?;
        }
        if let Some(p) = &self.prefix {
            o.set("--prefix", &format!("{p:?}"), |c| c.ipc.prefix = p.clone())?;
        }
        if let Some(d) = self.duration {
            // As `sim closed-loop --duration`: the transient shrinks with a shorter run.
            o.set("--duration", &format!("{d}s"), |c| {
                c.run.duration_s = d;
                c.run.transient_s = c.run.transient_s.min(0.5 * d);
            })?;
        }
        for f in &self.faults {
            o.set("--fault", &format!("{f:?}"), |c| c.faults.push(*f))?;
        }
        Ok((cfg, base))
    }
}

/// `ehactl controller`.
#[derive(clap::Args, Debug)]
pub struct ControllerArgs {
    /// What the controller and the plant share.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Output directory.
    #[arg(long, default_value = "out/controller")]
    pub out: PathBuf,
    /// Record the run: start `ehactl record` beside the controller, into `{out}/record` (or
    /// `--record-dir`), before the loop starts; it ends with the run.
    #[arg(long)]
    pub record: bool,
    /// The recording's folder (implies `--record`).
    #[arg(long, value_name = "DIR")]
    pub record_dir: Option<PathBuf>,
}

impl ProcessArgs {
    /// These flags again, for a child of the same run (the recorder).
    pub fn to_args(&self) -> Vec<std::ffi::OsString> {
        let mut v: Vec<std::ffi::OsString> = Vec::new();
        if let Some(c) = &self.config {
            v.extend(["--config".into(), c.clone().into_os_string()]);
        }
        if let Some(m) = self.mode {
            v.extend(["--mode".into(), format!("{m:?}").to_lowercase().into()]);
        }
        if let Some(p) = &self.prefix {
            v.extend(["--prefix".into(), p.into()]);
        }
        if let Some(d) = self.duration {
            v.extend(["--duration".into(), format!("{d}").into()]);
        }
        for f in &self.faults {
            v.extend(["--fault".into(), f.to_text().into()]);
        }
        v
    }
}

/// `ehactl plant`.
#[derive(clap::Args, Debug)]
pub struct PlantArgs {
    /// What the controller and the plant share.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// Output directory.
    #[arg(long, default_value = "out/plant")]
    pub out: PathBuf,
}

/// Run the controller until the run ends or a signal stops it.
pub fn controller(a: &ControllerArgs) -> Result<(), CliError> {
    let (cfg, base) = a.process.load()?;
    let stop = stop_flag()?;
    let record_dir = match (&a.record_dir, a.record) {
        (Some(d), _) => Some(d.clone()),
        (None, true) => Some(a.out.join("record")),
        (None, false) => None,
    };
    let mut recorder = match record_dir {
        Some(dir) => {
            let exe = super::current_exe()?;
            Some(
                crate::orchestrate::children::start_recorder(&exe, &a.process.to_args(), &dir)
                    .context("starting the recorder")?,
            )
        }
        None => None,
    };
    let mut c = plan::controller(&cfg, &base, a.process.trace_rows)?;
    // The parameter thread starts before the loop's thread is pinned, so it is not pinned.
    let file = a
        .process
        .config
        .clone()
        .unwrap_or_else(|| std::path::PathBuf::from("config/rig.toml (embedded)"));
    let params = match ParamStart::for_config(&cfg, &file, &base) {
        Ok(start) => {
            let shared = std::sync::Arc::new(ParamShared::default());
            c.with_params(std::sync::Arc::clone(&shared));
            Some(params::spawn(cfg.run_ipc(), start, shared))
        }
        Err(e) => {
            eprintln!("warning: no live parameters: {e}");
            None
        }
    };
    for w in c.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let ran = c.run(&cfg.run_ipc(), &stop, u64::MAX);
    if let Some(p) = params {
        p.stop();
    }
    let summary = ran?;
    c.write_outputs(&summary, &a.out)?;
    if let Some(k) = recorder.as_mut() {
        k.wait_or_stop(crate::orchestrate::children::RECORDER_PATIENCE);
        eprintln!(
            "controller: recording in {} (recorder {})",
            k.summary
                .parent()
                .map_or(String::new(), |p| p.display().to_string()),
            summary.recording.recorder
        );
    }
    eprintln!(
        "controller: {} cycles, {} stale, {} rejected, {} lost; compute p99 {:.1} µs",
        summary.counters.cycles,
        summary.counters.stale_cycles,
        summary.counters.rejected_frames,
        summary.counters.lost_frames,
        summary.compute.p99_ns as f64 / 1e3
    );
    if summary.exit_code() != 0 {
        return Err(CliError::InputTimeout(format!(
            "controller: ended {:?} (outputs written to {})",
            summary.ended,
            a.out.display()
        )));
    }
    Ok(())
}

/// Run the simulated plant for the run's samples or until a signal stops it.
pub fn plant(a: &PlantArgs) -> Result<(), CliError> {
    let (cfg, _) = a.process.load()?;
    let stop = stop_flag()?;
    let mut p = plan::plant(&cfg, a.process.trace_rows)?;
    for w in p.setup_rt()? {
        eprintln!("warning: {w}");
    }
    let summary = p.run(&cfg.run_ipc(), &stop)?;
    p.write_outputs(&summary, &a.out)?;
    eprintln!(
        "plant: {} samples, {} late commands",
        summary.samples, summary.late_commands
    );
    if summary.ended == crate::process::plant::PlantEnd::NoCommand {
        return Err(CliError::InputTimeout(format!(
            "plant: lockstep: no command for sample {} within {} s (is the controller running with the same prefix?); ended no_command, outputs written to {}",
            summary.unanswered_seq.unwrap_or(0),
            cfg.realtime.lockstep_timeout_s,
            a.out.display()
        )));
    }
    Ok(())
}
