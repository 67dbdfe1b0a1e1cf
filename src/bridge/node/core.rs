//! The bridge's core: the driver's datagrams in, sensor frames out; the controller's commands
//! in, command datagrams out; the watchdog, the driver's sessions and the malformed-datagram
//! counts in between. No iceoryx2, no socket, no clock: every instant is an argument.
//!
//! A sample, in order: [`BridgeCore::datagram`] (accept or refuse what the socket received;
//! `Some` is the sensor frame to publish), then for each command frame received while
//! waiting [`BridgeCore::offer`] (is it the answer?), then [`BridgeCore::answer`] (the
//! watchdog and the command datagram to send). [`BridgeCore::quiet`] accounts a receive
//! timeout. All run on the real-time path: no allocation, no system call.

use zerocopy::little_endian::{F64, U16, U32, U64};

use crate::bridge::mac::{MacKey, TAG_LEN};
use crate::bridge::udp_wire::{
    self, COMMAND_LEN, CommandDatagram, FLAG_HELD, FLAG_SAFE_COMMAND, Malformed, MalformedCounts,
    SensorDatagram, SeqGate, SeqVerdict,
};
use crate::config::io_nodes::BridgeSettings;
use crate::config::realtime::Mode;
use crate::safety::CommandWatchdog;
use crate::wire::{
    CommandFrame, ControllerState, LAYOUT_VERSION, MAX_AXES, NO_AXIS, STATUS_END_OF_RUN,
    STATUS_SAFE_COMMAND_LATCHED, SensorAxis, SensorFrame,
};

/// A sample accepted by [`BridgeCore::datagram`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forward<'a> {
    /// The sensor frame to publish (sample `frame.seq`).
    pub frame: &'a SensorFrame,
    /// The sensor hop: receipt − the driver's `t_send_ns` \[ns\].
    pub sensor_hop_ns: i64,
}

/// The counters of a run so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeCounts {
    /// Datagrams received, from anyone, valid or not.
    pub received: u64,
    /// Sensor frames published.
    pub forwarded: u64,
    /// Command datagrams sent.
    pub sent: u64,
    /// Of those, with a fresh command of a Running controller.
    pub fresh: u64,
    /// Of those, without one.
    pub held: u64,
    /// Times the driver went silent for longer than `driver_timeout_ms`.
    pub driver_losses: u64,
    /// Driver sessions (1, plus one per restart of the driver).
    pub driver_sessions: u64,
}

/// Why [`BridgeCore::judge`] refuses a datagram: one class of [`MalformedCounts`] each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refusal {
    WrongPeer,
    Unauthenticated,
    Malformed(Malformed),
    Stale,
    Jump,
}

/// A datagram [`BridgeCore::judge`] would accept.
#[derive(Clone, Copy, Debug)]
struct Judged {
    d: SensorDatagram,
    /// The driver came back after a silence numbering from elsewhere: a new session.
    new_session: bool,
    /// The driver was silent (or never seen) before it.
    after_silence: bool,
}

/// The bridge without its socket and ports.
#[derive(Clone, Debug)]
pub struct BridgeCore {
    lockstep: bool,
    safe_u: f64,
    driver_timeout_ns: u64,
    mac: Option<MacKey>,
    wire: [u8; COMMAND_LEN + TAG_LEN],
    gate: SeqGate,
    seq_offset: u64,
    last_published: Option<u64>,
    watchdog: CommandWatchdog,
    malformed: MalformedCounts,
    frame: SensorFrame,
    answer: CommandDatagram,
    u: [f64; MAX_AXES],
    state: u32,
    fault: u32,
    fault_axis: u32,
    /// The layout version of the first datagram of the driver refused as `bad_version`.
    foreign_version: Option<u16>,
    counts: BridgeCounts,
    last_rx: Option<u64>,
    present: bool,
    // The sample being answered.
    n: usize,
    driver_seq: U64,
    driver_t_sample: U64,
    end_of_run: bool,
    fresh: bool,
}

