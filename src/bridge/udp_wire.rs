//! The UDP datagrams between the bridge and a rig's driver
//! (`docs/wire-udp.md` is the third-party description of the same bytes).
//!
//! Two fixed-size datagrams, one each way per cycle, every multi-byte field little-endian
//! whatever the host, no implicit padding, a CRC-32 (IEEE 802.3, the one of zlib and
//! Python's `zlib.crc32`) over every byte before it:
//!
//! * [`SensorDatagram`], driver → bridge, [`SENSOR_LEN`] = 548 bytes, magic `EHAS`;
//! * [`CommandDatagram`], bridge → driver, [`COMMAND_LEN`] = 188 bytes, magic `EHAC`.
//!
//! Layout version 2 ([`UDP_LAYOUT_VERSION`]): 16 axis slots ([`MAX_AXES`]) in both, and the
//! command datagram's bytes 52..56 carry the controller's `fault_axis` (version 1 had 4 slots,
//! 164 and 92 bytes, and a zero `reserved` word there). A datagram of another version is
//! refused as [`Malformed::BadVersion`] whatever its length; [`layout_version_of`] and
//! [`foreign_version_note`] name it.
//!
//! Decoding is a view, not a copy: [`decode_sensor`] and [`decode_command`] check the
//! datagram in a fixed order (length enough for the header → magic → version → exact length →
//! CRC → axis count) and return a reference into the receive buffer (zerocopy, byte-order
//! types, alignment 1). They never allocate and never panic, whatever the bytes. Encoding
//! writes into a caller's fixed array. Pure: no I/O, no clock.
//!
//! What is not the codec's business: whether the datagram came from the configured peer and
//! whether its `seq` is fresh and within the window ([`SeqGate`]), whether its MAC tag is
//! right ([`crate::bridge::mac`]); all are counted in [`MalformedCounts`] beside
//! the codec's own classes, so one struct tells every reason a datagram was not forwarded.

use serde::Serialize;
use zerocopy::little_endian::{F64, U16, U32, U64};
use zerocopy::{FromBytes, Immutable, IntoBytes, KnownLayout, Unaligned};

use crate::wire::MAX_AXES;

/// Magic of a sensor datagram: the ASCII bytes `EHAS`.
pub const SENSOR_MAGIC: [u8; 4] = *b"EHAS";
/// Magic of a command datagram: the ASCII bytes `EHAC`.
pub const COMMAND_MAGIC: [u8; 4] = *b"EHAC";
/// The datagram layout version this build writes and reads.
pub const UDP_LAYOUT_VERSION: u16 = 2;
/// Bytes of a sensor datagram (layout version 2: 16 axis slots).
pub const SENSOR_LEN: usize = 32 + 32 * MAX_AXES + 4;
/// Bytes of a command datagram (layout version 2: 16 axis slots).
pub const COMMAND_LEN: usize = 56 + 8 * MAX_AXES + 4;
/// Bytes of the common header a decoder needs before it can tell anything but "short":
/// magic, version, axis count.
pub const HEADER_LEN: usize = 8;
/// A receive buffer one byte longer than the longest datagram (a sensor datagram with its
/// MAC tag, [`crate::bridge::mac::TAG_LEN`]), so an over-long datagram is seen as such instead
/// of being silently truncated to a valid length.
pub const RECV_BUF_LEN: usize = SENSOR_LEN + crate::bridge::mac::TAG_LEN + 1;

/// [`CommandDatagram::flags`] bit: the bridge's command watchdog has latched; the `u_v` are
/// its safe command.
pub const FLAG_SAFE_COMMAND: u32 = 1 << 0;
/// [`CommandDatagram::flags`] bit: no fresh command arrived for this sample; the `u_v` repeat
/// the last one (or are the safe command, with [`FLAG_SAFE_COMMAND`]).
pub const FLAG_HELD: u32 = 1 << 1;
/// All flag bits defined in layout versions 1 and 2; others are zero.
pub const FLAG_KNOWN_BITS: u32 = FLAG_SAFE_COMMAND | FLAG_HELD;

// ------------------------------------------------------------------------------------------
// CRC-32
// ------------------------------------------------------------------------------------------

/// The reflected IEEE 802.3 polynomial.
const CRC_POLY: u32 = 0xEDB8_8320;

