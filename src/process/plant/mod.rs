//! `ehactl plant`: the simulated P1 rig as the other end of the loop (issue 4 item 4).
//!
//! Each period: publish the sensor frame of sample k (true state plus seeded noise), take the
//! command, apply it zero-order-held over `[t_k, t_{k+1})` (RK4 sub-steps), measure the
//! end-to-end latency (command receipt − sample publish). In `timer` and `triggered` mode the
//! period is the plant's own absolute 1 kHz clock and the command for sample k is awaited
//! until 90 % of the period (then the last command is held); in `lockstep` the plant waits for
//! command k however long it takes (up to `lockstep_timeout_s`), with no wall clock.
//!
//! A command watchdog (timer and triggered modes): no fresh command from a Running controller
//! for `realtime.watchdog_periods` periods → `realtime.plant_safe_command_v`, latched and
//! flagged with `STATUS_SAFE_COMMAND_LATCHED` in the sensor frames until the controller is
//! Running again.
//!
//! A command from a controller that is not Running (Armed, SafeHold, Stopped) is answered with
//! the plant's own safe command at once; only a Running controller's finite command counts as
//! fresh for the watchdog.
//!
//! Faults from `[[faults]]` / `--fault` ([`super::faults`]) are applied to the frames before
//! they are published (value, `seq` and time faults, dropped, delayed or stopped frames).
//!
//! The true position of every sample is recorded (`plant_trace.csv`) so the demo can build
//! the same `trace.csv` as `ehactl sim closed-loop`.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::config::realtime::Mode;
use crate::faults::{Publish, SensorFaults};
use crate::ipc::services::{self, IpcConfig};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::model::p1::P1Rig;
use crate::rt::{self, RtReport, Ticker};
use crate::safety::CommandWatchdog;
use crate::telemetry::records::Recorder;
use crate::wire::{
    ControllerState, LAYOUT_VERSION, STATUS_END_OF_RUN, STATUS_SAFE_COMMAND_LATCHED,
    STATUS_SIMULATED, SensorFrame,
};

