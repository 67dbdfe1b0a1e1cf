//! `ehactl rearm`, `ehactl stop`, `ehactl status`: the operator's side of the control and
//! status services (docs/design.md §3 "status / parameters", §4 re-arm).
//!
//! When it runs: on the operator's command, beside a running controller, never on the RT path.
//! A request is a [`ControlFrame`] with a fresh `request_id`, sent every 20 ms until the
//! controller's status frames show its effect (or the timeout passes): the controller reads
//! the control service at its cycle boundary and acts once per id, so resending is harmless
//! and survives a subscriber that connected late. Before its first frame the request's
//! [`ControlNote`] names who sent it on `{prefix}/control_log`, for recorders.

use std::time::{Duration, Instant};

use crate::ipc::services::{self, IpcConfig};
use crate::rt;
use crate::wire::{
    ControlFrame, ControlNote, ControlRequest, ControllerState, FaultCode, LAYOUT_VERSION,
    StatusFrame,
};

/// Why an operator request failed.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// iceoryx2 could not be set up.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// No status frame arrived: no controller runs under this prefix.
    #[error("no status from a controller on prefix `{prefix}` within {timeout_s} s")]
    NoController {
        /// The prefix.
        prefix: String,
        /// The timeout.
        timeout_s: f64,
    },
    /// The controller did not act on the request in time.
    #[error("the controller did not {what} within {timeout_s} s (state {state}, fault {fault})")]
    NotDone {
        /// What was asked.
        what: &'static str,
        /// The timeout.
        timeout_s: f64,
        /// Its state then.
        state: String,
        /// Its fault then.
        fault: String,
    },
}

/// A readable one-line description of a status frame.
pub fn describe(s: &StatusFrame) -> String {
    let state = ControllerState::from_u32(s.state)
        .map_or_else(|| format!("unknown({})", s.state), |x| format!("{x:?}"));
    let fault = FaultCode::from_u32(s.fault_code).map_or("unknown", |f| f.name());
    let recorder = crate::wire::RecorderState::from_u32(s.recorder).map_or_else(
        || format!("unknown({})", s.recorder),
        |r| r.name().to_owned(),
    );
    format!(
        "state {state}, fault {fault}, sample {}, cycles {}, stale {}, rejected {}, lost {}, \
         overruns {}, safe holds {}, re-arms {}, compute max {:.1} µs, recorder {recorder} \
         (journal frames it may lack {})",
        s.last_sample_seq,
        s.cycles,
        s.stale_cycles,
        s.rejected_frames,
        s.lost_frames,
        s.overruns,
        s.safe_holds,
        s.rearms,
        s.compute_max_ns as f64 / 1e3,
        s.journal_dropped
    ) + &params(s)
}

/// The parameter part of [`describe`]: version and changes, and the ramp while one runs.
fn params(s: &StatusFrame) -> String {
    let ramp = if s.param_ramp_left > 0 {
        format!(", ramp left {} samples", s.param_ramp_left)
    } else {
        String::new()
    };
    format!(
        ", parameters version {} ({} change(s) taken{ramp})",
        s.param_version, s.param_changes
    )
}

fn ipc_err(e: impl std::fmt::Display) -> OperatorError {
    OperatorError::Ipc(e.to_string())
}

/// The controller's newest status frame, waiting up to `timeout`.
pub fn read_status(ipc: &IpcConfig, timeout: Duration) -> Result<StatusFrame, OperatorError> {
    let node =
        services::create_node(ipc, &format!("operator-{}", std::process::id())).map_err(ipc_err)?;
    let sub = services::status_subscriber(&node, ipc).map_err(ipc_err)?;
    let start = Instant::now();
    loop {
        if let Some(s) = services::receive_latest(&sub).map_err(ipc_err)? {
            return Ok(s);
        }
        if start.elapsed() > timeout {
            return Err(OperatorError::NoController {
                prefix: ipc.prefix.clone(),
                timeout_s: timeout.as_secs_f64(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Send `request` on behalf of `who` (`user@host pid N`, [`crate::process::param_client::who`])
/// and wait until the status shows it done; returns that status. The note naming `who` goes
/// out once, before the first frame; a control log that cannot be opened (another peer's
/// limits) costs the recording its `who`, never the request.
pub fn request(
    ipc: &IpcConfig,
    request: ControlRequest,
    who: &str,
    timeout: Duration,
) -> Result<StatusFrame, OperatorError> {
    let node =
        services::create_node(ipc, &format!("operator-{}", std::process::id())).map_err(ipc_err)?;
    let status = services::status_subscriber(&node, ipc).map_err(ipc_err)?;
    let control = services::control_publisher(&node, ipc).map_err(ipc_err)?;
    let mut log = services::control_log_publisher(&node, ipc).ok();
    let start = Instant::now();
    // The state before, to see a re-arm happen even if it is followed at once by Running.
    let mut before: Option<StatusFrame> = None;
    let mut last: Option<StatusFrame> = None;
    let frame = ControlFrame {
        layout_version: LAYOUT_VERSION,
        request: request as u32,
        request_id: rt::now_ns() ^ (u64::from(std::process::id()) << 40),
        t_request_ns: rt::now_ns(),
    };
    let what = match request {
        ControlRequest::Rearm => "re-arm",
        ControlRequest::Stop => "stop",
    };
    loop {
        if let Some(s) = services::receive_latest(&status).map_err(ipc_err)? {
            before.get_or_insert(s);
            last = Some(s);
        }
        if let (Some(b), Some(s)) = (before, last) {
            let done = match request {
                ControlRequest::Rearm => {
                    s.rearms > b.rearms || s.state != ControllerState::SafeHold as u32
                }
                ControlRequest::Stop => {
                    s.state == ControllerState::SafeHold as u32
                        && s.fault_code == FaultCode::OperatorStop as u32
                }
            };
            if done {
                return Ok(s);
            }
            if let Some(l) = log.take() {
                // Best effort, as the open: the request matters, the note only records it.
                let _ = services::send_copy(&l, &ControlNote::new(&frame, who));
            }
            services::send_copy(&control, &frame).map_err(ipc_err)?;
        }
        if start.elapsed() > timeout {
            return Err(match last {
                None => OperatorError::NoController {
                    prefix: ipc.prefix.clone(),
                    timeout_s: timeout.as_secs_f64(),
                },
                Some(s) => OperatorError::NotDone {
                    what,
                    timeout_s: timeout.as_secs_f64(),
                    state: ControllerState::from_u32(s.state)
                        .map_or_else(|| s.state.to_string(), |x| format!("{x:?}")),
                    fault: FaultCode::from_u32(s.fault_code)
                        .map_or("unknown", |f| f.name())
                        .to_string(),
                },
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_status_line_shows_the_parameter_version_and_a_running_ramp() {
        let mut s = StatusFrame::zeroed();
        s.param_version = 3;
        s.param_changes = 2;
        let line = describe(&s);
        assert!(
            line.ends_with(", parameters version 3 (2 change(s) taken)"),
            "{line}"
        );
        s.param_ramp_left = 120;
        assert!(
            describe(&s)
                .ends_with(", parameters version 3 (2 change(s) taken, ramp left 120 samples)"),
            "{}",
            describe(&s)
        );
    }
}