/// The byte-at-a-time table, built at compile time.
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                CRC_POLY ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// CRC-32 (IEEE 802.3: reflected, initial value and final XOR `0xFFFF_FFFF`) of `bytes`;
/// `crc32(b"123456789") == 0xCBF4_3926`, equal to zlib's `crc32`.
pub const fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    let mut i = 0;
    while i < bytes.len() {
        c = CRC_TABLE[((c ^ bytes[i] as u32) & 0xFF) as usize] ^ (c >> 8);
        i += 1;
    }
    !c
}

// ------------------------------------------------------------------------------------------
// The datagrams
// ------------------------------------------------------------------------------------------

/// One axis of a [`SensorDatagram`], 32 bytes: the values and status bits of
/// [`crate::wire::SensorAxis`], little-endian.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned,
)]
pub struct SensorAxisLe {
    /// Piston position \[m\].
    pub y_m: F64,
    /// Load pressure `P_L` \[Pa\].
    pub p_l_pa: F64,
    /// Spool signal `v_e` \[V\].
    pub v_e_v: F64,
    /// `STATUS_*` bits of `crate::wire` (the same bits as the iceoryx2 frame).
    pub status: U32,
    /// Zero.
    pub reserved: U32,
}

/// Driver → bridge, one per sample, [`SENSOR_LEN`] bytes.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned,
)]
pub struct SensorDatagram {
    /// [`SENSOR_MAGIC`].
    pub magic: [u8; 4],
    /// [`UDP_LAYOUT_VERSION`].
    pub version: U16,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: U16,
    /// +1 per sample; the bridge forwards only increasing values.
    pub seq: U64,
    /// Sample instant on the driver's clock \[ns\].
    pub t_sample_ns: U64,
    /// Instant the datagram was sent, driver's clock \[ns\].
    pub t_send_ns: U64,
    /// Axis slots; unused ones are zero.
    pub axes: [SensorAxisLe; MAX_AXES],
    /// CRC-32 of bytes `0..544`.
    pub crc: U32,
}

/// Bridge → driver, one per sensor datagram, [`COMMAND_LEN`] bytes.
#[repr(C)]
#[derive(
    Clone, Copy, Debug, PartialEq, FromBytes, IntoBytes, KnownLayout, Immutable, Unaligned,
)]
pub struct CommandDatagram {
    /// [`COMMAND_MAGIC`].
    pub magic: [u8; 4],
    /// [`UDP_LAYOUT_VERSION`].
    pub version: U16,
    /// Axes in use, `1..=MAX_AXES`.
    pub axis_count: U16,
    /// +1 per command datagram.
    pub seq: U64,
    /// `seq` of the sensor datagram this answers.
    pub sample_seq: U64,
    /// That sensor datagram's `t_sample_ns`, echoed (driver's clock) \[ns\].
    pub t_sample_ns: U64,
    /// Instant the datagram was sent, bridge's clock \[ns\].
    pub t_command_ns: U64,
    /// The controller's state ([`crate::wire::ControllerState`] as u32).
    pub controller_state: U32,
    /// The controller's fault code (0 = none).
    pub fault_code: U32,
    /// `FLAG_*` bits.
    pub flags: U32,
    /// The axis that caused the controller's fault (0-based), or `u32::MAX`
    /// ([`crate::wire::NO_AXIS`]) when no single axis did or there is none (layout version 2).
    pub fault_axis: U32,
    /// Valve command per axis \[V\]; unused slots zero.
    pub u_v: [F64; MAX_AXES],
    /// CRC-32 of bytes `0..184`.
    pub crc: U32,
}

const _: () = assert!(size_of::<SensorAxisLe>() == 32);
const _: () = assert!(size_of::<SensorDatagram>() == SENSOR_LEN);
const _: () = assert!(size_of::<CommandDatagram>() == COMMAND_LEN);
const _: () = assert!(RECV_BUF_LEN > SENSOR_LEN && RECV_BUF_LEN > COMMAND_LEN);

impl SensorAxisLe {
    /// All zero.
    pub const ZERO: Self = Self {
        y_m: F64::ZERO,
        p_l_pa: F64::ZERO,
        v_e_v: F64::ZERO,
        status: U32::ZERO,
        reserved: U32::ZERO,
    };
}

