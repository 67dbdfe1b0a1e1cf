//! The bridge to a real rig's driver over UDP (issue 7; DESIGN §2 "or bridge to a real
//! driver"): the datagram codec ([`udp_wire`], pure), the socket ([`socket`], the only code
//! here that touches the OS), and the three-process chain controller ⇄ iceoryx2 ⇄ bridge ⇄
//! UDP ⇄ fake driver ([`chain`], `ehactl udp-demo`).
//!
//! The processes themselves are [`crate::process::bridge`] (`ehactl bridge`) and
//! [`crate::process::fake_driver`] (`ehactl fake-driver`). The byte layout for third parties
//! is `docs/wire-udp.md`.

pub mod chain;
pub mod socket;
pub mod udp_wire;
