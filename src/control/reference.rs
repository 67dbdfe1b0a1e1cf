//! Position references `y_d(t)` with their first three derivatives, for the NDO-SMC position
//! loop (docs/maths.md §2.5, §4.1 step 1, §4.3–4.4).
//!
//! The surface `S = ë + c₁ė + c₀e` needs `y_d`, `ẏ_d`, `ÿ_d`, and the term
//! `w = −y_d''' + c₁ë + c₀ė` needs the jerk `y_d'''` as well (docs/maths.md §2.5 eqs. 8–12, generalised
//! in §4.3). A step in any of the four is a step in `S` or `w`, i.e. a kick in `u`, so docs/maths.md
//! §4.1 step 1 asks for references of class C³. Every kind below says how smooth it is.
//!
//! # Kinds ([`ReferenceConfig`])
//!
//! | `kind` | `y_d(t)` | smoothness |
//! |---|---|---|
//! | `hold` | `y_m` | C^∞ |
//! | `point_to_point` | `from + (to − from)·s(τ)`, `τ = (t − start)/T` clamped to [0, 1] | `septic`: C³; `quintic`: C² |
//! | `sine` | `offset + A·b(t)·sin(2πf(t − start))` for `t ≥ start`, `offset` before | C³ with `fade_in_s > 0`; velocity steps by `2πfA` at `start` without |
//! | `segments` | moves one after another, each followed by a hold | as the profiles used |
//! | `sum` | the sum of its `parts` | the least smooth part |
//! | `table` | a CSV file, linearly interpolated (see below) | C⁰ in each of the four columns |
//!
//! Profiles ([`Profile`]), with `s(0) = 0`, `s(1) = 1`:
//! * `septic` (default): `s = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`. `s′`, `s″`, `s‴` vanish at both ends, so
//!   position, velocity, acceleration and jerk are continuous (C³); the snap steps.
//! * `quintic`: `s = 10τ³ − 15τ⁴ + 6τ⁵` (the docs/maths.md §4.4 example's profile). `s′`, `s″` vanish at
//!   both ends but `s‴(0) = s‴(1) = 60`: the **jerk steps** by `60·(to − from)/T³` at the start
//!   and at the end of the move (C² only), which is a step of the same size in `w`.
//!
//! The sine's fade-in multiplies the amplitude by the septic blend `b(t) = s((t − start)/F)`
//! over `[start, start + F]` (1 afterwards), so `b`, `ḃ`, `b̈`, `b⃛` are 0 at `start` and
//! `1, 0, 0, 0` at `start + F`; position..jerk are continuous at both (C³). Its derivatives are
//! exact, by the product rule. The phase is 0 at `start`.
//!
//! # The docs/maths.md §4.4 example
//!
//! "quintic 0→50 mm in 1 s, hold, then ±20 mm at 0.5 Hz from t = 4 s", with the septic profile
//! and a 1 s fade-in so that the reference is C³ throughout (the literal example has a jerk
//! step of 3 m/s³ at 0 s and 1 s, and an unfaded sine has a velocity step of 63 mm/s at 4 s):
//!
//! ```toml
//! [reference]
//! kind = "sum"
//!
//! [[reference.parts]]
//! kind = "point_to_point"
//! from_m = 0.0
//! to_m = 0.05
//! start_s = 0.0
//! duration_s = 1.0
//! # profile = "quintic"   # docs/maths.md's literal profile (jerk steps, see above)
//!
//! [[reference.parts]]
//! kind = "sine"
//! offset_m = 0.0
//! amplitude_m = 0.02
//! frequency_hz = 0.5
//! start_s = 4.0
//! fade_in_s = 1.0
//! ```
//!
//! A `segments` programme: start at 0, go to 50 mm in 1 s, hold 2 s, back to 10 mm in 0.5 s:
//!
//! ```toml
//! kind = "segments"
//! start_m = 0.0
//! start_s = 0.5          # optional, default 0: when the first move starts
//! segments = [
//!     { to_m = 0.05, duration_s = 1.0, hold_s = 2.0 },
//!     { to_m = 0.01, duration_s = 0.5, profile = "quintic" },
//! ]
//! ```
//!
//! # CSV tables (`kind = "table"`, `path = "…"`)
//!
//! `path` is relative to the `base_dir` given to [`ReferenceConfig::build`] (normally the
//! config file's directory); an absolute path is used as is. The file is plain CSV, parsed with
//! `std` only:
//! * Fields are split on `,` and trimmed. Blank lines and lines whose first non-blank character
//!   is `#` are ignored (a leading UTF-8 byte-order mark is skipped). There is no quoting.
//! * The first other line is the header. It names the columns, in any order: `t_s` and `y_m`
//!   are required, `y_dot_m_s`, `y_ddot_m_s2`, `y_dddot_m_s3` are optional. Any other name is
//!   an error ([`ReferenceError::UnknownColumn`]).
//! * Every further line is a row with one finite number per column; `t_s` strictly increasing.
//!   At least 2 rows, or 3 when a derivative column has to be computed.
//! * A missing derivative column is computed from the previous one (`y_dot_m_s` from `y_m`,
//!   `y_ddot_m_s2` from `y_dot_m_s`, `y_dddot_m_s3` from `y_ddot_m_s2`) by finite differences:
//!   the derivative of the polynomial through the five nearest rows, i.e. the five-point
//!   central difference `(y_{i−2} − 8y_{i−1} + 8y_{i+1} − y_{i+2})/(12h)` on a uniform grid
//!   (its non-uniform generalisation otherwise), one-sided at the first and last two rows.
//!   It is exact for polynomials up to degree 4. Each stage amplifies noise and rounding by
//!   about `1/h`, so a file that relies on this must be **densely sampled and smooth** (e.g.
//!   written by a program with full-precision numbers at ≤ 1 ms; a computed jerk from a
//!   position quantised to 1 µm at 1 ms would be noise of order 1e3 m/s³); give the derivative
//!   columns explicitly when they are known.
//! * Evaluation interpolates each column linearly between rows. Before the first row the
//!   sample is the first row's `y_m` at rest (derivatives 0), after the last row the last
//!   row's `y_m` at rest, so the file should begin and end at rest.
//!
//! # Evaluation
//!
//! [`ReferenceConfig::build`] validates the configuration, reads any CSV file (the only I/O in
//! this module) and flattens nested `sum`s and `segments` into one flat list of primitive
//! parts (a constant, move sequences, sines, tables). [`Reference::at`] sums over that list:
//! no allocation, no I/O, no clock. A non-finite time (NaN or ±∞) gives [`RefSample::NAN`];
//! the caller must check ([`RefSample::is_finite`]) rather than feed it to the controller.

