//! `ehactl check-config`, `check-rt` and `wire-layout`: checks and contracts, no processes.

use std::path::PathBuf;

use super::{CliError, Context, MANIPULATOR, OBSERVERS, over_budget};
use crate::config;
use crate::ipc::service_table::service_table;
use crate::ipc::wire::layout_table;
use crate::rt::RtConfig;

/// `ehactl check-config`.
#[derive(clap::Args, Debug)]
pub struct CheckConfigArgs {
    /// The file: an observer-study, closed-loop or manipulator config (told by its sections).
    pub file: PathBuf,
}

/// `ehactl check-rt`.
#[derive(clap::Args, Debug)]
pub struct CheckRtArgs {
    /// The CPU the controller would be pinned to (default: `rt.cpu`'s default).
    #[arg(long, allow_negative_numbers = true, value_parser = super::parse_cpu, default_value_t = RtConfig::default().cpu.unwrap_or_default())]
    pub cpu: usize,
    /// The SCHED_FIFO priority it would run at (default: `rt.fifo_priority`'s default).
    #[arg(long, allow_negative_numbers = true, value_parser = super::parse_priority, default_value_t = RtConfig::default().fifo_priority.unwrap_or_default())]
    pub priority: u8,
    /// Machine-readable JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `ehactl wire-layout`.
#[derive(clap::Args, Debug)]
pub struct WireLayoutArgs {
    /// Machine-readable JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Parse and validate the file as the kind its sections tell ([`config::kind_of`]), exactly as
/// the commands that run it do ([`config::check_file`], reference tables included), and print
/// the effective config.
pub fn check_config(a: &CheckConfigArgs) -> Result<(), CliError> {
    let kind = config::check_file(&a.file)?;
    // The offline studies' memory plan is part of their run: a study over it is refused here
    // as `sim` would refuse it. A closed-loop config also serves the real-time processes,
    // whose trace is bounded, so there the plan is a note about `sim closed-loop` alone.
    let file = Some(a.file.as_path());
    match &kind {
        config::Kind::ObserverStudy(c) => crate::sim::observers::memory_bytes(c)
            .check()
            .map(drop)
            .map_err(|e| over_budget(&e, None, file, OBSERVERS))?,
        config::Kind::Manipulator(c) => crate::sim::manipulator::memory_bytes(c)
            .check()
            .map(drop)
            .map_err(|e| over_budget(&e, None, file, MANIPULATOR))?,
        config::Kind::ClosedLoop(c) => {
            if let Err(e) = crate::sim::closed_loop::memory_bytes(c).check() {
                eprintln!(
                    "note: valid for the real-time processes, but `ehactl sim closed-loop` refuses it: {e}"
                );
            }
        }
    }
    match kind.to_toml() {
        Ok(s) => print!("{s}"),
        Err(e) => eprintln!("(cannot print the effective config: {e})"),
    }
    Ok(())
}

/// Print the preflight report; unfit ([`CliError::Unfit`]) when a check is bad.
pub fn check_rt(a: &CheckRtArgs) -> Result<(), CliError> {
    let report = crate::rt::check::run(a.cpu, a.priority)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    if report.fit_for_strict {
        Ok(())
    } else {
        Err(CliError::Unfit {
            bad: report.counts.bad,
        })
    }
}

/// Print the wire layout and the services, as a table or as JSON.
pub fn wire_layout(a: &WireLayoutArgs) -> Result<(), CliError> {
    let wire = layout_table();
    // Through a JSON value, so that keys print in the same (sorted) order as ever.
    let services = serde_json::to_value(service_table()).context("the services table")?;
    if a.json {
        let v = serde_json::json!({"wire": wire, "services": services});
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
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
    println!();
    for e in services["services"].as_array().into_iter().flatten() {
        println!(
            "{{prefix}}/{:<14} {:<17} {:<15} {}",
            e["suffix"].as_str().unwrap_or(""),
            e["kind"].as_str().unwrap_or(""),
            e["payload"].as_str().unwrap_or(""),
            e["qos"]
        );
    }
    Ok(())
}
