//! The fake driver's core: the simulated P1 rigs (one per axis, `run.axes` of them, as the
//! plant simulates them) behind the driver end of the UDP protocol, with its own command
//! watchdog. No socket, no clock: every instant is an argument.
//!
//! A period, in order: [`DriverCore::sample`] (fill the sensor datagram of sample k),
//! [`DriverCore::seal`] (stamp its send instant; the bytes to send), then for each datagram
//! received while waiting [`DriverCore::datagram`] (is it the command answering sample k?),
//! [`DriverCore::missed`] if none came in time, and [`DriverCore::end_period`] (the watchdog,
//! then the command zero-order-held). All run on the real-time path: no allocation, no system
//! call.

use zerocopy::little_endian::{F64, U16, U32, U64};

use crate::bridge::mac::{MacKey, TAG_LEN};
use crate::bridge::udp_wire::{
    self, FLAG_HELD, FLAG_SAFE_COMMAND, MalformedCounts, SENSOR_LEN, SensorDatagram,
};
use crate::config::io_nodes::FakeDriverSettings;
use crate::config::realtime::Mode;
use crate::model::p1::{P1Rig, P1RigParams};
use crate::safety::CommandWatchdog;
use crate::wire::{MAX_AXES, STATUS_END_OF_RUN, STATUS_SAFE_COMMAND_LATCHED, STATUS_SIMULATED};

/// The command datagram answering the current sample, as [`DriverCore::datagram`] saw it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reply {
    /// Sensor datagram sent → this datagram received \[ns\].
    pub round_trip_ns: i64,
    /// Receipt − the bridge's `t_command_ns` \[ns\].
    pub command_hop_ns: i64,
    /// Its command was finite and is applied.
    pub applied: bool,
}

/// The counters of a run so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DriverCounts {
    /// Sensor datagrams sent.
    pub sent: u64,
    /// Samples whose command datagram did not arrive in time.
    pub late: u64,
    /// Answers flagged as the bridge's latched safe command.
    pub bridge_safe: u64,
    /// Answers flagged as held.
    pub bridge_held: u64,
}

/// The fake driver without its socket.
#[derive(Clone, Debug)]
pub struct DriverCore {
    lockstep: bool,
    mac: Option<MacKey>,
    wire: [u8; SENSOR_LEN + TAG_LEN],
    samples: u64,
    ts: f64,
    safe_u: f64,
    /// One simulated rig per axis, each with its own parameters and noise seed.
    rigs: Vec<P1Rig>,
    watchdog: CommandWatchdog,
    malformed: MalformedCounts,
    d: SensorDatagram,
    k: u64,
    y_true: [f64; MAX_AXES],
    t_send_ns: u64,
    u_v: [f64; MAX_AXES],
    answered: bool,
    counts: DriverCounts,
}

impl DriverCore {
    /// A core for `samples` samples of one axis, the rig `s.rig` with seed `s.seed`. Not
    /// real-time (it builds the rig).
    pub fn new(s: &FakeDriverSettings, samples: u64) -> Self {
        Self::with_rigs(s, &[(s.rig, s.seed)], samples)
    }

    /// A core for `samples` samples of `rigs.len()` axes (at most [`MAX_AXES`]; at least
    /// one, `s.rig` if `rigs` is empty): axis `i` simulates rig `rigs[i].0` with noise seed
    /// `rigs[i].1` — the plant's rigs, so `cfg.axis_configs()` gives them (seed `run.seed` +
    /// axis). Not real-time (it builds the rigs).
    pub fn with_rigs(s: &FakeDriverSettings, rigs: &[(P1RigParams, u64)], samples: u64) -> Self {
        let mut rigs: Vec<P1Rig> = rigs
            .iter()
            .take(MAX_AXES)
            .map(|(p, seed)| P1Rig::new(*p, s.sample_period_s, *seed))
            .collect();
        if rigs.is_empty() {
            rigs.push(P1Rig::new(s.rig, s.sample_period_s, s.seed));
        }
        let mut d = SensorDatagram::new();
        d.axis_count = U16::new(rigs.len() as u16);
        Self {
            lockstep: s.mode == Mode::Lockstep,
            mac: None,
            wire: [0; SENSOR_LEN + TAG_LEN],
            samples,
            ts: s.sample_period_s,
            safe_u: s.safe_command_v,
            rigs,
            watchdog: CommandWatchdog::new(s.watchdog_periods),
            malformed: MalformedCounts::default(),
            d,
            k: 0,
            y_true: [0.0; MAX_AXES],
            t_send_ns: 0,
            u_v: [0.0; MAX_AXES],
            answered: false,
            counts: DriverCounts::default(),
        }
    }