// This file holds `RefSample` and `Reference` (evaluation); `config` the configuration, its
// validation and `ReferenceConfig::build`; `parts` the moves and sines a programme is
// flattened into; `table` the CSV tables; `profile` the shapes `s(τ)` and the septic blend.
mod config;
mod parts;
mod profile;
mod table;

pub use config::{ReferenceConfig, ReferenceError, Segment};
pub use profile::Profile;

use parts::Part;

/// The reference and its first three time derivatives at one instant (docs/maths.md §4.1 step 1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefSample {
    /// Position `y_d` \[m\].
    pub y_m: f64,
    /// Velocity `ẏ_d` [m/s].
    pub y_dot_m_s: f64,
    /// Acceleration `ÿ_d` [m/s²].
    pub y_ddot_m_s2: f64,
    /// Jerk `y_d'''` [m/s³].
    pub y_dddot_m_s3: f64,
}

impl RefSample {
    /// All four channels NaN: what [`Reference::at`] returns for a non-finite time.
    pub const NAN: Self = Self {
        y_m: f64::NAN,
        y_dot_m_s: f64::NAN,
        y_ddot_m_s2: f64::NAN,
        y_dddot_m_s3: f64::NAN,
    };

    /// Standing still at `y_m`.
    #[inline]
    pub const fn at_rest(y_m: f64) -> Self {
        Self {
            y_m,
            y_dot_m_s: 0.0,
            y_ddot_m_s2: 0.0,
            y_dddot_m_s3: 0.0,
        }
    }

