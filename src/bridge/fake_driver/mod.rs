//! `ehactl fake-driver`: the rig's driver end of the UDP protocol, around the simulated P1
//! rig (issue 7 item 2), so the whole chain controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ driver
//! runs on one machine (or across two network namespaces).
//!
//! It is the plant process with UDP in place of iceoryx2: the same [`P1Rig`], the same seed,
//! the same order of draws and steps, so a lockstep run through the bridge gives the same
//! trace as `ehactl demo --mode lockstep` and `ehactl sim closed-loop`. Each period: send the
//! sensor datagram of sample k, wait for the command datagram answering it, apply it
//! zero-order-held. In `timer` and `triggered` mode it keeps its own absolute 1 kHz clock and
//! waits until 90 % of the period; in `lockstep` it waits up to `realtime.lockstep_timeout_s`
//! and then fails with a clear error (UDP may drop; on loopback it does not in practice).
//!
//! Its own command watchdog, as a real driver would have: no command datagram for
//! `bridge.driver_watchdog_periods` periods → `bridge.driver_safe_command_v`, latched and
//! flagged in its sensor datagrams, until a command datagram arrives again.
//!
//! It records the round trip (sensor datagram sent → command datagram received) in a
//! [`LatencyHistogram`], comparable with the plant's `end_to_end`, and the true position of
//! every sample in `plant_trace.csv` (the plant's columns, plus whether a command arrived and
//! whether the safe command was latched).

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Serialize;
use zerocopy::little_endian::{F64, U16, U32, U64};

use crate::bridge::socket::{self, Received, UdpPort};
use crate::bridge::udp_wire::{
    self, FLAG_HELD, FLAG_SAFE_COMMAND, MalformedCounts, RECV_BUF_LEN, SensorDatagram,
};
use crate::config::bridge::BridgeConfig;
use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::realtime::Mode;
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::model::p1::P1Rig;
use crate::rt::{self, RtReport, Ticker};
use crate::safety::CommandWatchdog;
use crate::telemetry::records::Recorder;
use crate::wire::{STATUS_END_OF_RUN, STATUS_SAFE_COMMAND_LATCHED, STATUS_SIMULATED};

