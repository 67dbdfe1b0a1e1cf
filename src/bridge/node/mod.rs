//! `ehactl bridge`: the I/O side of the loop for a real rig's driver. It takes the simulated plant's place on iceoryx2 — the same sensor publisher, command
//! subscriber and sensor-ready event — and talks to the driver over UDP
//! (`docs/wire-udp.md`), so the controller cannot tell the difference.
//!
//! Per sensor datagram from the driver: check the source address (only the configured driver
//! is accepted), decode it ([`crate::bridge::udp_wire`], no allocation), drop a `seq` that is
//! not newer than the last one, publish it as sample `seq` (its `t_sample_ns` is the bridge's
//! own `CLOCK_MONOTONIC` receive instant, the controller's time base), wait for the
//! controller's command for that sample, and answer the driver with exactly one command
//! datagram. Every dropped datagram is counted by class and never forwarded. All
//! `axis_count` (`1..=16`) axes go both ways, and the command datagram carries the controller's
//! state, fault code and faulted axis (`fault_axis`). A driver of another datagram layout
//! version is refused (`bad_version`) and named once in the summary (`foreign_layout`:
//! `datagram layout version 1 from <driver>; this build reads version 2`).
//!
//! The driver keeps the clock: the bridge has none. In `timer` and `triggered` mode it waits
//! `bridge.command_timeout_us` for the command, then answers with the last command, flagged
//! [`FLAG_HELD`](crate::bridge::udp_wire::FLAG_HELD); the command watchdog (the plant's [`CommandWatchdog`]) latches the safe
//! command after `bridge.watchdog_periods` such samples, flags it in the command datagrams
//! ([`FLAG_SAFE_COMMAND`](crate::bridge::udp_wire::FLAG_SAFE_COMMAND)) and in the sensor frames (`STATUS_SAFE_COMMAND_LATCHED`), until a
//! Running controller answers again. In `lockstep` it waits `realtime.lockstep_timeout_s`;
//! if the controller never answers (or the driver, once heard, falls silent that long) it
//! ends with [`EndReason::NoCommand`] ([`EndReason::NoSensor`]): outputs written, exit 4.
//!
//! A `seq` more than `bridge.seq_window` ahead is refused and never adopted; with
//! `bridge.mac_key_file` every datagram must carry the right HMAC-SHA256 tag
//! ([`crate::bridge::mac`]), and every answer carries one.
//!
//! It ends on SIGINT/SIGTERM or after answering a sample flagged `STATUS_END_OF_RUN` — in
//! lockstep at once; on a clock only once [`BridgeSettings::END_CONFIRM_PERIODS`] periods of
//! the driver's silence confirm it (any other acceptable datagram of the driver first voids
//! it, `unconfirmed_end_of_run`), so one forged datagram cannot end a run. When the
//! driver goes silent it publishes nothing (the controller sees no new `seq`) and counts the
//! loss; it keeps waiting for the driver to come back. A driver that returns after a loss
//! counting from an earlier `seq` (restarted) starts a new session: its samples are forwarded
//! again, published as `seq` + offset so the controller's `seq` keeps increasing.
//!
//! [`BridgeCore`] ([`core`]) holds all of that logic without socket, ports or clock; [`Bridge::run`]
//! is the shell: receive a datagram → [`BridgeCore::datagram`] → publish and notify → wait for
//! the answer ([`crate::ipc::answer`], receiving into [`BridgeCore::offer`]) →
//! [`BridgeCore::answer`] → send → record. Its settings are [`BridgeSettings`].

pub mod core;

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Serialize;

pub use self::core::{BridgeCore, BridgeCounts, Forward};
use crate::bridge::mac::MacKey;
use crate::bridge::socket::{self, Received, UdpPort};
use crate::bridge::udp_wire::{self, MalformedCounts, RECV_BUF_LEN};
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::io_nodes::{BridgeSettings, IoSettingsError};
use crate::config::realtime::Mode;
use crate::ipc::answer::{self, WaitPolicy, Waited};
use crate::ipc::services::{self, IpcConfig};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::rt::{self, RtReport};
use crate::safety::CommandWatchdog;