    /// True when every channel is a finite number.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.y_m.is_finite()
            && self.y_dot_m_s.is_finite()
            && self.y_ddot_m_s2.is_finite()
            && self.y_dddot_m_s3.is_finite()
    }

    /// This sample plus an offset that starts at `offset_m` at `t_s = 0` and fades to zero at
    /// `t_s = fade_s` along the septic blend, so the sum stays C³ (`1 − s(t/fade_s)` times the
    /// offset, with its three derivatives). The reference of a re-arm: it starts at the
    /// measured position and joins the programme (docs/design.md §4, "no jump"). `fade_s <= 0` keeps
    /// the whole offset for good (the programme is shifted, as [`Reference::starting_at`]).
    #[inline]
    pub fn with_fading_offset(mut self, offset_m: f64, t_s: f64, fade_s: f64) -> Self {
        if fade_s <= 0.0 {
            self.y_m += offset_m;
            return self;
        }
        let (s, [d1, d2, d3]) = septic_blend(t_s, fade_s);
        self.y_m += offset_m * (1.0 - s);
        self.y_dot_m_s -= offset_m * d1 / fade_s;
        self.y_ddot_m_s2 -= offset_m * d2 / (fade_s * fade_s);
        self.y_dddot_m_s3 -= offset_m * d3 / (fade_s * fade_s * fade_s);
        self
    }

    /// The septic crossfade from `old` to `new` (docs/parameters.md): `new + w·(old − new)`
    /// with `w = 1 − s(τ)`, `s` the septic blend of the sine's fade-in and the re-arm's offset
    /// ([`RefSample::with_fading_offset`]), `τ = t_s/fade_s` clamped to [0, 1], and its three
    /// derivatives by the product rule. `w` is 1 with `w′ = w″ = w‴ = 0` at `τ = 0` and 0 with
    /// the same at `τ = 1`, so the blended reference is C³ where both are. Pure.
    #[inline]
    pub fn crossfade(old: Self, new: Self, t_s: f64, fade_s: f64) -> Self {
        if fade_s <= 0.0 || t_s >= fade_s {
            return new;
        }
        let (s, [d1, d2, d3]) = septic_blend(t_s, fade_s);
        let w = 1.0 - s;
        let (w1, w2, w3) = (
            -d1 / fade_s,
            -d2 / (fade_s * fade_s),
            -d3 / (fade_s * fade_s * fade_s),
        );
        let d = [
            old.y_m - new.y_m,
            old.y_dot_m_s - new.y_dot_m_s,
            old.y_ddot_m_s2 - new.y_ddot_m_s2,
            old.y_dddot_m_s3 - new.y_dddot_m_s3,
        ];
        Self {
            y_m: new.y_m + w * d[0],
            y_dot_m_s: new.y_dot_m_s + w1 * d[0] + w * d[1],
            y_ddot_m_s2: new.y_ddot_m_s2 + w2 * d[0] + 2.0 * w1 * d[1] + w * d[2],
            y_dddot_m_s3: new.y_dddot_m_s3
                + w3 * d[0]
                + 3.0 * w2 * d[1]
                + 3.0 * w1 * d[2]
                + w * d[3],
        }
    }

    #[inline]
    fn accumulate(&mut self, o: Self) {
        self.y_m += o.y_m;
        self.y_dot_m_s += o.y_dot_m_s;
        self.y_ddot_m_s2 += o.y_ddot_m_s2;
        self.y_dddot_m_s3 += o.y_dddot_m_s3;
    }
}

/// The septic blend `s(τ)`, `τ = t_s/fade_s` clamped to [0, 1], and its three derivatives in
/// `τ` (the sine's fade-in, the re-arm's offset and a change's crossfade share it).
#[inline]
fn septic_blend(t_s: f64, fade_s: f64) -> (f64, [f64; 3]) {
    let tau = (t_s / fade_s).clamp(0.0, 1.0);
    let u = 1.0 - tau;
    let p = Profile::Septic;
    let s = if tau <= 0.5 {
        p.s_lower_half(tau)
    } else {
        1.0 - p.s_lower_half(u)
    };
    (s, p.derivatives(tau, u))
}

/// An evaluable reference: a constant plus a flat list of primitive parts. Built by
/// [`ReferenceConfig::build`] (or [`Reference::constant`]); evaluated by [`Reference::at`].
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// The constant parts (holds, constant sines, empty `segments`) plus any `with_offset`.
    offset_m: f64,
    parts: Vec<Part>,
}

impl Reference {
    /// A constant reference at `y_m` (e.g. "hold where the piston is").
    pub fn constant(y_m: f64) -> Self {
        Self {
            offset_m: y_m,
            parts: Vec::new(),
        }
    }

