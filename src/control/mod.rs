//! Position control, pure: no I/O, no clock, no allocation.
//!
//! * [`smc`]: P2's sliding-mode controller (surface, reaching law, switching gains, boundary
//!   layers) and docs/maths.md's composite law for the P1 rig.
//! * [`ndo`]: P2's nonlinear disturbance observer (eq. 25) and its reference filter (eq. 26).
//! * [`obsmc`]: P3's basic SMC (eq. 6) and observer-based SMC (eq. 33) for manipulators.
//! * [`reference`](mod@reference): references smooth to the third derivative.
//!
//! When it runs: once per sample, after the observer, with the observer's estimates mapped to
//! the third-order model (`crate::pipeline`); its output is the valve command for the next period.

pub mod ndo;
pub mod obsmc;
pub mod reference;
pub mod smc;

pub use smc::{ControlInput, ControlOutput, NdoSmc, SmcParams};