/// How the bridge polls the socket while it holds a datagram flagged end of run.
const HOLD_POLL: WaitPolicy = WaitPolicy::Spin {
    check_every: 1,
    pause: answer::Pause::SleepNs(50_000),
    busy_ns: 0,
};

/// Why the bridge stopped early.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The config has no `[bridge]` section.
    #[error("the config has no [bridge] section")]
    NoBridgeSection,
    /// The config cannot run the bridge for another reason.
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
    /// iceoryx2 could not be set up or failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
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

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// It answered a sample flagged `STATUS_END_OF_RUN`.
    EndOfRun,
    /// SIGINT or SIGTERM.
    Stopped,
    /// Lockstep: the controller did not answer a forwarded sample within
    /// `realtime.lockstep_timeout_s` (exit status 4, outputs written).
    NoCommand,
    /// Lockstep: the driver, once heard, sent nothing for `realtime.lockstep_timeout_s`
    /// (exit status 4, outputs written).
    NoSensor,
}

impl EndReason {
    /// Whether it is a lockstep peer's timeout (`EXIT_LOCKSTEP_TIMEOUT`).
    pub fn is_lockstep_timeout(self) -> bool {
        matches!(self, Self::NoCommand | Self::NoSensor)
    }
}

/// `bridge_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct BridgeSummary {
    /// The mode it ran in.
    pub mode: Mode,
    /// Its UDP address.
    pub bind: SocketAddr,
    /// The driver's address.
    pub driver: SocketAddr,
    /// Datagrams received, from anyone, valid or not.
    pub datagrams_received: u64,
    /// Sensor frames published (valid, fresh datagrams from the driver).
    pub forwarded: u64,
    /// Command datagrams sent (one per forwarded sample).
    pub commands_sent: u64,
    /// Of those, answers with a fresh command of a Running controller.
    pub fresh_commands: u64,
    /// Of those, answers without one (the last command held, or the safe command).
    pub held_commands: u64,
    /// Times the command watchdog latched the safe command.
    pub watchdog_trips: u64,
    /// Samples answered with the latched safe command.
    pub latched_samples: u64,
    /// Datagrams dropped, per class; none of them was forwarded.
    pub malformed: MalformedCounts,
    /// Said once when the driver sent datagrams of another layout version (refused as
    /// `bad_version`): `datagram layout version 1 from <driver>; this build reads version 2`.
    /// `None` if it never did.
    pub foreign_layout: Option<String>,
    /// Whether the datagrams carry a MAC tag (`bridge.mac_key_file`).
    pub mac: bool,
    /// Lockstep: the sample whose command never came, with [`EndReason::NoCommand`].
    pub waited_for_seq: Option<u64>,
    /// Times the driver went silent for longer than `bridge.driver_timeout_ms`.
    pub driver_losses: u64,
    /// The `seq` of the last published sample.
    pub last_seq: Option<u64>,
    /// Driver sessions: 1, plus one each time the driver came back after a loss counting
    /// from an earlier `seq` (restarted); its samples are then published as `seq` + offset,
    /// continuing the published sequence.
    pub driver_sessions: u64,
    /// Why it ended.
    pub ended: EndReason,
    /// Turnaround: sensor datagram received → command datagram sent \[ns\].
    pub turnaround: Percentiles,
    /// The sensor hop: receipt here − the driver's `t_send_ns` \[ns\]. Meaningful only when the
    /// driver reads the same `CLOCK_MONOTONIC` (same machine; network namespaces share it),
    /// as the fake driver does.
    pub sensor_hop: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// The bridge process, built and ready to run: the shell around a [`BridgeCore`].
pub struct Bridge {
    s: BridgeSettings,
    mac: Option<MacKey>,
    turnaround: LatencyHistogram,
    sensor_hop: LatencyHistogram,
    rt_report: Option<RtReport>,
}

