//! `ehactl rearm`, `stop` and `status`: operator requests to a running controller over its
//! control and status services.
//!
//! What they print: the controller's state and counters on one line, then — when the fault
//! names an axis — `SafeHold(position_limit) on axis 4`, then one line per axis in use
//! (largest tracking error since the previous status frame, last command, frames refused
//! for its values, SafeHolds it caused). With `--json`, the status frame as the recording's
//! `/ehactl/status` message (`fault_axis`, `axes`) with the prefix beside it.

use std::path::PathBuf;
use std::time::Duration;

use super::{CliError, load_closed_loop, parse_timeout};
use crate::ipc::IpcConfig;
use crate::ipc::wire::ControlRequest;
use crate::process::operator;
use crate::record::channels::StatusMsg;
use crate::wire::{ControllerState, FaultCode, NO_AXIS, StatusFrame};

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
    /// Print the status as JSON (the `/ehactl/status` message of a recording, with
    /// `prefix`): per-axis state in `axes`, the faulted axis in `fault_axis`.
    #[arg(long)]
    pub json: bool,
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
        Some(r) => operator::request(&ipc, r, &crate::process::param_client::who(), timeout)?,
    };
    if a.json {
        println!("{}", status_json(&ipc.prefix, &s));
    } else {
        println!("{}: {}", ipc.prefix, operator::describe(&s));
        for line in axis_lines(&s) {
            println!("  {line}");
        }
    }
    Ok(())
}

/// The status frame `s` of the controller at `prefix` as JSON text.
pub fn status_json(prefix: &str, s: &StatusFrame) -> String {
    let mut v = serde_json::to_value(StatusMsg::from(s)).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.insert("prefix".into(), prefix.into());
    }
    serde_json::to_string_pretty(&v).unwrap_or_default()
}

/// The lines after the state's: the faulted axis (when the fault names one), then one per
/// axis in use.
pub fn axis_lines(s: &StatusFrame) -> Vec<String> {
    let mut out = Vec::new();
    if s.fault_code != 0 && s.fault_axis != NO_AXIS {
        let state = ControllerState::from_u32(s.state)
            .map_or_else(|| format!("unknown({})", s.state), |x| format!("{x:?}"));
        let fault = FaultCode::from_u32(s.fault_code).map_or("unknown", |f| f.name());
        out.push(format!("{state}({fault}) on axis {}", s.fault_axis));
    }
    let n = (s.axis_count as usize).min(s.axes.len());
    for (i, a) in s.axes[..n].iter().enumerate() {
        let blamed = if s.fault_code != 0 && s.fault_axis == i as u32 {
            " <- fault"
        } else {
            ""
        };
        out.push(format!(
            "axis {i}: err max {:.4} mm, u {:.4} V, refused {}, faults {}{blamed}",
            a.err_abs_max_m * 1e3,
            a.u_v,
            a.refused,
            a.faults
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::StatusAxis;

    fn faulted() -> StatusFrame {
        let mut s = StatusFrame::zeroed();
        s.state = ControllerState::SafeHold as u32;
        s.fault_code = FaultCode::PositionLimit as u32;
        s.fault_axis = 4;
        s.axis_count = 6;
        s.axes[4] = StatusAxis {
            err_abs_max_m: 0.0125,
            u_v: -0.5,
            refused: 2,
            faults: 1,
        };
        s
    }

    #[test]
    fn a_fault_on_one_axis_is_named_and_every_axis_has_a_line() {
        let lines = axis_lines(&faulted());
        assert_eq!(lines[0], "SafeHold(position_limit) on axis 4");
        assert_eq!(lines.len(), 7, "{lines:?}");
        assert_eq!(
            lines[5],
            "axis 4: err max 12.5000 mm, u -0.5000 V, refused 2, faults 1 <- fault"
        );
        assert!(
            lines[1].starts_with("axis 0: err max 0.0000 mm"),
            "{lines:?}"
        );
    }

    #[test]
    fn a_whole_rig_fault_names_no_axis() {
        let mut s = faulted();
        s.fault_axis = NO_AXIS;
        let lines = axis_lines(&s);
        assert_eq!(lines.len(), 6);
        assert!(lines.iter().all(|l| !l.ends_with("<- fault")), "{lines:?}");
    }

    #[test]
    fn the_json_carries_the_axes_and_the_fault_axis() {
        let v: serde_json::Value = serde_json::from_str(&status_json("p", &faulted())).unwrap();
        assert_eq!(v["prefix"], "p");
        assert_eq!(v["fault_axis"], 4);
        assert_eq!(v["fault_name"], "position_limit");
        assert_eq!(v["axes"].as_array().unwrap().len(), 6);
        assert_eq!(v["axes"][4]["refused"], 2);
        assert_eq!(v["axes"][4]["err_abs_max_m"], 0.0125);
        let mut s = faulted();
        s.fault_axis = NO_AXIS;
        let v: serde_json::Value = serde_json::from_str(&status_json("p", &s)).unwrap();
        assert!(v["fault_axis"].is_null());
    }
}
