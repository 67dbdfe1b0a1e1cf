//! `ehactl plant`: the simulated P1 rig as the other end of the loop.
//!
//! Each period: publish the sensor frame of sample k (true state plus seeded noise), take the
//! command, apply it zero-order-held over `[t_k, t_{k+1})` (RK4 sub-steps), measure the
//! end-to-end latency (command receipt − sample publish). In `timer` and `triggered` mode the
//! period is the plant's own absolute 1 kHz clock and the command for sample k is awaited
//! until 90 % of the period (then the last command is held); in `lockstep` the plant waits for
//! command k however long it takes (up to `lockstep_timeout_s`), with no wall clock. A plant
//! left alone (no command within that timeout: its controller is gone) ends the run there:
//! it writes its outputs with `ended` = `no_command` and `ehactl plant` exits 4.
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
//! Faults from `[[faults]]` / `--fault` ([`crate::faults`]) are applied to the frames before
//! they are published (value, `seq` and time faults, dropped, delayed or stopped frames).
//!
//! The true position of every sample is recorded (`plant_trace.csv`) so the demo can build
//! the same `trace.csv` as `ehactl sim closed-loop`.
//!
//! # Core and shell
//!
//! [`PlantCore`] ([`core`]) is the rig, its faults and its watchdog, one period at a time,
//! with every instant an argument; [`Plant::run`] is the shell around it: wait for the clock
//! (or not, in lockstep) → [`PlantCore::sample`] → publish and notify → wait for the answer
//! ([`crate::ipc::answer`], receiving into [`PlantCore::offer`]) → [`PlantCore::end_period`]
//! → record. Its settings are [`PlantSettings`].
//!
//! # `sensor_ready` and a third-party plant
//!
//! The plant notifies `sensor_ready` after every published frame, in every mode. Only the
//! controller's `triggered` mode waits on it (`services::wait_events`, 1 ms timeout): a plant
//! that does not notify leaves a triggered controller waking on that timeout, taking frames
//! up to a millisecond late and counting stale cycles. In `timer` mode the controller wakes
//! on its own clock and in `lockstep` it polls the sensor service for the next frame, so
//! neither reads the event. A third-party lockstep plant therefore need not notify; what it
//! must do is publish sample k on the sensor service (history 1, so a controller that
//! attaches late still gets it once the publisher updates its connections), then poll the
//! command service until a command with `sample_seq == k` arrives (or one with state
//! `Stopped`, the controller's last), ignoring commands with `sample_seq == NO_SAMPLE` (state
//! announcements), and only then publish sample k + 1. Notifying anyway does no harm (the
//! event is not queued per notification), and keeps the plant usable in triggered mode.

pub mod core;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

pub use self::core::{Offered, PlantCore, PlantCounts};
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::io_nodes::{IoSettingsError, PlantSettings};
use crate::config::realtime::Mode;
use crate::faults::Publish;
use crate::ipc::answer::{self, WaitPolicy, Waited};
use crate::ipc::services::{self, IpcConfig};
use crate::metrics::latency::{LatencyHistogram, Percentiles};
use crate::rt::{self, RtReport, Ticker};
use crate::telemetry::records::Recorder;
use crate::wire::{PlantAxis, PlantFrame};

/// Why the plant process could not run (a lockstep run with no command in time is not an
/// error: it ends with its outputs, [`PlantEnd::NoCommand`]).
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
    /// The config cannot run the plant for another reason.
    #[error(transparent)]
    Settings(IoSettingsError),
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
    /// Longest time from the last fresh command to the watchdog latching \[ns\] (0: never).
    pub watchdog_worst_ns: u64,
    /// Samples a fault changed or withheld.
    pub faults_injected: u64,
    /// Commands applied that were not finite or outside ±`controller.u_max_v` (must be 0).
    pub bad_commands: u64,
    /// End-to-end latency, command receipt − sample publish \[ns\].
    pub end_to_end: Percentiles,
    /// Why the run ended.
    pub ended: PlantEnd,
    /// The sample no command came for (`ended` = `no_command`).
    pub unanswered_seq: Option<u64>,
    /// Truth frames published for recorders (`{prefix}/plant`, one per period).
    pub truth_sent: u64,
    /// From the first answer taken to the last \[s\] (0 with fewer than two): with
    /// `end_to_end.count` answers, the loop's own pace, without the processes' start-up (the
    /// lockstep speed of `ehactl bench scale`).
    pub answered_span_s: f64,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Why [`Plant::run`] returned (`plant_summary.json`'s `ended`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantEnd {
    /// Not run yet.
    #[default]
    NotRun,
    /// All samples done.
    Done,
    /// The stop flag (SIGINT, SIGTERM, SIGHUP).
    Stopped,
    /// Lockstep: no command within `realtime.lockstep_timeout_s` for the sample in
    /// `unanswered_seq` (a lone peer: the controller is gone or never came).
    NoCommand,
}

