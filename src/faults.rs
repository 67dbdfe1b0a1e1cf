//! Fault injection : what the simulated plant does to its sensor frames, and
//! what the controller does to its own cycles, to exercise every detector of docs/design.md §4.
//!
//! When it runs: the plant asks [`SensorFaults::apply`] once per sample, after filling the
//! frame and before publishing it; the controller asks [`OverrunFaults::extra_ns`] once per
//! cycle. Both are pure (no I/O, no clock, no allocation after construction): a fault is a
//! window of samples `[at, at + frames)` in sample time `k·T_s`, so a run with faults is as
//! reproducible as one without.
//!
//! Faults come from `[[faults]]` tables in the config or `--fault kind@at[:frames[:magnitude]]`
//! on the command line of `ehactl plant`, `controller`, `demo` and `soak` (e.g.
//! `--fault nan@2s:10`, `--fault stop@3s`, `--fault overrun@2s:20:1500`).

use serde::{Deserialize, Serialize};

use crate::wire::{LAYOUT_VERSION, MAX_AXES, STATUS_SENSOR_FAULT, SensorFrame};

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The axis's position is NaN (a NaN burst).
    Nan,
    /// The axis's load pressure is +∞.
    Inf,
    /// The axis's position jumps by `magnitude` \[m\] (default 1 m: outside the range).
    Spike,
    /// The axis's values stay those of the fault's first sample (`seq` still advances).
    Freeze,
    /// `seq` goes back by `magnitude` (default 10).
    SeqBack,
    /// `seq` repeats the previous frame's.
    Duplicate,
    /// `seq` jumps ahead by `magnitude` (default 1000).
    SeqJump,
    /// `t_sample_ns` goes back by `magnitude` ns (default 1e6) from the previous frame's.
    TimeBack,
    /// `layout_version` is wrong.
    Layout,
    /// The driver flags the axis's reading as invalid (`STATUS_SENSOR_FAULT`).
    Flag,
    /// The frame is not published.
    Drop,
    /// The frame is published `magnitude` µs late (default 3000; timer and triggered modes).
    Delay,
    /// No frame is published from `at_s` on (timer and triggered modes).
    Stop,
    /// Controller side: each cycle's compute takes `magnitude` µs longer (default 1500), to
    /// exercise the overrun policy and the overrun trip.
    Overrun,
}

impl FaultKind {
    /// The kind's `magnitude` when the config gives none (0).
    pub fn default_magnitude(self) -> f64 {
        match self {
            Self::Spike => 1.0,
            Self::SeqBack => 10.0,
            Self::SeqJump => 1000.0,
            Self::TimeBack => 1e6,
            Self::Delay => 3000.0,
            Self::Overrun => 1500.0,
            _ => 0.0,
        }
    }

    /// Faults that need the wall clock (not allowed in lockstep, which has none).
    pub fn needs_clock(self) -> bool {
        matches!(self, Self::Delay | Self::Stop | Self::Overrun)
    }

    const NAMES: [(&'static str, FaultKind); 14] = [
        ("nan", Self::Nan),
        ("inf", Self::Inf),
        ("spike", Self::Spike),
        ("freeze", Self::Freeze),
        ("seq_back", Self::SeqBack),
        ("duplicate", Self::Duplicate),
        ("seq_jump", Self::SeqJump),
        ("time_back", Self::TimeBack),
        ("layout", Self::Layout),
        ("flag", Self::Flag),
        ("drop", Self::Drop),
        ("delay", Self::Delay),
        ("stop", Self::Stop),
        ("overrun", Self::Overrun),
    ];
}

/// `[[faults]]`: one injected fault.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// What it does.
    pub kind: FaultKind,
    /// When it starts, in sample time \[s\].
    pub at_s: f64,
    /// How many samples (or cycles) it lasts. Default 1; ignored by `stop`.
    #[serde(default = "one")]
    pub frames: u64,
    /// Kind-specific size (see [`FaultKind`]); 0 = the kind's default.
    #[serde(default)]
    pub magnitude: f64,
    /// The axis it hits (value faults). Default 0.
    #[serde(default)]
    pub axis: u32,
}

fn one() -> u64 {
    1
}

