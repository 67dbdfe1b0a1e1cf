//! `ehactl fake-driver`: the rig's driver end of the UDP protocol, around the simulated P1
//! rig, so the whole chain controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ driver
//! runs on one machine (or across two network namespaces).
//!
//! It is the plant process with UDP in place of iceoryx2: the same [`P1Rig`](crate::model::p1::P1Rig)s, one per
//! axis (`run.axes`, each axis's `[[axis]]` overrides, seed `run.seed` + axis), the same order
//! of draws and steps, so a lockstep run through the bridge gives the same
//! trace as `ehactl demo --mode lockstep` and `ehactl sim closed-loop`. Each period: send the
//! sensor datagram of sample k, wait for the command datagram answering it, apply it
//! zero-order-held. In `timer` and `triggered` mode it keeps its own absolute 1 kHz clock and
//! waits until 90 % of the period (the last sample up to 10 periods: the bridge confirms the
//! end of a clocked run by this driver's silence first); in `lockstep` it waits up to
//! `realtime.lockstep_timeout_s` and then ends with [`DriverEnd::NoCommand`], outputs written,
//! exit 4 (UDP may drop; on loopback it does not in practice). Every wait polls the socket
//! without blocking against a deadline on the clock ([`crate::ipc::answer`]), never a socket
//! receive timeout, which the kernel rounds up to its tick.
//!
//! Its own command watchdog, as a real driver would have: no command datagram for
//! `bridge.driver_watchdog_periods` periods → `bridge.driver_safe_command_v`, latched and
//! flagged in its sensor datagrams, until a command datagram arrives again.
//!
//! It records the round trip (sensor datagram sent → command datagram received) in a
//! [`LatencyHistogram`], comparable with the plant's `end_to_end`, and the true position of
//! every sample in `plant_trace.csv` (the plant's columns, plus whether a command arrived and
//! whether the safe command was latched).
//!
//! [`DriverCore`] ([`core`]) is the rig and the watchdog without socket or clock;
//! [`FakeDriver::run`] is the shell: wait for the clock → [`DriverCore::sample`] →
//! [`DriverCore::seal_wire`] → send → wait for the answer ([`crate::ipc::answer`], non-blocking
//! receives into [`DriverCore::datagram`]) → [`DriverCore::end_period`] → record. Its settings
//! are [`FakeDriverSettings`].

pub mod core;

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

pub use self::core::{DriverCore, DriverCounts, Reply};
use crate::bridge::mac::MacKey;
use crate::bridge::socket::{self, Received, UdpPort};
use crate::bridge::udp_wire::{MalformedCounts, RECV_BUF_LEN};
use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::io_nodes::{FakeDriverSettings, IoSettingsError};
use crate::config::realtime::Mode;
use crate::ipc::answer::{self, WaitPolicy};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::model::p1::P1RigParams;
use crate::rt::{self, RtReport, Ticker};
use crate::telemetry::records::Recorder;

