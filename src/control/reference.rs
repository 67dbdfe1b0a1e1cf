//! Position references `y_d(t)` with their first three derivatives, for the NDO-SMC position
//! loop (`spec/math.md` §2.5, §4.1 step 1, §4.3–4.4).
//!
//! The surface `S = ë + c₁ė + c₀e` needs `y_d`, `ẏ_d`, `ÿ_d`, and the term
//! `w = −y_d''' + c₁ë + c₀ė` needs the jerk `y_d'''` as well (spec §2.5 eqs. 8–12, generalised
//! in §4.3). A step in any of the four is a step in `S` or `w`, i.e. a kick in `u`, so spec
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
//! * `quintic`: `s = 10τ³ − 15τ⁴ + 6τ⁵` (the spec §4.4 example's profile). `s′`, `s″` vanish at
//!   both ends but `s‴(0) = s‴(1) = 60`: the **jerk steps** by `60·(to − from)/T³` at the start
//!   and at the end of the move (C² only), which is a step of the same size in `w`.
//!
//! The sine's fade-in multiplies the amplitude by the septic blend `b(t) = s((t − start)/F)`
//! over `[start, start + F]` (1 afterwards), so `b`, `ḃ`, `b̈`, `b⃛` are 0 at `start` and
//! `1, 0, 0, 0` at `start + F`; position..jerk are continuous at both (C³). Its derivatives are
//! exact, by the product rule. The phase is 0 at `start`.
//!
//! # The spec §4.4 example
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
//! # profile = "quintic"   # the spec's literal profile (jerk steps, see above)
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

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The reference and its first three time derivatives at one instant (spec §4.1 step 1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefSample {
    /// Position `y_d` [m].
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
    /// measured position and joins the programme (DESIGN §4, "no jump"). `fade_s <= 0` keeps
    /// the whole offset for good (the programme is shifted, as [`Reference::starting_at`]).
    #[inline]
    pub fn with_fading_offset(mut self, offset_m: f64, t_s: f64, fade_s: f64) -> Self {
        if fade_s <= 0.0 {
            self.y_m += offset_m;
            return self;
        }
        let tau = (t_s / fade_s).clamp(0.0, 1.0);
        let u = 1.0 - tau;
        let p = Profile::Septic;
        let s = if tau <= 0.5 {
            p.s_lower_half(tau)
        } else {
            1.0 - p.s_lower_half(u)
        };
        let [d1, d2, d3] = p.derivatives(tau, u);
        self.y_m += offset_m * (1.0 - s);
        self.y_dot_m_s -= offset_m * d1 / fade_s;
        self.y_ddot_m_s2 -= offset_m * d2 / (fade_s * fade_s);
        self.y_dddot_m_s3 -= offset_m * d3 / (fade_s * fade_s * fade_s);
        self
    }

    #[inline]
    fn accumulate(&mut self, o: Self) {
        self.y_m += o.y_m;
        self.y_dot_m_s += o.y_dot_m_s;
        self.y_ddot_m_s2 += o.y_ddot_m_s2;
        self.y_dddot_m_s3 += o.y_dddot_m_s3;
    }
}

/// The normalised shape `s(τ)`, `τ ∈ [0, 1]`, of a move (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// `10τ³ − 15τ⁴ + 6τ⁵`: C². Velocity and acceleration are 0 at both ends, but the jerk
    /// steps by `60·Δ/T³` at the start and the end of the move.
    Quintic,
    /// `35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷`: C³. Velocity, acceleration and jerk are 0 at both ends.
    #[default]
    Septic,
}

impl Profile {
    /// `s(τ)` for `τ ∈ [0, ½]`, in Horner form. Both profiles are point-symmetric,
    /// `s(1 − τ) = 1 − s(τ)`, so the upper half is evaluated as `1 − s(1 − τ)`, which is exact
    /// at `τ = 1` and keeps the rounding small near both ends.
    #[inline]
    fn s_lower_half(self, tau: f64) -> f64 {
        match self {
            Self::Quintic => tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
            Self::Septic => {
                let t2 = tau * tau;
                t2 * t2 * (35.0 + tau * (-84.0 + tau * (70.0 - 20.0 * tau)))
            }
        }
    }

    /// `[s′, s″, s‴]` at `τ`, with `u = 1 − τ`, in factored form:
    /// quintic `30τ²u²`, `60τu(u − τ)`, `60(1 − 6τu)`;
    /// septic `140τ³u³`, `420τ²u²(u − τ)`, `840τu(1 − 5τu)`.
    #[inline]
    fn derivatives(self, tau: f64, u: f64) -> [f64; 3] {
        let tu = tau * u;
        match self {
            Self::Quintic => [
                30.0 * tu * tu,
                60.0 * tu * (u - tau),
                60.0 * (1.0 - 6.0 * tu),
            ],
            Self::Septic => [
                140.0 * tu * tu * tu,
                420.0 * tu * tu * (u - tau),
                840.0 * tu * (1.0 - 5.0 * tu),
            ],
        }
    }
}

/// One move of a [`ReferenceConfig::Segments`] programme.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Where the move ends [m].
    pub to_m: f64,
    /// How long the move takes [s] (> 0).
    pub duration_s: f64,
    /// How long to stand still at `to_m` before the next move starts [s] (≥ 0). Default 0.
    #[serde(default)]
    pub hold_s: f64,
    /// The move's shape. Default `septic`.
    #[serde(default)]
    pub profile: Profile,
}

/// A reference as written in a config file (see the module docs for the TOML form).
///
/// Build it into an evaluable [`Reference`] with [`ReferenceConfig::build`], which validates
/// every number (finite; durations > 0; holds, fades and frequencies ≥ 0) and reads tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// A constant position.
    Hold {
        /// The position [m].
        y_m: f64,
    },
    /// One move from `from_m` (for `t ≤ start_s`) to `to_m` (for `t ≥ start_s + duration_s`).
    PointToPoint {
        /// Position before the move [m].
        from_m: f64,
        /// Position after the move [m].
        to_m: f64,
        /// When the move starts [s].
        start_s: f64,
        /// How long it takes [s] (> 0).
        duration_s: f64,
        /// The shape. Default `septic` (C³); `quintic` is C² (jerk steps at both ends).
        #[serde(default)]
        profile: Profile,
    },
    /// `offset + A·b(t)·sin(2πf(t − start))` from `start_s` on, `offset` before; `b` is the
    /// septic fade-in blend over `fade_in_s` (1 when `fade_in_s = 0`).
    Sine {
        /// Centre position [m].
        offset_m: f64,
        /// Amplitude `A` [m] (the sign flips the phase).
        amplitude_m: f64,
        /// Frequency `f` [Hz] (≥ 0).
        frequency_hz: f64,
        /// When the oscillation starts (phase 0) [s].
        start_s: f64,
        /// Length of the C³ amplitude fade-in [s] (≥ 0). Default 0: no fade, so the velocity
        /// steps by `2πfA` at `start_s`.
        #[serde(default)]
        fade_in_s: f64,
    },
    /// A programme of moves: from `start_m`, each segment moves to its `to_m` and then holds
    /// for its `hold_s`; the next segment starts when the hold ends.
    Segments {
        /// Position before the first move [m].
        start_m: f64,
        /// When the first move starts [s]. Default 0.
        #[serde(default)]
        start_s: f64,
        /// The moves, in order (may be empty: a constant `start_m`).
        segments: Vec<Segment>,
    },
    /// The sum of `parts` (e.g. a point-to-point move plus a faded sine). Empty: zero.
    Sum {
        /// The summands.
        parts: Vec<ReferenceConfig>,
    },
    /// A CSV file (format in the module docs), read by [`ReferenceConfig::build`].
    Table {
        /// The file, relative to `build`'s `base_dir` unless absolute.
        path: String,
    },
}

