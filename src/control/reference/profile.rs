//! The normalised move shapes `s(τ)` and their derivatives: the profile of a move, and the
//! septic blend of the sine's fade-in and of [`RefSample::with_fading_offset`].
//!
//! [`RefSample::with_fading_offset`]: super::RefSample::with_fading_offset

use serde::{Deserialize, Serialize};

/// The normalised shape `s(τ)`, `τ ∈ [0, 1]`, of a move (see the [module docs](super)).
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
    pub(super) fn s_lower_half(self, tau: f64) -> f64 {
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
    pub(super) fn derivatives(self, tau: f64, u: f64) -> [f64; 3] {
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