impl BridgeCore {
    /// A core with these settings. Not real-time.
    pub fn new(s: &BridgeSettings) -> Self {
        Self {
            lockstep: s.mode == Mode::Lockstep,
            safe_u: s.safe_command_v,
            driver_timeout_ns: s.driver_timeout_ns(),
            mac: None,
            wire: [0; COMMAND_LEN + TAG_LEN],
            gate: SeqGate::with_window(s.seq_window),
            seq_offset: 0,
            last_published: None,
            watchdog: CommandWatchdog::new(s.watchdog_periods),
            malformed: MalformedCounts::default(),
            frame: SensorFrame::zeroed(),
            answer: CommandDatagram::new(),
            u: [s.safe_command_v; MAX_AXES],
            state: ControllerState::Starting as u32,
            fault: 0,
            fault_axis: NO_AXIS,
            foreign_version: None,
            counts: BridgeCounts {
                driver_sessions: 1,
                ..BridgeCounts::default()
            },
            last_rx: None,
            present: false,
            n: 0,
            driver_seq: U64::new(0),
            driver_t_sample: U64::new(0),
            end_of_run: false,
            fresh: false,
        }
    }

    /// Nothing arrived within a receive timeout, at `now_ns`: a driver silent for longer
    /// than `driver_timeout_ms` counts as one loss. Real-time path.
    pub fn quiet(&mut self, now_ns: u64) {
        if self.present
            && self
                .last_rx
                .is_some_and(|t| now_ns - t > self.driver_timeout_ns)
        {
            self.present = false;
            self.counts.driver_losses += 1;
        }
    }

    /// The same core with the MAC enabled: every datagram must carry `key`'s tag, and every
    /// answer from [`BridgeCore::answer_wire`] carries one. Not real-time.
    pub fn with_mac(mut self, key: MacKey) -> Self {
        self.mac = Some(key);
        self
    }

    /// What [`BridgeCore::datagram`] would do with `bytes`, without doing it: the checks in
    /// order — the source, the MAC tag (if enabled), the codec, then the `seq` (fresh and
    /// within the window; after a silence of `driver_timeout_ms` a driver numbering from
    /// an earlier `seq`, or from beyond the window, starts a new session). Real-time path.
    fn judge(&self, bytes: &[u8], from_peer: bool, t_rx_ns: u64) -> Result<Judged, Refusal> {
        if !from_peer {
            return Err(Refusal::WrongPeer);
        }
        let bytes = match &self.mac {
            Some(k) => k.verify(bytes).ok_or(Refusal::Unauthenticated)?,
            None => bytes,
        };
        let d = *udp_wire::decode_sensor(bytes).map_err(Refusal::Malformed)?;
        let seq = d.seq.get();
        let after_silence = !self.present
            || self
                .last_rx
                .is_some_and(|t| t_rx_ns.saturating_sub(t) > self.driver_timeout_ns);
        let verdict = self.gate.judge(seq);
        let new_session =
            after_silence && self.last_published.is_some() && verdict != SeqVerdict::Fresh;
        match verdict {
            _ if new_session => {}
            SeqVerdict::Fresh => {}
            SeqVerdict::Stale => return Err(Refusal::Stale),
            SeqVerdict::Jump => return Err(Refusal::Jump),
        }
        Ok(Judged {
            d,
            new_session,
            after_silence,
        })
    }

    /// Whether [`BridgeCore::datagram`] would accept `bytes` now, and if so whether it is
    /// flagged end of run. Changes nothing, counts nothing. Real-time path.
    pub fn peek(&self, bytes: &[u8], from_peer: bool, t_rx_ns: u64) -> Option<bool> {
        let j = self.judge(bytes, from_peer, t_rx_ns).ok()?;
        let n = usize::from(j.d.axis_count.get());
        Some(
            j.d.axes[..n]
                .iter()
                .any(|a| a.status.get() & STATUS_END_OF_RUN != 0),
        )
    }

    /// Timer and triggered modes: a datagram flagged end of run was held, and another
    /// datagram of the driver came after it, so it was not the driver's last: dropped, counted
    /// (`unconfirmed_end_of_run`). Real-time path.
    pub fn unconfirmed_end_of_run(&mut self) {
        self.counts.received += 1;
        self.malformed.unconfirmed_end_of_run += 1;
    }