/// Why a `--fault` argument could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultParseError {
    /// Not `kind@at[:frames[:magnitude]]`.
    #[error("`{0}`: expected kind@at[:frames[:magnitude]], e.g. nan@2s:10")]
    Shape(String),
    /// Unknown kind.
    #[error("`{0}`: unknown fault kind (one of {1})")]
    Kind(String, String),
    /// A number could not be read.
    #[error("`{0}`: {1}")]
    Number(String, String),
}

impl FaultSpec {
    /// The `kind@at_s:frames:magnitude` text [`FaultSpec::parse`] reads back (the command
    /// line's form: axis 0).
    pub fn to_text(&self) -> String {
        let name = FaultKind::NAMES
            .iter()
            .find(|(_, k)| *k == self.kind)
            .map_or("?", |(n, _)| n);
        format!("{name}@{}:{}:{}", self.at_s, self.frames, self.magnitude)
    }

    /// Parse `kind@at[:frames[:magnitude]]`; `at` is read by `parse_time` (e.g. `2s`).
    pub fn parse(
        s: &str,
        parse_time: impl Fn(&str) -> Result<f64, String>,
    ) -> Result<Self, FaultParseError> {
        let (kind, rest) = s
            .split_once('@')
            .ok_or_else(|| FaultParseError::Shape(s.into()))?;
        let kind = FaultKind::NAMES
            .iter()
            .find(|(n, _)| *n == kind)
            .map(|(_, k)| *k)
            .ok_or_else(|| {
                let all: Vec<_> = FaultKind::NAMES.iter().map(|(n, _)| *n).collect();
                FaultParseError::Kind(kind.into(), all.join(", "))
            })?;
        let mut parts = rest.split(':');
        let at = parts.next().unwrap_or_default();
        let at_s = parse_time(at).map_err(|e| FaultParseError::Number(s.into(), e))?;
        let num = |p: Option<&str>| -> Result<Option<f64>, FaultParseError> {
            p.map(|x| {
                x.parse::<f64>()
                    .map_err(|e| FaultParseError::Number(s.into(), format!("{x}: {e}")))
            })
            .transpose()
        };
        let frames = num(parts.next())?.unwrap_or(1.0);
        let magnitude = num(parts.next())?.unwrap_or(0.0);
        if parts.next().is_some() || frames < 1.0 || frames.fract() != 0.0 {
            return Err(FaultParseError::Shape(s.into()));
        }
        Ok(Self {
            kind,
            at_s,
            frames: frames as u64,
            magnitude,
            axis: 0,
        })
    }

    /// The magnitude to use (the kind's default for 0).
    pub fn magnitude(&self) -> f64 {
        if self.magnitude == 0.0 {
            self.kind.default_magnitude()
        } else {
            self.magnitude
        }
    }

    /// A message for each thing wrong with it, with the key it concerns.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            out.push(("at_s", format!("must be >= 0 (got {})", self.at_s)));
        }
        if self.frames < 1 {
            out.push(("frames", "must be >= 1".to_string()));
        }
        if !self.magnitude.is_finite() || self.magnitude < 0.0 {
            out.push((
                "magnitude",
                format!("must be >= 0 (got {})", self.magnitude),
            ));
        }
        if self.axis as usize >= MAX_AXES {
            out.push(("axis", format!("must be < {MAX_AXES} (got {})", self.axis)));
        }
        out
    }
}

/// Faults planned per run: at most this many of each side.
pub const MAX_FAULTS: usize = 16;

/// What the plant does with a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Publish {
    /// Publish it now.
    Now,
    /// Publish it this many ns late.
    Late(u64),
    /// Do not publish it.
    Never,
}

#[derive(Clone, Copy, Debug)]
struct Window {
    spec: FaultSpec,
    from: u64,
    to: u64,
}

fn windows(
    specs: &[FaultSpec],
    ts: f64,
    controller_side: bool,
) -> ([Option<Window>; MAX_FAULTS], usize) {
    let mut out = [None; MAX_FAULTS];
    let mut n = 0;
    for s in specs
        .iter()
        .filter(|s| (s.kind == FaultKind::Overrun) == controller_side)
        .take(MAX_FAULTS)
    {
        let from = (s.at_s / ts).round() as u64;
        let to = if s.kind == FaultKind::Stop {
            u64::MAX
        } else {
            from.saturating_add(s.frames)
        };
        out[n] = Some(Window { spec: *s, from, to });
        n += 1;
    }
    (out, n)
}

