//! Validation of every sensor frame (DESIGN §4; issue 5 item 3).
//!
//! A frame is refused, and never reaches the command, when its layout is wrong, a value is
//! NaN or infinite or outside the physical range, its `seq` repeats, goes back or jumps, or its
//! timestamp goes back. Each class is counted on its own; `trip_after` refusals in a row mark
//! the input as failed ([`Validator::tripped`]), which the state machine turns into SafeHold.

use serde::{Deserialize, Serialize};

use crate::ipc::wire::{LAYOUT_VERSION, MAX_AXES, SensorFrame};

/// `[safety]`: limits and thresholds of the input validation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Lowest plausible position [m]. Default −0.25 (the P1 rig's stroke is ±0.2 m).
    pub y_min_m: f64,
    /// Highest plausible position [m]. Default 0.25.
    pub y_max_m: f64,
    /// Largest plausible |P_L| [Pa]. Default 1.2e7 (supply 1e7 Pa plus margin).
    pub p_l_max_pa: f64,
    /// Largest plausible |v_e| [V]. Default 12.
    pub v_e_max_v: f64,
    /// A `seq` more than this ahead of the last accepted one is a jump [frames]. Default 100.
    pub max_seq_jump: u64,
    /// Refusals in a row that mark the input as failed. Default 5.
    pub trip_after: u32,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            y_min_m: -0.25,
            y_max_m: 0.25,
            p_l_max_pa: 1.2e7,
            v_e_max_v: 12.0,
            max_seq_jump: 100,
            trip_after: 5,
        }
    }
}

/// Why a frame was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Rejection {
    /// `layout_version` or `axis_count` is not what this build reads.
    #[error("wrong layout version or axis count")]
    Layout,
    /// A value of an active axis is NaN or infinite.
    #[error("non-finite value")]
    NonFinite,
    /// A value is outside the physical range of `[safety]`.
    #[error("value outside the physical range")]
    OutOfRange,
    /// The same `seq` as the last accepted frame.
    #[error("duplicated seq")]
    Duplicate,
    /// A `seq` below the last accepted one.
    #[error("seq out of order")]
    OutOfOrder,
    /// A `seq` more than `max_seq_jump` ahead.
    #[error("seq jumped")]
    Jump,
    /// `t_sample_ns` below the last accepted frame's.
    #[error("timestamp went backwards")]
    TimeBackwards,
}

/// Refusals per class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct RejectionCounts {
    /// Wrong layout version or axis count.
    pub layout: u64,
    /// NaN or Inf.
    pub non_finite: u64,
    /// Outside the physical range.
    pub out_of_range: u64,
    /// Duplicated `seq`.
    pub duplicate: u64,
    /// `seq` out of order.
    pub out_of_order: u64,
    /// `seq` jumped.
    pub jump: u64,
    /// Timestamp went backwards.
    pub time_backwards: u64,
}

impl RejectionCounts {
    /// All refusals.
    pub fn total(&self) -> u64 {
        self.layout
            + self.non_finite
            + self.out_of_range
            + self.duplicate
            + self.out_of_order
            + self.jump
            + self.time_backwards
    }

    fn count(&mut self, r: Rejection) {
        let c = match r {
            Rejection::Layout => &mut self.layout,
            Rejection::NonFinite => &mut self.non_finite,
            Rejection::OutOfRange => &mut self.out_of_range,
            Rejection::Duplicate => &mut self.duplicate,
            Rejection::OutOfOrder => &mut self.out_of_order,
            Rejection::Jump => &mut self.jump,
            Rejection::TimeBackwards => &mut self.time_backwards,
        };
        *c += 1;
    }
}

/// The validator's state: the last accepted frame's `seq` and time, and the counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Validator {
    cfg: SafetyConfig,
    last: Option<(u64, u64)>,
    in_a_row: u32,
    counts: RejectionCounts,
    lost: u64,
}

impl Validator {
    /// A validator that has accepted nothing yet.
    pub fn new(cfg: SafetyConfig) -> Self {
        Self {
            cfg,
            last: None,
            in_a_row: 0,
            counts: RejectionCounts::default(),
            lost: 0,
        }
    }

    /// Check a frame; on acceptance it becomes the reference for the next one.
    pub fn check(&mut self, f: &SensorFrame) -> Result<(), Rejection> {
        match self.classify(f) {
            Ok(()) => {
                if let Some((seq, _)) = self.last {
                    self.lost += f.seq - seq - 1;
                }
                self.last = Some((f.seq, f.t_sample_ns));
                self.in_a_row = 0;
                Ok(())
            }
            Err(r) => {
                self.counts.count(r);
                self.in_a_row = self.in_a_row.saturating_add(1);
                Err(r)
            }
        }
    }

