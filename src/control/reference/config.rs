//! The reference as written in a config file ([`ReferenceConfig`], [`Segment`]), its
//! validation, and building it into an evaluable [`Reference`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::parts::{Move, MovePath, Part, Sine};
use super::table::parse_table;
use super::{Profile, Reference};

/// One move of a [`ReferenceConfig::Segments`] programme.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Where the move ends \[m\].
    pub to_m: f64,
    /// How long the move takes \[s\] (> 0).
    pub duration_s: f64,
    /// How long to stand still at `to_m` before the next move starts \[s\] (≥ 0). Default 0.
    #[serde(default)]
    pub hold_s: f64,
    /// The move's shape. Default `septic`.
    #[serde(default)]
    pub profile: Profile,
}

/// A reference as written in a config file (see the [module docs](super) for the TOML form).
///
/// Build it into an evaluable [`Reference`] with [`ReferenceConfig::build`], which validates
/// every number (finite; durations > 0; holds, fades and frequencies ≥ 0) and reads tables.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// A constant position.
    Hold {
        /// The position \[m\].
        y_m: f64,
    },
    /// One move from `from_m` (for `t ≤ start_s`) to `to_m` (for `t ≥ start_s + duration_s`).
    PointToPoint {
        /// Position before the move \[m\].
        from_m: f64,
        /// Position after the move \[m\].
        to_m: f64,
        /// When the move starts \[s\].
        start_s: f64,
        /// How long it takes \[s\] (> 0).
        duration_s: f64,
        /// The shape. Default `septic` (C³); `quintic` is C² (jerk steps at both ends).
        #[serde(default)]
        profile: Profile,
    },
    /// `offset + A·b(t)·sin(2πf(t − start))` from `start_s` on, `offset` before; `b` is the
    /// septic fade-in blend over `fade_in_s` (1 when `fade_in_s = 0`).
    Sine {
        /// Centre position \[m\].
        offset_m: f64,
        /// Amplitude `A` \[m\] (the sign flips the phase).
        amplitude_m: f64,
        /// Frequency `f` \[Hz\] (≥ 0).
        frequency_hz: f64,
        /// When the oscillation starts (phase 0) \[s\].
        start_s: f64,
        /// Length of the C³ amplitude fade-in \[s\] (≥ 0). Default 0: no fade, so the velocity
        /// steps by `2πfA` at `start_s`.
        #[serde(default)]
        fade_in_s: f64,
    },
    /// A programme of moves: from `start_m`, each segment moves to its `to_m` and then holds
    /// for its `hold_s`; the next segment starts when the hold ends.
    Segments {
        /// Position before the first move \[m\].
        start_m: f64,
        /// When the first move starts \[s\]. Default 0.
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
    /// A CSV file (format in the [module docs](super)), read by [`ReferenceConfig::build`].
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
        /// Its time \[s\].
        t_s: f64,
        /// The previous row's time \[s\].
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
