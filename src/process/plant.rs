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
//! The true position of every sample is recorded (`plant_trace.csv`) so the demo can build
//! the same `trace.csv` as `ehactl sim closed-loop`.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use super::Mode;
use super::trace::Recorder;
use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use crate::ipc::services::{self, IpcConfig};
use crate::ipc::wire::{
    ControllerState, LAYOUT_VERSION, STATUS_END_OF_RUN, STATUS_SAFE_COMMAND_LATCHED,
    STATUS_SIMULATED, SensorFrame,
};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::model::p1::P1Rig;
use crate::rt::{self, RtReport, Ticker};
use crate::safety::CommandWatchdog;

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
    /// Samples the safe command was applied for.
    pub latched_samples: u64,
    /// End-to-end latency, command receipt − sample publish [ns].
    pub end_to_end: Percentiles,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Column names of `plant_trace.csv`.
pub const PLANT_COLS: [&str; 4] = ["seq", "t_s", "y_m", "u_applied_v"];

/// The plant process, built (all allocation done) and ready to run.
pub struct Plant {
    cfg: ClosedLoopConfig,
    mode: Mode,
    samples: u64,
    rig: P1Rig,
    e2e: LatencyHistogram,
    trace: Recorder<4>,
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
        Ok(Self {
            cfg: cfg.clone(),
            mode,
            samples,
            rig,
            e2e: LatencyHistogram::new(),
            trace: Recorder::new(PLANT_COLS, samples.min(1_000_000) as usize),
            late: 0,
            rt_report: None,
        })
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
        let mut watchdog = CommandWatchdog::new(self.cfg.realtime.watchdog_periods);
        for k in 0..self.samples {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let t_publish = if self.mode == Mode::Lockstep {
                rt::now_ns()
            } else {
                ticker.wait().deadline_ns.max(rt::now_ns())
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
            services::send_copy(&sensor, &frame).map_err(|e| PlantError::Ipc(e.to_string()))?;
            let _ = services::notify(&ready);
            published += 1;
            // Wait for command k: in lockstep as long as it takes, otherwise until 90 % of
            // the period has passed (then the previous command is held).
            let give_up = if self.mode == Mode::Lockstep {
                t_publish + timeout_ns
            } else {
                t_publish + period_ns * 9 / 10
            };
            let mut answered = false;
            let mut spins = 0u32;
            loop {
                match services::receive_latest(&command) {
                    Ok(Some(c)) if c.sample_seq == k && c.layout_version == LAYOUT_VERSION => {
                        let now = rt::now_ns();
                        self.e2e.record(now as i64 - t_publish as i64);
                        let u = c.axes[0].u_v;
                        // Only a Running controller's finite command counts as fresh.
                        if u.is_finite() && c.controller_state == ControllerState::Running as u32 {
                            u_v = u;
                            answered = true;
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
                    // A subscriber that attached after the send gets the history sample only
                    // when the publisher updates its connections (iceoryx2 has no background
                    // thread), so a controller started late still sees sample k.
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
                        seq: k,
                        timeout_s: self.cfg.realtime.lockstep_timeout_s,
                    });
                }
                self.late += 1;
            }
            // The command watchdog (DESIGN §4): no fresh command for `watchdog_periods`
            // periods → the safe command, latched and flagged in the sensor frames, until a
            // Running controller answers again.
            // (Lockstep has no clock: a missing answer ended the run above.)
            if watchdog.period(answered || self.mode == Mode::Lockstep) {
                u_v = safe_u;
            }
            self.trace.push([k as f64, k as f64 * ts, y_true, u_v]);
            self.rig.step(u_v);
        }
        Ok(PlantSummary {
            mode: self.mode,
            samples: published,
            late_commands: self.late,
            watchdog_trips: watchdog.trips(),
            latched_samples: watchdog.latched_periods(),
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
