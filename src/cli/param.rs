//! `ehactl param list|get|set`: a running controller's parameters over its parameter service
//! (docs/parameters.md).

use std::time::Duration;

use super::CliError;
use super::operator::OperatorArgs;
use crate::ipc::wire::{NO_SAMPLE, ParamOp, ParamRefusal, ParamReply};
use crate::process::param_client::{self, Answer};

/// `ehactl param …`.
#[derive(clap::Subcommand, Debug)]
pub enum ParamCommand {
    /// Every parameter with unit, range, current value and whether it may change while
    /// running (optionally only keys starting with the given prefixes).
    List(ListArgs),
    /// The current values of the named `[axis.]key`s.
    Get(GetArgs),
    /// Change `[axis.]key=value` pairs as one atomic change, at a cycle boundary.
    Set(SetArgs),
}

/// `ehactl param list`.
#[derive(clap::Args, Debug)]
pub struct ListArgs {
    /// Which controller.
    #[command(flatten)]
    pub op: OperatorArgs,
    /// Print JSON lines (one object per parameter).
    #[arg(long)]
    pub json: bool,
    /// Only the live parameters.
    #[arg(long)]
    pub live: bool,
    /// Key prefixes (e.g. `controller.`).
    pub prefixes: Vec<String>,
}

/// `ehactl param get`.
#[derive(clap::Args, Debug)]
pub struct GetArgs {
    /// Which controller.
    #[command(flatten)]
    pub op: OperatorArgs,
    /// Print JSON lines.
    #[arg(long)]
    pub json: bool,
    /// `[axis.]key`s.
    #[arg(required = true)]
    pub keys: Vec<String>,
}

/// `ehactl param set`.
#[derive(clap::Args, Debug)]
pub struct SetArgs {
    /// Which controller.
    #[command(flatten)]
    pub op: OperatorArgs,
    /// Print the answer as JSON.
    #[arg(long)]
    pub json: bool,
    /// `[axis.]key=value` (a TOML value: `15`, `[200.0, 300.0, 400.0]`), all taken together.
    #[arg(required = true)]
    pub assignments: Vec<String>,
}

fn timeout(a: &OperatorArgs) -> Result<Duration, CliError> {
    Duration::try_from_secs_f64(a.timeout_s)
        .map_err(|e| CliError::Usage(format!("--timeout-s {}: {e}", a.timeout_s)))
}

fn refused(a: &Answer) -> CliError {
    CliError::Refused(format!(
        "refused ({}): {}",
        a.refusal.name(),
        a.reason.as_deref().unwrap_or("")
    ))
}

/// Run `ehactl param …`.
pub fn run(c: &ParamCommand) -> Result<(), CliError> {
    match c {
        ParamCommand::List(a) => {
            let ipc = a.op.ipc()?;
            let ans =
                param_client::call(&ipc, ParamOp::List, &a.prefixes.join("\n"), timeout(&a.op)?)?;
            print_entries(&ans, a.json, a.live)
        }
        ParamCommand::Get(a) => {
            let ipc = a.op.ipc()?;
            let ans = param_client::call(&ipc, ParamOp::Get, &a.keys.join("\n"), timeout(&a.op)?)?;
            print_entries(&ans, a.json, false)
        }
        ParamCommand::Set(a) => {
            for s in &a.assignments {
                if !s.contains('=') {
                    return Err(CliError::Usage(format!(
                        "`{s}`: expected `[axis.]key=value`"
                    )));
                }
            }
            let ipc = a.op.ipc()?;
            let ans = param_client::call(
                &ipc,
                ParamOp::Set,
                &a.assignments.join("\n"),
                timeout(&a.op)?,
            )?;
            if a.json {
                println!("{}", ans.json());
            }
            match ans.kind {
                ParamReply::Accepted => {
                    if !a.json {
                        let first = match ans.first_seq {
                            NO_SAMPLE => "no frame computed with it yet".to_string(),
                            s => format!(
                                "first sample {s}, {:.3} ms after the request",
                                ans.latency_ns().unwrap_or(0) as f64 / 1e6
                            ),
                        };
                        println!("{}: accepted, version {}; {first}", ipc.prefix, ans.version);
                        for c in &ans.changes {
                            println!("  {c}");
                        }
                    }
                    Ok(())
                }
                _ => Err(refused(&ans)),
            }
        }
    }
}

fn print_entries(ans: &Answer, json: bool, live_only: bool) -> Result<(), CliError> {
    if ans.kind == ParamReply::Refused || ans.refusal != ParamRefusal::None {
        return Err(refused(ans));
    }
    let entries: Vec<&serde_json::Value> = ans
        .entries
        .iter()
        .filter(|e| !live_only || e["live"].as_bool() == Some(true))
        .collect();
    if json {
        for e in entries {
            println!("{e}");
        }
        return Ok(());
    }
    let s = |e: &serde_json::Value, k: &str| e[k].as_str().unwrap_or("").to_string();
    let w = entries.iter().map(|e| s(e, "key").len()).max().unwrap_or(3);
    let wv = entries
        .iter()
        .map(|e| s(e, "value").len())
        .max()
        .unwrap_or(5)
        .min(40);
    for e in entries {
        let live = match (e["live"].as_bool(), e["ramp_s"].as_f64()) {
            (Some(true), Some(r)) if r > 0.0 => format!("live, ramp {r} s"),
            (Some(true), _) => "live".to_string(),
            _ => "fixed".to_string(),
        };
        println!(
            "{:w$}  {:wv$}  {:8}  {:16}  {}",
            s(e, "key"),
            s(e, "value"),
            s(e, "unit"),
            live,
            s(e, "range"),
        );
    }
    println!("(parameter set version {})", ans.version);
    Ok(())
}