    /// Sample `k`, taken at `t_sample_ns`: measure every axis's rig (the same draws, in the
    /// same order, as the plant) and fill the sensor datagram (simulated, end of run on the
    /// last sample, the watchdog's latch, on every axis). Real-time path.
    pub fn sample(&mut self, k: u64, t_sample_ns: u64) {
        self.k = k;
        self.answered = false;
        let status = U32::new(
            STATUS_SIMULATED
                | if k + 1 == self.samples {
                    STATUS_END_OF_RUN
                } else {
                    0
                }
                | if self.watchdog.latched() {
                    STATUS_SAFE_COMMAND_LATCHED
                } else {
                    0
                },
        );
        let d = &mut self.d;
        d.seq = U64::new(k);
        d.t_sample_ns = U64::new(t_sample_ns);
        for (i, rig) in self.rigs.iter_mut().enumerate() {
            let z = rig.measure();
            self.y_true[i] = rig.state()[0];
            let a = &mut d.axes[i];
            a.y_m = F64::new(z.y_m);
            a.p_l_pa = F64::new(z.p_l_pa);
            a.v_e_v = F64::new(z.v_e_v);
            a.status = status;
        }
    }

    /// Stamp the sensor datagram with its send instant `t_send_ns` and seal it (CRC): the
    /// bytes to send. Counts it as sent. Real-time path.
    pub fn seal(&mut self, t_send_ns: u64) -> &[u8; SENSOR_LEN] {
        self.t_send_ns = t_send_ns;
        self.d.t_send_ns = U64::new(t_send_ns);
        self.counts.sent += 1;
        self.d.seal()
    }

    /// The same core with the MAC enabled: every command datagram must carry `key`'s tag,
    /// and [`DriverCore::seal_wire`] tags every sensor datagram. Not real-time.
    pub fn with_mac(mut self, key: MacKey) -> Self {
        self.mac = Some(key);
        self
    }

    /// [`DriverCore::seal`], as it goes on the wire: with the MAC enabled, the sensor
    /// datagram followed by its tag. Real-time path.
    pub fn seal_wire(&mut self, t_send_ns: u64) -> &[u8] {
        let bytes = *self.seal(t_send_ns);
        self.wire[..SENSOR_LEN].copy_from_slice(&bytes);
        let len = match &self.mac {
            Some(k) => {
                self.wire[SENSOR_LEN..].copy_from_slice(&k.tag(&bytes));
                SENSOR_LEN + TAG_LEN
            }
            None => SENSOR_LEN,
        };
        &self.wire[..len]
    }

    /// Whether sample `k` is the run's last.
    pub fn is_last(&self, k: u64) -> bool {
        k + 1 == self.samples
    }