impl SensorDatagram {
    /// A datagram with the magic and version set, everything else zero.
    pub const fn new() -> Self {
        Self {
            magic: SENSOR_MAGIC,
            version: U16::new(UDP_LAYOUT_VERSION),
            axis_count: U16::ZERO,
            seq: U64::ZERO,
            t_sample_ns: U64::ZERO,
            t_send_ns: U64::ZERO,
            axes: [SensorAxisLe::ZERO; MAX_AXES],
            crc: U32::ZERO,
        }
    }

    /// The CRC of this datagram's bytes before the `crc` field.
    pub fn compute_crc(&self) -> u32 {
        crc32(&self.as_bytes()[..SENSOR_LEN - 4])
    }

    /// Fill in the CRC and return the bytes to send.
    pub fn seal(&mut self) -> &[u8; SENSOR_LEN] {
        self.crc = U32::new(self.compute_crc());
        zerocopy::transmute_ref!(&*self)
    }

    /// The axes in use (`axis_count` clamped to [`MAX_AXES`]).
    pub fn active_axes(&self) -> &[SensorAxisLe] {
        &self.axes[..usize::from(self.axis_count.get()).min(MAX_AXES)]
    }
}

impl Default for SensorDatagram {
    fn default() -> Self {
        Self::new()
    }
}

impl CommandDatagram {
    /// A datagram with the magic and version set, everything else zero.
    pub const fn new() -> Self {
        Self {
            magic: COMMAND_MAGIC,
            version: U16::new(UDP_LAYOUT_VERSION),
            axis_count: U16::ZERO,
            seq: U64::ZERO,
            sample_seq: U64::ZERO,
            t_sample_ns: U64::ZERO,
            t_command_ns: U64::ZERO,
            controller_state: U32::ZERO,
            fault_code: U32::ZERO,
            flags: U32::ZERO,
            fault_axis: U32::new(crate::wire::NO_AXIS),
            u_v: [F64::ZERO; MAX_AXES],
            crc: U32::ZERO,
        }
    }

    /// The CRC of this datagram's bytes before the `crc` field.
    pub fn compute_crc(&self) -> u32 {
        crc32(&self.as_bytes()[..COMMAND_LEN - 4])
    }

    /// Fill in the CRC and return the bytes to send.
    pub fn seal(&mut self) -> &[u8; COMMAND_LEN] {
        self.crc = U32::new(self.compute_crc());
        zerocopy::transmute_ref!(&*self)
    }
}

impl Default for CommandDatagram {
    fn default() -> Self {
        Self::new()
    }
}

// ------------------------------------------------------------------------------------------
// Decoding
// ------------------------------------------------------------------------------------------

/// Why the codec refused a datagram, in the order the checks run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, thiserror::Error)]
pub enum Malformed {
    /// Fewer bytes than the header, or than this version's datagram.
    #[error("short datagram")]
    Short,
    /// More bytes than this version's datagram.
    #[error("over-long datagram")]
    Long,
    /// Not the magic of the expected datagram kind.
    #[error("bad magic")]
    BadMagic,
    /// A layout version this build does not read.
    #[error("bad layout version")]
    BadVersion,
    /// The CRC does not match the bytes.
    #[error("bad CRC")]
    BadCrc,
    /// `axis_count` outside `1..=MAX_AXES` (in a datagram whose CRC is right).
    #[error("bad axis count")]
    BadAxisCount,
}

/// The checks both kinds share; `len` is the datagram size of `magic`'s kind.
fn check(bytes: &[u8], magic: [u8; 4], len: usize) -> Result<(), Malformed> {
    if bytes.len() < HEADER_LEN {
        return Err(Malformed::Short);
    }
    if bytes[0..4] != magic {
        return Err(Malformed::BadMagic);
    }
    if u16::from_le_bytes([bytes[4], bytes[5]]) != UDP_LAYOUT_VERSION {
        return Err(Malformed::BadVersion);
    }
    if bytes.len() < len {
        return Err(Malformed::Short);
    }
    if bytes.len() > len {
        return Err(Malformed::Long);
    }
    let (body, tail) = bytes.split_at(len - 4);
    if crc32(body) != u32::from_le_bytes([tail[0], tail[1], tail[2], tail[3]]) {
        return Err(Malformed::BadCrc);
    }
    let axes = u16::from_le_bytes([bytes[6], bytes[7]]);
    if axes == 0 || usize::from(axes) > MAX_AXES {
        return Err(Malformed::BadAxisCount);
    }
    Ok(())
}