    /// A datagram `bytes` received at `t_rx_ns`, `from_peer` if its source is the configured
    /// driver. Refused (counted by class, never forwarded): a wrong source, a missing or wrong
    /// MAC tag (if enabled), a malformed datagram, a `seq` not newer than the last, a `seq`
    /// more than `bridge.seq_window` ahead (never adopted). A driver that comes back after a
    /// silence of `driver_timeout_ms` numbering from an earlier `seq` (or from beyond the
    /// window) has restarted: a new session, whose samples are published as `seq` + offset
    /// so the published `seq` keeps increasing by one. Returns the sensor frame to publish
    /// (its `t_sample_ns` is `t_rx_ns`, the controller's time base). Real-time path.
    pub fn datagram(&mut self, bytes: &[u8], from_peer: bool, t_rx_ns: u64) -> Option<Forward<'_>> {
        self.counts.received += 1;
        let j = match self.judge(bytes, from_peer, t_rx_ns) {
            Ok(j) => j,
            Err(r) => {
                let m = &mut self.malformed;
                match r {
                    Refusal::WrongPeer => m.wrong_peer += 1,
                    Refusal::Unauthenticated => m.unauthenticated += 1,
                    Refusal::Malformed(x) => {
                        m.record(x);
                        if x == Malformed::BadVersion && self.foreign_version.is_none() {
                            self.foreign_version = udp_wire::layout_version_of(bytes);
                        }
                    }
                    Refusal::Stale => m.stale_seq += 1,
                    Refusal::Jump => m.seq_jump += 1,
                }
                return None;
            }
        };
        let d = j.d;
        let driver_seq = d.seq.get();
        if j.after_silence && self.present {
            // A silence the receive timeouts did not see (other senders kept the socket busy).
            self.counts.driver_losses += 1;
        }
        if j.new_session
            && let Some(published) = self.last_published
        {
            self.gate.reset();
            self.seq_offset = (published + 1).wrapping_sub(driver_seq);
            self.counts.driver_sessions += 1;
        }
        let fresh = self.gate.accept(driver_seq);
        debug_assert!(fresh);
        let k = driver_seq.wrapping_add(self.seq_offset);
        self.last_published = Some(k);
        self.present = true;
        self.last_rx = Some(t_rx_ns);