/// Why the fake driver stopped early.
#[derive(Debug, thiserror::Error)]
pub enum FakeDriverError {
    /// Only the P1 rig is simulated.
    #[error("the fake driver simulates the P1 rig; this config's plant is P2's cylinder")]
    NotP1,
    /// The config has no `[bridge]` section.
    #[error("the config has no [bridge] section")]
    NoBridgeSection,
    /// The UDP socket could not be bound.
    #[error(transparent)]
    Bind(#[from] socket::BindError),
    /// Receiving failed.
    #[error(transparent)]
    Recv(#[from] socket::RecvError),
    /// Sending failed.
    #[error(transparent)]
    Send(#[from] socket::SendError),
    /// The clock could not be set up.
    #[error("clock: {0}")]
    Clock(#[from] rt::TickerError),
    /// Real-time setup failed in strict mode.
    #[error(transparent)]
    Rt(#[from] rt::RtError),
    /// Lockstep: no command datagram answered the sample in time.
    #[error(
        "lockstep: no command datagram for sample {seq} from {bridge} within {timeout_s} s (is the bridge running there? a datagram may also have been lost)"
    )]
    NoAnswer {
        /// The sample waited for.
        seq: u64,
        /// The bridge's address.
        bridge: SocketAddr,
        /// The timeout.
        timeout_s: f64,
    },
    /// Writing the outputs failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// `driver_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct DriverSummary {
    /// The mode it ran in.
    pub mode: Mode,
    /// Its UDP address.
    pub bind: SocketAddr,
    /// The bridge's address.
    pub bridge: SocketAddr,
    /// Sensor datagrams sent (= samples).
    pub samples: u64,
    /// Samples whose command datagram did not arrive in time.
    pub late_commands: u64,
    /// Command datagrams the bridge flagged as its latched safe command.
    pub bridge_safe_commands: u64,
    /// Command datagrams the bridge flagged as held (no fresh command from the controller).
    pub bridge_held_commands: u64,
    /// Times its own watchdog latched the safe command.
    pub watchdog_trips: u64,
    /// Samples its safe command was applied for.
    pub latched_samples: u64,
    /// Datagrams dropped, per class (`stale_seq`: answers to another sample than the one
    /// waited for, i.e. late ones).
    pub malformed: MalformedCounts,
    /// Round trip: sensor datagram sent → command datagram received [ns].
    pub round_trip: Percentiles,
    /// The command hop: receipt here − the bridge's `t_command_ns` [ns] (the same clock only
    /// on one machine; network namespaces share it).
    pub command_hop: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Column names of the fake driver's `plant_trace.csv`: the plant's four, then `fresh` (1 if
/// a command datagram answered the sample) and `latched` (1 if the safe command applied).
pub const DRIVER_COLS: [&str; 6] = ["seq", "t_s", "y_m", "u_applied_v", "fresh", "latched"];

/// The fake driver, built (all allocation done) and ready to run.
pub struct FakeDriver {
    cfg: ClosedLoopConfig,
    b: BridgeConfig,
    mode: Mode,
    samples: u64,
    rig: P1Rig,
    round_trip: LatencyHistogram,
    command_hop: LatencyHistogram,
    trace: Recorder<6>,
    rt_report: Option<RtReport>,
}

impl FakeDriver {
    /// A driver for `samples` samples (k = 0 … samples − 1).
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode, samples: u64) -> Result<Self, FakeDriverError> {
        let PlantConfig::P1(p) = &cfg.plant else {
            return Err(FakeDriverError::NotP1);
        };
        let b = cfg.bridge.clone().ok_or(FakeDriverError::NoBridgeSection)?;
        Ok(Self {
            rig: P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed),
            cfg: cfg.clone(),
            b,
            mode,
            samples,
            round_trip: LatencyHistogram::new(),
            command_hop: LatencyHistogram::new(),
            trace: Recorder::new(DRIVER_COLS, samples.min(1_000_000) as usize),
            rt_report: None,
        })
    }

    /// Pin and prioritise the calling thread as `[bridge.driver_rt]` says; returns the
    /// warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, FakeDriverError> {
        let report = rt::setup_current_thread(&self.mode.rt_config(&self.b.driver_rt))?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// Bind the socket, call `ready` with its address, and run until all samples are done or
    /// `stop` is set.
    pub fn run(
        &mut self,
        stop: &AtomicBool,
        ready: impl FnOnce(SocketAddr),
    ) -> Result<DriverSummary, FakeDriverError> {
        let mut port = UdpPort::bind(self.b.driver, self.b.bind)?;
        ready(port.local_addr());
        let lockstep = self.mode == Mode::Lockstep;
        let ts = self.cfg.run.sample_period_s;
        let period_ns = (ts * 1e9).round() as u64;
        let timeout_s = self.cfg.realtime.lockstep_timeout_s;
        let timeout_ns = (timeout_s * 1e9) as u64;
        let mut ticker =
            Ticker::aligned(period_ns, 0)?.with_overrun_policy(self.cfg.realtime.overrun);
        let safe_u = self.b.driver_safe_command_v;
        let mut watchdog = CommandWatchdog::new(self.b.driver_watchdog_periods);
        let mut counts = MalformedCounts::default();
        let mut buf = [0u8; RECV_BUF_LEN];
        let mut d = SensorDatagram::new();
        d.axis_count = U16::new(1);
        let mut u_v = 0.0;
        let (mut sent, mut late, mut safe_n, mut held_n) = (0, 0, 0, 0);
        for k in 0..self.samples {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let t_sample = if lockstep {
                rt::now_ns()
            } else {
                ticker.wait().deadline_ns.max(rt::now_ns())
            };
            let z = self.rig.measure();
            let y_true = self.rig.state()[0];
            d.seq = U64::new(k);
            d.t_sample_ns = U64::new(t_sample);
            d.axes[0].y_m = F64::new(z.y_m);
            d.axes[0].p_l_pa = F64::new(z.p_l_pa);
            d.axes[0].v_e_v = F64::new(z.v_e_v);
            d.axes[0].status = U32::new(
                STATUS_SIMULATED
                    | if k + 1 == self.samples {
                        STATUS_END_OF_RUN
                    } else {
                        0
                    }
                    | if watchdog.latched() {
                        STATUS_SAFE_COMMAND_LATCHED
                    } else {
                        0
                    },
            );
            let t_send = rt::now_ns();
            d.t_send_ns = U64::new(t_send);
            port.send(d.seal())?;
            sent += 1;
            // Wait for the command datagram answering sample k.
            let give_up = if lockstep {
                t_send + timeout_ns
            } else {
                t_sample + period_ns * 9 / 10
            };
            let mut answered = false;
            loop {
                let now = rt::now_ns();
                if now >= give_up || stop.load(Ordering::Relaxed) {
                    break;
                }
                // In slices of at most 100 ms, so a stop request is seen.
                let wait = Duration::from_nanos((give_up - now).min(100_000_000));
                let len = match port.recv(&mut buf, wait)? {
                    Received::Timeout => continue,
                    Received::Datagram {
                        from_peer: false, ..
                    } => {
                        counts.wrong_peer += 1;
                        continue;
                    }
                    Received::Datagram { len, .. } => len,
                };
                let t_rx = rt::now_ns();
                let c = match udp_wire::decode_command(&buf[..len]) {
                    Ok(c) => c,
                    Err(m) => {
                        counts.record(m);
                        continue;
                    }
                };
                // Only the answer to this sample counts; an answer to an earlier one came
                // after its period (it is not matched by the bridge's own `seq`, so a
                // restarted bridge, counting from 0 again, is answered at once).
                if c.sample_seq.get() != k {
                    counts.stale_seq += 1;
                    continue;
                }
                self.round_trip.record(t_rx as i64 - t_send as i64);
                self.command_hop
                    .record(t_rx as i64 - c.t_command_ns.get() as i64);
                let flags = c.flags.get();
                safe_n += u64::from(flags & FLAG_SAFE_COMMAND != 0);
                held_n += u64::from(flags & FLAG_HELD != 0);
                let u = c.u_v[0].get();
                if u.is_finite() {
                    u_v = u;
                    answered = true;
                }
                break;
            }
            if !answered {
                if lockstep && !stop.load(Ordering::Relaxed) {
                    return Err(FakeDriverError::NoAnswer {
                        seq: k,
                        bridge: port.peer(),
                        timeout_s,
                    });
                }
                late += 1;
            }
            let latched = watchdog.period(answered || lockstep);
            if latched {
                u_v = safe_u;
            }
            self.trace.push([
                k as f64,
                k as f64 * ts,
                y_true,
                u_v,
                f64::from(u8::from(answered)),
                f64::from(u8::from(latched)),
            ]);
            self.rig.step(u_v);
        }
        Ok(DriverSummary {
            mode: self.mode,
            bind: port.local_addr(),
            bridge: port.peer(),
            samples: sent,
            late_commands: late,
            bridge_safe_commands: safe_n,
            bridge_held_commands: held_n,
            watchdog_trips: watchdog.trips(),
            latched_samples: watchdog.latched_periods(),
            malformed: counts,
            round_trip: self.round_trip.percentiles(),
            command_hop: self.command_hop.percentiles(),
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
        })
    }

    /// Write `driver_summary.json`, `plant_trace.csv` and `round_trip.hgrm` into `dir`.
    pub fn write_outputs(
        &self,
        summary: &DriverSummary,
        dir: &Path,
    ) -> Result<(), FakeDriverError> {
        let w = |path: std::path::PathBuf| move |source| FakeDriverError::Write { path, source };
        std::fs::create_dir_all(dir).map_err(w(dir.to_path_buf()))?;
        let p = dir.join("driver_summary.json");
        crate::telemetry::write_json(&p, summary).map_err(w(p.clone()))?;
        let p = dir.join("plant_trace.csv");
        self.trace.write_csv(&p).map_err(w(p.clone()))?;
        let p = dir.join("round_trip.hgrm");
        let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
        self.round_trip
            .write_hgrm(std::io::BufWriter::new(f))
            .map_err(w(p.clone()))?;
        Ok(())
    }
}
