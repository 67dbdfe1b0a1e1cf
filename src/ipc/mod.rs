//! iceoryx2 wire types and services (DESIGN §3; notes/platform.md on iceoryx2 0.10).
//!
//! * [`wire`]: the frames, `#[repr(C)]`, fixed-width, no implicit padding, layout-versioned.
//! * [`services`]: the services under a configurable prefix, their QoS, and thin send/receive
//!   helpers. Ports hold `Rc` and are `!Send`: create them on the thread that uses them.

pub mod services;
pub mod wire;
