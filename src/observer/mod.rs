//! State and disturbance observers, pure: no I/O, no clock, no allocation.
//!
//! * [`levant`]: Levant's recursive arbitrary-order differentiator (P1 eqs. 11–12).
//! * [`gain`]: the gain laws — fixed (HSMO), constant-rate (AHSMO, P1 eq. 14) and
//!   error-proportional (A+HSMO, P1 eq. 15).
//! * [`eha`]: the EHA observer of P1 composed of three differentiator channels, in both
//!   readings of docs/maths.md §1.3/§1.9, with the disturbance reconstruction of eq. (13).
//! * [`ando`]: P3's adaptive-gain nonlinear disturbance observer (eqs. 8, 22) with the
//!   singular-`Jᵀ` guard of docs/maths.md §3.8, and Chen's NDO (eq. 45), for manipulators.
//!
//! When it runs: once per sample, after the measurement is taken and before the controller;
//! it needs the command that was *applied* during the previous period (docs/maths.md §1.3, §4.1).

pub mod ando;
pub mod eha;
pub mod gain;
pub mod levant;

pub use eha::{EhaObserver, Form, HsmoEstimate, ObserverParams, Rejected, Stepping};
pub use gain::{AdaptiveGain, GainLaw, GainSchedule};
pub use levant::{Discretisation, Levant};