/// Why a [`ReferenceConfig`] could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// A number in the configuration is out of range. `key` is the dotted path below the
    /// reference, e.g. `parts[0].duration_s`.
    #[error("reference key `{key}`: {message}")]
    Invalid {
        /// The offending key, e.g. `parts[1].segments[0].hold_s`.
        key: String,
        /// What is wrong, e.g. `must be > 0 (got -1)`.
        message: String,
    },
    /// The CSV file could not be read.
    #[error("reference table {}: {source}", path.display())]
    Read {
        /// The file, as resolved against `base_dir`.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A line of the CSV file could not be parsed (wrong field count, not a finite number,
    /// duplicated or missing header column).
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The 1-based line number in the file.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The header names a column this module does not know.
    #[error(
        "{}:{line}: unknown column `{name}` (expected t_s, y_m, y_dot_m_s, y_ddot_m_s2, y_dddot_m_s3)",
        path.display()
    )]
    UnknownColumn {
        /// The file.
        path: PathBuf,
        /// The 1-based line number of the header.
        line: usize,
        /// The unknown name.
        name: String,
    },
    /// A row's time is not strictly after the previous row's.
    #[error("{}:{line}: t_s = {t_s} is not after the previous row's {previous_s}", path.display())]
    NonMonotonicTime {
        /// The file.
        path: PathBuf,
        /// The 1-based line number of the offending row.
        line: usize,
        /// Its time [s].
        t_s: f64,
        /// The previous row's time [s].
        previous_s: f64,
    },
    /// The file has too few data rows.
    #[error("{}: {rows} data row(s), need at least {min}", path.display())]
    TooFewRows {
        /// The file.
        path: PathBuf,
        /// How many data rows it has.
        rows: usize,
        /// How many are needed (2, or 3 when a derivative column is computed).
        min: usize,
    },
}

/// An evaluable reference: a constant plus a flat list of primitive parts. Built by
/// [`ReferenceConfig::build`] (or [`Reference::constant`]); evaluated by [`Reference::at`].
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// The constant parts (holds, constant sines, empty `segments`) plus any `with_offset`.
    offset_m: f64,
    parts: Vec<Part>,
}

/// A primitive part of a [`Reference`].
#[derive(Clone, Debug, PartialEq)]
enum Part {
    /// A sequence of moves (a point-to-point move or a `segments` programme).
    Path(MovePath),
    /// A (faded) sine.
    Sine(Sine),
    /// A CSV table.
    Table(Table),
}

