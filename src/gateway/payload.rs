//! The payloads the gateway puts and answers: JSON text (encoding `application/json`), so that
//! any Zenoh client decodes them with a JSON parser (`docs/fleet.md`, "Payloads").
//!
//! * status: the recording's `/ehactl/status` message ([`StatusMsg`], every field named with
//!   its unit, `docs/recording.md`) with the gateway's fields beside it ([`GatewayFields`]);
//! * telemetry: the recording's `/ehactl/telemetry` message ([`TelemetryMsg`]) with `rig`
//!   and `t_unix_ns`;
//! * a remote request ([`RemoteRequest`]) and its answer ([`RemoteAnswer`]).
//!
//! Pure: values in, JSON out; instants come in as arguments.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::record::channels::{StatusMsg, TelemetryMsg};
use crate::wire::{StatusFrame, TelemetryFrame};

/// What the gateway adds to every status it puts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GatewayFields {
    /// The rig's name (`--rig`), the `<rig>` of the key.
    pub rig: String,
    /// The controller's iceoryx2 prefix on its machine.
    pub prefix: String,
    /// +1 per status the gateway puts, from 0 (a gap is a lost put; a restart begins at 0).
    pub gateway_seq: u64,
    /// The gateway's wall clock when it put this status, Unix time \[ns\].
    pub t_unix_ns: u64,
    /// Whether the controller's status frames come: `false` before the first one and when
    /// none came for the gateway's `silent_after_s` (the fields of the last one stay).
    pub controller_seen: bool,
    /// Seconds since the controller's newest status frame reached the gateway (`null`: none yet).
    pub status_age_s: Option<f64>,
    /// The largest tracking error of any axis over every status frame since the previous put
    /// \[m\] (`null`: no frame since).
    pub tracking_err_max_m: Option<f64>,
    /// Whether the gateway forwards remote requests (its `--remote-ops`).
    pub remote_ops: bool,
    /// The rate the telemetry is decimated to \[Hz\].
    pub telemetry_hz: f64,
}

/// The largest `err_abs_max_m` of the axes in use of `s` (NaN ignored; 0 without axes).
pub fn tracking_err_max_m(s: &StatusFrame) -> f64 {
    let n = (s.axis_count as usize).min(s.axes.len());
    s.axes[..n]
        .iter()
        .map(|a| a.err_abs_max_m.abs())
        .filter(|e| e.is_finite())
        .fold(0.0, f64::max)
}

/// The status payload: the fields of the frame's [`StatusMsg`] (none before the first frame)
/// and those of `g`, in one JSON object.
pub fn status_json(frame: Option<&StatusFrame>, g: &GatewayFields) -> Vec<u8> {
    let mut o = match frame.map(|s| serde_json::to_value(StatusMsg::from(s))) {
        Some(Ok(Value::Object(m))) => m,
        _ => Map::new(),
    };
    if let Ok(Value::Object(m)) = serde_json::to_value(g) {
        o.extend(m);
    }
    serde_json::to_vec(&Value::Object(o)).unwrap_or_default()
}

/// The telemetry payload: `t`'s [`TelemetryMsg`] with `rig` and `t_unix_ns` (the sample's
/// instant in Unix time \[ns\], from the gateway's offset between the clocks).
pub fn telemetry_json(t: &TelemetryFrame, rig: &str, t_unix_ns: u64) -> Vec<u8> {
    let mut o = match serde_json::to_value(TelemetryMsg::from(t)) {
        Ok(Value::Object(m)) => m,
        _ => Map::new(),
    };
    o.insert("rig".into(), rig.into());
    o.insert("t_unix_ns".into(), t_unix_ns.into());
    serde_json::to_vec(&Value::Object(o)).unwrap_or_default()
}

/// A remote request's payload (the user is the key's; this says who, on the sending machine).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RemoteRequest {
    /// The sender, as `user@host pid N` on its own machine.
    #[serde(default)]
    pub who: String,
    /// `param`: `[axis.]key=value` assignments, taken together.
    #[serde(default)]
    pub assignments: Vec<String>,
}

/// A remote request's answer (an error reply carries one too, with `accepted = false`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RemoteAnswer {
    /// The rig.
    pub rig: String,
    /// `stop`, `rearm` or `param`.
    pub op: String,
    /// The authenticated user (from the key the access-control rules allowed).
    pub user: String,
    /// Whether the controller did it.
    pub accepted: bool,
    /// The controller's state after it (`null` when it could not be read).
    pub state_name: Option<String>,
    /// The controller's fault after it.
    pub fault_name: Option<String>,
    /// `param`: the parameter set's version after it.
    pub param_version: Option<u32>,
    /// Why not, or what was done.
    pub message: String,
}

/// The parse of a request's payload; an absent or empty payload is an empty request.
pub fn parse_request(bytes: &[u8]) -> Result<RemoteRequest, String> {
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Ok(RemoteRequest::default());
    }
    serde_json::from_slice(bytes).map_err(|e| format!("unreadable request: {e}"))
}

/// `who` as the controller's parameter log and the control log record it (at most 64 bytes,
/// cut on a character boundary): `zenoh:<user> <who>`.
pub fn param_who(user: &str, who: &str) -> String {
    let mut s = format!("zenoh:{user} {who}");
    while s.len() > crate::wire::param::PARAM_WHO {
        s.pop();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{ControllerState, StatusAxis};

    fn fields() -> GatewayFields {
        GatewayFields {
            rig: "r1".into(),
            prefix: "p".into(),
            gateway_seq: 3,
            t_unix_ns: 5,
            controller_seen: true,
            status_age_s: Some(0.1),
            tracking_err_max_m: Some(1e-4),
            remote_ops: false,
            telemetry_hz: 10.0,
        }
    }

    #[test]
    fn the_status_payload_is_the_recordings_message_with_the_gateways_fields() {
        let mut s = StatusFrame::zeroed();
        s.state = ControllerState::Running as u32;
        s.deadline_misses = 7;
        s.axis_count = 2;
        s.axes[1] = StatusAxis {
            err_abs_max_m: -2e-4,
            u_v: 0.0,
            refused: 0,
            faults: 0,
        };
        assert_eq!(tracking_err_max_m(&s), 2e-4);
        let v: Value = serde_json::from_slice(&status_json(Some(&s), &fields())).unwrap();
        assert_eq!(v["state_name"], "running");
        assert_eq!(v["deadline_misses"], 7);
        assert_eq!(v["rig"], "r1");
        assert_eq!(v["gateway_seq"], 3);
        assert_eq!(v["axes"].as_array().unwrap().len(), 2);
        let v: Value = serde_json::from_slice(&status_json(None, &fields())).unwrap();
        assert!(v.get("state_name").is_none());
        assert_eq!(v["controller_seen"], true);
    }

    #[test]
    fn requests_parse_and_who_fits_the_parameter_log() {
        assert_eq!(parse_request(b"").unwrap(), RemoteRequest::default());
        let r = parse_request(br#"{"who":"a@b pid 1","assignments":["controller.k_per_s=15"]}"#)
            .unwrap();
        assert_eq!(r.assignments.len(), 1);
        assert!(parse_request(b"{").is_err());
        assert_eq!(param_who("alice", "a@b pid 1"), "zenoh:alice a@b pid 1");
        assert_eq!(param_who("alice", &"é".repeat(60)).len(), 64);
    }
}
