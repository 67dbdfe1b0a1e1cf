//! Offline, deterministic studies: the plant and the observers stepped in one process, with
//! no clock. The same seed gives a bit-identical trace.
//!
//! * [`observers`]: `ehactl sim observers`, P1's HSMO / AHSMO / A+HSMO comparison.
//! * [`sweep`]: `ehactl sim observer-sweep`, the gain sweep behind `config/p1-tuned.toml`.
//! * [`trace`]: a column store written as CSV.

pub mod observers;
pub mod sweep;
pub mod trace;
