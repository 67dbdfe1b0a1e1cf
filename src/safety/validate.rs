//! Validation of every sensor frame (docs/design.md §4).
//!
//! A frame is refused, and never reaches the command, when its layout is wrong, a value is
//! NaN or infinite or outside the physical range, its `seq` repeats, goes back or jumps, or its
//! timestamp goes back (strictly earlier than the last accepted frame's; an equal one, as from
//! a driver with a coarse clock, is accepted). Each class is counted on its own; `trip_after` refusals in a row mark
//! the input as failed ([`Validator::tripped`]), which the state machine turns into SafeHold.

use serde::{Deserialize, Serialize};

use crate::wire::{LAYOUT_VERSION, MAX_AXES, STATUS_SENSOR_FAULT, SensorFrame};

/// `[safety]`: limits and thresholds of the input validation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Lowest plausible position \[m\]. Default −0.25 (the P1 rig's stroke is ±0.2 m).
    pub y_min_m: f64,
    /// Highest plausible position \[m\]. Default 0.25.
    pub y_max_m: f64,
    /// Largest plausible |P_L| \[Pa\]. Default 1.2e7 (supply 1e7 Pa plus margin).
    pub p_l_max_pa: f64,
    /// Largest plausible |v_e| \[V\]. Default 12.
    pub v_e_max_v: f64,
    /// A `seq` more than this ahead of the last accepted one is a jump \[frames\]. Default 100.
    pub max_seq_jump: u64,
    /// Refusals in a row that mark the input as failed (SafeHold, sensor invalid). Default 5.
    pub trip_after: u32,
    /// Frames in a row with bit-identical values on every channel of an axis after which the
    /// sensor counts as frozen and its frames are refused (0 = never). Default 100 (0.1 s):
    /// a live, noisy sensor never repeats; a quantised one at rest might, so raise it there.
    pub frozen_after_frames: u32,
    /// Cycles in a row without a new sensor `seq` that trip SafeHold (sensor stale); timer
    /// and triggered modes. Default 20.
    pub stale_after_cycles: u32,
    /// Overruns in a row that trip SafeHold (overruns). Default 10.
    pub overrun_trip_after: u32,
    /// Leave SafeHold by itself after this long \[s\], once fresh valid samples arrive again;
    /// 0 = only an explicit `ehactl rearm`. Never after an operator stop. Default 0.
    pub auto_rearm_after_s: f64,
    /// After a (re-)arm mid-run the reference starts at the measured position and blends into
    /// the programme over this long \[s\] (C³ septic blend). Default 1.
    pub rearm_blend_s: f64,
    /// Publish a status frame every this many cycles (and on every state change). Default 100.
    pub status_every_cycles: u32,
    /// `[[safety.limits]]`: per-axis limits that trip SafeHold; entry i is axis i, the last
    /// entry applies to the axes beyond. Default one entry of [`AxisLimits::default`].
    #[serde(with = "axis_limits")]
    pub limits: [AxisLimits; MAX_AXES],
}

/// `[[safety.limits]]`: what one axis may measure and be commanded before SafeHold.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AxisLimits {
    /// Lowest allowed measured position \[m\]. Default −0.19 (P1 rig stroke −0.2 m).
    pub y_min_m: f64,
    /// Highest allowed measured position \[m\]. Default 0.19.
    pub y_max_m: f64,
    /// Largest allowed measured |P_L| \[Pa\]. Default 9.5e6 (95 % of the supply pressure).
    pub p_l_abs_max_pa: f64,
    /// Largest allowed |u| of a computed command \[V\] (a non-finite one always trips).
    /// Default 10 (the valve's input range).
    pub u_abs_max_v: f64,
}

impl Default for AxisLimits {
    fn default() -> Self {
        Self {
            y_min_m: -0.19,
            y_max_m: 0.19,
            p_l_abs_max_pa: 9.5e6,
            u_abs_max_v: 10.0,
        }
    }
}