    /// A datagram `bytes` received at `t_rx_ns`, `from_peer` if its source is the bridge.
    /// `Some` when it is the command datagram answering the current sample (matched by its
    /// `sample_seq`, not by the bridge's own `seq`, so a restarted bridge counting from 0
    /// again is answered at once); a finite command is then applied. Refused and counted: a
    /// wrong source, a missing or wrong MAC tag (if enabled; before anything else reads
    /// it), a malformed datagram, an answer to another sample (late, as `stale_seq`). The
    /// command is applied only when it covers every simulated axis (`axis_count` = the axes)
    /// with finite values. Real-time path.
    pub fn datagram(&mut self, bytes: &[u8], from_peer: bool, t_rx_ns: u64) -> Option<Reply> {
        if !from_peer {
            self.malformed.wrong_peer += 1;
            return None;
        }
        let bytes = match &self.mac {
            Some(k) => match k.verify(bytes) {
                Some(b) => b,
                None => {
                    self.malformed.unauthenticated += 1;
                    return None;
                }
            },
            None => bytes,
        };
        let c = match udp_wire::decode_command(bytes) {
            Ok(c) => c,
            Err(m) => {
                self.malformed.record(m);
                return None;
            }
        };
        if c.sample_seq.get() != self.k {
            self.malformed.stale_seq += 1;
            return None;
        }
        let flags = c.flags.get();
        self.counts.bridge_safe += u64::from(flags & FLAG_SAFE_COMMAND != 0);
        self.counts.bridge_held += u64::from(flags & FLAG_HELD != 0);
        let n = self.rigs.len();
        if usize::from(c.axis_count.get()) == n && c.u_v[..n].iter().all(|u| u.get().is_finite()) {
            for (u, c) in self.u_v.iter_mut().zip(&c.u_v[..n]) {
                *u = c.get();
            }
            self.answered = true;
        }
        Some(Reply {
            round_trip_ns: t_rx_ns as i64 - self.t_send_ns as i64,
            command_hop_ns: t_rx_ns as i64 - c.t_command_ns.get() as i64,
            applied: self.answered,
        })
    }

    /// Whether a finite command answered the current sample.
    pub fn answered(&self) -> bool {
        self.answered
    }

    /// No usable answer came in time (timer and triggered modes; lockstep ends the run
    /// instead): the previous command is held. Real-time path.
    pub fn missed(&mut self) {
        self.counts.late += 1;
    }

    /// End the period: the watchdog (no command datagram for `watchdog_periods` periods →
    /// the safe command, latched, on every axis; lockstep's periods count as answered), then
    /// step every rig. Returns the `plant_trace.csv` row ([`super::DRIVER_COLS`], axis 0, as
    /// the plant's trace). Real-time path.
    pub fn end_period(&mut self) -> [f64; 6] {
        let latched = self.watchdog.period(self.answered || self.lockstep);
        if latched {
            self.u_v = [self.safe_u; MAX_AXES];
        }
        let k = self.k;
        let row = [
            k as f64,
            k as f64 * self.ts,
            self.y_true[0],
            self.u_v[0],
            f64::from(u8::from(self.answered)),
            f64::from(u8::from(latched)),
        ];
        for (rig, u) in self.rigs.iter_mut().zip(&self.u_v) {
            rig.step(*u);
        }
        row
    }

    /// The command applied to axis 0 (or to be applied) \[V\].
    pub fn u_applied_v(&self) -> f64 {
        self.u_v[0]
    }

    /// The command applied to axis `i` (or to be applied) \[V\]; 0 beyond the axes.
    pub fn u_applied_axis_v(&self, i: usize) -> f64 {
        self.u_v.get(i).copied().unwrap_or(0.0)
    }

    /// The true position of axis `i` at the current sample \[m\]; 0 beyond the axes.
    pub fn y_true_m(&self, i: usize) -> f64 {
        self.y_true.get(i).copied().unwrap_or(0.0)
    }

    /// Axes simulated.
    pub fn axes(&self) -> usize {
        self.rigs.len()
    }

    /// The watchdog.
    pub fn watchdog(&self) -> &CommandWatchdog {
        &self.watchdog
    }

    /// Datagrams refused so far, per class.
    pub fn malformed(&self) -> MalformedCounts {
        self.malformed
    }

    /// The counters so far.
    pub fn counts(&self) -> DriverCounts {
        self.counts
    }
}
