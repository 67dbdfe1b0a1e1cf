//! The bridge to a real rig's driver over UDP: the datagram codec ([`udp_wire`], pure), the
//! socket ([`socket`], the only code here that touches the OS), the bridge node that takes the
//! simulated plant's place on iceoryx2 ([`node`], `ehactl bridge`), and the driver end around
//! the simulated rig ([`fake_driver`], `ehactl fake-driver`). The byte layout for third
//! parties is `docs/wire-udp.md`; the three-process chain is
//! [`crate::orchestrate::udp_chain`] (`ehactl udp-demo`).

pub mod fake_driver;
pub mod mac;
pub mod node;
pub mod socket;
pub mod udp_wire;