    fn classify(&self, f: &SensorFrame) -> Result<(), Rejection> {
        if f.layout_version != LAYOUT_VERSION || !(1..=MAX_AXES as u32).contains(&f.axis_count) {
            return Err(Rejection::Layout);
        }
        let c = &self.cfg;
        let axes = &f.axes[..f.axis_count as usize];
        if axes
            .iter()
            .any(|a| !(a.y_m.is_finite() && a.p_l_pa.is_finite() && a.v_e_v.is_finite()))
        {
            return Err(Rejection::NonFinite);
        }
        if axes.iter().any(|a| {
            a.y_m < c.y_min_m
                || a.y_m > c.y_max_m
                || a.p_l_pa.abs() > c.p_l_max_pa
                || a.v_e_v.abs() > c.v_e_max_v
        }) {
            return Err(Rejection::OutOfRange);
        }
        if let Some((seq, t)) = self.last {
            if f.seq == seq {
                return Err(Rejection::Duplicate);
            }
            if f.seq < seq {
                return Err(Rejection::OutOfOrder);
            }
            if f.seq - seq > c.max_seq_jump {
                return Err(Rejection::Jump);
            }
            if f.t_sample_ns < t {
                return Err(Rejection::TimeBackwards);
            }
        }
        Ok(())
    }

    /// `trip_after` or more refusals in a row.
    pub fn tripped(&self) -> bool {
        self.in_a_row >= self.cfg.trip_after
    }

    /// Refusals per class so far.
    pub fn counts(&self) -> &RejectionCounts {
        &self.counts
    }

    /// Frames never seen between accepted ones (gaps in `seq`).
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Forget the last accepted frame (after a re-arm or a plant restart, whose `seq` restarts).
    pub fn reset_sequence(&mut self) {
        self.last = None;
        self.in_a_row = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64, t: u64) -> SensorFrame {
        let mut f = SensorFrame::zeroed();
        f.layout_version = LAYOUT_VERSION;
        f.axis_count = 1;
        f.seq = seq;
        f.t_sample_ns = t;
        f.axes[0].y_m = 0.01;
        f.axes[0].p_l_pa = 1e5;
        f.axes[0].v_e_v = 0.2;
        f
    }

    #[test]
    fn each_class_is_refused_and_counted_separately() {
        let mut v = Validator::new(SafetyConfig::default());
        assert_eq!(v.check(&frame(10, 1000)), Ok(()));
        let cases: [(SensorFrame, Rejection); 9] = [
            (
                {
                    let mut f = frame(11, 2000);
                    f.layout_version = 2;
                    f
                },
                Rejection::Layout,
            ),
            (
                {
                    let mut f = frame(11, 2000);
                    f.axis_count = 0;
                    f
                },
                Rejection::Layout,
            ),
            (
                {
                    let mut f = frame(11, 2000);
                    f.axes[0].p_l_pa = f64::NAN;
                    f
                },
                Rejection::NonFinite,
            ),
            (
                {
                    let mut f = frame(11, 2000);
                    f.axes[0].v_e_v = f64::INFINITY;
                    f
                },
                Rejection::NonFinite,
            ),
            (
                {
                    let mut f = frame(11, 2000);
                    f.axes[0].y_m = 0.3;
                    f
                },
                Rejection::OutOfRange,
            ),
            (frame(10, 2000), Rejection::Duplicate),
            (frame(9, 2000), Rejection::OutOfOrder),
            (frame(500, 2000), Rejection::Jump),
            (frame(11, 500), Rejection::TimeBackwards),
        ];
        for (f, want) in cases {
            assert_eq!(v.check(&f), Err(want), "{want:?}");
        }
        let c = v.counts();
        assert_eq!(
            [
                c.layout,
                c.non_finite,
                c.out_of_range,
                c.duplicate,
                c.out_of_order,
                c.jump,
                c.time_backwards
            ],
            [2, 2, 1, 1, 1, 1, 1]
        );
        assert_eq!(c.total(), 9);
        assert!(v.tripped(), "9 refusals in a row trip (trip_after = 5)");
        // A good frame resets the run; the gap 10 → 13 counts two lost frames.
        assert_eq!(v.check(&frame(13, 3000)), Ok(()));
        assert!(!v.tripped());
        assert_eq!(v.lost(), 2);
    }

    #[test]
    fn trips_after_k_in_a_row_and_not_before() {
        let cfg = SafetyConfig {
            trip_after: 3,
            ..Default::default()
        };
        let mut v = Validator::new(cfg);
        v.check(&frame(1, 1)).unwrap();
        let mut bad = frame(2, 2);
        bad.axes[0].y_m = f64::NAN;
        for k in 1..=3 {
            assert!(v.check(&bad).is_err());
            assert_eq!(v.tripped(), k >= 3, "after {k}");
        }
        v.reset_sequence();
        assert_eq!(
            v.check(&frame(0, 0)),
            Ok(()),
            "a restarted plant's seq is taken after a reset"
        );
    }
}
