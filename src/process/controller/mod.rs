//! `ehactl controller`: the real-time loop, as a shell around a pure core.
//!
//! * [`core`]: [`ControllerCore`] — validation, the state machine, the pipelines of every
//!   axis (the same [`crate::pipeline::AxisPipeline::step`] the offline simulation calls) and
//!   the frames it answers with; no iceoryx2, no clock, no OS, driven frame by frame by
//!   `tests/controller_core.rs`.
//! * This module: [`Controller`], the shell — wait (clock, event or lockstep poll) → receive
//!   → core → send → record into [`LoopInstruments`]. Its settings are
//!   [`ControllerSettings`], built from the closed-loop file.
//!
//! The reference is evaluated at the *sample's* time `seq·T_s`, never at the wall clock, so
//! a lockstep run over iceoryx2 reproduces `ehactl sim closed-loop` bit for bit.
//!
//! Modes: `timer` (own absolute clock, wakes `phase_us` after each sample instant, takes the
//! newest frame), `triggered` (wakes on the plant's sensor event), `lockstep` (answers every
//! frame, no clock). The loop ends on SIGINT/SIGTERM (`stop`), on the plant's end-of-run
//! flag, after `max_cycles`, or — lockstep only — after `realtime.lockstep_timeout_s`
//! without a sensor frame (including before the first one): it then enters
//! SafeHold(sensor_stale), announces it, publishes a status frame and returns
//! [`RunEnd::LockstepTimeout`]; `ehactl controller` writes its outputs (the summary's `ended`
//! says why) and exits with status [`EXIT_LOCKSTEP_TIMEOUT`]. On every end it publishes the
//! `Stopped` frame (the safe command) and a last status frame. An iceoryx2 failure ends it
//! with an error (`ehactl controller` exits with status 1, no outputs).
//!
//! Every frame taken is answered with a command frame carrying the state machine's state
//! ([`crate::safety::state`]): in `Running` the pipelines' command (or, for a refused frame,
//! the previous command held — a refused frame never reaches the command); in `Armed` and
//! `SafeHold` the safe command with the fault code. The state machine trips on stale input
//! (`safety.stale_after_cycles` cycles without a new `seq`), on `trip_after` refused frames
//! in a row, on the per-axis limits, on an observer that refuses its sample, on
//! `overrun_trip_after` overruns in a row and on an operator stop; it leaves SafeHold on
//! `ehactl rearm` or after `auto_rearm_after_s`. A (re-)arm mid-run re-initialises the
//! observers from the frame and starts the reference at the measured position, blending into
//! the programme over `rearm_blend_s`.
//!
//! # Announcements: when a change no answer carries goes out
//!
//! Every state change that no answer carries gets a command frame with `sample_seq` =
//! [`NO_SAMPLE`] and a status frame, in every mode. The command service holds one frame
//! (latest value), so an announcement must never overwrite an answer the I/O side has not
//! read yet; hence:
//!
//! * timer and triggered: at the cycle boundary (after the wake-up, before the frame is
//!   taken: the previous answer went out a period ago), and at once on a stale cycle;
//! * lockstep: when the next sensor frame has arrived (the I/O side publishes frame k+1 only
//!   after reading answer k), before its answer; with no frame, on the lockstep timeout. The
//!   status frame goes out at once, even while idle.
//!
//! # Operator requests
//!
//! The control service (4-deep queue) is read at the cycle boundary — in lockstep at every
//! poll, idle or not. Every queued request is handled, in arrival order: a frame of another
//! `layout_version` is dropped and counted (`request_counts.wrong_version` in the summary); a
//! `request_id` among the last [`REQUEST_IDS_REMEMBERED`] acted on is ignored (so a
//! tool may resend one request until it sees its effect); anything else is acted on once.
//!
//! # Status frames
//!
//! Every `status_every_cycles` cycles and on every state change; a lockstep controller that
//! has no frames publishes one every `status_every_cycles` sample periods, so `ehactl status`
//! answers against an idle controller too.
//!
//! Everything that allocates is built in [`Controller::new`]; the loop itself allocates
//! nothing but iceoryx2 0.10's one small allocation per loaned sample (two per cycle), which
//! [`ControllerSummary::loans`] counts.

pub mod core;
pub mod params;
pub mod recording;

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

