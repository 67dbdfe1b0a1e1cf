//! `ehactl bridge`: the I/O side of the loop for a real rig's driver (issue 7 item 1). It
//! takes the simulated plant's place on iceoryx2 — the same sensor publisher, command
//! subscriber and sensor-ready event — and talks to the driver over UDP
//! (`docs/wire-udp.md`), so the controller cannot tell the difference.
//!
//! Per sensor datagram from the driver: check the source address (only the configured driver
//! is accepted), decode it ([`crate::bridge::udp_wire`], no allocation), drop a `seq` that is
//! not newer than the last one, publish it as sample `seq` (its `t_sample_ns` is the bridge's
//! own `CLOCK_MONOTONIC` receive instant, the controller's time base), wait for the
//! controller's command for that sample, and answer the driver with exactly one command
//! datagram. Every dropped datagram is counted by class and never forwarded.
//!
//! The driver keeps the clock: the bridge has none. In `timer` and `triggered` mode it waits
//! `bridge.command_timeout_us` for the command, then answers with the last command, flagged
//! [`FLAG_HELD`]; the command watchdog (the plant's [`CommandWatchdog`]) latches the safe
//! command after `bridge.watchdog_periods` such samples, flags it in the command datagrams
//! ([`FLAG_SAFE_COMMAND`]) and in the sensor frames (`STATUS_SAFE_COMMAND_LATCHED`), until a
//! Running controller answers again. In `lockstep` it waits `realtime.lockstep_timeout_s`
//! and fails with a clear error if the controller never answers.
//!
//! It ends on SIGINT/SIGTERM or after answering a sample flagged `STATUS_END_OF_RUN`. When the
//! driver goes silent it publishes nothing (the controller sees no new `seq`) and counts the
//! loss; it keeps waiting for the driver to come back. A driver that returns after a loss
//! counting from an earlier `seq` (restarted) starts a new session: its samples are forwarded
//! again, published as `seq` + offset so the controller's `seq` keeps increasing.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::Serialize;
use zerocopy::little_endian::{F64, U16, U32, U64};

use crate::bridge::socket::{self, Received, UdpPort};
use crate::bridge::udp_wire::{
    self, CommandDatagram, FLAG_HELD, FLAG_SAFE_COMMAND, MalformedCounts, RECV_BUF_LEN, SeqGate,
};
use crate::config::bridge::BridgeConfig;
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::ipc::services::{self, IpcConfig};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::rt::{self, RtReport};
use crate::safety::CommandWatchdog;
use crate::wire::{
    ControllerState, LAYOUT_VERSION, MAX_AXES, STATUS_END_OF_RUN, STATUS_SAFE_COMMAND_LATCHED,
    SensorFrame,
};

