//! The fleet view's table: the newest status each rig put, when it was heard, and one row per
//! rig (state, fault, tracking error, deadline misses, recorder, parameter version, last
//! heard), stale when silent for longer than the timeout.
//!
//! Pure: payloads and instants (the viewer's `CLOCK_MONOTONIC` \[ns\]) come in as arguments.

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value;

/// One rig as last heard.
#[derive(Clone, Debug)]
struct Heard {
    status: Value,
    at_ns: u64,
    telemetry: u64,
}

/// Every rig seen.
#[derive(Clone, Debug)]
pub struct Fleet {
    stale_after_ns: u64,
    rigs: BTreeMap<String, Heard>,
}

/// One line of the view.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// The rig.
    pub rig: String,
    /// `live`, `stale` (nothing heard for the timeout) or `silent` (the gateway is heard but
    /// its controller's status frames stopped).
    pub link: &'static str,
    /// The controller's state (`null` before its first status frame).
    pub state: Option<String>,
    /// Its fault (`none` when there is none).
    pub fault: Option<String>,
    /// The faulted axis, when one.
    pub fault_axis: Option<u64>,
    /// The largest tracking error since the gateway's previous put \[m\].
    pub tracking_err_max_m: Option<f64>,
    /// Deadline misses so far.
    pub deadline_misses: Option<u64>,
    /// The recorder's state.
    pub recorder: Option<String>,
    /// The parameter set's version.
    pub param_version: Option<u64>,
    /// Seconds since the rig was last heard.
    pub last_heard_s: f64,
    /// Telemetry payloads received from it.
    pub telemetry: u64,
    /// Whether its gateway forwards remote requests.
    pub remote_ops: Option<bool>,
}

impl Fleet {
    /// A table calling a rig stale after `stale_after_ns` without a status.
    pub fn new(stale_after_ns: u64) -> Self {
        Self {
            stale_after_ns,
            rigs: BTreeMap::new(),
        }
    }

    /// A status payload of `rig` at `now_ns` (an unreadable one is ignored: `false`).
    pub fn on_status(&mut self, rig: &str, payload: &[u8], now_ns: u64) -> bool {
        let Ok(status @ Value::Object(_)) = serde_json::from_slice::<Value>(payload) else {
            return false;
        };
        let telemetry = self.rigs.get(rig).map_or(0, |h| h.telemetry);
        self.rigs.insert(
            rig.to_owned(),
            Heard {
                status,
                at_ns: now_ns,
                telemetry,
            },
        );
        true
    }

    /// A telemetry payload of `rig` (counted only; it is no sign of the controller's state).
    pub fn on_telemetry(&mut self, rig: &str) {
        if let Some(h) = self.rigs.get_mut(rig) {
            h.telemetry += 1;
        }
    }

    /// The rigs, by name.
    pub fn rows(&self, now_ns: u64) -> Vec<Row> {
        self.rigs
            .iter()
            .map(|(rig, h)| {
                let s = &h.status;
                let age = now_ns.saturating_sub(h.at_ns);
                let link = if age > self.stale_after_ns {
                    "stale"
                } else if s["controller_seen"] == Value::Bool(false) {
                    "silent"
                } else {
                    "live"
                };
                let text = |k: &str| s[k].as_str().map(str::to_owned);
                Row {
                    rig: rig.clone(),
                    link,
                    state: text("state_name"),
                    fault: text("fault_name"),
                    fault_axis: s["fault_axis"].as_u64(),
                    tracking_err_max_m: s["tracking_err_max_m"].as_f64(),
                    deadline_misses: s["deadline_misses"].as_u64(),
                    recorder: text("recorder_name"),
                    param_version: s["param_version"].as_u64(),
                    last_heard_s: age as f64 / 1e9,
                    telemetry: h.telemetry,
                    remote_ops: s["remote_ops"].as_bool(),
                }
            })
            .collect()
    }

    /// The table as one JSON document: `{"stale_after_s": …, "rigs": [row, …]}`.
    pub fn json(&self, now_ns: u64) -> Value {
        serde_json::json!({
            "stale_after_s": self.stale_after_ns as f64 / 1e9,
            "rigs": self.rows(now_ns),
        })
    }
}

/// The header of [`line()`]'s columns.
pub const HEADER: &str = "rig               link    state      fault             err mm    misses  recorder      params  heard";

/// One row as a line of text (the plain view, and each line of the terminal view).
pub fn line(r: &Row) -> String {
    let dash = || "-".to_string();
    // The status keeps the last fault after a re-arm; the line shows it only while held.
    let held = r.state.as_deref() == Some("safe_hold");
    let fault = match (&r.fault, r.fault_axis) {
        (Some(f), Some(a)) if held => format!("{f}@{a}"),
        (Some(f), None) if held => f.clone(),
        _ => dash(),
    };
    format!(
        "{:17} {:7} {:10} {:17} {:>8} {:>8}  {:13} {:>6}  {:.1} s",
        r.rig,
        r.link,
        r.state.clone().unwrap_or_else(dash),
        fault,
        r.tracking_err_max_m
            .map_or_else(dash, |e| format!("{:.4}", e * 1e3)),
        r.deadline_misses.map_or_else(dash, |m| m.to_string()),
        r.recorder.clone().unwrap_or_else(dash),
        r.param_version.map_or_else(dash, |v| v.to_string()),
        r.last_heard_s
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn rows_go_stale_after_the_timeout_and_live_again() {
        let mut f = Fleet::new(3 * S);
        let p = br#"{"rig":"a","state_name":"running","fault_name":"none","deadline_misses":2,
                    "tracking_err_max_m":0.0004,"recorder_name":"recording","param_version":1,
                    "controller_seen":true,"remote_ops":false}"#;
        assert!(f.on_status("a", p, S));
        assert!(!f.on_status("b", b"not json", S));
        f.on_telemetry("a");
        let r = &f.rows(2 * S)[0];
        assert_eq!((r.link, r.state.as_deref()), ("live", Some("running")));
        assert_eq!(
            (r.deadline_misses, r.param_version, r.telemetry),
            (Some(2), Some(1), 1)
        );
        assert!(line(r).contains("0.4000"), "{}", line(r));
        assert_eq!(f.rows(5 * S)[0].link, "stale");
        f.on_status("a", p, 6 * S);
        assert_eq!(f.rows(6 * S)[0].link, "live");
        let j = f.json(6 * S);
        assert_eq!(j["rigs"][0]["state"], "running");
        assert_eq!(j["stale_after_s"], 3.0);
    }

    #[test]
    fn a_gateway_without_its_controller_is_silent() {
        let mut f = Fleet::new(3 * S);
        f.on_status("a", br#"{"controller_seen":false}"#, 0);
        let r = &f.rows(0)[0];
        assert_eq!((r.link, r.state.clone()), ("silent", None));
        assert!(line(r).starts_with("a "), "{}", line(r));
    }
}