/// The layout version a datagram says it has (bytes 4..6, either kind), without any other
/// check; `None` when it is too short to hold one. For naming the version of a datagram
/// refused as [`Malformed::BadVersion`].
pub fn layout_version_of(bytes: &[u8]) -> Option<u16> {
    match bytes {
        [_, _, _, _, lo, hi, ..] => Some(u16::from_le_bytes([*lo, *hi])),
        _ => None,
    }
}

/// What to tell the operator about a datagram of layout `version` from `peer` that this build
/// cannot read: `datagram layout version 1 from 10.0.0.2:9000; this build reads version 2`.
pub fn foreign_version_note(version: u16, peer: impl core::fmt::Display) -> String {
    format!(
        "datagram layout version {version} from {peer}; this build reads version {UDP_LAYOUT_VERSION}"
    )
}

/// View `bytes` (one received datagram, exactly as long as it came) as a sensor datagram.
pub fn decode_sensor(bytes: &[u8]) -> Result<&SensorDatagram, Malformed> {
    check(bytes, SENSOR_MAGIC, SENSOR_LEN)?;
    // The length was checked above; the conversion cannot fail (alignment is 1).
    SensorDatagram::ref_from_bytes(bytes).map_err(|_| Malformed::Short)
}

/// View `bytes` (one received datagram, exactly as long as it came) as a command datagram.
pub fn decode_command(bytes: &[u8]) -> Result<&CommandDatagram, Malformed> {
    check(bytes, COMMAND_MAGIC, COMMAND_LEN)?;
    CommandDatagram::ref_from_bytes(bytes).map_err(|_| Malformed::Short)
}

// ------------------------------------------------------------------------------------------
// Freshness and counting
// ------------------------------------------------------------------------------------------

/// What [`SeqGate::judge`] says of a `seq`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer than the last accepted one, and within the window (or the first one).
    Fresh,
    /// Not newer than the last accepted one (a duplicate or going back).
    Stale,
    /// More than the window ahead of the last accepted one.
    Jump,
}

/// Accepts only strictly increasing `seq` values no more than `window` ahead of the last
/// accepted one (the first one is always accepted). A refused `seq` is never adopted: one
/// forged datagram numbered far ahead does not make every later genuine one look stale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SeqGate {
    last: Option<u64>,
    window: u64,
}

impl Default for SeqGate {
    fn default() -> Self {
        Self::new()
    }
}

impl SeqGate {
    /// A gate that has seen nothing, with no window (any increase is fresh).
    pub const fn new() -> Self {
        Self::with_window(u64::MAX)
    }

    /// A gate that has seen nothing and refuses a `seq` more than `window` (at least 1)
    /// ahead of the last accepted one.
    pub const fn with_window(window: u64) -> Self {
        Self {
            last: None,
            window: if window == 0 { 1 } else { window },
        }
    }

    /// What `seq` would be, without accepting it.
    pub fn judge(&self, seq: u64) -> SeqVerdict {
        match self.last {
            None => SeqVerdict::Fresh,
            Some(l) if seq <= l => SeqVerdict::Stale,
            Some(l) if seq - l > self.window => SeqVerdict::Jump,
            Some(_) => SeqVerdict::Fresh,
        }
    }

    /// Whether `seq` is [`SeqVerdict::Fresh`]; if so it becomes the last accepted.
    pub fn accept(&mut self, seq: u64) -> bool {
        let fresh = self.judge(seq) == SeqVerdict::Fresh;
        if fresh {
            self.last = Some(seq);
        }
        fresh
    }

    /// Forget the last accepted `seq` (a new session of the driver).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The last accepted `seq`.
    pub fn last(&self) -> Option<u64> {
        self.last
    }
}