pub use self::core::{ControllerCore, REQUEST_IDS_REMEMBERED, RequestCounts};
use crate::config::closed_loop::ClosedLoopConfig;
pub use crate::config::controller::{ControllerSettings, ControllerSettingsError, LoopTiming};
use crate::config::realtime::Mode;
use crate::faults::OverrunFaults;
use crate::ipc::answer::Pacer;
use crate::ipc::services::{self, IpcConfig, Loaned};
pub use crate::metrics::instruments::LoopInstruments;
use crate::metrics::latency::{LatencyHistogram, LoopCounters, Percentiles};
use crate::rt::wake::{SpinSettings, Wake, WakeReport};
use crate::rt::{self, RtReport, Ticker};
use crate::safety::RejectionCounts;
use crate::safety::state::{StateName, SupervisorCounters, Transition};
use crate::wire::{
    CommandFrame, ControlFrame, ControllerState, FaultCode, JournalFrame, NO_SAMPLE, RecorderAck,
    SensorFrame, StatusFrame, TelemetryFrame,
};

/// Exit status of `ehactl controller` after a lockstep run that ended because no sensor frame
/// came for `realtime.lockstep_timeout_s` (outputs written, summary `ended` =
/// `lockstep_timeout`).
pub const EXIT_LOCKSTEP_TIMEOUT: u8 = 4;

/// Why the controller could not run.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The config cannot drive the controller.
    #[error(transparent)]
    Settings(#[from] ControllerSettingsError),
    /// iceoryx2 could not be set up or failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Real-time setup failed in strict mode.
    #[error(transparent)]
    Rt(#[from] rt::RtError),
    /// Writing the outputs failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Why [`Controller::run_with`] returned.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunEnd {
    /// Not run yet.
    #[default]
    NotRun,
    /// The stop flag (SIGINT/SIGTERM).
    Stopped,
    /// The plant flagged its last sample (`STATUS_END_OF_RUN`).
    EndOfRun,
    /// `max_cycles` cycles.
    MaxCycles,
    /// Lockstep: no sensor frame for `realtime.lockstep_timeout_s`; SafeHold(sensor_stale).
    LockstepTimeout,
}

/// `controller_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct ControllerSummary {
    /// The mode it ran in.
    pub mode: Mode,
    /// The state at the end (before `Stopped`).
    pub state: StateName,
    /// The last SafeHold reason (`none` if it never entered SafeHold).
    pub fault: FaultCode,
    /// The axis that caused it (0-based), or `null` when the whole rig did (stale input,
    /// overruns, an operator stop) or there was none.
    pub fault_axis: Option<u32>,
    /// Axes in the loop (`run.axes`).
    pub axes: usize,
    /// Event counters.
    pub counters: LoopCounters,
    /// State-machine counters.
    pub supervisor: SupervisorCounters,
    /// The first state changes, with the cycle and sample they happened at.
    pub transitions: Vec<Transition>,
    /// Wake-up lateness: actual wake − the instant slept to, deadline − `prewarm_us` (timer),
    /// or wake − sample time (triggered) \[ns\].
    pub wake_lateness: Percentiles,
    /// Compute time: frame taken → command sent \[ns\].
    pub compute: Percentiles,
    /// The part of it spent validating and stepping the pipelines (before the send) \[ns\].
    pub pipeline_step: Percentiles,
    /// The whole cycle's work: frame taken → command sent, telemetry published and the next
    /// command's sample loaned \[ns\].
    pub cycle_busy: Percentiles,
    /// Sample age: command sent − sample timestamp \[ns\].
    pub sample_age: Percentiles,
    /// Triggered mode: how the frames were seen (spin, already there, event), the sleep
    /// before each spin and the spins ([`crate::rt::wake`]); `null` in the other modes.
    pub triggered_wake: Option<WakeReport>,
    /// Refused frames per class (`counters.rejected_frames` is their total).
    pub rejections: RejectionCounts,
    /// Whether the input validation tripped (that many refusals in a row) at the end.
    pub input_tripped: bool,
    /// Command frames published: one per frame taken, one per announced state change, and
    /// the final `Stopped` (command `seq` counts them, +1 each).
    pub commands_sent: u64,
    /// Of those, not finite or outside the axis's `u_abs_max_v` (must be 0).
    pub commands_out_of_limits: u64,
    /// Status frames published.
    pub status_sent: u64,
    /// Operator requests acted on (`request_counts.acted`).
    pub requests: u64,
    /// Operator requests: acted on, ignored as repeats, dropped for another layout version,
    /// unknown.
    pub request_counts: RequestCounts,
    /// Telemetry frames published.
    pub telemetry_sent: u64,
    /// Cycles given injected extra compute time.
    pub injected_overruns: u64,
    /// iceoryx2 samples loaned (each allocates once in 0.10).
    pub loans: u64,
    /// Trace rows that did not fit the pre-sized buffer.
    pub trace_dropped: u64,
    /// The journal and the recorder, as the controller saw them.
    pub recording: RecordingSummary,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
    /// Why the loop ended.
    pub ended: RunEnd,
}