    /// The reference and its first three derivatives at time `t_s` \[s\]. No allocation, no I/O.
    ///
    /// A non-finite `t_s` (NaN, ±∞) gives [`RefSample::NAN`]; the controller must detect it
    /// ([`RefSample::is_finite`]) and not act on it.
    #[inline]
    pub fn at(&self, t_s: f64) -> RefSample {
        if !t_s.is_finite() {
            return RefSample::NAN;
        }
        let mut r = RefSample::at_rest(self.offset_m);
        for p in &self.parts {
            r.accumulate(match p {
                Part::Path(m) => m.at(t_s),
                Part::Sine(s) => s.at(t_s),
                Part::Table(tb) => tb.at(t_s),
            });
        }
        r
    }

    /// The same reference shifted by the constant `offset_m` \[m\] (all of it, targets included;
    /// derivatives unchanged).
    pub fn with_offset(mut self, offset_m: f64) -> Self {
        self.offset_m += offset_m;
        self
    }

    /// The same reference shifted so that `at(t0_s).y_m == y0_m` (up to rounding): "start the
    /// reference at the measured position, no jump". Like [`Reference::with_offset`] it moves
    /// the whole trajectory, targets included. A non-finite `t0_s` or `y0_m` makes the whole
    /// reference NaN.
    pub fn starting_at(self, t0_s: f64, y0_m: f64) -> Self {
        let offset = y0_m - self.at(t0_s).y_m;
        self.with_offset(offset)
    }

    /// When the last motion ends \[s\]: the latest end of a move (for `segments`, of its last
    /// hold) or last table row, and at least 0. `None` if the reference contains an oscillating
    /// sine, which never ends. A constant gives `Some(0.0)`.
    pub fn duration_hint_s(&self) -> Option<f64> {
        let mut end = 0.0_f64;
        for p in &self.parts {
            match p {
                Part::Path(m) => end = end.max(m.end_s),
                Part::Sine(_) => return None,
                Part::Table(tb) => end = end.max(tb.t_s[tb.t_s.len() - 1]),
            }
        }
        Some(end)
    }
}

/// A reference that may change while running (docs/parameters.md): the programme in force
/// and the one before it, crossfaded ([`RefSample::crossfade`]) over a whole number of samples
/// after a change, so position, velocity, acceleration and jerk never step.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveReference {
    active: Reference,
    previous: Reference,
    /// The crossfade: from sample `seq0`, over `n` samples (`n = 0`: none).
    seq0: u64,
    n: u64,
}

impl LiveReference {
    /// `r` in force, no crossfade. Allocates (a copy of `r`); not real-time.
    pub fn new(r: Reference) -> Self {
        Self {
            previous: r.clone(),
            active: r,
            seq0: 0,
            n: 0,
        }
    }

    /// The programme in force.
    pub fn active(&self) -> &Reference {
        &self.active
    }

    /// The reference of sample `seq` at time `t_s` (the caller's clock: `seq·T_s`, or the
    /// time since a re-arm); during a crossfade, blended from the previous programme by
    /// `(seq − seq0)/n`, `T_s` = `sample_period_s`. No allocation. Real-time path.
    #[inline]
    pub fn at(&self, seq: u64, t_s: f64, sample_period_s: f64) -> RefSample {
        let new = self.active.at(t_s);
        if self.n == 0 || seq < self.seq0 || seq - self.seq0 >= self.n {
            return new;
        }
        let k = (seq - self.seq0) as f64;
        let fade = self.n as f64;
        RefSample::crossfade(
            self.previous.at(t_s),
            new,
            k * sample_period_s,
            fade * sample_period_s,
        )
    }

    /// The crossfade taken by [`LiveReference::switch`] starts at sample `seq0` (when the
    /// sample is known only later than the switch). Real-time path.
    pub fn begin(&mut self, seq0: u64) {
        self.seq0 = seq0;
    }

    /// Samples of the crossfade left at sample `seq` (0: none). Real-time path.
    pub fn blend_left(&self, seq: u64) -> u64 {
        (self.seq0 + self.n)
            .saturating_sub(seq.max(self.seq0))
            .min(self.n)
    }

    /// Take `incoming` as the programme from sample `seq0` on, crossfaded over `n` samples
    /// from the one in force (a crossfade in progress is cut short: the programme in force
    /// becomes the one faded from). `incoming` is left holding the programme no longer needed,
    /// for the caller to drop off the real-time thread. No allocation, no free. Real-time path.
    pub fn switch(&mut self, incoming: &mut Reference, seq0: u64, n: u64) {
        std::mem::swap(&mut self.previous, incoming);
        std::mem::swap(&mut self.active, &mut self.previous);
        self.seq0 = seq0;
        self.n = n;
    }
}

#[cfg(test)]
mod tests;