/// Why the bridge stopped early.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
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
    /// iceoryx2 could not be set up or failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Real-time setup failed in strict mode.
    #[error(transparent)]
    Rt(#[from] rt::RtError),
    /// Lockstep: the controller did not answer in time.
    #[error(
        "lockstep: no command for sample {seq} within {timeout_s} s (is the controller running with the same prefix?)"
    )]
    NoAnswer {
        /// The sample waited for.
        seq: u64,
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

/// Why the loop ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// It answered a sample flagged `STATUS_END_OF_RUN`.
    EndOfRun,
    /// SIGINT or SIGTERM.
    Stopped,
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
    /// Turnaround: sensor datagram received → command datagram sent [ns].
    pub turnaround: Percentiles,
    /// The sensor hop: receipt here − the driver's `t_send_ns` [ns]. Meaningful only when the
    /// driver reads the same `CLOCK_MONOTONIC` (same machine; network namespaces share it),
    /// as the fake driver does.
    pub sensor_hop: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// The bridge process, built and ready to run.
pub struct Bridge {
    cfg: ClosedLoopConfig,
    b: BridgeConfig,
    mode: Mode,
    turnaround: LatencyHistogram,
    sensor_hop: LatencyHistogram,
    rt_report: Option<RtReport>,
}

impl Bridge {
    /// A bridge for `cfg` (which must have a `[bridge]` section) in `mode`.
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode) -> Result<Self, BridgeError> {
        let b = cfg.bridge.clone().ok_or(BridgeError::NoBridgeSection)?;
        Ok(Self {
            cfg: cfg.clone(),
            b,
            mode,
            turnaround: LatencyHistogram::new(),
            sensor_hop: LatencyHistogram::new(),
            rt_report: None,
        })
    }

    /// Pin and prioritise the calling thread as `[bridge.rt]` says; returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, BridgeError> {
        let report = rt::setup_current_thread(&self.mode.rt_config(&self.b.rt))?;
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
        let mut port = UdpPort::bind(self.b.bind, self.b.driver)?;
        ready(port.local_addr());

        let lockstep = self.mode == Mode::Lockstep;
        let timeout_s = self.cfg.realtime.lockstep_timeout_s;
        let wait_ns = if lockstep {
            (timeout_s * 1e9) as u64
        } else {
            (self.b.command_timeout_us * 1e3) as u64
        };
        let driver_timeout_ns = (self.b.driver_timeout_ms * 1e6) as u64;
        let poll = Duration::from_nanos(driver_timeout_ns.min(100_000_000));
        let safe_u = self.b.safe_command_v;

        let mut buf = [0u8; RECV_BUF_LEN];
        let mut gate = SeqGate::new();
        let (mut seq_offset, mut last_published, mut sessions) = (0u64, None::<u64>, 1u64);
        let mut watchdog = CommandWatchdog::new(self.b.watchdog_periods);
        let mut counts = MalformedCounts::default();
        let mut frame = SensorFrame::zeroed();
        let mut answer = CommandDatagram::new();
        let mut u = [safe_u; MAX_AXES];
        let (mut state, mut fault) = (ControllerState::Starting as u32, 0u32);
        let (mut received, mut forwarded, mut sent, mut fresh_n, mut held_n) = (0, 0, 0, 0, 0);
        let mut losses = 0u64;
        let mut last_rx: Option<u64> = None;
        let mut present = false;
        let mut ended = EndReason::Stopped;

        while !stop.load(Ordering::Relaxed) {
            let len = match port.recv(&mut buf, poll)? {
                Received::Timeout => {
                    if present && last_rx.is_some_and(|t| rt::now_ns() - t > driver_timeout_ns) {
                        present = false;
                        losses += 1;
                    }
                    continue;
                }
                Received::Datagram { from_peer, len } => {
                    received += 1;
                    if !from_peer {
                        counts.wrong_peer += 1;
                        continue;
                    }
                    len
                }
            };
            let t_rx = rt::now_ns();
            let d = match udp_wire::decode_sensor(&buf[..len]) {
                Ok(d) => *d,
                Err(m) => {
                    counts.record(m);
                    continue;
                }
            };
            let driver_seq = d.seq.get();
            let silent = last_rx.is_some_and(|t| t_rx - t > driver_timeout_ns);
            if !present || silent {
                // A silence (counted here if the receive timeouts did not see it, e.g. other
                // senders kept the socket busy). A driver that comes back counting from an
                // earlier `seq` has restarted: a new session, whose samples continue the
                // published `seq` so the controller sees no step back.
                if present {
                    losses += 1;
                }
                if let (Some(last), Some(published)) = (gate.last(), last_published)
                    && driver_seq <= last
                {
                    gate = SeqGate::new();
                    seq_offset = published + 1 - driver_seq;
                    sessions += 1;
                }
            }
            if !gate.accept(driver_seq) {
                counts.stale_seq += 1;
                continue;
            }
            let k = driver_seq + seq_offset;
            last_published = Some(k);
            present = true;
            last_rx = Some(t_rx);
            self.sensor_hop
                .record(t_rx as i64 - d.t_send_ns.get() as i64);

            // Publish sample k.
            let n = usize::from(d.axis_count.get());
            frame.layout_version = LAYOUT_VERSION;
            frame.axis_count = n as u32;
            frame.seq = k;
            frame.t_sample_ns = t_rx;
            let latched_bit = if watchdog.latched() {
                STATUS_SAFE_COMMAND_LATCHED
            } else {
                0
            };
            let mut end_of_run = false;
            for (i, slot) in frame.axes.iter_mut().enumerate() {
                let a = &d.axes[i];
                if i < n {
                    slot.y_m = a.y_m.get();
                    slot.p_l_pa = a.p_l_pa.get();
                    slot.v_e_v = a.v_e_v.get();
                    slot.status = a.status.get() | latched_bit;
                    end_of_run |= slot.status & STATUS_END_OF_RUN != 0;
                } else {
                    *slot = crate::wire::SensorAxis::ZERO;
                }
            }
            services::send_copy(&sensor, &frame).map_err(|x| e(&x))?;
            let _ = services::notify(&notifier);
            forwarded += 1;

            // Wait for command k (polling, as the plant does).
            let give_up = t_rx + wait_ns;
            let mut replied = false;
            let mut fresh = false;
            let mut spins = 0u32;
            loop {
                match services::receive_latest(&command) {
                    Ok(Some(c)) if c.sample_seq == k && c.layout_version == LAYOUT_VERSION => {
                        replied = true;
                        state = c.controller_state;
                        fault = c.fault_code;
                        let finite = c.axes[..n].iter().all(|a| a.u_v.is_finite());
                        if finite && state == ControllerState::Running as u32 {
                            for (ui, a) in u.iter_mut().zip(&c.axes[..n]) {
                                *ui = a.u_v;
                            }
                            fresh = true;
                        }
                        break;
                    }
                    Ok(_) => {}
                    Err(x) => return Err(e(&x)),
                }
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                spins += 1;
                if spins.is_multiple_of(if lockstep { 512 } else { 64 }) {
                    if rt::now_ns() > give_up {
                        break;
                    }
                    // A controller that subscribed after the send gets the history sample
                    // only when the publisher updates its connections.
                    let _ = services::update_connections(&sensor);
                    if lockstep {
                        std::thread::yield_now();
                    } else {
                        std::thread::sleep(Duration::from_micros(10));
                    }
                } else {
                    std::hint::spin_loop();
                }
            }
            if !replied && lockstep && !stop.load(Ordering::Relaxed) {
                return Err(BridgeError::NoAnswer { seq: k, timeout_s });
            }
            // The command watchdog (DESIGN §4), as the plant's. Lockstep has no clock: a
            // missing answer ended the run above.
            let latched = watchdog.period(fresh || lockstep);
            if latched {
                u = [safe_u; MAX_AXES];
            }

            // Answer the driver: exactly one command datagram per forwarded sample.
            answer.axis_count = U16::new(n as u16);
            answer.seq = U64::new(sent);
            answer.sample_seq = d.seq; // the driver's own numbering
            answer.t_sample_ns = d.t_sample_ns;
            answer.controller_state = U32::new(state);
            answer.fault_code = U32::new(fault);
            answer.flags = U32::new(
                if latched { FLAG_SAFE_COMMAND } else { 0 } | if fresh { 0 } else { FLAG_HELD },
            );
            for (i, slot) in answer.u_v.iter_mut().enumerate() {
                *slot = F64::new(if i < n { u[i] } else { 0.0 });
            }
            answer.t_command_ns = U64::new(rt::now_ns());
            port.send(answer.seal())?;
            self.turnaround.record(rt::now_ns() as i64 - t_rx as i64);
            sent += 1;
            if fresh {
                fresh_n += 1;
            } else {
                held_n += 1;
            }
            if end_of_run {
                ended = EndReason::EndOfRun;
                break;
            }
        }
        Ok(BridgeSummary {
            mode: self.mode,
            bind: port.local_addr(),
            driver: port.peer(),
            datagrams_received: received,
            forwarded,
            commands_sent: sent,
            fresh_commands: fresh_n,
            held_commands: held_n,
            watchdog_trips: watchdog.trips(),
            latched_samples: watchdog.latched_periods(),
            malformed: counts,
            driver_losses: losses,
            last_seq: last_published,
            driver_sessions: sessions,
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