/// `controller_summary.json`'s `recording`: the journal the controller published and what it
/// knew of the recorder.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct RecordingSummary {
    /// Journal frames published (one per loop step that gave the core anything).
    pub journal_sent: u64,
    /// The recorder's state at the end (`none`: no recorder acknowledged).
    pub recorder: &'static str,
    /// Journal frames the recording may lack (published while the recorder's queue was full
    /// or it was lost).
    pub journal_dropped: u64,
    /// The recorder's own count of missing journal frames, as last acknowledged.
    pub recorder_gaps: u64,
    /// Lockstep waits for the recorder that ran out (`record.wait_s`).
    pub waits_given_up: u64,
    /// Lockstep: time spent waiting for the recorder \[ns\].
    pub waited_ns: u64,
}

/// Column names of `controller_trace.csv` (axis 0; one row per command published for a
/// frame). `state` is the [`ControllerState`] wire value, `fault` the [`FaultCode`]; outside
/// `Running` only `seq`, `u_v`, `state` and `fault` are meaningful (the rest are NaN).
pub const CONTROLLER_COLS: [&str; 13] = [
    "seq",
    "ref_y_m",
    "y_hat_m",
    "u_v",
    "s_m_s2",
    "q_m_s3",
    "phi_m_s2",
    "d_hat_m_s3",
    "d_f_m_s3",
    "x3_hat_m_s2",
    "bias_filtered_v",
    "state",
    "fault",
];

/// The controller's iceoryx2 node and ports (`!Send`: they stay on the thread that made them).
pub struct Ports {
    /// The node (kept alive with its ports).
    pub node: iceoryx2::node::Node<iceoryx2::service::ipc::Service>,
    sensor:
        iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, SensorFrame, ()>,
    command:
        iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, CommandFrame, ()>,
    telemetry:
        iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, TelemetryFrame, ()>,
    status: iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, StatusFrame, ()>,
    control:
        iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, ControlFrame, ()>,
    listener: iceoryx2::port::listener::Listener<iceoryx2::service::ipc::Service>,
    journal:
        iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, JournalFrame, ()>,
    record_ack:
        iceoryx2::port::subscriber::Subscriber<iceoryx2::service::ipc::Service, RecorderAck, ()>,
}

impl ControllerSummary {
    /// The exit status `ehactl controller` ends with after writing this summary: 0, or
    /// [`EXIT_LOCKSTEP_TIMEOUT`].
    pub fn exit_code(&self) -> u8 {
        match self.ended {
            RunEnd::LockstepTimeout => EXIT_LOCKSTEP_TIMEOUT,
            _ => 0,
        }
    }
}

/// The counters after [`Controller::run_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunStats {
    /// Event counters.
    pub counters: LoopCounters,
    /// iceoryx2 samples loaned so far.
    pub loans: u64,
    /// Why this call returned.
    pub ended: RunEnd,
}

type CommandSample = Loaned<iceoryx2::service::ipc::Service, CommandFrame>;

/// The shell's own state across the cycles of one [`Controller::run_with`]: the clock, the
/// command sample loaned ahead of its send, and the lockstep idle bookkeeping.
struct Shell {
    ticker: Ticker,
    loaned: Option<CommandSample>,
    idle_since_ns: u64,
    pacer: Pacer,
}

/// The loop: the shell around a [`ControllerCore`].
pub struct Controller {
    core: ControllerCore,
    timing: LoopTiming,
    status_every_cycles: u64,
    rt_cfg: rt::RtConfig,
    injected: OverrunFaults,
    inst: LoopInstruments,
    rt_report: Option<RtReport>,
    ended: RunEnd,
    last_status_ns: u64,
    /// The state when [`Controller::finish`] was called (before `Stopped`).
    state_at_finish: Option<ControllerState>,
    /// Journal frames published.
    journal_sent: u64,
    /// Lockstep: time spent waiting for the recorder \[ns\].
    recording_waited_ns: u64,
    /// The parameter thread's handoff, if live parameters are served.
    params: Option<std::sync::Arc<params::ParamShared>>,
    /// Triggered mode: the wake-up (the learnt arrival phase, the bounded spin, the event).
    wake: Wake,
}

impl Controller {
    /// Build everything the loop needs from the closed-loop file (`mode` overrides its
    /// `[realtime] mode`); `trace_rows` sizes the trace buffer. Not real-time.
    pub fn new(
        cfg: &ClosedLoopConfig,
        base_dir: &Path,
        mode: Mode,
        trace_rows: usize,
    ) -> Result<Self, ControllerError> {
        let mut c = Self::with_settings(
            ControllerSettings::from_config(cfg, base_dir, mode)?,
            trace_rows,
        );
        c.with_wake(cfg.realtime.spin_settings());
        Ok(c)
    }

