//! Plant physics, pure: no I/O, no clock, no allocation, fixed-size nalgebra types.
//!
//! * [`eha`]: P1's nominal fifth-order double-rod EHA model, eqs. (1)–(5), and its
//!   parameter set (Table 1).
//! * [`p1`]: the simulated P1 rig: the nominal model plus everything P1 leaves to the rig
//!   (friction, dead zone, spool bias, flow law, leakage, the isolator load, stroke limits,
//!   sensor noise), integrated with fixed-step RK4 under a zero-order-held input.
//! * [`p2`]: P2's single-rod cylinder with LuGre friction and a position-proportional load.
//! * [`manipulator`]: P3's two-link (eqs. 38–42) and single-link (eq. 43) arms with unknown
//!   payloads, generic over the number of joints.
//! * [`friction`]: Stribeck (static) and LuGre (dynamic) friction.
//! * [`integrate`]: the fixed-step RK4 integrator.
//! * [`noise`]: a seeded, portable Gaussian noise source.
//! * [`perturb`]: an initial state moved by whole ulps (the round-off sensitivity study).

pub mod eha;
pub mod friction;
pub mod integrate;
pub mod manipulator;
pub mod noise;
pub mod p1;
pub mod p2;
pub mod perturb;

pub use eha::{EhaParams, Measurement, State5};