/// Moves in time order; `start_m` before the first. Non-empty.
#[derive(Clone, Debug, PartialEq)]
struct MovePath {
    start_m: f64,
    moves: Vec<Move>,
    /// End of the last move's hold [s].
    end_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Move {
    start_s: f64,
    duration_s: f64,
    from_m: f64,
    to_m: f64,
    profile: Profile,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Sine {
    offset_m: f64,
    amplitude_m: f64,
    omega_rad_s: f64,
    start_s: f64,
    fade_in_s: f64,
}

/// Columns of a CSV table: `t_s` strictly increasing, `cols` = `[y, ẏ, ÿ, y⃛]`, all the same
/// length (≥ 2).
#[derive(Clone, Debug, PartialEq)]
struct Table {
    t_s: Vec<f64>,
    cols: [Vec<f64>; 4],
}

impl Move {
    /// `from` for `t ≤ start`, `to` for `t ≥ start + T`, the profile in between.
    #[inline]
    fn at(&self, t_s: f64) -> RefSample {
        let tau = (t_s - self.start_s) / self.duration_s;
        if tau <= 0.0 {
            return RefSample::at_rest(self.from_m);
        }
        if tau >= 1.0 {
            return RefSample::at_rest(self.to_m);
        }
        let u = 1.0 - tau;
        let delta = self.to_m - self.from_m;
        let y_m = if tau <= 0.5 {
            self.from_m + delta * self.profile.s_lower_half(tau)
        } else {
            self.to_m - delta * self.profile.s_lower_half(u)
        };
        let [d1, d2, d3] = self.profile.derivatives(tau, u);
        let k1 = delta / self.duration_s;
        let k2 = k1 / self.duration_s;
        let k3 = k2 / self.duration_s;
        RefSample {
            y_m,
            y_dot_m_s: k1 * d1,
            y_ddot_m_s2: k2 * d2,
            y_dddot_m_s3: k3 * d3,
        }
    }
}

impl MovePath {
    #[inline]
    fn at(&self, t_s: f64) -> RefSample {
        // Index of the first move that has not started; the one before it is active (or held).
        let k = self.moves.partition_point(|m| m.start_s <= t_s);
        match k.checked_sub(1) {
            None => RefSample::at_rest(self.start_m),
            Some(i) => self.moves[i].at(t_s),
        }
    }
}

impl Sine {
    /// `offset + A·b·g` with `g = sin(ω(t − start))`; derivatives by the product rule.
    #[inline]
    fn at(&self, t_s: f64) -> RefSample {
        let tp = t_s - self.start_s;
        if tp <= 0.0 {
            return RefSample::at_rest(self.offset_m);
        }
        let w = self.omega_rad_s;
        let (sn, cs) = (w * tp).sin_cos();
        let g = [sn, w * cs, -w * w * sn, -w * w * w * cs];
        let b = if tp < self.fade_in_s {
            let f = self.fade_in_s;
            let tau = tp / f;
            let u = 1.0 - tau;
            let s = if tau <= 0.5 {
                Profile::Septic.s_lower_half(tau)
            } else {
                1.0 - Profile::Septic.s_lower_half(u)
            };
            let [d1, d2, d3] = Profile::Septic.derivatives(tau, u);
            [s, d1 / f, d2 / (f * f), d3 / (f * f * f)]
        } else {
            [1.0, 0.0, 0.0, 0.0]
        };
        let a = self.amplitude_m;
        RefSample {
            y_m: self.offset_m + a * (b[0] * g[0]),
            y_dot_m_s: a * (b[1] * g[0] + b[0] * g[1]),
            y_ddot_m_s2: a * (b[2] * g[0] + 2.0 * b[1] * g[1] + b[0] * g[2]),
            y_dddot_m_s3: a * (b[3] * g[0] + 3.0 * b[2] * g[1] + 3.0 * b[1] * g[2] + b[0] * g[3]),
        }
    }
}

impl Table {
    /// Linear interpolation of each column; the first/last `y` at rest outside the range.
    #[inline]
    fn at(&self, t_s: f64) -> RefSample {
        let t = &self.t_s;
        let [y, yd, ydd, yddd] = &self.cols;
        let last = t.len() - 1;
        if t_s < t[0] {
            return RefSample::at_rest(y[0]);
        }
        if t_s > t[last] {
            return RefSample::at_rest(y[last]);
        }
        if t_s == t[last] {
            return RefSample {
                y_m: y[last],
                y_dot_m_s: yd[last],
                y_ddot_m_s2: ydd[last],
                y_dddot_m_s3: yddd[last],
            };
        }
        // t[0] ≤ t_s < t[last], so 1 ≤ k ≤ last.
        let k = t.partition_point(|&x| x <= t_s);
        let (i, j) = (k - 1, k);
        let alpha = (t_s - t[i]) / (t[j] - t[i]);
        let lerp = |c: &[f64]| c[i] + alpha * (c[j] - c[i]);
        RefSample {
            y_m: lerp(y),
            y_dot_m_s: lerp(yd),
            y_ddot_m_s2: lerp(ydd),
            y_dddot_m_s3: lerp(yddd),
        }
    }
}

impl Reference {
    /// A constant reference at `y_m` (e.g. "hold where the piston is").
    pub fn constant(y_m: f64) -> Self {
        Self {
            offset_m: y_m,
            parts: Vec::new(),
        }
    }

    /// The reference and its first three derivatives at time `t_s` [s]. No allocation, no I/O.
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

    /// The same reference shifted by the constant `offset_m` [m] (all of it, targets included;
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

    /// When the last motion ends [s]: the latest end of a move (for `segments`, of its last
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

impl ReferenceConfig {
    /// Validates the configuration, reads any CSV table (resolving its path against
    /// `base_dir`) and flattens it into an evaluable [`Reference`]. The only I/O of the module.
    pub fn build(&self, base_dir: &Path) -> Result<Reference, ReferenceError> {
        let mut out = Reference::constant(0.0);
        self.flatten_into(base_dir, "", &mut out)?;
        Ok(out)
    }

    fn flatten_into(
        &self,
        base_dir: &Path,
        key: &str,
        out: &mut Reference,
    ) -> Result<(), ReferenceError> {
        let k = |field: &str| join_key(key, field);
        match self {
            Self::Hold { y_m } => out.offset_m += finite(&k("y_m"), *y_m)?,
            Self::PointToPoint {
                from_m,
                to_m,
                start_s,
                duration_s,
                profile,
            } => {
                let mv = Move {
                    start_s: finite(&k("start_s"), *start_s)?,
                    duration_s: positive(&k("duration_s"), *duration_s)?,
                    from_m: finite(&k("from_m"), *from_m)?,
                    to_m: finite(&k("to_m"), *to_m)?,
                    profile: *profile,
                };
                out.parts.push(Part::Path(MovePath {
                    start_m: mv.from_m,
                    end_s: mv.start_s + mv.duration_s,
                    moves: vec![mv],
                }));
            }
            Self::Sine {
                offset_m,
                amplitude_m,
                frequency_hz,
                start_s,
                fade_in_s,
            } => {
                let s = Sine {
                    offset_m: finite(&k("offset_m"), *offset_m)?,
                    amplitude_m: finite(&k("amplitude_m"), *amplitude_m)?,
                    omega_rad_s: 2.0
                        * std::f64::consts::PI
                        * non_negative(&k("frequency_hz"), *frequency_hz)?,
                    start_s: finite(&k("start_s"), *start_s)?,
                    fade_in_s: non_negative(&k("fade_in_s"), *fade_in_s)?,
                };
                if s.amplitude_m == 0.0 || s.omega_rad_s == 0.0 {
                    out.offset_m += s.offset_m; // sin ≡ 0: a constant
                } else {
                    out.parts.push(Part::Sine(s));
                }
            }
            Self::Segments {
                start_m,
                start_s,
                segments,
            } => {
                let start_m = finite(&k("start_m"), *start_m)?;
                let mut t = finite(&k("start_s"), *start_s)?;
                let mut from = start_m;
                let mut moves = Vec::with_capacity(segments.len());
                for (i, seg) in segments.iter().enumerate() {
                    let sk = |field: &str| join_key(key, &format!("segments[{i}].{field}"));
                    let mv = Move {
                        start_s: t,
                        duration_s: positive(&sk("duration_s"), seg.duration_s)?,
                        from_m: from,
                        to_m: finite(&sk("to_m"), seg.to_m)?,
                        profile: seg.profile,
                    };
                    t += mv.duration_s + non_negative(&sk("hold_s"), seg.hold_s)?;
                    from = mv.to_m;
                    moves.push(mv);
                }
                if moves.is_empty() {
                    out.offset_m += start_m;
                } else {
                    out.parts.push(Part::Path(MovePath {
                        start_m,
                        moves,
                        end_s: t,
                    }));
                }
            }
            Self::Sum { parts } => {
                for (i, p) in parts.iter().enumerate() {
                    p.flatten_into(base_dir, &join_key(key, &format!("parts[{i}]")), out)?;
                }
            }
            Self::Table { path } => {
                let full = base_dir.join(path);
                let text =
                    std::fs::read_to_string(&full).map_err(|source| ReferenceError::Read {
                        path: full.clone(),
                        source,
                    })?;
                out.parts.push(Part::Table(parse_table(&text, &full)?));
            }
        }
        Ok(())
    }
}

fn join_key(key: &str, field: &str) -> String {
    if key.is_empty() {
        field.to_owned()
    } else {
        format!("{key}.{field}")
    }
}

fn invalid(key: &str, what: &str, v: f64) -> ReferenceError {
    ReferenceError::Invalid {
        key: key.to_owned(),
        message: format!("must be {what} (got {v})"),
    }
}

fn finite(key: &str, v: f64) -> Result<f64, ReferenceError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(key, "finite", v))
    }
}

fn positive(key: &str, v: f64) -> Result<f64, ReferenceError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(key, "finite and > 0", v))
    }
}

fn non_negative(key: &str, v: f64) -> Result<f64, ReferenceError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(key, "finite and ≥ 0", v))
    }
}

/// Header names, in [`Table::cols`] order after `t_s`.
const COLUMNS: [&str; 5] = ["t_s", "y_m", "y_dot_m_s", "y_ddot_m_s2", "y_dddot_m_s3"];

/// Parses the CSV text of a table (format in the module docs); `path` is for errors only.
fn parse_table(text: &str, path: &Path) -> Result<Table, ReferenceError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let parse_err = |line: usize, message: String| ReferenceError::Parse {
        path: path.to_owned(),
        line,
        message,
    };
    // Field index → column index in COLUMNS.
    let mut header: Option<Vec<usize>> = None;
    // COLUMNS order: t, y, ẏ, ÿ, y⃛.
    let mut data: [Vec<f64>; 5] = Default::default();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let Some(map) = &header else {
            let mut map = Vec::new();
            for name in trimmed.split(',').map(str::trim) {
                let Some(c) = COLUMNS.iter().position(|&n| n == name) else {
                    return Err(ReferenceError::UnknownColumn {
                        path: path.to_owned(),
                        line,
                        name: name.to_owned(),
                    });
                };
                if map.contains(&c) {
                    return Err(parse_err(line, format!("column `{name}` appears twice")));
                }
                map.push(c);
            }
            for required in [0, 1] {
                if !map.contains(&required) {
                    let name = COLUMNS[required];
                    return Err(parse_err(line, format!("header lacks column `{name}`")));
                }
            }
            header = Some(map);
            continue;
        };
        let n_fields = trimmed.split(',').count();
        if n_fields != map.len() {
            return Err(parse_err(
                line,
                format!("expected {} fields, got {n_fields}", map.len()),
            ));
        }
        for (field, &c) in trimmed.split(',').map(str::trim).zip(map) {
            let v: f64 = field
                .parse()
                .map_err(|_| parse_err(line, format!("`{field}` is not a number")))?;
            if !v.is_finite() {
                return Err(parse_err(line, format!("`{field}` is not finite")));
            }
            data[c].push(v);
        }
        let t = &data[0];
        if let [.., prev, cur] = t[..]
            && cur <= prev
        {
            return Err(ReferenceError::NonMonotonicTime {
                path: path.to_owned(),
                line,
                t_s: cur,
                previous_s: prev,
            });
        }
    }
    let map = header.unwrap_or_default();
    let rows = data[0].len();
    let computes = (2..5).any(|c| !map.contains(&c));
    let min = if computes { 3 } else { 2 };
    if rows < min {
        return Err(ReferenceError::TooFewRows {
            path: path.to_owned(),
            rows,
            min,
        });
    }
    let [t_s, y, mut yd, mut ydd, mut yddd] = data;
    if !map.contains(&2) {
        yd = differentiate(&t_s, &y);
    }
    if !map.contains(&3) {
        ydd = differentiate(&t_s, &yd);
    }
    if !map.contains(&4) {
        yddd = differentiate(&t_s, &ydd);
    }
    Ok(Table {
        t_s,
        cols: [y, yd, ydd, yddd],
    })
}