    /// Triggered mode: learn that a frame arrived as `s` says (`[realtime] spin_us`,
    /// `spin_lead_us`; [`SpinSettings::EVENT_ONLY`]: the event alone). Before the loop
    /// (allocates the wake-up's histograms).
    pub fn with_wake(&mut self, s: SpinSettings) {
        self.wake = Wake::new(s, self.timing.period_ns);
    }

    /// Build everything the loop needs from its settings. Not real-time.
    pub fn with_settings(s: ControllerSettings, trace_rows: usize) -> Self {
        let wake = Wake::new(
            crate::config::realtime::RealtimeConfig::default().spin_settings(),
            s.timing.period_ns,
        );
        Self {
            status_every_cycles: s.core.status_every_cycles,
            core: ControllerCore::new(s.core, trace_rows),
            timing: s.timing,
            rt_cfg: s.rt,
            injected: s.overruns,
            inst: LoopInstruments::new(),
            rt_report: None,
            ended: RunEnd::NotRun,
            last_status_ns: 0,
            state_at_finish: None,
            journal_sent: 0,
            recording_waited_ns: 0,
            params: None,
            wake,
        }
    }

    /// Serve live parameters through `shared` (the parameter thread's other end,
    /// [`params::spawn`]). Before the loop.
    pub fn with_params(&mut self, shared: std::sync::Arc<params::ParamShared>) {
        self.params = Some(shared);
    }

    /// Pin and prioritise the calling thread (`[realtime.controller]`); returns the warnings.
    /// System calls; before the loop.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, ControllerError> {
        let report = rt::setup_current_thread(&self.timing.mode.rt_config(&self.rt_cfg))?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// The state machine's state now (allocation-free).
    pub fn state(&self) -> ControllerState {
        self.core.state()
    }

    /// The core (read-only; e.g. for its trace after the run).
    pub fn core(&self) -> &ControllerCore {
        &self.core
    }

    /// The instruments (read-only).
    pub fn instruments(&self) -> &LoopInstruments {
        &self.inst
    }

    /// Create the node and the controller's ports (allocates; call it on the loop's thread).
    pub fn connect(ipc: &IpcConfig) -> Result<Ports, ControllerError> {
        let e = |e: &dyn std::fmt::Display| ControllerError::Ipc(e.to_string());
        let node = services::create_node(ipc, "controller").map_err(|x| e(&x))?;
        Ok(Ports {
            sensor: services::sensor_subscriber(&node, ipc).map_err(|x| e(&x))?,
            command: services::command_publisher(&node, ipc).map_err(|x| e(&x))?,
            telemetry: services::telemetry_publisher(&node, ipc).map_err(|x| e(&x))?,
            status: services::status_publisher(&node, ipc).map_err(|x| e(&x))?,
            control: services::control_subscriber(&node, ipc).map_err(|x| e(&x))?,
            listener: services::sensor_ready_listener(&node, ipc).map_err(|x| e(&x))?,
            journal: services::journal_publisher(&node, ipc).map_err(|x| e(&x))?,
            record_ack: services::record_ack_subscriber(&node, ipc).map_err(|x| e(&x))?,
            node,
        })
    }

    /// Run the loop until `stop`, the plant's end-of-run flag, `max_cycles` cycles or the
    /// lockstep timeout. Ports are created here, on the calling thread (they are `!Send`).
    pub fn run(
        &mut self,
        ipc: &IpcConfig,
        stop: &AtomicBool,
        max_cycles: u64,
    ) -> Result<ControllerSummary, ControllerError> {
        let ports = Self::connect(ipc)?;
        if let Some(p) = &self.params {
            p.set_ready();
        }
        let ran = self.run_with(&ports, stop, max_cycles);
        self.finish(&ports);
        ran.map(|_| self.summary())
    }

    /// Loan the next command's sample (one allocation in iceoryx2 0.10). Real-time path.
    #[inline]
    fn loan(&mut self, ports: &Ports) -> Result<CommandSample, ControllerError> {
        self.inst.loans += 1;
        services::loan(&ports.command, self.core.command()).map_err(ipc_err)
    }

    /// Send `frame` in the loaned sample if there is one (the publisher admits one loan),
    /// else in a fresh one. Real-time path.
    #[inline]
    fn send_command(
        ports: &Ports,
        inst: &mut LoopInstruments,
        loaned: &mut Option<CommandSample>,
        frame: &CommandFrame,
    ) -> Result<(), ControllerError> {
        match loaned.take() {
            Some(s) => services::send_loaned(s, frame),
            None => {
                inst.loans += 1;
                services::send_copy(&ports.command, frame)
            }
        }
        .map_err(ipc_err)?;
        inst.commands_sent += 1;
        Ok(())
    }