/// `[[safety.limits]]` as a list of 1..=MAX_AXES tables ↔ one entry per axis.
mod axis_limits {
    use super::{AxisLimits, MAX_AXES};
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    /// Up to the last table that differs from the one before it (the last applies to the axes
    /// beyond it), so an effective config lists what a file would.
    pub fn serialize<S: Serializer>(v: &[AxisLimits; MAX_AXES], s: S) -> Result<S::Ok, S::Error> {
        let k = (1..MAX_AXES)
            .rev()
            .find(|&i| v[i] != v[i - 1])
            .map_or(1, |i| i + 1);
        serde::Serialize::serialize(&v[..k], s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<[AxisLimits; MAX_AXES], D::Error> {
        let v = Vec::<AxisLimits>::deserialize(d)?;
        if v.is_empty() || v.len() > MAX_AXES {
            return Err(D::Error::custom(format!(
                "needs 1 to {MAX_AXES} [[safety.limits]] tables (got {})",
                v.len()
            )));
        }
        Ok(core::array::from_fn(|i| v[i.min(v.len() - 1)]))
    }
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
            frozen_after_frames: 100,
            stale_after_cycles: 20,
            overrun_trip_after: 10,
            auto_rearm_after_s: 0.0,
            rearm_blend_s: 1.0,
            status_every_cycles: 100,
            limits: [AxisLimits::default(); MAX_AXES],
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
    /// `t_sample_ns` strictly below the last accepted frame's (an equal one is accepted).
    #[error("timestamp went backwards")]
    TimeBackwards,
    /// The values of an axis have not changed for `frozen_after_frames` frames.
    #[error("sensor frozen")]
    Frozen,
    /// The driver flags an axis's reading as invalid (`STATUS_SENSOR_FAULT`).
    #[error("reading flagged invalid by the driver")]
    Flagged,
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
    /// Sensor frozen.
    pub frozen: u64,
    /// Flagged invalid by the driver.
    pub flagged: u64,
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
            + self.frozen
            + self.flagged
    }

    /// The counts in the order of the status frame's `rejections` field.
    pub fn as_array(&self) -> [u64; 9] {
        [
            self.layout,
            self.non_finite,
            self.out_of_range,
            self.duplicate,
            self.out_of_order,
            self.jump,
            self.time_backwards,
            self.frozen,
            self.flagged,
        ]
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
            Rejection::Frozen => &mut self.frozen,
            Rejection::Flagged => &mut self.flagged,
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
    /// The values of the last frame that passed the range checks, and how many frames in a
    /// row have repeated them exactly.
    prev_values: [[u64; 3]; MAX_AXES],
    same_run: [u32; MAX_AXES],
    /// The highest `seq` delivered in order (accepted, or refused for its values only).
    seen: Option<u64>,
    /// The `axis_count` a frame must have (the config's `run.axes`; 0 = any in `1..=MAX_AXES`).
    axes: u32,
    /// The axis whose values refused the last frame (non-finite, out of range, flagged).
    refused_axis: Option<usize>,
    /// Frames refused per axis for that axis's values.
    axis_refused: [u32; MAX_AXES],
}

impl Validator {
    /// A validator that has accepted nothing yet and takes frames of any axis count in
    /// `1..=MAX_AXES`.
    pub fn new(cfg: SafetyConfig) -> Self {
        Self::with_axes(cfg, 0)
    }

    /// A validator that also refuses (as [`Rejection::Layout`]) a frame whose `axis_count` is
    /// not `axes` (0: any in `1..=MAX_AXES`).
    pub fn with_axes(cfg: SafetyConfig, axes: u32) -> Self {
        Self {
            axes,
            refused_axis: None,
            axis_refused: [0; MAX_AXES],
            cfg,
            last: None,
            in_a_row: 0,
            counts: RejectionCounts::default(),
            lost: 0,
            prev_values: [[u64::MAX; 3]; MAX_AXES],
            same_run: [0; MAX_AXES],
            seen: None,
        }
    }

    /// Check a frame; on acceptance it becomes the reference for the next one.
    pub fn check(&mut self, f: &SensorFrame) -> Result<(), Rejection> {
        self.refused_axis = None;
        let verdict = self.classify(f).and_then(|()| self.frozen(f));
        if let Some(i) = self.refused_axis {
            self.axis_refused[i] = self.axis_refused[i].saturating_add(1);
        }
        // Gaps in `seq` count as lost frames; a frame refused for its values (not its `seq`)
        // was delivered, so it closes the gap before it.
        let plausible_seq = match self.seen {
            Some(s) => f.seq > s && f.seq - s <= self.cfg.max_seq_jump,
            None => true,
        };
        match verdict {
            Ok(()) => {
                if let Some(s) = self.seen {
                    self.lost += f.seq - s - 1;
                }
                self.seen = Some(f.seq);
                self.last = Some((f.seq, f.t_sample_ns));
                self.in_a_row = 0;
                Ok(())
            }
            Err(r) => {
                if plausible_seq
                    && matches!(
                        r,
                        Rejection::NonFinite
                            | Rejection::OutOfRange
                            | Rejection::Frozen
                            | Rejection::Flagged
                    )
                {
                    if let Some(s) = self.seen {
                        self.lost += f.seq - s - 1;
                    }
                    self.seen = Some(f.seq);
                }
                self.counts.count(r);
                self.in_a_row = self.in_a_row.saturating_add(1);
                Err(r)
            }
        }
    }

    /// The axis whose values refused the last frame checked (non-finite, out of range,
    /// flagged: the first such axis), `None` if it was accepted or refused for its layout,
    /// sequence, time or a frozen sensor.
    pub fn refused_axis(&self) -> Option<usize> {
        self.refused_axis
    }

    /// Frames refused for axis `i`'s values so far.
    pub fn axis_refused(&self, i: usize) -> u32 {
        self.axis_refused.get(i).copied().unwrap_or(0)
    }

    fn classify(&mut self, f: &SensorFrame) -> Result<(), Rejection> {
        let count_ok = if self.axes == 0 {
            (1..=MAX_AXES as u32).contains(&f.axis_count)
        } else {
            f.axis_count == self.axes
        };
        if f.layout_version != LAYOUT_VERSION || !count_ok {
            return Err(Rejection::Layout);
        }
        let c = &self.cfg;
        let axes = &f.axes[..f.axis_count as usize];
        let first = |bad: &dyn Fn(&crate::wire::SensorAxis) -> bool| axes.iter().position(bad);
        if let Some(i) =
            first(&|a| !(a.y_m.is_finite() && a.p_l_pa.is_finite() && a.v_e_v.is_finite()))
        {
            self.refused_axis = Some(i);
            return Err(Rejection::NonFinite);
        }
        if let Some(i) = first(&|a| {
            a.y_m < c.y_min_m
                || a.y_m > c.y_max_m
                || a.p_l_pa.abs() > c.p_l_max_pa
                || a.v_e_v.abs() > c.v_e_max_v
        }) {
            self.refused_axis = Some(i);
            return Err(Rejection::OutOfRange);
        }
        if let Some(i) = first(&|a| a.status & STATUS_SENSOR_FAULT != 0) {
            self.refused_axis = Some(i);
            return Err(Rejection::Flagged);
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

    /// Frozen-sensor detection on a frame that passed the other checks: every channel of every
    /// active axis bit-identical to the previous such frame, `frozen_after_frames` times in a
    /// row.
    fn frozen(&mut self, f: &SensorFrame) -> Result<(), Rejection> {
        let n = f.axis_count as usize;
        let limit = self.cfg.frozen_after_frames;
        let mut frozen = None;
        for (i, (a, prev)) in f.axes[..n]
            .iter()
            .zip(self.prev_values.iter_mut())
            .enumerate()
        {
            let now = [a.y_m.to_bits(), a.p_l_pa.to_bits(), a.v_e_v.to_bits()];
            let run = &mut self.same_run[i];
            *run = if now == *prev {
                run.saturating_add(1)
            } else {
                0
            };
            *prev = now;
            if frozen.is_none() && limit > 0 && *run >= limit {
                frozen = Some(i);
            }
        }
        match frozen {
            Some(i) => {
                self.refused_axis = Some(i);
                Err(Rejection::Frozen)
            }
            None => Ok(()),
        }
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
        self.same_run = [0; MAX_AXES];
        self.seen = None;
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
                    f.layout_version = LAYOUT_VERSION + 1;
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
        let c = *v.counts();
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
        assert_eq!(c.as_array(), [2, 2, 1, 1, 1, 1, 1, 0, 0]);
        let mut flagged = frame(11, 2000);
        flagged.axes[0].status = STATUS_SENSOR_FAULT;
        assert_eq!(v.check(&flagged), Err(Rejection::Flagged));
        assert_eq!(v.counts().flagged, 1);
        assert_eq!(c.total(), 9);
        assert!(v.tripped(), "9 refusals in a row trip (trip_after = 5)");
        // A good frame resets the run. Frame 11 was delivered (refused for its values), so
        // only 12 is lost on the way to 13.
        assert_eq!(v.check(&frame(13, 3000)), Ok(()));
        assert!(!v.tripped());
        assert_eq!(v.lost(), 1);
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

    #[test]
    fn a_frozen_sensor_is_refused_after_the_configured_frames() {
        let cfg = SafetyConfig {
            frozen_after_frames: 4,
            trip_after: 2,
            ..Default::default()
        };
        let mut v = Validator::new(cfg);
        // Seq and time advance, values stay bit-identical: frames 1..=3 repeat the first
        // 3 times and pass, the 4th repeat is refused.
        for k in 0..4 {
            assert_eq!(v.check(&frame(k, k)), Ok(()), "frame {k}");
        }
        assert_eq!(v.check(&frame(4, 4)), Err(Rejection::Frozen));
        assert!(!v.tripped());
        assert_eq!(v.check(&frame(5, 5)), Err(Rejection::Frozen));
        assert!(v.tripped());
        let mut live = frame(6, 6);
        live.axes[0].y_m += 1e-6;
        assert_eq!(v.check(&live), Ok(()), "a changed value unfreezes");
        assert_eq!(v.counts().frozen, 2);
        assert_eq!(v.lost(), 0, "refused frames were delivered, not lost");
        let off = SafetyConfig {
            frozen_after_frames: 0,
            ..Default::default()
        };
        let mut v = Validator::new(off);
        for k in 0..1000 {
            assert_eq!(v.check(&frame(k, k)), Ok(()), "0 disables the check");
        }
    }

    #[test]
    fn an_equal_timestamp_is_accepted_an_earlier_one_refused() {
        let mut v = Validator::new(SafetyConfig::default());
        assert_eq!(v.check(&frame(1, 1000)), Ok(()));
        let mut f = frame(2, 1000);
        f.axes[0].y_m = 0.02;
        assert_eq!(v.check(&f), Ok(()), "same instant: a coarse clock");
        assert_eq!(v.check(&frame(3, 999)), Err(Rejection::TimeBackwards));
    }

    #[test]
    fn only_gaps_in_seq_count_as_lost() {
        let mut v = Validator::new(SafetyConfig::default());
        v.check(&frame(0, 0)).unwrap();
        let mut moved = frame(5, 5);
        moved.axes[0].y_m = 0.02;
        v.check(&moved).unwrap();
        assert_eq!(v.lost(), 4);
        let mut dup = frame(5, 6);
        dup.axes[0].y_m = 0.03;
        assert_eq!(v.check(&dup), Err(Rejection::Duplicate));
        let mut next = frame(6, 7);
        next.axes[0].y_m = 0.04;
        v.check(&next).unwrap();
        assert_eq!(v.lost(), 4);
    }

    #[test]
    fn reserved_bits_and_fields_set_by_a_peer_are_ignored() {
        use crate::wire::{STATUS_END_OF_RUN, STATUS_KNOWN_BITS};
        let mut v = Validator::new(SafetyConfig::default());
        let mut f = frame(1, 1000);
        f.axes[0].status = !STATUS_KNOWN_BITS;
        f.axes[0]._reserved = 0xdead_beef;
        assert_eq!(
            v.check(&f),
            Ok(()),
            "reserved bits and words are not judged"
        );
        let mut g = frame(2, 2000);
        g.axes[0].y_m = 0.02;
        g.axes[0].status = (1 << 31) | STATUS_END_OF_RUN;
        assert_eq!(v.check(&g), Ok(()));
        let mut h = frame(3, 3000);
        h.axes[0].y_m = 0.03;
        h.axes[0].status = (1 << 17) | STATUS_SENSOR_FAULT;
        assert_eq!(v.check(&h), Err(Rejection::Flagged));
    }
}