/// Why the plant process stopped early.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// Only the P1 rig runs as a real-time plant.
    #[error("the plant process simulates the P1 rig; this config's plant is P2's cylinder")]
    NotP1,
    /// iceoryx2 could not be set up.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Real-time setup failed in strict mode.
    #[error(transparent)]
    Rt(#[from] rt::RtError),
    /// A fault needs the wall clock, which lockstep does not have.
    #[error("fault `{0:?}` needs timer or triggered mode (lockstep has no clock)")]
    FaultNeedsClock(crate::faults::FaultKind),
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

/// `plant_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct PlantSummary {
    /// The mode it ran in.
    pub mode: Mode,
    /// Samples published.
    pub samples: u64,
    /// Samples whose command did not arrive in time (the previous command was held).
    pub late_commands: u64,
    /// Times the command watchdog latched the safe command.
    pub watchdog_trips: u64,
    /// Samples the watchdog's safe command was applied for.
    pub latched_samples: u64,
    /// Samples answered by a controller that was not Running (the safe command applied).
    pub not_running_answers: u64,
    /// Longest time from the last fresh command to the watchdog latching [ns] (0: never).
    pub watchdog_worst_ns: u64,
    /// Samples a fault changed or withheld.
    pub faults_injected: u64,
    /// Commands applied that were not finite or outside ±`controller.u_max_v` (must be 0).
    pub bad_commands: u64,
    /// End-to-end latency, command receipt − sample publish [ns].
    pub end_to_end: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Column names of `plant_trace.csv`.
/// `latched` is 1 while the watchdog's safe command applies.
pub const PLANT_COLS: [&str; 5] = ["seq", "t_s", "y_m", "u_applied_v", "latched"];

/// The plant process, built (all allocation done) and ready to run.
pub struct Plant {
    cfg: ClosedLoopConfig,
    mode: Mode,
    samples: u64,
    rig: P1Rig,
    e2e: LatencyHistogram,
    trace: Recorder<5>,
    faults: SensorFaults,
    late: u64,
    rt_report: Option<RtReport>,
}

impl Plant {
    /// A plant for `samples` samples (k = 0 … samples − 1).
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode, samples: u64) -> Result<Self, PlantError> {
        let PlantConfig::P1(p) = &cfg.plant else {
            return Err(PlantError::NotP1);
        };
        let rig = P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed);
        let faults = SensorFaults::new(&cfg.faults, cfg.run.sample_period_s);
        if mode == Mode::Lockstep
            && let Some(f) = cfg
                .faults
                .iter()
                .find(|f| f.kind.needs_clock() && f.kind != crate::faults::FaultKind::Overrun)
        {
            return Err(PlantError::FaultNeedsClock(f.kind));
        }
        Ok(Self {
            cfg: cfg.clone(),
            mode,
            samples,
            rig,
            e2e: LatencyHistogram::new(),
            trace: Recorder::new(PLANT_COLS, samples.min(1_000_000) as usize),
            faults,
            late: 0,
            rt_report: None,
        })
    }

    /// Keep at most `rows` rows of `plant_trace.csv` (0 for a soak: no trace, flat memory).
    pub fn with_trace_rows(mut self, rows: usize) -> Self {
        self.trace = Recorder::new(PLANT_COLS, rows);
        self
    }

    /// Pin and prioritise the calling thread as `[realtime.plant]` says; returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, PlantError> {
        let report = rt::setup_current_thread(&self.mode.rt_config(&self.cfg.realtime.plant))?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// Run until all samples are done or `stop` is set. Ports are created here, on the
    /// calling thread.
    pub fn run(&mut self, ipc: &IpcConfig, stop: &AtomicBool) -> Result<PlantSummary, PlantError> {
        let node =
            services::create_node(ipc, "plant").map_err(|e| PlantError::Ipc(e.to_string()))?;
        let sensor =
            services::sensor_publisher(&node, ipc).map_err(|e| PlantError::Ipc(e.to_string()))?;
        let command =
            services::command_subscriber(&node, ipc).map_err(|e| PlantError::Ipc(e.to_string()))?;
        let ready = services::sensor_ready_notifier(&node, ipc)
            .map_err(|e| PlantError::Ipc(e.to_string()))?;
        let ts = self.cfg.run.sample_period_s;
        let period_ns = (ts * 1e9).round() as u64;
        let timeout_ns = (self.cfg.realtime.lockstep_timeout_s * 1e9) as u64;
        let mut ticker = Ticker::aligned(period_ns, 0)
            .map_err(|e| PlantError::Ipc(format!("clock: {e}")))?
            .with_overrun_policy(self.cfg.realtime.overrun);
        let mut frame = SensorFrame::zeroed();
        frame.axis_count = 1;
        let mut u_v = 0.0;
        let mut published = 0;
        let safe_u = self.cfg.realtime.plant_safe_command_v;
        let u_max = self.cfg.controller.u_max_v;
        let mut watchdog = CommandWatchdog::new(self.cfg.realtime.watchdog_periods);
        let (mut not_running, mut worst_ns, mut bad) = (0u64, 0u64, 0u64);
        let mut last_fresh_ns = rt::now_ns();
        for k in 0..self.samples {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            // The sample's time stamp is when it is taken; the answer window is anchored to
            // the clock's deadline, so one late wake-up cannot shift the samples after it.
            let (t_publish, deadline_ns) = if self.mode == Mode::Lockstep {
                let now = rt::now_ns();
                (now, now)
            } else {
                let d = ticker.wait().deadline_ns;
                (d.max(rt::now_ns()), d)
            };
            let z = self.rig.measure();
            frame.layout_version = LAYOUT_VERSION;
            frame.seq = k;
            frame.t_sample_ns = t_publish;
            frame.axes[0].y_m = z.y_m;
            frame.axes[0].p_l_pa = z.p_l_pa;
            frame.axes[0].v_e_v = z.v_e_v;
            frame.axes[0].status = STATUS_SIMULATED
                | if k + 1 == self.samples {
                    STATUS_END_OF_RUN
                } else {
                    0
                }
                | if watchdog.latched() {
                    STATUS_SAFE_COMMAND_LATCHED
                } else {
                    0
                };
            let y_true = self.rig.state()[0];
            let publish = self.faults.apply(k, &mut frame);
            if let Publish::Late(ns) = publish {
                rt::sleep_until_ns(t_publish + ns);
            }
            let mut answered = false;
            let mut fresh = false;
            if publish != Publish::Never {
                services::send_copy(&sensor, &frame).map_err(|e| PlantError::Ipc(e.to_string()))?;
                let _ = services::notify(&ready);
                published += 1;
                // Wait for the answer to this frame: in lockstep as long as it takes, otherwise
                // until 90 % of the period has passed (then the previous command is held).
                let give_up = if self.mode == Mode::Lockstep {
                    t_publish + timeout_ns
                } else {
                    deadline_ns + period_ns * 9 / 10
                };
                let mut spins = 0u32;
                loop {
                    match services::receive_latest(&command) {
                        // The answer to this frame, or the controller's last frame (Stopped,
                        // which may overwrite the answer in the latest-value buffer).
                        Ok(Some(c))
                            if c.layout_version == LAYOUT_VERSION
                                && (c.sample_seq == frame.seq
                                    || c.controller_state == ControllerState::Stopped as u32) =>
                        {
                            let now = rt::now_ns();
                            self.e2e.record(now as i64 - t_publish as i64);
                            answered = true;
                            let u = c.axes[0].u_v;
                            // Only a Running controller's finite command is applied and counts
                            // as fresh; any other answer gets the plant's safe command now.
                            if u.is_finite()
                                && c.controller_state == ControllerState::Running as u32
                            {
                                u_v = u;
                                fresh = true;
                                last_fresh_ns = now;
                            } else {
                                u_v = safe_u;
                                not_running += 1;
                            }
                            break;
                        }
                        Ok(_) => {}
                        Err(e) => return Err(PlantError::Ipc(e.to_string())),
                    }
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    spins += 1;
                    if spins.is_multiple_of(if self.mode == Mode::Lockstep { 512 } else { 64 }) {
                        if rt::now_ns() > give_up {
                            break;
                        }
                        // A subscriber that attached after the send gets the history sample
                        // only when the publisher updates its connections (iceoryx2 has no
                        // background thread), so a controller started late still sees it.
                        let _ = services::update_connections(&sensor);
                        if self.mode == Mode::Lockstep {
                            std::thread::yield_now();
                        } else {
                            std::thread::sleep(std::time::Duration::from_micros(10));
                        }
                    } else {
                        std::hint::spin_loop();
                    }
                }
                if !answered {
                    if self.mode == Mode::Lockstep && !stop.load(Ordering::Relaxed) {
                        return Err(PlantError::NoAnswer {
                            seq: frame.seq,
                            timeout_s: self.cfg.realtime.lockstep_timeout_s,
                        });
                    }
                    self.late += 1;
                }
            }
            // The command watchdog (DESIGN §4): no fresh command for `watchdog_periods`
            // periods → the safe command, latched and flagged in the sensor frames, until a
            // Running controller answers again. (Lockstep has no clock: a missing answer
            // ended the run above.)
            let trips = watchdog.trips();
            if watchdog.period(fresh || self.mode == Mode::Lockstep) {
                u_v = safe_u;
                if watchdog.trips() > trips {
                    worst_ns = worst_ns.max(rt::now_ns().saturating_sub(last_fresh_ns));
                }
            }
            if !(u_v.is_finite() && u_v.abs() <= u_max) {
                bad += 1;
            }
            self.trace.push([
                k as f64,
                k as f64 * ts,
                y_true,
                u_v,
                f64::from(u8::from(watchdog.latched())),
            ]);
            self.rig.step(u_v);
        }
        Ok(PlantSummary {
            mode: self.mode,
            samples: published,
            late_commands: self.late,
            watchdog_trips: watchdog.trips(),
            latched_samples: watchdog.latched_periods(),
            not_running_answers: not_running,
            watchdog_worst_ns: worst_ns,
            faults_injected: self.faults.injected(),
            bad_commands: bad,
            end_to_end: self.e2e.percentiles(),
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
        })
    }

    /// Write `plant_summary.json`, `plant_trace.csv` and `end_to_end.hgrm` into `dir`.
    pub fn write_outputs(&self, summary: &PlantSummary, dir: &Path) -> Result<(), PlantError> {
        let w = |path: std::path::PathBuf| move |source| PlantError::Write { path, source };
        std::fs::create_dir_all(dir).map_err(w(dir.to_path_buf()))?;
        let p = dir.join("plant_summary.json");
        crate::telemetry::write_json(&p, summary).map_err(w(p.clone()))?;
        let p = dir.join("plant_trace.csv");
        self.trace.write_csv(&p).map_err(w(p.clone()))?;
        let p = dir.join("end_to_end.hgrm");
        let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
        self.e2e
            .write_hgrm(std::io::BufWriter::new(f))
            .map_err(w(p.clone()))?;
        Ok(())
    }
}