    /// Publish the pending announcement, if any, keeping a sample loaned if one was.
    /// Real-time path.
    #[inline]
    fn flush_announcement(
        &mut self,
        ports: &Ports,
        loaned: &mut Option<CommandSample>,
    ) -> Result<(), ControllerError> {
        if !self.core.announcement_pending() {
            return Ok(());
        }
        let had_loan = loaned.is_some();
        if let Some(frame) = self.core.announce(rt::now_ns()) {
            Self::send_command(ports, &mut self.inst, loaned, frame)?;
        }
        if had_loan {
            *loaned = Some(self.loan(ports)?);
        }
        Ok(())
    }

    /// Act on every operator request queued in the control service, and take a prepared
    /// parameter change if the parameter thread offers one. Real-time path.
    #[inline]
    fn poll_requests(&mut self, ports: &Ports) {
        let core = &mut self.core;
        let _ = services::receive_each(&ports.control, |r: &ControlFrame| {
            core.on_request(r);
        });
        if let Some(p) = &self.params {
            p.take(&mut self.core);
        }
    }

    /// The cycle is over: count it, and publish a status frame if one is due. Real-time path.
    #[inline]
    fn end_cycle(&mut self, ports: &Ports) {
        if let Some(p) = &self.params {
            p.after_cycle(&mut self.core);
        }
        if self.core.end_cycle() {
            self.publish_status(ports);
        }
    }

    /// The loop on ports from [`Controller::connect`]; call [`Controller::finish`] after the
    /// last call and [`Controller::summary`] for the figures. It may be called again to
    /// continue (e.g. after a warm-up). Returns the counters so far (allocation-free).
    ///
    /// The shell: wait (`wait`) → receive at the cycle boundary (`receive`) → the core answers
    /// the frame, the command is sent and the cycle recorded (`answer`), or a cycle without a
    /// frame (`idle`).
    pub fn run_with(
        &mut self,
        ports: &Ports,
        stop: &AtomicBool,
        max_cycles: u64,
    ) -> Result<RunStats, ControllerError> {
        let mut shell = self.start_loop(ports)?;
        let start_cycles = self.core.cycles();
        self.ended = RunEnd::MaxCycles;
        while self.core.cycles() - start_cycles < max_cycles {
            if stop.load(Ordering::Relaxed) {
                self.ended = RunEnd::Stopped;
                break;
            }
            let (wake_ns, deadline_ns) = self.wait(ports, &mut shell)?;
            let frame = self.receive(ports, &mut shell)?;
            let t_taken = rt::now_ns();
            let Some(f) = frame else {
                let end = self.idle(ports, &mut shell, t_taken)?;
                self.record(ports, &mut shell, wake_ns, false)?;
                if let Some(end) = end {
                    self.ended = end;
                    break;
                }
                continue;
            };
            self.answer(ports, &mut shell, &f, wake_ns, deadline_ns, t_taken)?;
            self.record(ports, &mut shell, wake_ns, false)?;
            if self.core.end_of_run() {
                self.ended = RunEnd::EndOfRun;
                break;
            }
        }
        Ok(RunStats {
            counters: self.core.loop_counters(&self.inst),
            loans: self.inst.loans,
            ended: self.ended,
        })
    }

    /// Before the first cycle of a [`Self::run_with`]: the clock, the Armed announcement and
    /// status (once), and the first command sample loaned. Not on the real-time path (it
    /// runs once; the loan allocates as every loan does).
    fn start_loop(&mut self, ports: &Ports) -> Result<Shell, ControllerError> {
        let ticker = Ticker::aligned(self.timing.period_ns, self.timing.phase_ns)
            .map_err(|x| ControllerError::Ipc(format!("clock: {x}")))?
            .with_overrun_policy(self.timing.overrun);
        let mut shell = Shell {
            ticker,
            loaned: None,
            idle_since_ns: rt::now_ns(),
            pacer: Pacer::lockstep(),
        };
        if self.core.state() == ControllerState::Starting {
            // Armed: say so once (safe command, no sample answered yet).
            self.core.connected();
        }
        self.flush_announcement(ports, &mut shell.loaned)?;
        if self.core.take_state_changed() {
            self.publish_status(ports);
        }
        let _ = services::update_connections(&ports.journal);
        let now = rt::now_ns();
        self.record(ports, &mut shell, now, false)?;
        shell.loaned = Some(self.loan(ports)?);
        Ok(shell)
    }