/// The plant's faults.
#[derive(Clone, Copy, Debug)]
pub struct SensorFaults {
    windows: [Option<Window>; MAX_FAULTS],
    frozen: [Option<[f64; 3]>; MAX_FAULTS],
    prev_seq: u64,
    prev_t_ns: u64,
    injected: u64,
}

impl SensorFaults {
    /// The sensor-side faults of `specs` at sample period `ts` \[s\] (overruns are ignored here).
    pub fn new(specs: &[FaultSpec], ts: f64) -> Self {
        Self {
            windows: windows(specs, ts, false).0,
            frozen: [None; MAX_FAULTS],
            prev_seq: 0,
            prev_t_ns: 0,
            injected: 0,
        }
    }

    /// True when any planned fault needs the wall clock.
    pub fn need_clock(&self) -> bool {
        self.windows
            .iter()
            .flatten()
            .any(|w| w.spec.kind.needs_clock())
    }

    /// Frames a fault changed or withheld so far.
    pub fn injected(&self) -> u64 {
        self.injected
    }

    /// Apply the faults active at sample `k` to its frame (filled honestly by the caller) and
    /// say when to publish it.
    pub fn apply(&mut self, k: u64, f: &mut SensorFrame) -> Publish {
        let mut publish = Publish::Now;
        let (honest_seq, honest_t) = (f.seq, f.t_sample_ns);
        let mut hit = false;
        for (w, frozen) in self.windows.iter().zip(self.frozen.iter_mut()) {
            let Some(w) = w else { continue };
            if k < w.from || k >= w.to {
                continue;
            }
            hit = true;
            let a = &mut f.axes[(w.spec.axis as usize).min(MAX_AXES - 1)];
            let m = w.spec.magnitude();
            match w.spec.kind {
                FaultKind::Nan => a.y_m = f64::NAN,
                FaultKind::Inf => a.p_l_pa = f64::INFINITY,
                FaultKind::Spike => a.y_m += m,
                FaultKind::Freeze => {
                    let v = frozen.get_or_insert([a.y_m, a.p_l_pa, a.v_e_v]);
                    [a.y_m, a.p_l_pa, a.v_e_v] = *v;
                }
                FaultKind::SeqBack => f.seq = f.seq.saturating_sub(m as u64),
                FaultKind::Duplicate => f.seq = self.prev_seq,
                FaultKind::SeqJump => f.seq = f.seq.saturating_add(m as u64),
                FaultKind::TimeBack => f.t_sample_ns = self.prev_t_ns.saturating_sub(m as u64),
                FaultKind::Layout => f.layout_version = LAYOUT_VERSION + 1,
                FaultKind::Flag => a.status |= STATUS_SENSOR_FAULT,
                FaultKind::Drop | FaultKind::Stop => publish = Publish::Never,
                FaultKind::Delay => {
                    if publish == Publish::Now {
                        publish = Publish::Late((m * 1e3) as u64);
                    }
                }
                FaultKind::Overrun => {}
            }
        }
        if hit {
            self.injected += 1;
        }
        self.prev_seq = honest_seq;
        self.prev_t_ns = honest_t;
        publish
    }
}

/// The controller's injected overruns.
#[derive(Clone, Copy, Debug)]
pub struct OverrunFaults {
    windows: [Option<Window>; MAX_FAULTS],
}

impl OverrunFaults {
    /// The `overrun` faults of `specs` at sample period `ts` \[s\].
    pub fn new(specs: &[FaultSpec], ts: f64) -> Self {
        Self {
            windows: windows(specs, ts, true).0,
        }
    }