impl Bridge {
    /// A bridge for `cfg` (which must have a `[bridge]` section) in `mode`:
    /// [`Bridge::with_settings`] on [`BridgeSettings::from_config`].
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode) -> Result<Self, BridgeError> {
        let s = BridgeSettings::from_config(cfg, mode).map_err(|e| match e {
            IoSettingsError::NoBridgeSection
            | IoSettingsError::NotP1
            | IoSettingsError::FaultNeedsClock(_) => BridgeError::NoBridgeSection,
            e @ IoSettingsError::Axis(_) => BridgeError::Settings(e),
        })?;
        Self::with_settings(s)
    }

    /// A bridge with these settings; reads and checks the MAC key file if one is set
    /// ([`MacKey::load`]).
    pub fn with_settings(s: BridgeSettings) -> Result<Self, BridgeError> {
        let mac = match &s.mac_key_file {
            Some(p) => Some(MacKey::load(p)?),
            None => None,
        };
        Ok(Self {
            s,
            mac,
            turnaround: LatencyHistogram::new(),
            sensor_hop: LatencyHistogram::new(),
            rt_report: None,
        })
    }

    /// Pin and prioritise the calling thread as `[bridge.rt]` says; returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, BridgeError> {
        let report = rt::setup_current_thread(&self.s.rt)?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// Bind the socket, open the iceoryx2 ports (on the calling thread), call `ready` with the
    /// bound address, then run until the end of the run or `stop`.
    pub fn run(
        &mut self,
        ipc: &IpcConfig,
        stop: &AtomicBool,
        ready: impl FnOnce(SocketAddr),
    ) -> Result<BridgeSummary, BridgeError> {
        let e = |x: &dyn std::fmt::Display| BridgeError::Ipc(x.to_string());
        let node = services::create_node(ipc, "bridge").map_err(|x| e(&x))?;
        let sensor = services::sensor_publisher(&node, ipc).map_err(|x| e(&x))?;
        let command = services::command_subscriber(&node, ipc).map_err(|x| e(&x))?;
        let notifier = services::sensor_ready_notifier(&node, ipc).map_err(|x| e(&x))?;
        let mac = self.mac.clone();
        let mut port = UdpPort::bind(self.s.bind, self.s.driver)?;
        ready(port.local_addr());

        let lockstep = self.s.mode == Mode::Lockstep;
        let wait_ns = self.s.command_wait_ns();
        let lockstep_timeout_ns = (self.s.lockstep_timeout_s * 1e9) as u64;
        let confirm_ns = self.s.end_confirm_ns();
        let poll = Duration::from_nanos(self.s.driver_timeout_ns().min(100_000_000));
        let policy = WaitPolicy::spin(lockstep, (self.s.sample_period_s * 1e9).round() as u64);
        let mut core = BridgeCore::new(&self.s);
        if let Some(k) = &mac {
            core = core.with_mac(k.clone());
        }
        let mut buf = [0u8; RECV_BUF_LEN];
        // Timer and triggered: a datagram flagged end of run waits here until the driver's
        // silence confirms it (`held` = its length and receipt instant).
        let mut held_buf = [0u8; RECV_BUF_LEN];
        let mut held: Option<(usize, u64)> = None;
        let mut ended = EndReason::Stopped;
        let mut waited_for_seq = None;

        while !stop.load(Ordering::Relaxed) {
            // The next datagram: the held one once confirmed, or the socket's.
            let mut release = None;
            let (len, from_peer, t_rx) = if let Some((hlen, t_held)) = held {
                // Poll without blocking until the confirmation deadline (the clock's, not a
                // socket timeout's), sleeping 50 µs between polls: a spin here would starve a
                // driver sharing the CPU at a lower priority, the very silence it waits for.
                let got = answer::wait_for_answer(
                    HOLD_POLL,
                    t_held + confirm_ns,
                    stop,
                    rt::now_ns,
                    |_| -> Result<_, BridgeError> {
                        Ok(match port.try_recv(&mut buf)? {
                            Received::Datagram { len, from_peer } => Some((len, from_peer)),
                            Received::Timeout => None,
                        })
                    },
                    || {},
                )?;
                match got {
                    Waited::Answer((len, from_peer)) => {
                        let t = rt::now_ns();
                        if core.peek(&buf[..len], from_peer, t).is_none() {
                            // Refused anyway (counted there); the hold goes on.
                            let _ = core.datagram(&buf[..len], from_peer, t);
                            continue;
                        }
                        // The driver spoke again: the flagged datagram was not its last.
                        core.unconfirmed_end_of_run();
                        held = None;
                        (len, from_peer, t)
                    }
                    Waited::GaveUp => {
                        held = None;
                        release = Some(hlen);
                        (hlen, true, t_held)
                    }
                    Waited::Stopped => break,
                }
            } else {
                match port.recv(&mut buf, poll)? {
                    Received::Timeout => {
                        let now = rt::now_ns();
                        core.quiet(now);
                        if lockstep
                            && core
                                .last_rx_ns()
                                .is_some_and(|t| now.saturating_sub(t) > lockstep_timeout_ns)
                        {
                            ended = EndReason::NoSensor;
                            break;
                        }
                        continue;
                    }
                    Received::Datagram { from_peer, len } => (len, from_peer, rt::now_ns()),
                }
            };
            if !lockstep
                && release.is_none()
                && core.peek(&buf[..len], from_peer, t_rx) == Some(true)
            {
                held_buf[..len].copy_from_slice(&buf[..len]);
                held = Some((len, t_rx));
                continue;
            }
            let bytes: &[u8] = match release {
                Some(n) => &held_buf[..n],
                None => &buf[..len],
            };
            let Some(fwd) = core.datagram(bytes, from_peer, t_rx) else {
                continue;
            };
            self.sensor_hop.record(fwd.sensor_hop_ns);
            services::send_copy(&sensor, fwd.frame).map_err(|x| e(&x))?;
            let _ = services::notify(&notifier);
            let k = core.frame().seq;

            // Wait for command k (polling, as the plant does).
            let waited = answer::wait_for_answer(
                policy,
                rt::now_ns().max(t_rx) + wait_ns,
                stop,
                rt::now_ns,
                |_| -> Result<_, BridgeError> {
                    match services::receive_latest(&command).map_err(|x| e(&x))? {
                        Some(c) if core.offer(&c) => Ok(Some(())),
                        _ => Ok(None),
                    }
                },
                // A controller that subscribed after the send gets the history sample only
                // when the publisher updates its connections.
                || {
                    let _ = services::update_connections(&sensor);
                },
            )?;
            if waited == Waited::GaveUp && lockstep {
                ended = EndReason::NoCommand;
                waited_for_seq = Some(k);
                break;
            }

            // Answer the driver: exactly one command datagram per forwarded sample.
            let (bytes, end_of_run) = core.answer_wire(rt::now_ns());
            port.send(bytes)?;
            self.turnaround.record(rt::now_ns() as i64 - t_rx as i64);
            if end_of_run {
                ended = EndReason::EndOfRun;
                break;
            }
        }
        let c = core.counts();
        let w: &CommandWatchdog = core.watchdog();
        Ok(BridgeSummary {
            mode: self.s.mode,
            bind: port.local_addr(),
            driver: port.peer(),
            datagrams_received: c.received,
            forwarded: c.forwarded,
            commands_sent: c.sent,
            fresh_commands: c.fresh,
            held_commands: c.held,
            watchdog_trips: w.trips(),
            latched_samples: w.latched_periods(),
            malformed: core.malformed(),
            foreign_layout: core
                .foreign_version()
                .map(|v| udp_wire::foreign_version_note(v, port.peer())),
            mac: mac.is_some(),
            waited_for_seq,
            driver_losses: c.driver_losses,
            last_seq: core.last_published(),
            driver_sessions: c.driver_sessions,
            ended,
            turnaround: self.turnaround.percentiles(),
            sensor_hop: self.sensor_hop.percentiles(),
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
        })
    }

    /// Write `bridge_summary.json` and `turnaround.hgrm` into `dir`.
    pub fn write_outputs(&self, summary: &BridgeSummary, dir: &Path) -> Result<(), BridgeError> {
        let w = |path: std::path::PathBuf| move |source| BridgeError::Write { path, source };
        std::fs::create_dir_all(dir).map_err(w(dir.to_path_buf()))?;
        let p = dir.join("bridge_summary.json");
        crate::telemetry::write_json(&p, summary).map_err(w(p.clone()))?;
        let p = dir.join("turnaround.hgrm");
        let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
        self.turnaround
            .write_hgrm(std::io::BufWriter::new(f))
            .map_err(w(p.clone()))?;
        Ok(())
    }
}
