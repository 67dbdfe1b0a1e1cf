//! Commands that start other ehactl processes and collect their outputs: the demo
//! ([`demo`], controller + simulated plant), the soak ([`soak`]), the latency benchmark's
//! rounds ([`bench`]) and the UDP chain ([`udp_chain`], controller + bridge + fake driver).
//! Nothing here runs on a real-time path.

pub mod bench;
pub mod demo;
pub mod soak;
pub mod udp_chain;