    /// Extra compute time \[ns\] to add to the cycle answering sample `seq`.
    pub fn extra_ns(&self, seq: u64) -> u64 {
        self.windows
            .iter()
            .flatten()
            .filter(|w| (w.from..w.to).contains(&seq))
            .map(|w| (w.spec.magnitude() * 1e3) as u64)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secs(s: &str) -> Result<f64, String> {
        s.trim_end_matches('s').parse().map_err(|e| format!("{e}"))
    }

    fn frame(k: u64) -> SensorFrame {
        let mut f = SensorFrame::zeroed();
        f.axis_count = 1;
        f.seq = k;
        f.t_sample_ns = 1_000_000 * k;
        f.axes[0].y_m = k as f64 * 1e-4;
        f
    }

    #[test]
    fn parses_the_command_line_form() {
        let f = FaultSpec::parse("nan@2s:10", secs).unwrap();
        assert_eq!(
            (f.kind, f.at_s, f.frames, f.magnitude),
            (FaultKind::Nan, 2.0, 10, 0.0)
        );
        let f = FaultSpec::parse("overrun@1.5s:20:1500", secs).unwrap();
        assert_eq!(
            (f.kind, f.frames, f.magnitude()),
            (FaultKind::Overrun, 20, 1500.0)
        );
        assert_eq!(FaultSpec::parse("stop@3s", secs).unwrap().frames, 1);
        assert!(matches!(
            FaultSpec::parse("nan", secs),
            Err(FaultParseError::Shape(_))
        ));
        assert!(matches!(
            FaultSpec::parse("boom@1s", secs),
            Err(FaultParseError::Kind(..))
        ));
        assert!(matches!(
            FaultSpec::parse("nan@xs", secs),
            Err(FaultParseError::Number(..))
        ));
        assert!(FaultSpec::parse("nan@1s:0", secs).is_err());
    }

    #[test]
    fn each_kind_changes_exactly_its_window() {
        let ts = 1e-3;
        let spec = |kind, frames| FaultSpec {
            kind,
            at_s: 0.005,
            frames,
            magnitude: 0.0,
            axis: 0,
        };
        for kind in [
            FaultKind::Nan,
            FaultKind::Inf,
            FaultKind::Spike,
            FaultKind::Freeze,
            FaultKind::SeqBack,
            FaultKind::Duplicate,
            FaultKind::SeqJump,
            FaultKind::TimeBack,
            FaultKind::Layout,
            FaultKind::Flag,
            FaultKind::Drop,
            FaultKind::Delay,
        ] {
            let mut p = SensorFaults::new(&[spec(kind, 3)], ts);
            for k in 0..12 {
                let honest = frame(k);
                let mut f = honest;
                let publish = p.apply(k, &mut f);
                let inside = (5..8).contains(&k);
                let changed = f.seq != honest.seq
                    || f.t_sample_ns != honest.t_sample_ns
                    || f.layout_version != honest.layout_version
                    || f.axes[0].y_m.to_bits() != honest.axes[0].y_m.to_bits()
                    || f.axes[0].p_l_pa.to_bits() != honest.axes[0].p_l_pa.to_bits()
                    || f.axes[0].status != honest.axes[0].status
                    || publish != Publish::Now;
                // A frozen sensor's first frame is still the honest one.
                let expect = inside && !(kind == FaultKind::Freeze && k == 5);
                assert_eq!(changed, expect, "{kind:?} at {k}");
            }
            assert_eq!(p.injected(), 3, "{kind:?}");
        }
        let mut p = SensorFaults::new(&[spec(FaultKind::Stop, 1)], ts);
        assert!(p.need_clock());
        let mut f = frame(1000);
        assert_eq!(p.apply(1000, &mut f), Publish::Never, "stop lasts");
    }

    #[test]
    fn overruns_are_the_controller_side() {
        let specs = [
            FaultSpec::parse("overrun@1s:3:200", secs).unwrap(),
            FaultSpec::parse("nan@1s", secs).unwrap(),
        ];
        let o = OverrunFaults::new(&specs, 1e-3);
        assert_eq!(o.extra_ns(999), 0);
        assert_eq!(o.extra_ns(1000), 200_000);
        assert_eq!(o.extra_ns(1002), 200_000);
        assert_eq!(o.extra_ns(1003), 0);
        let mut p = SensorFaults::new(&specs, 1e-3);
        let mut f = frame(1000);
        p.apply(1000, &mut f);
        assert!(f.axes[0].y_m.is_nan());
        assert!(!p.need_clock(), "the overrun is not the plant's");
    }
}