/// Rows in the finite-difference stencil of [`differentiate`].
const STENCIL: usize = 5;

/// `df/dt` at every row: the derivative at `t[i]` of the polynomial through the `STENCIL` (5)
/// rows nearest `i` (a centred window, moved inward at the first and last two rows; fewer rows
/// if the table is shorter). On a uniform grid that is the five-point central difference
/// `(f_{i−2} − 8f_{i−1} + 8f_{i+1} − f_{i+2})/(12h)`, error `O(h⁴)`; at the ends it is one-sided,
/// `O(h³)`. Being of higher order than three-point differences matters when the columns are
/// cascaded (`y → ẏ → ÿ → y⃛`): each stage turns the previous stage's end-row error into
/// `1/h` times as much, which three-point ends make `O(1)` in `y⃛`.
/// Needs `t.len() ≥ 2`, `t` strictly increasing.
fn differentiate(t: &[f64], f: &[f64]) -> Vec<f64> {
    let n = t.len();
    let m = STENCIL.min(n);
    (0..n)
        .map(|i| {
            let j = i.saturating_sub(m / 2).min(n - m);
            let (xs, fs) = (&t[j..j + m], &f[j..j + m]);
            let x = t[i];
            // Σ_a f_a·L_a′(x), L_a′(x) = Σ_{b≠a} 1/(x_a − x_b)·Π_{c≠a,b} (x − x_c)/(x_a − x_c).
            let mut d = 0.0;
            for a in 0..m {
                let mut la = 0.0;
                for b in (0..m).filter(|&b| b != a) {
                    let mut term = 1.0 / (xs[a] - xs[b]);
                    for c in (0..m).filter(|&c| c != a && c != b) {
                        term *= (x - xs[c]) / (xs[a] - xs[c]);
                    }
                    la += term;
                }
                d += fs[a] * la;
            }
            d
        })
        .collect()
}