/// Every reason a received datagram was dropped, one counter each.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct MalformedCounts {
    /// Shorter than the header or the datagram ([`Malformed::Short`]).
    pub short: u64,
    /// Longer than the datagram ([`Malformed::Long`]).
    pub long: u64,
    /// [`Malformed::BadMagic`].
    pub bad_magic: u64,
    /// [`Malformed::BadVersion`].
    pub bad_version: u64,
    /// [`Malformed::BadCrc`].
    pub bad_crc: u64,
    /// [`Malformed::BadAxisCount`].
    pub bad_axis_count: u64,
    /// From an address other than the configured peer's (checked before decoding).
    pub wrong_peer: u64,
    /// Well-formed, but its `seq` is not newer than the last accepted one.
    pub stale_seq: u64,
    /// Well-formed, but its `seq` is more than `bridge.seq_window` ahead of the last accepted
    /// one (never adopted).
    pub seq_jump: u64,
    /// The MAC is enabled and the datagram has no tag or a wrong one (checked right after
    /// the source address, before anything else reads it).
    pub unauthenticated: u64,
    /// Timer and triggered modes: a sensor datagram flagged end of run that the driver did not
    /// confirm by falling silent (another datagram of the driver came after it): not forwarded.
    pub unconfirmed_end_of_run: u64,
}

impl MalformedCounts {
    /// Count one codec refusal.
    pub fn record(&mut self, m: Malformed) {
        let c = match m {
            Malformed::Short => &mut self.short,
            Malformed::Long => &mut self.long,
            Malformed::BadMagic => &mut self.bad_magic,
            Malformed::BadVersion => &mut self.bad_version,
            Malformed::BadCrc => &mut self.bad_crc,
            Malformed::BadAxisCount => &mut self.bad_axis_count,
        };
        *c += 1;
    }

    /// All dropped datagrams.
    pub fn total(&self) -> u64 {
        self.short
            + self.long
            + self.bad_magic
            + self.bad_version
            + self.bad_crc
            + self.bad_axis_count
            + self.wrong_peer
            + self.stale_seq
            + self.seq_jump
            + self.unauthenticated
            + self.unconfirmed_end_of_run
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensor(seq: u64) -> SensorDatagram {
        let mut d = SensorDatagram::new();
        d.axis_count = U16::new(1);
        d.seq = U64::new(seq);
        d.t_sample_ns = U64::new(1_000_000 * seq);
        d.t_send_ns = U64::new(1_000_000 * seq + 7);
        d.axes[0].y_m = F64::new(0.05);
        d.axes[0].p_l_pa = F64::new(-1.5e5);
        d.axes[0].v_e_v = F64::new(0.25);
        d.axes[0].status = U32::new(2);
        d
    }

    #[test]
    fn crc_matches_the_check_value_and_crc32fast() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        let mut h = crc32fast::Hasher::new();
        let data: Vec<u8> = (0..=255u8).cycle().take(1000).collect();
        h.update(&data);
        assert_eq!(crc32(&data), h.finalize());
    }

    #[test]
    fn offsets_match_the_documented_table() {
        use std::mem::offset_of;
        assert_eq!(offset_of!(SensorDatagram, version), 4);
        assert_eq!(offset_of!(SensorDatagram, axis_count), 6);
        assert_eq!(offset_of!(SensorDatagram, seq), 8);
        assert_eq!(offset_of!(SensorDatagram, t_sample_ns), 16);
        assert_eq!(offset_of!(SensorDatagram, t_send_ns), 24);
        assert_eq!(offset_of!(SensorDatagram, axes), 32);
        assert_eq!(offset_of!(SensorDatagram, crc), 544);
        assert_eq!(offset_of!(SensorAxisLe, y_m), 0);
        assert_eq!(offset_of!(SensorAxisLe, p_l_pa), 8);
        assert_eq!(offset_of!(SensorAxisLe, v_e_v), 16);
        assert_eq!(offset_of!(SensorAxisLe, status), 24);
        assert_eq!(offset_of!(SensorAxisLe, reserved), 28);
        assert_eq!(size_of::<[SensorAxisLe; 16]>(), 512);
        assert_eq!((SENSOR_LEN, COMMAND_LEN, MAX_AXES), (548, 188, 16));
        assert_eq!(offset_of!(CommandDatagram, version), 4);
        assert_eq!(offset_of!(CommandDatagram, axis_count), 6);
        assert_eq!(offset_of!(CommandDatagram, seq), 8);
        assert_eq!(offset_of!(CommandDatagram, sample_seq), 16);
        assert_eq!(offset_of!(CommandDatagram, t_sample_ns), 24);
        assert_eq!(offset_of!(CommandDatagram, t_command_ns), 32);
        assert_eq!(offset_of!(CommandDatagram, controller_state), 40);
        assert_eq!(offset_of!(CommandDatagram, fault_code), 44);
        assert_eq!(offset_of!(CommandDatagram, flags), 48);
        assert_eq!(offset_of!(CommandDatagram, fault_axis), 52);
        assert_eq!(offset_of!(CommandDatagram, u_v), 56);
        assert_eq!(offset_of!(CommandDatagram, crc), 184);
    }