/// Why the fake driver stopped early.
#[derive(Debug, thiserror::Error)]
pub enum FakeDriverError {
    /// Only the P1 rig is simulated.
    #[error("the fake driver simulates the P1 rig; this config's plant is P2's cylinder")]
    NotP1,
    /// The config has no `[bridge]` section.
    #[error("the config has no [bridge] section")]
    NoBridgeSection,
    /// The config cannot run the fake driver for another reason.
    #[error(transparent)]
    Settings(IoSettingsError),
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
    /// The MAC key file was refused.
    #[error(transparent)]
    MacKey(#[from] crate::bridge::mac::MacKeyError),
    /// Writing the outputs failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Why the fake driver's run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DriverEnd {
    /// Every sample was sent.
    Completed,
    /// SIGINT or SIGTERM.
    Stopped,
    /// Lockstep: no command datagram answered a sample within `realtime.lockstep_timeout_s`
    /// (exit status 4, outputs written).
    NoCommand,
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
    /// Why it ended.
    pub ended: DriverEnd,
    /// Lockstep: the sample whose answer never came, with [`DriverEnd::NoCommand`].
    pub waited_for_seq: Option<u64>,
    /// Timer and triggered: periods whose sample was taken more than half a period after its
    /// deadline on the clock (the answer wait ends on the clock, so this stays near 0 even
    /// when nobody answers).
    pub missed_deadlines: u64,
    /// Whether the datagrams carry a MAC tag (`bridge.mac_key_file`).
    pub mac: bool,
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
    /// Round trip: sensor datagram sent → command datagram received \[ns\].
    pub round_trip: Percentiles,
    /// The command hop: receipt here − the bridge's `t_command_ns` \[ns\] (the same clock only
    /// on one machine; network namespaces share it).
    pub command_hop: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Column names of the fake driver's `plant_trace.csv`: the plant's four, then `fresh` (1 if
/// a command datagram answered the sample) and `latched` (1 if the safe command applied).
pub const DRIVER_COLS: [&str; 6] = ["seq", "t_s", "y_m", "u_applied_v", "fresh", "latched"];

/// The fake driver, built (all allocation done) and ready to run: the shell around a
/// [`DriverCore`].
pub struct FakeDriver {
    s: FakeDriverSettings,
    mac: bool,
    samples: u64,
    core: DriverCore,
    round_trip: LatencyHistogram,
    command_hop: LatencyHistogram,
    trace: Recorder<6>,
    rt_report: Option<RtReport>,
}

impl FakeDriver {
    /// A driver for `samples` samples (k = 0 … samples − 1): [`FakeDriver::with_settings`] on
    /// [`FakeDriverSettings::from_config`].
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode, samples: u64) -> Result<Self, FakeDriverError> {
        let settings_error = |e| match e {
            IoSettingsError::NotP1 => FakeDriverError::NotP1,
            IoSettingsError::NoBridgeSection | IoSettingsError::FaultNeedsClock(_) => {
                FakeDriverError::NoBridgeSection
            }
            e @ IoSettingsError::Axis(_) => FakeDriverError::Settings(e),
        };
        let s = FakeDriverSettings::from_config(cfg, mode).map_err(settings_error)?;
        // One rig per axis, as the plant builds them: each axis's own config (its `[[axis]]`
        // overrides, seed `run.seed` + axis).
        let axes = cfg
            .axis_configs()
            .map_err(|e| settings_error(IoSettingsError::from(e)))?;
        let mut rigs = Vec::with_capacity(axes.len());
        for a in &axes {
            let PlantConfig::P1(rig) = &a.plant else {
                return Err(FakeDriverError::NotP1);
            };
            rigs.push((*rig, a.run.seed));
        }
        Self::with_rigs(s, &rigs, samples)
    }

    /// A driver for `samples` samples of one axis with these settings (`s.rig`, `s.seed`):
    /// [`FakeDriver::with_rigs`].
    pub fn with_settings(s: FakeDriverSettings, samples: u64) -> Result<Self, FakeDriverError> {
        let rigs = [(s.rig, s.seed)];
        Self::with_rigs(s, &rigs, samples)
    }

    /// A driver for `samples` samples of `rigs.len()` axes (rig parameters and noise seed per
    /// axis, [`DriverCore::with_rigs`]); reads and checks the MAC key file if one is set
    /// ([`MacKey::load`]).
    pub fn with_rigs(
        s: FakeDriverSettings,
        rigs: &[(P1RigParams, u64)],
        samples: u64,
    ) -> Result<Self, FakeDriverError> {
        let mut core = DriverCore::with_rigs(&s, rigs, samples);
        let mac = s.mac_key_file.is_some();
        if let Some(p) = &s.mac_key_file {
            core = core.with_mac(MacKey::load(p)?);
        }
        Ok(Self {
            core,
            mac,
            s,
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
        let report = rt::setup_current_thread(&self.s.rt)?;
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
        let mut port = UdpPort::bind(self.s.bind, self.s.bridge)?;
        ready(port.local_addr());
        let lockstep = self.s.mode == Mode::Lockstep;
        let period_ns = (self.s.sample_period_s * 1e9).round() as u64;
        let timeout_s = self.s.lockstep_timeout_s;
        let timeout_ns = (timeout_s * 1e9) as u64;
        let mut ticker = Ticker::aligned(period_ns, 0)?.with_overrun_policy(self.s.overrun);
        let mut buf = [0u8; RECV_BUF_LEN];
        let policy = WaitPolicy::spin(lockstep, period_ns);
        let mut ended = DriverEnd::Completed;
        let mut waited_for_seq = None;
        let mut missed_deadlines = 0;
        for k in 0..self.samples {
            if stop.load(Ordering::Relaxed) {
                ended = DriverEnd::Stopped;
                break;
            }
            let t_sample = if lockstep {
                rt::now_ns()
            } else {
                let tick = ticker.wait();
                missed_deadlines += u64::from(tick.lateness_ns > (period_ns / 2) as i64);
                tick.deadline_ns.max(rt::now_ns())
            };
            self.core.sample(k, t_sample);
            let t_send = rt::now_ns();
            port.send(self.core.seal_wire(t_send))?;
            // Wait for the command datagram answering sample k, polling the socket without
            // blocking until a deadline on the clock (a socket timeout would round up to the
            // kernel's tick). The last sample of a clocked run waits longer: the bridge
            // answers it only once this driver's silence has confirmed the end of the run.
            let give_up = if lockstep {
                t_send + timeout_ns
            } else if self.core.is_last(k) {
                t_sample + period_ns * 10
            } else {
                t_sample + period_ns * 9 / 10
            };
            let (core, round_trip, command_hop) =
                (&mut self.core, &mut self.round_trip, &mut self.command_hop);
            answer::wait_for_answer(
                policy,
                give_up,
                stop,
                rt::now_ns,
                |_| {
                    let Received::Datagram { len, from_peer } = port.try_recv(&mut buf)? else {
                        return Ok(None);
                    };
                    let reply = core.datagram(&buf[..len], from_peer, rt::now_ns());
                    if let Some(r) = reply {
                        round_trip.record(r.round_trip_ns);
                        command_hop.record(r.command_hop_ns);
                    }
                    Ok::<_, FakeDriverError>(reply)
                },
                || {},
            )?;
            if !self.core.answered() {
                if stop.load(Ordering::Relaxed) {
                    ended = DriverEnd::Stopped;
                    break;
                }
                if lockstep {
                    ended = DriverEnd::NoCommand;
                    waited_for_seq = Some(k);
                    break;
                }
                self.core.missed();
            }
            let row = self.core.end_period();
            self.trace.push(row);
        }
        let c = self.core.counts();
        let w = self.core.watchdog();
        Ok(DriverSummary {
            mode: self.s.mode,
            bind: port.local_addr(),
            bridge: port.peer(),
            samples: c.sent,
            ended,
            waited_for_seq,
            missed_deadlines,
            mac: self.mac,
            late_commands: c.late,
            bridge_safe_commands: c.bridge_safe,
            bridge_held_commands: c.bridge_held,
            watchdog_trips: w.trips(),
            latched_samples: w.latched_periods(),
            malformed: self.core.malformed(),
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
