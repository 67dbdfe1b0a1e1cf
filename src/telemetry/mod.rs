//! Recording and presentation: plots now; the telemetry recorder of the real-time loop later.

pub mod plot;