    /// Step 4, record: the step's journal frame, if the core was given anything (or `finished`,
    /// the last one). Lockstep first waits, at most `record.wait_s`, for a recorder that would
    /// otherwise lose a frame (there is no clock to miss); timer and triggered modes never
    /// wait. Real-time path (one loan per frame, as every send).
    #[inline]
    fn record(
        &mut self,
        ports: &Ports,
        shell: &mut Shell,
        wake_ns: u64,
        finished: bool,
    ) -> Result<(), ControllerError> {
        let now = rt::now_ns();
        self.poll_ack(ports, now);
        if !self.core.journal_pending(finished) {
            return Ok(());
        }
        let seq = self.core.next_journal_seq();
        if self.timing.mode == Mode::Lockstep && self.core.recorder().must_wait(seq) {
            let start = now;
            loop {
                if shell.pacer.due() {
                    shell.pacer.pause();
                }
                let t = rt::now_ns();
                self.poll_ack(ports, t);
                if !self.core.recorder().must_wait(seq) {
                    break;
                }
                if t.saturating_sub(start) > self.timing.record_wait_ns {
                    self.core.recorder_wait_given_up();
                    break;
                }
            }
            self.recording_waited_ns += rt::now_ns().saturating_sub(start);
        }
        if let Some(j) = self.core.take_journal(wake_ns, finished) {
            services::send_copy(&ports.journal, j).map_err(ipc_err)?;
            self.inst.loans += 1;
            self.journal_sent += 1;
        }
        self.core.journal_published(seq, rt::now_ns());
        Ok(())
    }

    /// Take the recorder's newest acknowledgement, if a new one came. Real-time path.
    #[inline]
    fn poll_ack(&mut self, ports: &Ports, now_ns: u64) {
        if let Ok(Some(a)) = services::receive_latest::<_, RecorderAck>(&ports.record_ack) {
            self.core.on_recorder_ack(&a, now_ns);
        }
    }

    /// Step 1, wait: for the clock (timer: one sleep to the pre-warm lead, pre-warm, loan, spin to
    /// the deadline), the sensor frame (triggered: one sleep to `spin_lead_us` before the learnt
    /// arrival, a look at the subscriber until it is there, at most `spin_us`, then the event
    /// for the rest of the period; [`crate::rt::wake`]), or nothing (lockstep polls).
    /// Returns the wake-up instant and, in timer mode, the deadline. Real-time path.
    #[inline]
    fn wait(
        &mut self,
        ports: &Ports,
        shell: &mut Shell,
    ) -> Result<(u64, Option<u64>), ControllerError> {
        let timing = self.timing;
        Ok(match timing.mode {
            Mode::Timer => {
                // One sleep per period, as cyclictest: wake `prewarm_us` early (that wake-up's
                // lateness is the figure), pre-warm, then spin the rest of the lead to the
                // deadline (bounded by the lead).
                let t = shell.ticker.wait_lead(timing.prewarm_ns);
                self.inst.record_wake(t.lateness_ns);
                self.inst.skipped_periods += t.skipped;
                if timing.prewarm_ns > 0 {
                    self.core.prewarm();
                    // Loan the command's sample now: the loan takes back the samples the I/O
                    // side has released since the last send, so the send does not.
                    if shell.loaned.is_none() {
                        shell.loaned = Some(self.loan(ports)?);
                    }
                    // And the publishers' view of their subscribers, which every send reads
                    // first (it also connects a late subscriber, as a send would).
                    let _ = services::update_connections(&ports.command);
                    let _ = services::update_connections(&ports.telemetry);
                }
                t.finish_lead(timing.prewarm_ns);
                (t.woke_ns, Some(t.deadline_ns))
            }
            Mode::Triggered => {
                // The notifications of the frames taken so far: a fallback wait must block
                // until the next one.
                let _ = services::drain_events(&ports.listener);
                let (sensor, listener) = (&ports.sensor, &ports.listener);
                let w = self.wake.wait(
                    || services::has_samples(sensor),
                    |timeout| {
                        let _ = services::wait_events(listener, timeout);
                    },
                );
                (w.at_ns, None)
            }
            Mode::Lockstep => (rt::now_ns(), None),
        })
    }

    /// Step 2, the cycle boundary: operator requests, a pending announcement (in lockstep only once
    /// the next frame is there, so it cannot overwrite an unread answer), and the newest
    /// sensor frame. Real-time path.
    #[inline]
    fn receive(
        &mut self,
        ports: &Ports,
        shell: &mut Shell,
    ) -> Result<Option<SensorFrame>, ControllerError> {
        Ok(if self.timing.mode == Mode::Lockstep {
            let frame = services::receive_latest(&ports.sensor).map_err(ipc_err)?;
            self.poll_requests(ports);
            if frame.is_some() {
                self.flush_announcement(ports, &mut shell.loaned)?;
            }
            frame
        } else {
            self.poll_requests(ports);
            self.flush_announcement(ports, &mut shell.loaned)?;
            services::receive_latest(&ports.sensor).map_err(ipc_err)?
        })
    }