        let n = usize::from(d.axis_count.get());
        let f = &mut self.frame;
        f.layout_version = LAYOUT_VERSION;
        f.axis_count = n as u32;
        f.seq = k;
        f.t_sample_ns = t_rx_ns;
        let latched_bit = if self.watchdog.latched() {
            STATUS_SAFE_COMMAND_LATCHED
        } else {
            0
        };
        let mut end_of_run = false;
        for (i, slot) in f.axes.iter_mut().enumerate() {
            let a = &d.axes[i];
            if i < n {
                slot.y_m = a.y_m.get();
                slot.p_l_pa = a.p_l_pa.get();
                slot.v_e_v = a.v_e_v.get();
                slot.status = a.status.get() | latched_bit;
                end_of_run |= slot.status & STATUS_END_OF_RUN != 0;
            } else {
                *slot = SensorAxis::ZERO;
            }
        }
        self.n = n;
        self.driver_seq = d.seq;
        self.driver_t_sample = d.t_sample_ns;
        self.end_of_run = end_of_run;
        self.fresh = false;
        self.counts.forwarded += 1;
        Some(Forward {
            frame: &self.frame,
            sensor_hop_ns: t_rx_ns as i64 - d.t_send_ns.get() as i64,
        })
    }

    /// A command frame received while waiting for the answer to the forwarded sample: true if
    /// it is the answer (its `sample_seq` is the published `seq`) or the controller's last
    /// frame (`Stopped`, which may have overwritten the answer in the latest-value buffer, as
    /// the plant also takes it); then its state, fault code and faulted axis are kept, and a
    /// Running controller's finite command for every active axis becomes the command (fresh).
    /// Real-time path.
    pub fn offer(&mut self, c: &CommandFrame) -> bool {
        if c.layout_version != LAYOUT_VERSION
            || (c.sample_seq != self.frame.seq
                && c.controller_state != ControllerState::Stopped as u32)
        {
            return false;
        }
        self.state = c.controller_state;
        self.fault = c.fault_code;
        self.fault_axis = c.fault_axis;
        let n = self.n;
        let finite = c.axes[..n].iter().all(|a| a.u_v.is_finite());
        if finite && self.state == ControllerState::Running as u32 {
            for (ui, a) in self.u.iter_mut().zip(&c.axes[..n]) {
                *ui = a.u_v;
            }
            self.fresh = true;
        }
        true
    }

    /// The answer to the driver for the forwarded sample, stamped `t_command_ns`: the
    /// watchdog first (no fresh command for `watchdog_periods` samples → the safe command,
    /// latched; lockstep has no clock, so its samples count as fresh), then exactly one
    /// command datagram — the fresh command, or the last one held ([`FLAG_HELD`]), or the
    /// safe command ([`FLAG_SAFE_COMMAND`]) — numbered by the driver's own `seq`. Returns the
    /// bytes to send and whether the sample ended the run. Real-time path.
    pub fn answer(&mut self, t_command_ns: u64) -> (&[u8; COMMAND_LEN], bool) {
        let latched = self.watchdog.period(self.fresh || self.lockstep);
        if latched {
            self.u = [self.safe_u; MAX_AXES];
        }
        let n = self.n;
        let a = &mut self.answer;
        a.axis_count = U16::new(n as u16);
        a.seq = U64::new(self.counts.sent);
        a.sample_seq = self.driver_seq;
        a.t_sample_ns = self.driver_t_sample;
        a.controller_state = U32::new(self.state);
        a.fault_code = U32::new(self.fault);
        a.fault_axis = U32::new(self.fault_axis);
        a.flags = U32::new(
            if latched { FLAG_SAFE_COMMAND } else { 0 } | if self.fresh { 0 } else { FLAG_HELD },
        );
        for (i, slot) in a.u_v.iter_mut().enumerate() {
            *slot = F64::new(if i < n { self.u[i] } else { 0.0 });
        }
        a.t_command_ns = U64::new(t_command_ns);
        self.counts.sent += 1;
        if self.fresh {
            self.counts.fresh += 1;
        } else {
            self.counts.held += 1;
        }
        (self.answer.seal(), self.end_of_run)
    }

    /// [`BridgeCore::answer`], as it goes on the wire: with the MAC enabled, the command
    /// datagram followed by its tag. Real-time path.
    pub fn answer_wire(&mut self, t_command_ns: u64) -> (&[u8], bool) {
        let (bytes, end) = self.answer(t_command_ns);
        let bytes = *bytes;
        self.wire[..COMMAND_LEN].copy_from_slice(&bytes);
        let len = match &self.mac {
            Some(k) => {
                self.wire[COMMAND_LEN..].copy_from_slice(&k.tag(&bytes));
                COMMAND_LEN + TAG_LEN
            }
            None => COMMAND_LEN,
        };
        (&self.wire[..len], end)
    }

    /// When the last accepted datagram arrived \[ns\].
    pub fn last_rx_ns(&self) -> Option<u64> {
        self.last_rx
    }

    /// The sensor frame of the sample being answered.
    pub fn frame(&self) -> &SensorFrame {
        &self.frame
    }

    /// The watchdog.
    pub fn watchdog(&self) -> &CommandWatchdog {
        &self.watchdog
    }

    /// Datagrams refused so far, per class.
    pub fn malformed(&self) -> MalformedCounts {
        self.malformed
    }

    /// The layout version the first datagram from the driver refused as `bad_version`
    /// carried (a driver built for another datagram layout), if any.
    pub fn foreign_version(&self) -> Option<u16> {
        self.foreign_version
    }

    /// The `seq` of the last published sample.
    pub fn last_published(&self) -> Option<u64> {
        self.last_published
    }

    /// The counters so far.
    pub fn counts(&self) -> BridgeCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::fake_driver::DriverCore;
    use crate::config::io_nodes::FakeDriverSettings;
    use crate::wire::{CommandAxis, NO_SAMPLE};

    fn cfg(axes: u32) -> crate::config::closed_loop::ClosedLoopConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/bridge.toml");
        let mut c: crate::config::closed_loop::ClosedLoopConfig =
            crate::config::load(&path).unwrap().0;
        c.run.axes = axes;
        c
    }

    /// Six axes: the fake driver's six rigs out, the bridge's sensor frame holds all six, the
    /// controller's six commands and its faulted axis go back in the command datagram, and
    /// the driver applies all six.
    #[test]
    fn six_axes_and_the_fault_axis_go_both_ways() {
        let c = cfg(6);
        let rigs: Vec<_> = c
            .axis_configs()
            .unwrap()
            .iter()
            .map(|a| match &a.plant {
                crate::config::closed_loop::PlantConfig::P1(r) => (*r, a.run.seed),
                _ => unreachable!("bridge.toml is P1"),
            })
            .collect();
        let fs = FakeDriverSettings::from_config(&c, Mode::Lockstep).unwrap();
        let mut driver = DriverCore::with_rigs(&fs, &rigs, 10);
        assert_eq!(driver.axes(), 6);
        let mut bridge = BridgeCore::new(&BridgeSettings::from_config(&c, Mode::Lockstep).unwrap());

        driver.sample(0, 1_000);
        let bytes = *driver.seal(1_100);
        let sent = *udp_wire::decode_sensor(&bytes).unwrap();
        assert_eq!(sent.axis_count.get(), 6);
        let f = *bridge.datagram(&bytes, true, 2_000).unwrap().frame;
        assert_eq!((f.axis_count, f.seq), (6, 0));
        for i in 0..6 {
            assert_eq!(f.axes[i].y_m, sent.axes[i].y_m.get(), "axis {i}");
            assert_eq!(f.axes[i].p_l_pa, sent.axes[i].p_l_pa.get(), "axis {i}");
        }
        assert_ne!(f.axes[0].y_m, f.axes[5].y_m, "six rigs, six noise seeds");
        assert!(f.axes[6..].iter().all(|a| *a == SensorAxis::ZERO));

        let mut cmd = CommandFrame::zeroed();
        cmd.axis_count = 6;
        cmd.sample_seq = 0;
        cmd.controller_state = ControllerState::Running as u32;
        cmd.fault_axis = NO_AXIS;
        for i in 0..6 {
            cmd.axes[i] = CommandAxis {
                u_v: 0.5 + i as f64,
            };
        }
        let mut announcement = cmd;
        announcement.sample_seq = NO_SAMPLE;
        assert!(!bridge.offer(&announcement), "an announcement is no answer");
        assert!(bridge.offer(&cmd));
        let (wire, _) = bridge.answer(3_000);
        let wire = *wire;
        let d = *udp_wire::decode_command(&wire).unwrap();
        assert_eq!((d.axis_count.get(), d.fault_axis.get()), (6, NO_AXIS));
        for i in 0..6 {
            assert_eq!(d.u_v[i].get(), 0.5 + i as f64);
        }
        assert!(d.u_v[6..].iter().all(|u| u.get() == 0.0));
        assert!(driver.datagram(&wire, true, 3_500).is_some());
        assert!(driver.answered());
        for i in 0..6 {
            assert_eq!(driver.u_applied_axis_v(i), 0.5 + i as f64);
        }

        // A SafeHold caused by axis 4: the answer names it.
        driver.end_period();
        driver.sample(1, 2_000);
        let bytes = *driver.seal(2_100);
        assert!(bridge.datagram(&bytes, true, 3_000).is_some());
        let mut hold = cmd;
        hold.sample_seq = 1;
        hold.controller_state = ControllerState::SafeHold as u32;
        hold.fault_code = crate::wire::FaultCode::PositionLimit as u32;
        hold.fault_axis = 4;
        assert!(bridge.offer(&hold));
        let (wire, _) = bridge.answer(4_000);
        let d = *udp_wire::decode_command(wire).unwrap();
        assert_eq!(
            (
                d.controller_state.get(),
                d.fault_code.get(),
                d.fault_axis.get()
            ),
            (ControllerState::SafeHold as u32, 3, 4)
        );
    }

    /// A driver of datagram layout 1 is refused as `bad_version` and its version kept.
    #[test]
    fn a_version_1_driver_is_named() {
        let mut bridge =
            BridgeCore::new(&BridgeSettings::from_config(&cfg(1), Mode::Timer).unwrap());
        let mut v1 = [0u8; 164];
        v1[..4].copy_from_slice(b"EHAS");
        v1[4..6].copy_from_slice(&1u16.to_le_bytes());
        v1[6..8].copy_from_slice(&1u16.to_le_bytes());
        assert!(bridge.datagram(&v1, true, 1_000).is_none());
        v1[4] = 7;
        assert!(bridge.datagram(&v1, true, 2_000).is_none());
        assert_eq!(bridge.malformed().bad_version, 2);
        assert_eq!(bridge.foreign_version(), Some(1), "the first one is kept");
        assert!(bridge.datagram(&v1, false, 3_000).is_none());
        assert_eq!(bridge.malformed().wrong_peer, 1);
    }
}