/// Column names of `plant_trace.csv`.
/// `latched` is 1 while the watchdog's safe command applies.
pub const PLANT_COLS: [&str; 5] = ["seq", "t_s", "y_m", "u_applied_v", "latched"];

/// The plant process, built (all allocation done) and ready to run: the shell around a
/// [`PlantCore`].
pub struct Plant {
    s: PlantSettings,
    samples: u64,
    core: PlantCore,
    e2e: LatencyHistogram,
    trace: Recorder<5>,
    rt_report: Option<RtReport>,
    ended: PlantEnd,
    unanswered: Option<u64>,
    /// Truth frames published on `{prefix}/plant`.
    truth_sent: u64,
    /// When the first and the last answer were taken \[ns\].
    answered_at_ns: Option<(u64, u64)>,
}

impl From<IoSettingsError> for PlantError {
    fn from(e: IoSettingsError) -> Self {
        match e {
            IoSettingsError::FaultNeedsClock(k) => PlantError::FaultNeedsClock(k),
            IoSettingsError::NotP1 | IoSettingsError::NoBridgeSection => PlantError::NotP1,
            e @ IoSettingsError::Axis(_) => PlantError::Settings(e),
        }
    }
}

impl Plant {
    /// A plant for `samples` samples (k = 0 … samples − 1): [`Plant::with_settings`] on
    /// [`PlantSettings::from_config`].
    pub fn new(cfg: &ClosedLoopConfig, mode: Mode, samples: u64) -> Result<Self, PlantError> {
        Ok(Self::with_settings(
            PlantSettings::from_config(cfg, mode)?,
            samples,
        ))
    }

    /// A plant for `samples` samples with these settings.
    pub fn with_settings(s: PlantSettings, samples: u64) -> Self {
        Self {
            core: PlantCore::new(&s, samples),
            s,
            samples,
            e2e: LatencyHistogram::new(),
            trace: Recorder::new(PLANT_COLS, samples.min(1_000_000) as usize),
            rt_report: None,
            ended: PlantEnd::NotRun,
            unanswered: None,
            truth_sent: 0,
            answered_at_ns: None,
        }
    }

    /// Keep at most `rows` rows of `plant_trace.csv` (0 for a soak: no trace, flat memory).
    pub fn with_trace_rows(mut self, rows: usize) -> Self {
        self.trace = Recorder::new(PLANT_COLS, rows);
        self
    }

