//! The gateway's decisions, without Zenoh or iceoryx2: when to put the status (on every
//! change, else at `status_hz`), the largest tracking error between two puts, whether the
//! controller has fallen silent, and which recordings are the newest.
//!
//! Pure: frames and instants (`CLOCK_MONOTONIC` \[ns\]) come in as arguments.

use crate::gateway::payload::tracking_err_max_m;
use crate::wire::StatusFrame;

/// What makes a status frame a change worth putting at once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Signature {
    state: u32,
    fault_code: u32,
    fault_axis: u32,
    recorder: u32,
    param_version: u32,
}

impl From<&StatusFrame> for Signature {
    fn from(s: &StatusFrame) -> Self {
        Self {
            state: s.state,
            fault_code: s.fault_code,
            fault_axis: s.fault_axis,
            recorder: s.recorder,
            param_version: s.param_version,
        }
    }
}

/// The status side of the gateway.
#[derive(Clone, Debug)]
pub struct StatusGate {
    period_ns: u64,
    silent_after_ns: u64,
    latest: Option<(StatusFrame, u64)>,
    put: Option<(Signature, u64)>,
    seen_at_put: bool,
    err_max_m: Option<f64>,
    seq: u64,
}

/// One status to put: the newest frame, the gateway's counters beside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Due {
    /// The newest status frame (none yet: `None`).
    pub frame: Option<StatusFrame>,
    /// Its `gateway_seq`.
    pub seq: u64,
    /// Whether the controller is heard (a frame within `silent_after`).
    pub seen: bool,
    /// Seconds since the newest frame came.
    pub age_s: Option<f64>,
    /// The largest tracking error over the frames since the previous put \[m\].
    pub err_max_m: Option<f64>,
}

impl StatusGate {
    /// A gate putting at least every `period_ns` and calling the controller silent after
    /// `silent_after_ns` without a frame.
    pub fn new(period_ns: u64, silent_after_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            silent_after_ns,
            latest: None,
            put: None,
            seen_at_put: false,
            err_max_m: None,
            seq: 0,
        }
    }

    /// A status frame came at `now_ns`.
    pub fn on_frame(&mut self, s: &StatusFrame, now_ns: u64) {
        let e = tracking_err_max_m(s);
        self.err_max_m = Some(self.err_max_m.map_or(e, |m| m.max(e)));
        self.latest = Some((*s, now_ns));
    }

    fn seen(&self, now_ns: u64) -> bool {
        self.latest
            .is_some_and(|(_, t)| now_ns.saturating_sub(t) <= self.silent_after_ns)
    }

    /// The status to put now, if one is due: the first, a changed one (state, fault, faulted
    /// axis, recorder state, parameter version, the controller heard or not), or the period's.
    pub fn due(&mut self, now_ns: u64) -> Option<Due> {
        let sig = self.latest.as_ref().map(|(s, _)| Signature::from(s));
        let seen = self.seen(now_ns);
        let changed = match (self.put, sig) {
            (None, _) => true,
            (Some((p, _)), Some(s)) => p != s || seen != self.seen_at_put,
            (Some(_), None) => false,
        };
        let periodic = self
            .put
            .is_some_and(|(_, t)| now_ns.saturating_sub(t) >= self.period_ns);
        if !(changed || periodic) {
            return None;
        }
        let due = Due {
            frame: self.latest.map(|(s, _)| s),
            seq: self.seq,
            seen,
            age_s: self
                .latest
                .map(|(_, t)| now_ns.saturating_sub(t) as f64 / 1e9),
            err_max_m: self.err_max_m.take(),
        };
        self.seq += 1;
        self.seen_at_put = seen;
        self.put = Some((
            sig.unwrap_or(Signature {
                state: u32::MAX,
                fault_code: u32::MAX,
                fault_axis: u32::MAX,
                recorder: u32::MAX,
                param_version: u32::MAX,
            }),
            now_ns,
        ));
        Some(due)
    }

    /// The `gateway_seq` of the last status put (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.seq.saturating_sub(1)
    }

    /// The newest frame (for the status queryable).
    pub fn latest(&self) -> Option<&StatusFrame> {
        self.latest.as_ref().map(|(s, _)| s)
    }
}

/// The newest `n` of `files` (name, modification time \[s\], bytes), newest first, ties by name.
pub fn newest(mut files: Vec<(String, f64, u64)>, n: usize) -> Vec<(String, f64, u64)> {
    files.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    files.truncate(n);
    files
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{ControllerState, FaultCode};

    const MS: u64 = 1_000_000;

    fn frame(state: ControllerState, err: f64) -> StatusFrame {
        let mut s = StatusFrame::zeroed();
        s.state = state as u32;
        s.axis_count = 1;
        s.axes[0].err_abs_max_m = err;
        s
    }

    #[test]
    fn puts_on_change_and_at_the_period_with_the_largest_error_between() {
        let mut g = StatusGate::new(1000 * MS, 3000 * MS);
        let first = g.due(0).unwrap();
        assert_eq!((first.frame, first.seq, first.seen), (None, 0, false));
        g.on_frame(&frame(ControllerState::Running, 1e-4), 10 * MS);
        let d = g.due(10 * MS).expect("the first frame is a change");
        assert!(d.seen);
        assert_eq!(d.err_max_m, Some(1e-4));
        g.on_frame(&frame(ControllerState::Running, 3e-4), 100 * MS);
        g.on_frame(&frame(ControllerState::Running, 2e-4), 200 * MS);
        assert!(g.due(500 * MS).is_none(), "no change, not yet the period");
        let d = g.due(1010 * MS).expect("the period");
        assert_eq!((d.seq, d.err_max_m), (2, Some(3e-4)));
        let mut held = frame(ControllerState::SafeHold, 0.0);
        held.fault_code = FaultCode::OperatorStop as u32;
        g.on_frame(&held, 1020 * MS);
        let d = g.due(1020 * MS).expect("a state change goes at once");
        assert_eq!(d.frame.unwrap().fault_code, FaultCode::OperatorStop as u32);
        assert!(g.due(1030 * MS).is_none());
        // Silent: the next put says so at once.
        let d = g.due(4100 * MS).expect("silence is a change");
        assert!(!d.seen);
        assert_eq!(d.err_max_m, None);
    }

    #[test]
    fn the_newest_recordings_come_first() {
        let f = |n: &str, t: f64| (n.to_string(), t, 1);
        let got = newest(vec![f("a", 1.0), f("c", 3.0), f("b", 3.0), f("d", 2.0)], 3);
        let names: Vec<_> = got.iter().map(|x| x.0.as_str()).collect();
        assert_eq!(names, ["b", "c", "d"]);
    }
}
