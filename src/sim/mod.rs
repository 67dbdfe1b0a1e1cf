//! Offline, deterministic studies: the plant and the observers stepped in one process, with
//! no clock. The same seed gives a bit-identical trace.
//!
//! * [`closed_loop`]: `ehactl sim closed-loop`, the NDO-SMC on the P1 rig or P2's cylinder.
//! * [`observers`]: `ehactl sim observers`, P1's HSMO / AHSMO / A+HSMO comparison.
//! * [`sweep`]: `ehactl sim observer-sweep`, the gain sweep behind `config/p1-tuned.toml`.
//! * [`manipulator`]: `ehactl sim manipulator`, P3's ANDO, BSMC and OBSMC on its arms.
//! * [`trace`]: a column store written as CSV.
//! * [`spread`]: every figure's range under one-ulp perturbations of the initial state.
//! * [`budget`]: the memory a study will allocate, checked against a limit before it starts.

pub mod budget;
pub mod closed_loop;
pub mod manipulator;
pub mod observers;
pub mod spread;
pub mod sweep;
pub mod trace;