    #[test]
    fn round_trips_are_exact_and_little_endian() {
        let mut d = sensor(0x0102_0304_0506_0708);
        let bytes = *d.seal();
        assert_eq!(&bytes[0..4], b"EHAS");
        assert_eq!(&bytes[4..8], &[2, 0, 1, 0]);
        assert_eq!(&bytes[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&bytes[32..40], &0.05f64.to_le_bytes());
        let got = decode_sensor(&bytes).unwrap();
        assert_eq!(*got, d);
        assert_eq!(got.active_axes().len(), 1);

        let mut c = CommandDatagram::new();
        c.axis_count = U16::new(16);
        c.sample_seq = U64::new(9);
        c.fault_axis = U32::new(11);
        for (i, u) in c.u_v.iter_mut().enumerate() {
            *u = F64::new(i as f64 - 7.5);
        }
        c.u_v[2] = F64::new(f64::MIN_POSITIVE);
        c.u_v[15] = F64::new(-0.0);
        c.flags = U32::new(FLAG_HELD);
        let bytes = *c.seal();
        assert_eq!(&bytes[52..56], &11u32.to_le_bytes());
        assert_eq!(&bytes[56 + 8 * 15..184], &(-0.0f64).to_le_bytes());
        let got = decode_command(&bytes).unwrap();
        assert_eq!(got.u_v[15].get().to_bits(), (-0.0f64).to_bits());
        assert_eq!(got.fault_axis.get(), 11);
        assert_eq!(*got, c);
        assert_eq!(
            CommandDatagram::new().fault_axis.get(),
            crate::wire::NO_AXIS,
            "no fault axis until one is set"
        );

        let mut all = sensor(5);
        all.axis_count = U16::new(16);
        all.axes[15].y_m = F64::new(-0.125);
        let bytes = *all.seal();
        assert_eq!(
            &bytes[32 + 32 * 15..32 + 32 * 15 + 8],
            &(-0.125f64).to_le_bytes()
        );
        assert_eq!(decode_sensor(&bytes).unwrap().active_axes().len(), 16);
    }

    #[test]
    fn each_class_is_told_apart() {
        let mut d = sensor(3);
        let good = *d.seal();
        let mut buf = [0u8; RECV_BUF_LEN];
        buf[..SENSOR_LEN].copy_from_slice(&good);
        assert_eq!(decode_sensor(&good[..7]), Err(Malformed::Short));
        assert_eq!(
            decode_sensor(&good[..SENSOR_LEN - 1]),
            Err(Malformed::Short)
        );
        assert_eq!(decode_sensor(&buf), Err(Malformed::Long));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(decode_sensor(&b), Err(Malformed::BadMagic));
        assert_eq!(
            decode_command(&good[..COMMAND_LEN]),
            Err(Malformed::BadMagic)
        );
        let mut b = good;
        b[4] = 3;
        assert_eq!(decode_sensor(&b), Err(Malformed::BadVersion));
        assert_eq!(layout_version_of(&b), Some(3));
        let mut b = good;
        b[40] ^= 0x10;
        assert_eq!(decode_sensor(&b), Err(Malformed::BadCrc));
        let mut bad_axes = sensor(3);
        bad_axes.axis_count = U16::new(17);
        assert_eq!(decode_sensor(bad_axes.seal()), Err(Malformed::BadAxisCount));
        bad_axes.axis_count = U16::new(16);
        assert!(
            decode_sensor(bad_axes.seal()).is_ok(),
            "16 axes is the most"
        );
        bad_axes.axis_count = U16::new(0);
        assert_eq!(decode_sensor(bad_axes.seal()), Err(Malformed::BadAxisCount));
    }

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    /// The worked examples of `docs/wire-udp.md` (computed there with Python's `struct` and
    /// `zlib.crc32` from the byte table alone).
    #[test]
    fn the_documented_worked_examples() {
        let mut d = SensorDatagram::new();
        d.axis_count = U16::new(1);
        d.seq = U64::new(42);
        d.t_sample_ns = U64::new(1_000_000_000);
        d.t_send_ns = U64::new(1_000_012_500);
        d.axes[0].y_m = F64::new(0.05);
        d.axes[0].p_l_pa = F64::new(-150_000.0);
        d.axes[0].v_e_v = F64::new(0.25);
        d.axes[0].status = U32::new(2);
        let b = *d.seal();
        assert_eq!(d.crc.get(), 0x3940_35AE);
        assert_eq!(
            hex(&b[..64]),
            "45484153020001002a0000000000000000ca9a3b00000000d4fa9a3b00000000\
             9a9999999999a93f00000000804f02c1000000000000d03f0200000000000000"
        );
        assert!(b[64..544].iter().all(|&x| x == 0));
        assert_eq!(hex(&b[544..]), "ae354039");

        let mut c = CommandDatagram::new();
        c.axis_count = U16::new(1);
        c.seq = U64::new(42);
        c.sample_seq = U64::new(42);
        c.t_sample_ns = U64::new(1_000_000_000);
        c.t_command_ns = U64::new(1_000_180_000);
        c.controller_state = U32::new(2);
        c.u_v[0] = F64::new(1.5);
        let b = *c.seal();
        assert_eq!(c.crc.get(), 0xBF1E_1838);
        assert_eq!(
            hex(&b[..64]),
            "45484143020001002a000000000000002a0000000000000000ca9a3b00000000\
             20899d3b00000000020000000000000000000000ffffffff000000000000f83f"
        );
        assert!(b[64..184].iter().all(|&x| x == 0));
        assert_eq!(hex(&b[184..]), "38181ebf");
    }

    /// A datagram of layout version 1 (4 axis slots: 164 and 92 bytes) is refused as
    /// `bad_version`, whatever its length, and its version can be named.
    #[test]
    fn a_version_1_datagram_is_refused_as_bad_version() {
        let mut v1 = [0u8; 164];
        v1[..4].copy_from_slice(b"EHAS");
        v1[4..6].copy_from_slice(&1u16.to_le_bytes());
        v1[6..8].copy_from_slice(&1u16.to_le_bytes());
        let crc = crc32(&v1[..160]);
        v1[160..].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(decode_sensor(&v1), Err(Malformed::BadVersion));
        assert_eq!(layout_version_of(&v1), Some(1));
        let mut c1 = [0u8; 92];
        c1[..4].copy_from_slice(b"EHAC");
        c1[4..6].copy_from_slice(&1u16.to_le_bytes());
        assert_eq!(decode_command(&c1), Err(Malformed::BadVersion));
        assert_eq!(layout_version_of(&c1[..5]), None);
        assert_eq!(
            foreign_version_note(1, "127.0.0.1:47101"),
            "datagram layout version 1 from 127.0.0.1:47101; this build reads version 2"
        );
    }

    #[test]
    fn seq_gate_accepts_only_increasing() {
        let mut g = SeqGate::new();
        assert!(g.accept(5));
        assert!(!g.accept(5));
        assert!(!g.accept(4));
        assert!(g.accept(7));
        assert_eq!(g.last(), Some(7));
        let mut g = SeqGate::new();
        assert!(g.accept(0));
        assert!(!g.accept(0));
    }

    #[test]
    fn seq_gate_refuses_a_jump_beyond_its_window_without_adopting_it() {
        let mut g = SeqGate::with_window(10);
        assert!(g.accept(100));
        assert_eq!(g.judge(1 << 63), SeqVerdict::Jump);
        assert!(!g.accept(1 << 63));
        assert!(!g.accept(111));
        assert_eq!(g.last(), Some(100), "a refused jump is not adopted");
        assert!(g.accept(110), "exactly the window ahead is fresh");
        assert_eq!(g.judge(110), SeqVerdict::Stale);
        g.reset();
        assert!(g.accept(3), "a reset gate takes any seq");
    }

    #[test]
    fn counts_add_up() {
        let mut c = MalformedCounts::default();
        for m in [
            Malformed::Short,
            Malformed::Long,
            Malformed::BadMagic,
            Malformed::BadVersion,
            Malformed::BadCrc,
            Malformed::BadAxisCount,
        ] {
            c.record(m);
        }
        c.wrong_peer += 1;
        c.stale_seq += 1;
        c.seq_jump += 1;
        c.unauthenticated += 1;
        c.unconfirmed_end_of_run += 1;
        assert_eq!(c.total(), 11);
    }
}
