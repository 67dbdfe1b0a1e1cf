//! The primitive parts a programme is flattened into, and their evaluation: sequences of
//! moves (`point_to_point`, `segments`) and (faded) sines. Tables are in `table`.

use super::table::Table;
use super::{Profile, RefSample};

/// A primitive part of a [`Reference`](super::Reference).
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Part {
    /// A sequence of moves (a point-to-point move or a `segments` programme).
    Path(MovePath),
    /// A (faded) sine.
    Sine(Sine),
    /// A CSV table.
    Table(Table),
}

/// Moves in time order; `start_m` before the first. Non-empty.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct MovePath {
    pub(super) start_m: f64,
    pub(super) moves: Vec<Move>,
    /// End of the last move's hold [s].
    pub(super) end_s: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Move {
    pub(super) start_s: f64,
    pub(super) duration_s: f64,
    pub(super) from_m: f64,
    pub(super) to_m: f64,
    pub(super) profile: Profile,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Sine {
    pub(super) offset_m: f64,
    pub(super) amplitude_m: f64,
    pub(super) omega_rad_s: f64,
    pub(super) start_s: f64,
    pub(super) fade_in_s: f64,
}

impl Move {
    /// `from` for `t ≤ start`, `to` for `t ≥ start + T`, the profile in between.
    #[inline]
    pub(super) fn at(&self, t_s: f64) -> RefSample {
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
    pub(super) fn at(&self, t_s: f64) -> RefSample {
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
    pub(super) fn at(&self, t_s: f64) -> RefSample {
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