/// Writes `rows` of `[t, y, ẏ, ÿ, y⃛]` as CSV with the given columns (test helper).
#[cfg(test)]
fn to_csv(columns: &[usize], rows: impl Iterator<Item = [f64; 5]>) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let names: Vec<&str> = columns.iter().map(|&c| COLUMNS[c]).collect();
    let _ = writeln!(s, "{}", names.join(","));
    for r in rows {
        let fields: Vec<String> = columns.iter().map(|&c| format!("{}", r[c])).collect();
        let _ = writeln!(s, "{}", fields.join(", "));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn build(toml_text: &str) -> Reference {
        let cfg: ReferenceConfig = toml::from_str(toml_text).expect("toml");
        cfg.build(Path::new(".")).expect("build")
    }

    fn p2p(from: f64, to: f64, start: f64, dur: f64, profile: Profile) -> Reference {
        ReferenceConfig::PointToPoint {
            from_m: from,
            to_m: to,
            start_s: start,
            duration_s: dur,
            profile,
        }
        .build(Path::new("."))
        .unwrap()
    }

    fn sine(offset: f64, amp: f64, f: f64, start: f64, fade: f64) -> ReferenceConfig {
        ReferenceConfig::Sine {
            offset_m: offset,
            amplitude_m: amp,
            frequency_hz: f,
            start_s: start,
            fade_in_s: fade,
        }
    }

    /// The spec §4.4 example, made C³: septic 0→50 mm in 1 s, hold, ±20 mm at 0.5 Hz from 4 s
    /// with a 1 s fade-in.
    fn rig_default() -> ReferenceConfig {
        ReferenceConfig::Sum {
            parts: vec![
                ReferenceConfig::PointToPoint {
                    from_m: 0.0,
                    to_m: 0.05,
                    start_s: 0.0,
                    duration_s: 1.0,
                    profile: Profile::Septic,
                },
                sine(0.0, 0.02, 0.5, 4.0, 1.0),
            ],
        }
    }

    fn segments_cfg() -> ReferenceConfig {
        ReferenceConfig::Segments {
            start_m: 0.01,
            start_s: 0.5,
            segments: vec![
                Segment {
                    to_m: 0.05,
                    duration_s: 1.0,
                    hold_s: 0.0,
                    profile: Profile::Septic,
                },
                Segment {
                    to_m: -0.02,
                    duration_s: 0.7,
                    hold_s: 0.3,
                    profile: Profile::Septic,
                },
                Segment {
                    to_m: 0.0,
                    duration_s: 0.4,
                    hold_s: 1.0,
                    profile: Profile::Septic,
                },
            ],
        }
    }

    fn unique_temp(name: &str) -> PathBuf {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        std::env::temp_dir().join(format!(
            "ehactl-reference-test-{}-{n}-{name}.csv",
            std::process::id()
        ))
    }

    /// Central differences of each channel, on a dense grid over `[t0, t1]` that stays `10h`
    /// away from the points in `avoid`, agree with the next channel within `rel_tol` of that
    /// channel's largest magnitude on the grid (plus `abs_tol`).
    fn check_derivatives(
        r: &Reference,
        t0: f64,
        t1: f64,
        h: f64,
        avoid: &[f64],
        rel_tol: f64,
        abs_tol: f64,
    ) {
        let n = 3000;
        let grid: Vec<f64> = (0..n)
            .map(|i| t0 + (t1 - t0) * (i as f64 + 0.371) / n as f64)
            .filter(|t| avoid.iter().all(|b| (t - b).abs() > 10.0 * h))
            .collect();
        let chan = |s: RefSample| [s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3];
        let mut scale = [0.0_f64; 4];
        for &t in &grid {
            for (k, v) in chan(r.at(t)).into_iter().enumerate() {
                scale[k] = scale[k].max(v.abs());
            }
        }
        let mut checked = 0;
        for &t in &grid {
            let (m, c, p) = (chan(r.at(t - h)), chan(r.at(t)), chan(r.at(t + h)));
            for k in 0..3 {
                let fd = (p[k] - m[k]) / (2.0 * h);
                let tol = rel_tol * scale[k + 1] + abs_tol;
                assert!(
                    (fd - c[k + 1]).abs() <= tol,
                    "t={t}: d/dt of channel {k}: fd {fd} vs analytic {} (tol {tol})",
                    c[k + 1]
                );
            }
            checked += 1;
        }
        assert!(checked > n / 2);
    }

    /// `at(t + ε) − at(t − ε)` per channel.
    fn jump(r: &Reference, t: f64) -> [f64; 4] {
        let eps = 1e-9;
        let (a, b) = (r.at(t - eps), r.at(t + eps));
        [
            b.y_m - a.y_m,
            b.y_dot_m_s - a.y_dot_m_s,
            b.y_ddot_m_s2 - a.y_ddot_m_s2,
            b.y_dddot_m_s3 - a.y_dddot_m_s3,
        ]
    }

    fn assert_continuous(r: &Reference, t: f64, tol: f64) {
        let j = jump(r, t);
        assert!(j.iter().all(|d| d.abs() <= tol), "jump at t={t}: {j:?}");
    }

    // ----- finite-difference checks, one per kind -----

    #[test]
    fn hold_derivatives() {
        let r = build("kind = \"hold\"\ny_m = 0.03");
        check_derivatives(&r, -1.0, 1.0, 1e-5, &[], 0.0, 0.0);
        assert_eq!(r.at(123.0), RefSample::at_rest(0.03));
    }

    #[test]
    fn septic_point_to_point_derivatives() {
        let r = p2p(0.01, 0.06, 0.5, 1.0, Profile::Septic);
        check_derivatives(&r, 0.0, 2.0, 1e-5, &[0.5, 1.5], 1e-6, 1e-12);
    }

    #[test]
    fn quintic_point_to_point_derivatives() {
        let r = p2p(0.05, -0.02, -0.3, 0.8, Profile::Quintic);
        check_derivatives(&r, -0.5, 1.0, 1e-5, &[-0.3, 0.5], 1e-6, 1e-12);
    }

    #[test]
    fn sine_derivatives() {
        for fade in [0.0, 0.7] {
            let r = sine(0.01, 0.02, 0.5, 4.0, fade)
                .build(Path::new("."))
                .unwrap();
            check_derivatives(&r, 3.0, 8.0, 1e-5, &[4.0, 4.0 + fade], 1e-6, 1e-12);
        }
        // A faster sine with a short fade (large blend derivatives).
        let r = sine(0.0, 0.005, 7.0, 0.1, 0.05)
            .build(Path::new("."))
            .unwrap();
        check_derivatives(&r, 0.0, 0.4, 1e-6, &[0.1, 0.15], 1e-5, 1e-12);
    }

    #[test]
    fn segments_derivatives() {
        let r = segments_cfg().build(Path::new(".")).unwrap();
        let joints = [0.5, 1.5, 2.2, 2.5, 2.9, 3.9];
        check_derivatives(&r, 0.0, 4.5, 1e-5, &joints, 1e-6, 1e-12);
    }

    #[test]
    fn sum_derivatives() {
        let r = rig_default().build(Path::new(".")).unwrap();
        check_derivatives(&r, -0.5, 7.0, 1e-5, &[0.0, 1.0, 4.0, 5.0], 1e-6, 1e-12);
    }

    #[test]
    fn table_derivatives() {
        // A densely tabulated faded sine: the interpolated columns are each other's
        // derivatives up to the interpolation error (difference step spans several rows).
        let exact = sine(0.0, 0.02, 0.5, 0.5, 1.0)
            .build(Path::new("."))
            .unwrap();
        let rows = (0..=4000).map(|i| {
            let t = i as f64 * 1e-3;
            let s = exact.at(t);
            [t, s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3]
        });
        let path = unique_temp("fd");
        std::fs::write(&path, to_csv(&[0, 1, 2, 3, 4], rows)).unwrap();
        let r = ReferenceConfig::Table {
            path: path.to_string_lossy().into_owned(),
        }
        .build(Path::new("/nonexistent-base"))
        .unwrap();
        std::fs::remove_file(&path).unwrap();
        check_derivatives(&r, 0.1, 3.9, 3e-3, &[0.5, 1.5], 1e-3, 1e-9);
    }

    // ----- continuity -----

    #[test]
    fn septic_move_is_c3_at_both_ends() {
        let r = p2p(0.0, 0.05, 1.0, 1.0, Profile::Septic);
        for t in [1.0, 2.0] {
            assert_continuous(&r, t, 1e-6);
        }
    }

    #[test]
    fn quintic_jerk_steps_at_both_ends() {
        let (delta, dur) = (0.05, 0.8);
        let r = p2p(0.0, delta, 1.0, dur, Profile::Quintic);
        let expected = 60.0 * delta / (dur * dur * dur);
        for t in [1.0, 1.0 + dur] {
            let j = jump(&r, t);
            assert!(j[..3].iter().all(|d| d.abs() < 1e-6), "t={t}: {j:?}");
            assert!(
                (j[3].abs() - expected).abs() < 1e-6 * expected,
                "t={t}: {j:?}"
            );
        }
        // Jerk jumps from 0 up to +60Δ/T³ at the start and from +60Δ/T³ down to 0 at the end.
        assert!(jump(&r, 1.0)[3] > 0.0 && jump(&r, 1.0 + dur)[3] < 0.0);
    }

    #[test]
    fn segment_joints_are_c3() {
        let r = segments_cfg().build(Path::new(".")).unwrap();
        // Start, joint without hold (1.5), then move ends / starts around holds.
        for t in [0.5, 1.5, 2.2, 2.5, 2.9, 3.9] {
            assert_continuous(&r, t, 1e-6);
        }
        // Positions at the joints are the targets, exactly.
        assert_eq!(r.at(1.5).y_m, 0.05);
        assert_eq!(r.at(2.3).y_m, -0.02);
        assert_eq!(r.at(10.0), RefSample::at_rest(0.0));
        assert_eq!(r.at(0.2), RefSample::at_rest(0.01));
    }

    #[test]
    fn faded_sine_is_c3_and_unfaded_is_not() {
        let faded = sine(0.01, 0.02, 0.5, 4.0, 1.0)
            .build(Path::new("."))
            .unwrap();
        for t in [4.0, 5.0] {
            assert_continuous(&faded, t, 1e-6);
        }
        assert_eq!(faded.at(4.0), RefSample::at_rest(0.01));
        let plain = sine(0.01, 0.02, 0.5, 4.0, 0.0)
            .build(Path::new("."))
            .unwrap();
        let j = jump(&plain, 4.0);
        let w = PI;
        assert!(j[0].abs() < 1e-9);
        assert!((j[1] - 0.02 * w).abs() < 1e-9, "{j:?}");
        assert!((j[3] + 0.02 * w * w * w).abs() < 1e-6, "{j:?}");
        // After the fade the faded sine is the plain one.
        for t in [5.0, 6.3, 9.9] {
            let (a, b) = (faded.at(t), plain.at(t));
            assert!(
                (a.y_m - b.y_m).abs() < 1e-15 && (a.y_dddot_m_s3 - b.y_dddot_m_s3).abs() < 1e-12
            );
        }
    }

    #[test]
    fn rig_default_is_c3_everywhere() {
        let r = rig_default().build(Path::new(".")).unwrap();
        for t in [0.0, 1.0, 4.0, 5.0] {
            assert_continuous(&r, t, 1e-6);
        }
        assert_eq!(r.at(2.5), RefSample::at_rest(0.05));
        assert_eq!(r.at(4.0), RefSample::at_rest(0.05));
        // Past the fade: trough at 4 + 1.5 s, crest at 4 + 2.5 s (period 2 s, phase 0 at 4 s).
        assert!((r.at(5.5).y_m - 0.03).abs() < 1e-12);
        assert!((r.at(6.5).y_m - 0.07).abs() < 1e-12);
        assert_eq!(r.duration_hint_s(), None);
    }

    // ----- endpoints -----

    #[test]
    fn endpoints_are_exact() {
        for profile in [Profile::Quintic, Profile::Septic] {
            for (from, to, start, dur) in [
                (0.0, 0.05, 0.0, 1.0),
                (0.1, 0.3, 0.7, 0.3),
                (-0.013, 0.0271, 3.3, 1.7),
                (0.05, 0.05, 1.0, 1.0),
            ] {
                let r = p2p(from, to, start, dur, profile);
                assert_eq!(r.at(start), RefSample::at_rest(from), "{profile:?}");
                assert_eq!(r.at(start - 1.0), RefSample::at_rest(from));
                assert_eq!(r.at(start + dur + 1e-12), RefSample::at_rest(to));
                let end = r.at(start + dur);
                assert_eq!(end.y_m, to, "{profile:?} {from}->{to}");
                assert!(end.y_dot_m_s.abs() < 1e-15 && end.y_ddot_m_s2.abs() < 1e-12);
                let mid = r.at(start + 0.5 * dur);
                assert!((mid.y_m - 0.5 * (from + to)).abs() < 1e-15);
                assert!(mid.y_ddot_m_s2.abs() < 1e-12);
            }
        }
        let r = p2p(0.0, 0.05, 0.0, 1.0, Profile::Septic);
        let e = r.at(1.0);
        assert_eq!(e, RefSample::at_rest(0.05));
        // Peak velocity of the septic: s′(½) = 140/64.
        assert!((r.at(0.5).y_dot_m_s - 0.05 * 140.0 / 64.0).abs() < 1e-15);
    }

    // ----- evaluation details -----

    #[test]
    fn non_finite_time_gives_nan() {
        let r = rig_default().build(Path::new(".")).unwrap();
        for t in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let s = r.at(t);
            assert!(!s.is_finite());
            assert!(s.y_m.is_nan() && s.y_dot_m_s.is_nan());
            assert!(s.y_ddot_m_s2.is_nan() && s.y_dddot_m_s3.is_nan());
        }
        assert!(Reference::constant(1.0).at(f64::NAN).y_m.is_nan());
        assert!(r.at(0.3).is_finite());
    }

    #[test]
    fn offsets_shift_everything() {
        let r = rig_default().build(Path::new(".")).unwrap();
        let s = r.clone().with_offset(0.002);
        for t in [-1.0, 0.4, 2.0, 4.6] {
            let (a, b) = (r.at(t), s.at(t));
            assert!((b.y_m - a.y_m - 0.002).abs() < 1e-15);
            assert_eq!(
                (a.y_dot_m_s, a.y_ddot_m_s2, a.y_dddot_m_s3),
                (b.y_dot_m_s, b.y_ddot_m_s2, b.y_dddot_m_s3)
            );
        }
        let st = r.starting_at(0.0, 0.0123);
        assert!((st.at(0.0).y_m - 0.0123).abs() < 1e-15);
        assert!((st.at(2.0).y_m - 0.0623).abs() < 1e-15);
    }

    #[test]
    fn nested_sums_flatten() {
        let nested = ReferenceConfig::Sum {
            parts: vec![
                ReferenceConfig::Hold { y_m: 0.001 },
                ReferenceConfig::Sum {
                    parts: vec![
                        rig_default(),
                        segments_cfg(),
                        ReferenceConfig::Sum { parts: vec![] },
                    ],
                },
            ],
        };
        let r = nested.build(Path::new(".")).unwrap();
        assert_eq!(r.parts.len(), 3);
        let a = rig_default().build(Path::new(".")).unwrap();
        let b = segments_cfg().build(Path::new(".")).unwrap();
        for t in [-1.0, 0.3, 1.2, 2.6, 4.4, 7.0] {
            let (x, ya, yb) = (r.at(t), a.at(t), b.at(t));
            assert!((x.y_m - (0.001 + ya.y_m + yb.y_m)).abs() < 1e-15);
            assert!((x.y_dddot_m_s3 - (ya.y_dddot_m_s3 + yb.y_dddot_m_s3)).abs() < 1e-12);
        }
        let empty = ReferenceConfig::Sum { parts: vec![] }
            .build(Path::new("."))
            .unwrap();
        assert_eq!(empty.at(1.0), RefSample::default());
    }

    #[test]
    fn duration_hints() {
        let b = |c: ReferenceConfig| c.build(Path::new(".")).unwrap().duration_hint_s();
        assert_eq!(b(ReferenceConfig::Hold { y_m: 1.0 }), Some(0.0));
        assert_eq!(b(segments_cfg()), Some(0.5 + 1.0 + 0.7 + 0.3 + 0.4 + 1.0));
        let p = ReferenceConfig::PointToPoint {
            from_m: 0.0,
            to_m: 1.0,
            start_s: 2.0,
            duration_s: 1.5,
            profile: Profile::Quintic,
        };
        assert_eq!(b(p.clone()), Some(3.5));
        assert_eq!(b(rig_default()), None);
        // A sine with zero amplitude is a constant.
        let quiet = ReferenceConfig::Sum {
            parts: vec![p, sine(0.01, 0.0, 1.0, 0.0, 0.0)],
        };
        assert_eq!(b(quiet), Some(3.5));
    }

    #[test]
    fn invalid_numbers_are_rejected_with_their_key() {
        let err = |c: ReferenceConfig| match c.build(Path::new(".")) {
            Err(ReferenceError::Invalid { key, message }) => format!("{key}: {message}"),
            other => panic!("{other:?}"),
        };
        let mut seg = segments_cfg();
        if let ReferenceConfig::Segments { segments, .. } = &mut seg {
            segments[1].hold_s = -1.0;
        }
        let sum = ReferenceConfig::Sum {
            parts: vec![ReferenceConfig::Hold { y_m: 0.0 }, seg],
        };
        assert_eq!(
            err(sum),
            "parts[1].segments[1].hold_s: must be finite and ≥ 0 (got -1)"
        );
        let p = ReferenceConfig::PointToPoint {
            from_m: 0.0,
            to_m: 1.0,
            start_s: 0.0,
            duration_s: 0.0,
            profile: Profile::Septic,
        };
        assert_eq!(err(p), "duration_s: must be finite and > 0 (got 0)");
        assert_eq!(
            err(sine(0.0, f64::NAN, 1.0, 0.0, 0.0)),
            "amplitude_m: must be finite (got NaN)"
        );
        assert_eq!(
            err(sine(0.0, 1.0, -1.0, 0.0, 0.0)),
            "frequency_hz: must be finite and ≥ 0 (got -1)"
        );
        // TOML can spell NaN and infinity.
        let cfg: ReferenceConfig = toml::from_str("kind = \"hold\"\ny_m = inf").unwrap();
        let e = cfg.build(Path::new(".")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "reference key `y_m`: must be finite (got inf)"
        );
    }

    // ----- CSV tables -----

    fn table_at(text: &str) -> Result<Table, ReferenceError> {
        parse_table(text, Path::new("ref.csv"))
    }

    #[test]
    fn csv_round_trip_with_all_columns() {
        let text = "# a ramp and back\n\
                    t_s, y_m, y_dot_m_s, y_ddot_m_s2, y_dddot_m_s3\n\
                    \n\
                    1.0, 0.0, 0.0, 0.0, 0.0\n\
                    2.0, 0.1, 0.2, 0.3, 0.4\n\
                      # comment in between\n\
                    4.0, 0.3, 0.0, -0.3, 0.8\n";
        let path = unique_temp("all");
        std::fs::write(&path, text).unwrap();
        let dir = path.parent().unwrap();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let r = ReferenceConfig::Table { path: name }.build(dir).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(r.at(0.0), RefSample::at_rest(0.0));
        assert_eq!(r.at(1.0), RefSample::at_rest(0.0));
        let s = r.at(1.5);
        assert!((s.y_m - 0.05).abs() < 1e-15 && (s.y_dddot_m_s3 - 0.2).abs() < 1e-15);
        let s = r.at(3.0);
        assert!((s.y_m - 0.2).abs() < 1e-15 && (s.y_dot_m_s - 0.1).abs() < 1e-15);
        assert!((s.y_ddot_m_s2 - 0.0).abs() < 1e-15 && (s.y_dddot_m_s3 - 0.6).abs() < 1e-15);
        assert_eq!(
            r.at(4.0),
            RefSample {
                y_m: 0.3,
                y_dot_m_s: 0.0,
                y_ddot_m_s2: -0.3,
                y_dddot_m_s3: 0.8
            }
        );
        assert_eq!(r.at(4.0 + 1e-9), RefSample::at_rest(0.3));
        assert_eq!(r.duration_hint_s(), Some(4.0));
    }

    #[test]
    fn csv_computed_derivatives_match_a_sampled_sine() {
        let (a, f) = (0.02, 0.5);
        let w = 2.0 * PI * f;
        let dt = 1e-3;
        let rows = (0..=3000).map(|i| {
            let t = i as f64 * dt;
            [t, a * (w * t).sin(), 0.0, 0.0, 0.0]
        });
        let path = unique_temp("sine");
        std::fs::write(&path, to_csv(&[0, 1], rows)).unwrap();
        let r = ReferenceConfig::Table {
            path: path.to_string_lossy().into_owned(),
        }
        .build(Path::new("."))
        .unwrap();
        std::fs::remove_file(&path).unwrap();
        // Between rows and at rows, away from the first/last few rows (one-sided there).
        for i in 0..500 {
            let t = 0.01 + 2.98 * (i as f64 + 0.5) / 500.0;
            let s = r.at(t);
            let (sn, cs) = (w * t).sin_cos();
            let exact = [a * sn, a * w * cs, -a * w * w * sn, -a * w * w * w * cs];
            let got = [s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3];
            for k in 0..4 {
                let scale = a * w.powi(k as i32);
                assert!(
                    (got[k] - exact[k]).abs() < 1e-5 * scale,
                    "t={t} k={k}: {} vs {}",
                    got[k],
                    exact[k]
                );
            }
        }
        // The one-sided ends are close too (first/last row).
        for t in [0.0, 3.0] {
            let s = r.at(t);
            let (sn, cs) = (w * t).sin_cos();
            assert!((s.y_dot_m_s - a * w * cs).abs() < 1e-6 * a * w, "{s:?}");
            assert!(
                (s.y_ddot_m_s2 + a * w * w * sn).abs() < 1e-5 * a * w * w,
                "{s:?}"
            );
            assert!(
                (s.y_dddot_m_s3 + a * w * w * w * cs).abs() < 1e-3 * a * w.powi(3),
                "{s:?}"
            );
        }
    }

    #[test]
    fn csv_non_uniform_rows_and_partial_columns() {
        // The five-point rule is exact on quartics, so on a non-uniform grid y = t⁴ gives
        // ẏ = 4t³, ÿ = 12t², y⃛ = 24t up to rounding, ends included.
        let ts: [f64; 8] = [0.0, 0.1, 0.25, 0.3, 0.6, 1.0, 1.05, 1.3];
        let text = to_csv(&[0, 1], ts.iter().map(|&t| [t, t.powi(4), 0.0, 0.0, 0.0]));
        let tb = table_at(&text).unwrap();
        for (i, &t) in ts.iter().enumerate() {
            let c = |k: usize| tb.cols[k][i];
            assert!((c(1) - 4.0 * t.powi(3)).abs() < 1e-12, "{i}: {}", c(1));
            assert!((c(2) - 12.0 * t * t).abs() < 1e-10, "{i}: {}", c(2));
            assert!((c(3) - 24.0 * t).abs() < 1e-7, "{i}: {}", c(3));
        }
        // Given ẏ (columns in another order): ÿ is computed from ẏ, not from y (here y is
        // deliberately inconsistent).
        let text = to_csv(
            &[2, 0, 1],
            ts.iter().map(|&t| [t, 0.0, 3.0 * t * t, 0.0, 0.0]),
        );
        let tb = table_at(&text).unwrap();
        for (i, &t) in ts.iter().enumerate() {
            assert!(
                (tb.cols[2][i] - 6.0 * t).abs() < 1e-12,
                "{i}: {}",
                tb.cols[2][i]
            );
            assert!((tb.cols[3][i] - 6.0).abs() < 1e-9, "{i}: {}", tb.cols[3][i]);
        }
        // Three rows (the minimum when computing): the quadratic through them.
        let tb = table_at("t_s,y_m\n0,0\n1,1\n3,9\n").unwrap();
        let close = |got: &[f64], want: [f64; 3]| {
            assert!(
                got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12),
                "{got:?}"
            );
        };
        close(&tb.cols[1], [0.0, 2.0, 6.0]);
        close(&tb.cols[2], [2.0, 2.0, 2.0]);
        close(&tb.cols[3], [0.0, 0.0, 0.0]);
    }

    #[test]
    fn csv_errors_name_the_line() {
        let e = |text: &str| table_at(text).unwrap_err().to_string();
        assert_eq!(
            e("# c\n\nt_s,y_m,speed\n0,0,0\n"),
            "ref.csv:3: unknown column `speed` (expected t_s, y_m, y_dot_m_s, y_ddot_m_s2, y_dddot_m_s3)"
        );
        assert!(matches!(
            table_at("t_s,y_m,v\n"),
            Err(ReferenceError::UnknownColumn { line: 1, .. })
        ));
        assert_eq!(
            e("t_s,y_m\n0,0\n1,0.1\n\n1,0.2\n"),
            "ref.csv:5: t_s = 1 is not after the previous row's 1"
        );
        assert!(matches!(
            table_at("t_s,y_m\n0,0\n1,0.1\n0.5,0.2\n"),
            Err(ReferenceError::NonMonotonicTime { line: 4, .. })
        ));
        assert_eq!(
            e("t_s,y_m\n0,0\n1,abc\n"),
            "ref.csv:3: `abc` is not a number"
        );
        assert_eq!(e("t_s,y_m\n0,0\n1,NaN\n"), "ref.csv:3: `NaN` is not finite");
        assert_eq!(
            e("t_s,y_m\n0,0\n1,0.1,2\n"),
            "ref.csv:3: expected 2 fields, got 3"
        );
        assert_eq!(e("t_s,y_m\n0,0\n1,\n"), "ref.csv:3: `` is not a number");
        assert_eq!(e("y_m,y_dot_m_s\n"), "ref.csv:1: header lacks column `t_s`");
        assert_eq!(e("t_s,y_m,t_s\n"), "ref.csv:1: column `t_s` appears twice");
        assert_eq!(
            e("t_s,y_m\n0,0\n1,1\n"),
            "ref.csv: 2 data row(s), need at least 3"
        );
        assert_eq!(e("# nothing\n"), "ref.csv: 0 data row(s), need at least 3");
        assert_eq!(
            e("t_s,y_m,y_dot_m_s,y_ddot_m_s2,y_dddot_m_s3\n0,0,0,0,0\n"),
            "ref.csv: 1 data row(s), need at least 2"
        );
        // Two rows suffice when nothing has to be computed; BOM and CRLF are fine.
        let tb = table_at(
            "\u{feff}t_s,y_m,y_dot_m_s,y_ddot_m_s2,y_dddot_m_s3\r\n0,0,0,0,0\r\n1,1,0,0,0\r\n",
        )
        .unwrap();
        assert_eq!(tb.t_s, vec![0.0, 1.0]);
    }

    #[test]
    fn csv_read_failure_names_the_file() {
        let path = unique_temp("missing");
        let cfg = ReferenceConfig::Sum {
            parts: vec![ReferenceConfig::Table {
                path: path.to_string_lossy().into_owned(),
            }],
        };
        match cfg.build(Path::new(".")) {
            Err(e @ ReferenceError::Read { .. }) => {
                assert!(e.to_string().contains(&*path.to_string_lossy()), "{e}");
            }
            other => panic!("{other:?}"),
        }
    }

    // ----- serde -----

    #[test]
    fn toml_for_each_kind() {
        let hold: ReferenceConfig = toml::from_str("kind = \"hold\"\ny_m = 0").unwrap();
        assert_eq!(hold, ReferenceConfig::Hold { y_m: 0.0 });

        let p: ReferenceConfig = toml::from_str(
            "kind = \"point_to_point\"\nfrom_m = 0.0\nto_m = 0.05\nstart_s = 0\nduration_s = 1.0",
        )
        .unwrap();
        assert_eq!(
            p,
            ReferenceConfig::PointToPoint {
                from_m: 0.0,
                to_m: 0.05,
                start_s: 0.0,
                duration_s: 1.0,
                profile: Profile::Septic
            }
        );
        let q: ReferenceConfig = toml::from_str(
            "kind = \"point_to_point\"\nfrom_m = 0.0\nto_m = 0.05\nstart_s = 0\nduration_s = 1.0\nprofile = \"quintic\"",
        )
        .unwrap();
        assert!(matches!(
            q,
            ReferenceConfig::PointToPoint {
                profile: Profile::Quintic,
                ..
            }
        ));

        let s: ReferenceConfig = toml::from_str(
            "kind = \"sine\"\noffset_m = 0.0\namplitude_m = 0.02\nfrequency_hz = 0.5\nstart_s = 4.0",
        )
        .unwrap();
        assert_eq!(s, sine(0.0, 0.02, 0.5, 4.0, 0.0));

        let seg: ReferenceConfig = toml::from_str(
            r#"
            kind = "segments"
            start_m = 0.0
            segments = [
                { to_m = 0.05, duration_s = 1.0, hold_s = 2.0 },
                { to_m = 0.01, duration_s = 0.5, profile = "quintic" },
            ]
            "#,
        )
        .unwrap();
        assert_eq!(
            seg,
            ReferenceConfig::Segments {
                start_m: 0.0,
                start_s: 0.0,
                segments: vec![
                    Segment {
                        to_m: 0.05,
                        duration_s: 1.0,
                        hold_s: 2.0,
                        profile: Profile::Septic
                    },
                    Segment {
                        to_m: 0.01,
                        duration_s: 0.5,
                        hold_s: 0.0,
                        profile: Profile::Quintic
                    },
                ]
            }
        );

        let t: ReferenceConfig = toml::from_str("kind = \"table\"\npath = \"ref.csv\"").unwrap();
        assert_eq!(
            t,
            ReferenceConfig::Table {
                path: "ref.csv".into()
            }
        );

        // The module docs' rig example, inside a `[reference]` table.
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            reference: ReferenceConfig,
        }
        let f: File = toml::from_str(
            r#"
            [reference]
            kind = "sum"

            [[reference.parts]]
            kind = "point_to_point"
            from_m = 0.0
            to_m = 0.05
            start_s = 0.0
            duration_s = 1.0

            [[reference.parts]]
            kind = "sine"
            offset_m = 0.0
            amplitude_m = 0.02
            frequency_hz = 0.5
            start_s = 4.0
            fade_in_s = 1.0
            "#,
        )
        .unwrap();
        assert_eq!(f.reference, rig_default());

        // Serialising and reading back gives the same configuration.
        for c in [rig_default(), segments_cfg(), hold, t] {
            let text = toml::to_string(&c).unwrap();
            let back: ReferenceConfig = toml::from_str(&text).unwrap();
            assert_eq!(back, c, "{text}");
        }
    }

    #[test]
    fn toml_unknown_fields_and_kinds_are_rejected() {
        let bad = [
            "kind = \"hold\"\ny_m = 0\ny = 1",
            "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0\nduration_s = 1\nduration = 2",
            "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0\nduration_s = 1\nprofile = \"cubic\"",
            "kind = \"sine\"\noffset_m = 0\namplitude_m = 1\nfrequency_hz = 1\nstart_s = 0\nphase = 1",
            "kind = \"segments\"\nstart_m = 0\nsegments = [{ to_m = 1, duration_s = 1, hold = 1 }]",
            "kind = \"sum\"\nparts = [{ kind = \"hold\", y_m = 0, extra = 1 }]",
            "kind = \"table\"\npath = \"a.csv\"\nbase = \".\"",
            "kind = \"ramp\"\ny_m = 0",
            "y_m = 0",
            "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0",
        ];
        for text in bad {
            assert!(
                toml::from_str::<ReferenceConfig>(text).is_err(),
                "accepted:\n{text}"
            );
        }
        let e = toml::from_str::<ReferenceConfig>("kind = \"hold\"\ny_m = 0\ny = 1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `y`"), "{e}");
    }

    #[test]
    fn a_fading_offset_starts_at_the_offset_ends_at_zero_and_keeps_the_derivatives() {
        let r = Reference::constant(0.05);
        let at = |t: f64| r.at(t).with_fading_offset(-0.03, t, 1.0);
        assert!(
            (at(0.0).y_m - 0.02).abs() < 1e-15,
            "starts at the measured position"
        );
        assert_eq!(at(0.0).y_dot_m_s, 0.0);
        assert_eq!(at(1.0).y_m, 0.05);
        assert_eq!(at(2.0), RefSample::at_rest(0.05));
        // Derivatives by central differences.
        let h = 1e-5;
        for t in [0.1, 0.37, 0.5, 0.8] {
            let d = |f: &dyn Fn(f64) -> f64| (f(t + h) - f(t - h)) / (2.0 * h);
            assert!((d(&|t| at(t).y_m) - at(t).y_dot_m_s).abs() < 1e-8);
            assert!((d(&|t| at(t).y_dot_m_s) - at(t).y_ddot_m_s2).abs() < 1e-6);
            assert!((d(&|t| at(t).y_ddot_m_s2) - at(t).y_dddot_m_s3).abs() < 1e-4);
        }
        assert!((r.at(3.0).with_fading_offset(0.01, 3.0, 0.0).y_m - 0.06).abs() < 1e-15);
    }
}