    /// A cycle without a frame. Timer and triggered: a stale cycle for the state machine, and
    /// a change it brings (SafeHold on staleness, an automatic re-arm) announced at once with
    /// the safe command. Lockstep: status while idle, the input timeout, and a brief spin
    /// (it runs `SCHED_OTHER`). Returns how the run ends, if it does. Real-time path.
    #[inline]
    fn idle(
        &mut self,
        ports: &Ports,
        shell: &mut Shell,
        t_taken: u64,
    ) -> Result<Option<RunEnd>, ControllerError> {
        if self.timing.mode != Mode::Lockstep {
            if self.core.on_stale_cycle() {
                self.flush_announcement(ports, &mut shell.loaned)?;
            }
            self.end_cycle(ports);
            return Ok(None);
        }
        if self.core.take_state_changed() {
            // An operator request while idle: the status at once, the announcement with the
            // next frame.
            self.publish_status(ports);
        }
        if t_taken.saturating_sub(shell.idle_since_ns) > self.timing.lockstep_timeout_ns {
            self.core.on_input_timeout();
            self.flush_announcement(ports, &mut shell.loaned)?;
            self.publish_status(ports);
            return Ok(Some(RunEnd::LockstepTimeout));
        }
        let status_period_ns = self.timing.status_period_ns(self.status_every_cycles);
        if t_taken.saturating_sub(self.last_status_ns) >= status_period_ns {
            self.publish_status(ports);
        }
        // Lockstep runs SCHED_OTHER (see setup_rt): spin briefly, then let others run.
        if shell.pacer.due() {
            shell.pacer.pause();
        }
        Ok(None)
    }

    /// Step 3: the core answers frame `f` taken at `t_taken`; the command goes out in the sample
    /// loaned before the frame was taken, then telemetry, the next loan (outside the next
    /// cycle's compute time), the timings, deadline and overrun accounting, and the status if
    /// due. Real-time path.
    #[inline]
    fn answer(
        &mut self,
        ports: &Ports,
        shell: &mut Shell,
        f: &SensorFrame,
        wake_ns: u64,
        deadline_ns: Option<u64>,
        t_taken: u64,
    ) -> Result<(), ControllerError> {
        let timing = self.timing;
        let mode = timing.mode;
        if mode == Mode::Triggered {
            self.inst.wake.record(wake_ns as i64 - f.t_sample_ns as i64);
        }
        self.core.on_frame(f, t_taken);
        let extra_ns = self.injected.extra_ns(f.seq);
        if extra_ns > 0 {
            // Injected fault: the cycle takes longer (sleeping, never spinning under FIFO).
            self.inst.injected_overruns += 1;
            rt::sleep_until_ns(rt::now_ns() + extra_ns);
        }
        // One instant for the command and its telemetry frame.
        let t_command = rt::now_ns();
        let cmd = self.core.stamp_command(t_command);
        Self::send_command(ports, &mut self.inst, &mut shell.loaned, cmd)?;
        // Compute time ends when the command is out; the records and telemetry follow it.
        let t_sent = rt::now_ns();
        if let Some(tm) = self.core.fill_telemetry(wake_ns, t_command) {
            services::send_copy(&ports.telemetry, tm).map_err(ipc_err)?;
            self.inst.telemetry_sent += 1;
            self.inst.loans += 1;
        }
        // Loan the next command's sample outside the next cycle's compute time: in timer mode
        // at the pre-warm wake-up, otherwise now.
        if !(mode == Mode::Timer && timing.prewarm_ns > 0) {
            shell.loaned = Some(self.loan(ports)?);
        }
        self.inst
            .record_cycle(f.t_sample_ns, t_taken, t_command, t_sent, rt::now_ns());
        if t_sent > f.t_sample_ns + timing.budget_ns && mode != Mode::Lockstep {
            self.inst.deadline_misses += 1;
        }
        let overran = deadline_ns.is_some_and(|d| t_sent > d + timing.period_ns);
        if overran {
            self.inst.overruns += 1;
        }
        if mode != Mode::Lockstep {
            self.core.on_overrun(overran);
        }
        self.end_cycle(ports);
        shell.idle_since_ns = rt::now_ns();
        Ok(())
    }