    /// Pin and prioritise the calling thread as `[realtime.plant]` says; returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, PlantError> {
        let report = rt::setup_current_thread(&self.s.rt)?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// Run until all samples are done or `stop` is set. Ports are created here, on the
    /// calling thread.
    pub fn run(&mut self, ipc: &IpcConfig, stop: &AtomicBool) -> Result<PlantSummary, PlantError> {
        let e = |x: &dyn std::fmt::Display| PlantError::Ipc(x.to_string());
        let node = services::create_node(ipc, "plant").map_err(|x| e(&x))?;
        let sensor = services::sensor_publisher(&node, ipc).map_err(|x| e(&x))?;
        let command = services::command_subscriber(&node, ipc).map_err(|x| e(&x))?;
        let ready = services::sensor_ready_notifier(&node, ipc).map_err(|x| e(&x))?;
        let plant = services::plant_publisher(&node, ipc).map_err(|x| e(&x))?;
        let _ = services::update_connections(&plant);
        let mut truth = PlantFrame::zeroed();
        truth.axis_count = self.core.axes() as u32;
        let lockstep = self.s.mode == Mode::Lockstep;
        let period_ns = (self.s.sample_period_s * 1e9).round() as u64;
        let timeout_ns = (self.s.lockstep_timeout_s * 1e9) as u64;
        let mut ticker = Ticker::aligned(period_ns, 0)
            .map_err(|x| PlantError::Ipc(format!("clock: {x}")))?
            .with_overrun_policy(self.s.overrun);
        let policy = WaitPolicy::spin(lockstep, period_ns);
        self.core.start(rt::now_ns());
        self.ended = PlantEnd::Done;
        for k in 0..self.samples {
            if stop.load(Ordering::Relaxed) {
                self.ended = PlantEnd::Stopped;
                break;
            }
            // The sample's time stamp is when it is taken; the answer window is anchored to
            // the clock's deadline, so one late wake-up cannot shift the samples after it.
            let (t_publish, deadline_ns) = if lockstep {
                let now = rt::now_ns();
                (now, now)
            } else {
                let d = ticker.wait().deadline_ns;
                (d.max(rt::now_ns()), d)
            };
            let publish = self.core.sample(k, t_publish);
            if let Publish::Late(ns) = publish {
                rt::sleep_until_ns(t_publish + ns);
            }
            if publish != Publish::Never {
                services::send_copy(&sensor, self.core.frame()).map_err(|x| e(&x))?;
                let _ = services::notify(&ready);
                // Wait for the answer to this frame: in lockstep as long as it takes, otherwise
                // until 90 % of the period has passed (then the previous command is held).
                let give_up = if lockstep {
                    t_publish + timeout_ns
                } else {
                    deadline_ns + period_ns * 9 / 10
                };
                let (core, e2e, at) = (&mut self.core, &mut self.e2e, &mut self.answered_at_ns);
                let waited = answer::wait_for_answer(
                    policy,
                    give_up,
                    stop,
                    rt::now_ns,
                    |_| -> Result<_, PlantError> {
                        let Some(c) = services::receive_latest(&command).map_err(|x| e(&x))? else {
                            return Ok(None);
                        };
                        let now = rt::now_ns();
                        if core.offer(&c, now) == Offered::Ignored {
                            return Ok(None);
                        }
                        e2e.record(now as i64 - t_publish as i64);
                        *at = Some((at.map_or(now, |(first, _)| first), now));
                        Ok(Some(()))
                    },
                    // A subscriber that attached after the send gets the history sample only
                    // when the publisher updates its connections (iceoryx2 has no background
                    // thread), so a controller started late still sees it.
                    || {
                        let _ = services::update_connections(&sensor);
                    },
                )?;
                if waited != Waited::Answer(()) {
                    if lockstep && !stop.load(Ordering::Relaxed) {
                        // A lone peer: the controller is gone (or never came). Stop here;
                        // the caller writes the outputs and says why.
                        self.ended = PlantEnd::NoCommand;
                        self.unanswered = Some(self.core.frame().seq);
                        break;
                    }
                    self.core.missed();
                }
            }
            let row = self.core.end_period(k, rt::now_ns());
            self.trace.push(row);
            // The truth for recorders (a real rig has none): never waited for.
            truth.seq = k;
            truth.t_sample_ns = self.core.frame().t_sample_ns;
            let latched = u32::from(row[4] != 0.0);
            for (i, a) in truth.axes[..self.core.axes()].iter_mut().enumerate() {
                *a = PlantAxis {
                    y_true_m: self.core.y_true_m(i),
                    u_applied_v: self.core.u_applied_v(i),
                    latched,
                    _reserved: 0,
                };
            }
            let _ = services::send_copy(&plant, &truth);
            self.truth_sent += 1;
        }
        Ok(self.summary())
    }

    /// The summary so far.
    pub fn summary(&self) -> PlantSummary {
        let c = self.core.counts();
        let w = self.core.watchdog();
        PlantSummary {
            mode: self.s.mode,
            samples: c.published,
            late_commands: c.late,
            watchdog_trips: w.trips(),
            latched_samples: w.latched_periods(),
            not_running_answers: c.not_running,
            watchdog_worst_ns: c.watchdog_worst_ns,
            faults_injected: self.core.faults_injected(),
            bad_commands: c.bad,
            end_to_end: self.e2e.percentiles(),
            ended: self.ended,
            unanswered_seq: self.unanswered,
            truth_sent: self.truth_sent,
            answered_span_s: self
                .answered_at_ns
                .map_or(0.0, |(first, last)| (last - first) as f64 * 1e-9),
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
        }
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