    /// Publish the `Stopped` frame (the safe command, `sample_seq` = [`NO_SAMPLE`]) and a
    /// last status frame on the way out (after the loop; two loans).
    pub fn finish(&mut self, ports: &Ports) {
        self.state_at_finish.get_or_insert(self.core.state());
        // The last journal frame: nothing waits for the recorder any more (the run is over).
        let now = rt::now_ns();
        self.poll_ack(ports, now);
        let seq = self.core.next_journal_seq();
        if let Some(j) = self.core.take_journal(now, true)
            && services::send_copy(&ports.journal, j).is_ok()
        {
            self.journal_sent += 1;
        }
        self.inst.loans += 1;
        self.core.journal_published(seq, now);
        let frame = self.core.finish(rt::now_ns());
        debug_assert_eq!(frame.sample_seq, NO_SAMPLE);
        if services::send_copy(&ports.command, frame).is_ok() {
            self.inst.commands_sent += 1;
        }
        self.inst.loans += 1;
        self.publish_status(ports);
    }

    /// Fill and publish a status frame (one loan). Real-time path.
    fn publish_status(&mut self, ports: &Ports) {
        let now = rt::now_ns();
        self.last_status_ns = now;
        let s = self.core.fill_status(&self.inst, now);
        if services::send_copy(&ports.status, s).is_ok() {
            self.inst.status_sent += 1;
        }
        self.inst.loans += 1;
    }

    /// The summary so far (allocates; after the loop).
    pub fn summary(&self) -> ControllerSummary {
        let c = &self.core;
        let [wake, compute, step, busy, age]: [Percentiles; 5] = self.inst.percentiles();
        ControllerSummary {
            mode: self.timing.mode,
            state: self.state_at_finish.unwrap_or(c.state()).into(),
            fault: c.fault(),
            fault_axis: c.fault_axis(),
            axes: c.axes(),
            counters: c.loop_counters(&self.inst),
            supervisor: *c.supervisor_counters(),
            transitions: c.transitions().copied().collect(),
            wake_lateness: wake,
            compute,
            pipeline_step: step,
            cycle_busy: busy,
            sample_age: age,
            triggered_wake: (self.timing.mode == Mode::Triggered).then(|| self.wake.report()),
            rejections: *c.rejections(),
            input_tripped: c.input_tripped(),
            commands_sent: self.inst.commands_sent,
            commands_out_of_limits: c.commands_out_of_limits(),
            status_sent: self.inst.status_sent,
            requests: c.requests().acted,
            request_counts: *c.requests(),
            telemetry_sent: self.inst.telemetry_sent,
            injected_overruns: self.inst.injected_overruns,
            loans: self.inst.loans,
            trace_dropped: c.trace().dropped(),
            recording: RecordingSummary {
                journal_sent: self.journal_sent,
                recorder: c.recorder().state().name(),
                journal_dropped: c.recorder().dropped(),
                recorder_gaps: c.recorder().gaps(),
                waits_given_up: c.recorder().waits_given_up(),
                waited_ns: self.recording_waited_ns,
            },
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
            ended: self.ended,
        }
    }

    /// Write `controller_summary.json`, `controller_trace.csv`, the `.hgrm` files and the
    /// cyclictest-style wake-up histogram into `dir` (file I/O; after the loop).
    pub fn write_outputs(
        &self,
        summary: &ControllerSummary,
        dir: &Path,
    ) -> Result<(), ControllerError> {
        let w = |path: std::path::PathBuf| move |source| ControllerError::Write { path, source };
        std::fs::create_dir_all(dir).map_err(w(dir.to_path_buf()))?;
        let p = dir.join("controller_summary.json");
        crate::telemetry::write_json(&p, summary).map_err(w(p.clone()))?;
        let p = dir.join("controller_trace.csv");
        self.core.trace().write_csv(&p).map_err(w(p.clone()))?;
        for (name, h) in [
            ("wake_lateness", &self.inst.wake),
            ("compute", &self.inst.compute),
            ("sample_age", &self.inst.sample_age),
        ] {
            let p = dir.join(format!("{name}.hgrm"));
            let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
            h.write_hgrm(std::io::BufWriter::new(f))
                .map_err(w(p.clone()))?;
        }
        let p = dir.join("wake_lateness_histogram.txt");
        let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
        self.inst
            .wake
            .write_cyclictest_histogram(std::io::BufWriter::new(f), 20_000)
            .map_err(w(p.clone()))?;
        Ok(())
    }

    /// The wake-up lateness histogram (for the latency benchmark).
    pub fn wake_histogram(&self) -> &LatencyHistogram {
        &self.inst.wake
    }
}

/// An iceoryx2 error as a [`ControllerError`].
fn ipc_err(e: impl std::fmt::Display) -> ControllerError {
    ControllerError::Ipc(e.to_string())
}
