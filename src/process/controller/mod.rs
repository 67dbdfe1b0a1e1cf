//! `ehactl controller`: the real-time loop (issue 4 item 3; DESIGN §2, §6).
//!
//! Each cycle: drain the sensor service to its newest frame, validate it, step the pipeline of
//! every axis (the same [`AxisPipeline::step`] the offline simulation calls), publish the
//! command frame and the telemetry frame, and record the timings. The reference is evaluated
//! at the *sample's* time `seq·T_s`, never at the wall clock, so a lockstep run over iceoryx2
//! reproduces `ehactl sim closed-loop` bit for bit.
//!
//! Modes: `timer` (own absolute clock, wakes `phase_us` after each sample instant, takes the
//! newest frame), `triggered` (wakes on the plant's sensor event), `lockstep` (answers every
//! frame, no clock). The loop ends on SIGINT/SIGTERM (`stop`), on the plant's end-of-run
//! flag, or after `max_cycles`; it then publishes the safe command.
//!
//! Every frame taken is answered with a command frame carrying the state machine's state
//! ([`crate::safety::state`], DESIGN §4): in `Running` the pipelines' command (or, for a
//! refused frame, the previous command held — a refused frame never reaches the command);
//! in `Armed` and `SafeHold` the safe command with the fault code. The state machine trips on
//! stale input (`safety.stale_after_cycles` cycles without a new `seq`), on `trip_after`
//! refused frames in a row, on the per-axis limits, on an observer that refuses its sample,
//! on `overrun_trip_after` overruns in a row and on an operator stop; it leaves SafeHold on
//! `ehactl rearm` (the control service, read at the cycle boundary) or after
//! `auto_rearm_after_s`. A (re-)arm mid-run re-initialises the observers from the frame and
//! starts the reference at the measured position, blending into the programme over
//! `rearm_blend_s`. The state and counters go out on the status service every
//! `status_every_cycles` cycles and on every change.
//!
//! Everything that allocates is built in [`Controller::new`]; the loop itself allocates
//! nothing but iceoryx2 0.10's one small allocation per loaned sample (two per cycle), which
//! [`ControllerSummary::loans`] counts.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::realtime::Mode;
use crate::control::reference::{RefSample, Reference, ReferenceError};
use crate::control::smc::SmcParams;
use crate::faults::{FaultKind, OverrunFaults};
use crate::ipc::services::{self, IpcConfig};
use crate::metrics::latency::{LatencyHistogram, LoopCounters, Percentiles};
use crate::model::eha::Measurement;
use crate::observer::ObserverParams;
use crate::pipeline::{AxisPipeline, MappingParams};
use crate::rt::{self, RtReport, Ticker};
use crate::safety::state::{StateName, SupervisorCounters, Transition};
use crate::safety::{Action, AxisLimits, RejectionCounts, Supervisor, SupervisorConfig, Validator};
use crate::telemetry::records::Recorder;
use crate::wire::{
    CommandFrame, ControlFrame, ControlRequest, ControllerState, FaultCode, LAYOUT_VERSION,
    MAX_AXES, NO_SAMPLE, STATUS_END_OF_RUN, SensorAxis, SensorFrame, StatusFrame, TelemetryFrame,
};

/// Why the controller could not run.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The P1 rig (with an observer) is the only plant the loop drives.
    #[error("the controller needs the P1 rig with an [observer] section")]
    NoObserver,
    /// The reference could not be built.
    #[error("reference: {0}")]
    Reference(#[from] ReferenceError),
    /// A fault needs the wall clock, which lockstep does not have.
    #[error("fault `{0:?}` needs timer or triggered mode (lockstep has no clock)")]
    FaultNeedsClock(FaultKind),
    /// iceoryx2 could not be set up or failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Real-time setup failed in strict mode.
    #[error(transparent)]
    Rt(#[from] rt::RtError),
    /// Lockstep: no frame arrived in time.
    #[error("lockstep: no sensor frame within {0} s (is the plant running with the same prefix?)")]
    NoFrame(f64),
    /// Writing the outputs failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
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
    /// Event counters.
    pub counters: LoopCounters,
    /// State-machine counters.
    pub supervisor: SupervisorCounters,
    /// The first state changes, with the cycle and sample they happened at.
    pub transitions: Vec<Transition>,
    /// Wake-up lateness: actual wake − the instant slept to, deadline − `prewarm_us` (timer),
    /// or wake − sample time (triggered) [ns].
    pub wake_lateness: Percentiles,
    /// Compute time: frame taken → command sent [ns].
    pub compute: Percentiles,
    /// The part of it spent validating and stepping the pipelines (before the send) [ns].
    pub pipeline_step: Percentiles,
    /// The whole cycle's work: frame taken → command sent, telemetry published and the next
    /// command's sample loaned [ns].
    pub cycle_busy: Percentiles,
    /// Sample age: command sent − sample timestamp [ns].
    pub sample_age: Percentiles,
    /// Refused frames per class (`counters.rejected_frames` is their total).
    pub rejections: RejectionCounts,
    /// Whether the input validation tripped (that many refusals in a row) at the end.
    pub input_tripped: bool,
    /// Commands published (one per frame taken, plus the first and the last).
    pub commands_sent: u64,
    /// Of those, not finite or outside the axis's `u_abs_max_v` (must be 0).
    pub commands_out_of_limits: u64,
    /// Status frames published.
    pub status_sent: u64,
    /// Operator requests acted on.
    pub requests: u64,
    /// Cycles given injected extra compute time.
    pub injected_overruns: u64,
    /// iceoryx2 samples loaned (each allocates once in 0.10).
    pub loans: u64,
    /// Trace rows that did not fit the pre-sized buffer.
    pub trace_dropped: u64,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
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

/// Where the reference's clock starts.
#[derive(Clone, Copy, Debug, PartialEq)]
enum RefOrigin {
    /// The first start at sample 0: the reference at `seq·T_s`, as `sim closed-loop` runs it.
    Absolute,
    /// A (re-)arm at sample `seq0`: the reference from its own start, offset per axis to the
    /// measured position and blended into the programme.
    Rearmed {
        seq0: u64,
        offset_m: [f64; MAX_AXES],
    },
}

/// The loop's state, built before it runs.
pub struct Controller {
    mode: Mode,
    dt: f64,
    budget_ns: u64,
    phase_ns: u64,
    prewarm_ns: u64,
    timeout_ns: u64,
    overrun: rt::OverrunPolicy,
    rt_cfg: rt::RtConfig,
    observer: ObserverParams,
    smc: SmcParams,
    mapping: MappingParams,
    reference: Reference,
    origin: RefOrigin,
    blend_s: f64,
    pipes: [Option<AxisPipeline>; MAX_AXES],
    u_applied: [f64; MAX_AXES],
    validator: Validator,
    supervisor: Supervisor,
    limits: [AxisLimits; MAX_AXES],
    status_every: u64,
    injected: OverrunFaults,
    injected_cycles: u64,
    last_request: Option<u64>,
    requests: u64,
    last_frame: Option<SensorFrame>,
    cycles: u64,
    wake: LatencyHistogram,
    compute: LatencyHistogram,
    step_time: LatencyHistogram,
    busy: LatencyHistogram,
    /// This cycle's reference per axis, kept from the step until the command is out and it
    /// goes into telemetry and the trace with the pipeline's outputs.
    refs: [RefSample; MAX_AXES],
    age: LatencyHistogram,
    compute_max_ns: u64,
    wake_max_ns: u64,
    counters: LoopCounters,
    trace: Recorder<13>,
    loans: u64,
    commands_sent: u64,
    commands_bad: u64,
    status_sent: u64,
    rt_report: Option<RtReport>,
    telemetry: TelemetryFrame,
    command: CommandFrame,
    status: StatusFrame,
}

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
}

/// The measurement of one axis of a sensor frame.
#[inline]
fn measurement(a: &SensorAxis) -> Measurement {
    Measurement {
        y_m: a.y_m,
        p_l_pa: a.p_l_pa,
        v_e_v: a.v_e_v,
    }
}

/// The counters after [`Controller::run_with`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunStats {
    /// Event counters.
    pub counters: LoopCounters,
    /// iceoryx2 samples loaned so far.
    pub loans: u64,
}

/// What one cycle did with its frame.
struct Cycle {
    /// The plant flagged the frame as its last.
    end_of_run: bool,
    /// The pipelines ran (the command is theirs).
    stepped: bool,
    /// Axes in the command.
    n: usize,
    /// The state the command was sent in.
    state: ControllerState,
}

impl Controller {
    /// Build everything the loop needs; `trace_rows` sizes the trace buffer.
    pub fn new(
        cfg: &ClosedLoopConfig,
        base_dir: &Path,
        mode: Mode,
        trace_rows: usize,
    ) -> Result<Self, ControllerError> {
        let observer = cfg.observer_params().ok_or(ControllerError::NoObserver)?;
        if mode == Mode::Lockstep
            && let Some(f) = cfg.faults.iter().find(|f| f.kind == FaultKind::Overrun)
        {
            return Err(ControllerError::FaultNeedsClock(f.kind));
        }
        let rc = &cfg.realtime;
        let sc = &cfg.safety;
        let dt = cfg.run.sample_period_s;
        Ok(Self {
            mode,
            dt,
            budget_ns: (rc.deadline_budget_us * 1e3) as u64,
            phase_ns: (rc.phase_us * 1e3) as u64,
            prewarm_ns: (rc.prewarm_us * 1e3) as u64,
            timeout_ns: (rc.lockstep_timeout_s * 1e9) as u64,
            overrun: rc.overrun,
            rt_cfg: rc.controller.clone(),
            observer,
            smc: cfg.controller,
            mapping: cfg.mapping,
            reference: cfg.reference.build(base_dir)?,
            origin: RefOrigin::Absolute,
            blend_s: sc.rearm_blend_s,
            pipes: [None; MAX_AXES],
            u_applied: [0.0; MAX_AXES],
            validator: Validator::new(cfg.safety),
            supervisor: Supervisor::new(SupervisorConfig {
                stale_after_cycles: sc.stale_after_cycles,
                overrun_trip_after: sc.overrun_trip_after,
                auto_rearm_after_cycles: (sc.auto_rearm_after_s / dt).round() as u64,
            }),
            limits: sc.limits,
            status_every: u64::from(sc.status_every_cycles.max(1)),
            injected: OverrunFaults::new(&cfg.faults, dt),
            injected_cycles: 0,
            last_request: None,
            requests: 0,
            last_frame: None,
            cycles: 0,
            wake: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            step_time: LatencyHistogram::new(),
            busy: LatencyHistogram::new(),
            refs: [RefSample::default(); MAX_AXES],
            age: LatencyHistogram::new(),
            compute_max_ns: 0,
            wake_max_ns: 0,
            counters: LoopCounters::default(),
            trace: Recorder::new(CONTROLLER_COLS, trace_rows),
            loans: 0,
            commands_sent: 0,
            commands_bad: 0,
            status_sent: 0,
            rt_report: None,
            telemetry: TelemetryFrame::zeroed(),
            command: CommandFrame::zeroed(),
            status: StatusFrame::zeroed(),
        })
    }

    /// Pin and prioritise the calling thread (`[realtime.controller]`); returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, ControllerError> {
        let report = rt::setup_current_thread(&self.mode.rt_config(&self.rt_cfg))?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// The state machine's state now.
    pub fn state(&self) -> ControllerState {
        self.supervisor.state()
    }

    /// The reference of axis `axis` for sample `seq`.
    #[inline]
    fn reference_at(&self, seq: u64, axis: usize) -> RefSample {
        match self.origin {
            RefOrigin::Absolute => self.reference.at(seq as f64 * self.dt),
            RefOrigin::Rearmed { seq0, offset_m } => {
                let t = seq.saturating_sub(seq0) as f64 * self.dt;
                self.reference
                    .at(t)
                    .with_fading_offset(offset_m[axis], t, self.blend_s)
            }
        }
    }

    /// (Re-)initialise every axis on frame `f` and start the reference: at `seq·T_s` for the
    /// first start at sample 0 (so a lockstep run reproduces `sim closed-loop`), otherwise
    /// from its own start at the measured position.
    fn start(&mut self, f: &SensorFrame, first: bool) {
        let n = f.axis_count as usize;
        let mut offset_m = [0.0; MAX_AXES];
        let r0 = self.reference.at(0.0).y_m;
        for (i, a) in f.axes[..n].iter().enumerate() {
            let z = measurement(a);
            self.pipes[i] = Some(AxisPipeline::new(self.observer, self.smc, self.mapping, &z));
            offset_m[i] = a.y_m - r0;
            if !first {
                // What the I/O side applied while the loop was not Running.
                self.u_applied[i] = self.smc.safe_command_v;
            }
        }
        self.origin = if first && f.seq == 0 {
            RefOrigin::Absolute
        } else {
            RefOrigin::Rearmed {
                seq0: f.seq,
                offset_m,
            }
        };
    }

    /// Step every axis on the valid frame `f`; returns the fault found, if any (the command
    /// frame then still holds the pipelines' values, which the caller overwrites).
    #[inline]
    fn step_axes(&mut self, f: &SensorFrame) -> Option<FaultCode> {
        let n = f.axis_count as usize;
        for (a, limits) in f.axes[..n].iter().zip(&self.limits) {
            if let Some(fault) = limits.check_measurement(&measurement(a)) {
                return Some(fault);
            }
        }
        for i in 0..n {
            let a = &f.axes[i];
            let z = measurement(a);
            let r = self.reference_at(f.seq, i);
            let (observer, smc, mapping) = (self.observer, self.smc, self.mapping);
            let pipe =
                self.pipes[i].get_or_insert_with(|| AxisPipeline::new(observer, smc, mapping, &z));
            let tel = pipe.step(&z, &r, self.u_applied[i]);
            if tel.rejected.is_some() {
                return Some(FaultCode::ObserverDiverged);
            }
            let c = tel.control;
            if let Some(fault) = self.limits[i].check_command(c.u_v) {
                return Some(fault);
            }
            self.u_applied[i] = c.u_v;
            self.command.axes[i].u_v = c.u_v;
            // Telemetry and the trace are filled after the command is out (`record`).
            self.refs[i] = r;
        }
        None
    }

    /// One cycle on the newest frame `f`: validate, let the state machine decide, step or
    /// hold, and fill the command frame; [`Controller::record`] does the rest once the command
    /// is out. A refused frame
    /// (crate::safety::validate) never reaches the pipelines or the command.
    #[inline]
    fn cycle(&mut self, f: &SensorFrame) -> Cycle {
        let cyc = self.counters.cycles;
        let valid = self.validator.check(f).is_ok();
        self.counters.rejected_frames = self.validator.counts().total();
        self.counters.lost_frames = self.validator.lost();
        let n = if valid {
            f.axis_count as usize
        } else {
            (self.command.axis_count as usize).clamp(1, MAX_AXES)
        };
        let mut stepped = false;
        if !valid {
            self.supervisor
                .on_rejected(f.seq, self.validator.tripped(), cyc);
            self.after_rearm();
            // Running: the previous command is held (already in `self.command`).
        } else {
            self.last_frame = Some(*f);
            let run = match self.supervisor.on_valid_frame(f.seq, cyc) {
                Action::Hold => false,
                Action::Start { first } => {
                    self.after_rearm();
                    self.start(f, first);
                    true
                }
                Action::Run => true,
            };
            if run {
                match self.step_axes(f) {
                    None => stepped = true,
                    Some(fault) => self.supervisor.trip(fault, cyc),
                }
            }
        }
        let state = self.supervisor.state();
        if state != ControllerState::Running {
            let safe = self.smc.safe_command_v;
            for a in self.command.axes[..n].iter_mut() {
                a.u_v = safe;
            }
            for u in self.u_applied[..n].iter_mut() {
                *u = safe;
            }
        }
        let cmd = &mut self.command;
        cmd.layout_version = LAYOUT_VERSION;
        cmd.axis_count = n as u32;
        cmd.seq = self.cycles;
        cmd.sample_seq = f.seq;
        cmd.t_sample_ns = f.t_sample_ns;
        cmd.controller_state = state as u32;
        cmd.fault_code = if state == ControllerState::Running {
            0
        } else {
            self.supervisor.fault() as u32
        };
        self.cycles += 1;
        let end = valid
            && f.axes[..f.axis_count as usize]
                .iter()
                .any(|a| a.status & STATUS_END_OF_RUN != 0);
        Cycle {
            end_of_run: end,
            stepped,
            n,
            state,
        }
    }

    /// After the command is out: count an out-of-limit command, and fill the telemetry frame
    /// and the trace from what the cycle computed (`c`, the pipelines, `self.refs`).
    #[inline]
    fn record(&mut self, f: &SensorFrame, c: &Cycle, t_taken: u64) {
        let n = c.n;
        for (i, a) in self.command.axes[..n].iter().enumerate() {
            if self.limits[i].check_command(a.u_v).is_some() {
                self.commands_bad += 1;
            }
        }
        let tm = &mut self.telemetry;
        tm.layout_version = LAYOUT_VERSION;
        tm.axis_count = n as u32;
        tm.seq = self.command.seq;
        tm.sample_seq = f.seq;
        tm.t_sample_ns = f.t_sample_ns;
        tm.t_taken_ns = t_taken;
        if !c.stepped {
            let nan = f64::NAN;
            self.trace.push([
                f.seq as f64,
                nan,
                nan,
                self.command.axes[0].u_v,
                nan,
                nan,
                nan,
                nan,
                nan,
                nan,
                nan,
                c.state as u32 as f64,
                self.supervisor.fault() as u32 as f64,
            ]);
            return;
        }
        for i in 0..n {
            let Some(pipe) = self.pipes[i].as_ref() else {
                continue;
            };
            let (r, tel) = (self.refs[i], pipe.telemetry());
            let c = tel.control;
            let o = &tel.observer;
            let t = &mut self.telemetry.axes[i];
            t.ref_y_m = r.y_m;
            t.ref_y_dot_m_s = r.y_dot_m_s;
            t.y_hat_m = o.x_hat[0];
            t.y_dot_hat_m_s = o.x_hat[1];
            t.p_l_hat_pa = o.x_hat[2];
            t.v_e_hat_v = o.x_hat[3];
            t.v_e_dot_hat_v_s = o.x_hat[4];
            t.x3_hat_m_s2 = tel.x[2];
            t.phi2_hat_m_s2 = o.phi_hat[1];
            t.phi3_hat_pa_s = o.phi_hat[2];
            t.phi5_hat_v_s2 = o.phi_hat[4];
            [t.m_y, t.m_p_l, t.m_v_e] = o.gains;
            t.s_m_s2 = c.s;
            t.q_m_s3 = c.q;
            t.phi_bl_m_s2 = c.phi;
            t.d_hat_m_s3 = c.d_hat;
            t.d_f_m_s3 = c.d_f;
            t.bias_filtered_v = tel.spool_bias_filtered_v;
            t.u_v = c.u_v;
            if i == 0 {
                self.trace.push([
                    f.seq as f64,
                    r.y_m,
                    tel.x[0],
                    c.u_v,
                    c.s,
                    c.q,
                    c.phi,
                    c.d_hat,
                    c.d_f,
                    tel.x[2],
                    tel.spool_bias_filtered_v,
                    ControllerState::Running as u32 as f64,
                    0.0,
                ]);
            }
        }
    }
    /// Run the loop until `stop`, the plant's end-of-run flag, or `max_cycles` cycles. Ports
    /// are created here, on the calling thread (they are `!Send`).
    pub fn run(
        &mut self,
        ipc: &IpcConfig,
        stop: &AtomicBool,
        max_cycles: u64,
    ) -> Result<ControllerSummary, ControllerError> {
        let ports = Self::connect(ipc)?;
        let ran = self.run_with(&ports, stop, max_cycles);
        self.finish(&ports);
        ran.map(|_| self.summary())
    }

    /// Publish the safe command (state `Stopped`) and a last status frame on the way out.
    pub fn finish(&mut self, ports: &Ports) {
        let safe = self.smc.safe_command_v;
        for a in self.command.axes.iter_mut() {
            a.u_v = safe;
        }
        self.supervisor.stop(self.counters.cycles);
        self.command.controller_state = ControllerState::Stopped as u32;
        self.command.sample_seq = NO_SAMPLE;
        self.command.t_command_ns = rt::now_ns();
        let _ = services::send_copy(&ports.command, &self.command);
        self.commands_sent += 1;
        self.loans += 1;
        self.publish_status(ports);
    }

    /// Fill and publish a status frame (one loan).
    fn publish_status(&mut self, ports: &Ports) {
        let s = &mut self.status;
        let c = &self.counters;
        let sc = self.supervisor.counters();
        s.layout_version = LAYOUT_VERSION;
        s.state = self.supervisor.state() as u32;
        s.fault_code = self.supervisor.fault() as u32;
        s.axis_count = self.command.axis_count;
        s.seq = self.status_sent;
        s.t_status_ns = rt::now_ns();
        s.last_sample_seq = self.last_frame.map_or(0, |f| f.seq);
        s.cycles = c.cycles;
        s.stale_cycles = c.stale_cycles;
        s.rejected_frames = c.rejected_frames;
        s.lost_frames = c.lost_frames;
        s.overruns = c.overruns;
        s.skipped_periods = c.skipped_periods;
        s.deadline_misses = c.deadline_misses;
        s.state_changes = sc.state_changes;
        s.safe_holds = sc.safe_holds;
        s.rearms = sc.rearms;
        s.compute_max_ns = self.compute_max_ns;
        s.wake_late_max_ns = self.wake_max_ns;
        s.rejections = self.validator.counts().as_array();
        if services::send_copy(&ports.status, &self.status).is_ok() {
            self.status_sent += 1;
        }
        self.loans += 1;
    }

    /// Act on the operator's requests waiting in the control service (the cycle boundary).
    fn poll_requests(&mut self, ports: &Ports) {
        let mut latest = None;
        let _ = services::receive_each(&ports.control, |r: &ControlFrame| {
            if r.layout_version == LAYOUT_VERSION {
                latest = Some(*r);
            }
        });
        let Some(r) = latest else { return };
        if self.last_request == Some(r.request_id) {
            return;
        }
        self.last_request = Some(r.request_id);
        self.requests += 1;
        let cyc = self.counters.cycles;
        match ControlRequest::from_u32(r.request) {
            Some(ControlRequest::Rearm) => {
                self.supervisor.request_rearm(cyc);
            }
            Some(ControlRequest::Stop) => self.supervisor.request_stop(cyc),
            None => {}
        }
        self.after_rearm();
    }

    /// After a re-arm (operator or automatic): a restarted plant counts from 0 again, so the
    /// validator forgets the old sequence.
    #[inline]
    fn after_rearm(&mut self) {
        if self.supervisor.take_rearmed() {
            self.validator.reset_sequence();
        }
    }

    /// Run axis 0's pipeline once on a copy of its state with the last frame and the next
    /// reference, and throw the result away: the cycle that follows finds code and data in
    /// cache (timer mode wakes `prewarm_us` early for this). Changes no state.
    fn prewarm(&self) {
        if let (Some(pipe), Some(f)) = (self.pipes[0], self.last_frame) {
            let mut copy = pipe;
            let a = &f.axes[0];
            let z = measurement(a);
            let r = self.reference_at(f.seq + 1, 0);
            std::hint::black_box(copy.step(&z, &r, self.u_applied[0]).control.u_v);
            std::hint::black_box((&self.command, &self.telemetry));
        }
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
            node,
        })
    }

    /// The loop on ports from [`Controller::connect`]; call [`Controller::finish`] after the
    /// last call and [`Controller::summary`] for the figures. It may be called again to
    /// continue (e.g. after a warm-up). Returns the counters so far (allocation-free).
    pub fn run_with(
        &mut self,
        ports: &Ports,
        stop: &AtomicBool,
        max_cycles: u64,
    ) -> Result<RunStats, ControllerError> {
        let e = |e: &dyn std::fmt::Display| ControllerError::Ipc(e.to_string());
        let period_ns = (self.dt * 1e9).round() as u64;
        let mut ticker = Ticker::aligned(period_ns, self.phase_ns)
            .map_err(|x| ControllerError::Ipc(format!("clock: {x}")))?
            .with_overrun_policy(self.overrun);
        let mut idle_since = rt::now_ns();
        let mut idle_spins = 0u32;
        if self.supervisor.state() == ControllerState::Starting {
            // Armed: say so once (safe command, no sample answered yet).
            self.supervisor.connected(self.counters.cycles);
            self.announce(ports).map_err(|x| e(&x))?;
        }
        let mut loaned = Some(services::loan(&ports.command, &self.command).map_err(|x| e(&x))?);
        self.loans += 1;
        let start_cycles = self.counters.cycles;
        while !stop.load(Ordering::Relaxed) && self.counters.cycles - start_cycles < max_cycles {
            // 1. Wait: for the clock, the event, or (lockstep) the next frame.
            let (wake_ns, deadline_ns) = match self.mode {
                Mode::Timer => {
                    // One sleep per period, as cyclictest: wake `prewarm_us` early (that
                    // wake-up's lateness is the figure), pre-warm, then spin the rest of the
                    // lead to the deadline (bounded by the lead).
                    let t = ticker.wait_lead(self.prewarm_ns);
                    self.wake.record(t.lateness_ns);
                    self.wake_max_ns = self.wake_max_ns.max(t.lateness_ns.max(0) as u64);
                    self.counters.skipped_periods += t.skipped;
                    if self.prewarm_ns > 0 {
                        self.prewarm();
                        // Loan the command's sample now: the loan takes back the samples the
                        // I/O side has released since the last send, so the send does not.
                        if loaned.is_none() {
                            loaned = Some(
                                services::loan(&ports.command, &self.command).map_err(|x| e(&x))?,
                            );
                            self.loans += 1;
                        }
                        // And the publishers' view of their subscribers, which every send
                        // reads first (it also connects a late subscriber, as a send would).
                        let _ = services::update_connections(&ports.command);
                        let _ = services::update_connections(&ports.telemetry);
                    }
                    t.finish_lead(self.prewarm_ns);
                    (t.woke_ns, Some(t.deadline_ns))
                }
                Mode::Triggered => {
                    let _ =
                        services::wait_events(&ports.listener, std::time::Duration::from_millis(1));
                    (rt::now_ns(), None)
                }
                Mode::Lockstep => (rt::now_ns(), None),
            };
            // 2. The cycle boundary: operator requests.
            self.poll_requests(ports);
            // 3. Drain to the newest frame.
            let frame = services::receive_latest(&ports.sensor).map_err(|x| e(&x))?;
            let t_taken = rt::now_ns();
            let Some(f) = frame else {
                if self.mode != Mode::Lockstep {
                    self.counters.stale_cycles += 1;
                    let before = self.supervisor.state();
                    self.supervisor.on_stale_cycle(self.counters.cycles);
                    self.after_rearm();
                    if self.supervisor.state() != before {
                        // A change without a frame (SafeHold on staleness, an automatic
                        // re-arm): the I/O side hears it at once, with the safe command. The
                        // publisher admits one loan: give the pre-loaned sample back first.
                        drop(loaned.take());
                        self.announce(ports).map_err(|x| e(&x))?;
                        loaned =
                            Some(services::loan(&ports.command, &self.command).map_err(|x| e(&x))?);
                        self.loans += 1;
                    }
                    self.counters.cycles += 1;
                    self.after_cycle(ports);
                } else if t_taken - idle_since > self.timeout_ns {
                    return Err(ControllerError::NoFrame(self.timeout_ns as f64 * 1e-9));
                } else {
                    // Lockstep runs SCHED_OTHER (see setup_rt): spin briefly, then let others run.
                    idle_spins += 1;
                    if idle_spins.is_multiple_of(512) {
                        std::thread::yield_now();
                    } else {
                        std::hint::spin_loop();
                    }
                }
                continue;
            };
            if self.mode == Mode::Triggered {
                self.wake.record(wake_ns as i64 - f.t_sample_ns as i64);
            }
            let outcome = self.cycle(&f);
            let extra_ns = self.injected.extra_ns(f.seq);
            if extra_ns > 0 {
                // Injected fault: the cycle takes longer (sleeping, never spinning under FIFO).
                self.injected_cycles += 1;
                rt::sleep_until_ns(rt::now_ns() + extra_ns);
            }
            let t_stepped = rt::now_ns();
            self.command.t_command_ns = rt::now_ns();
            // The command goes out in the sample loaned before the frame was taken.
            let sample = match loaned.take() {
                Some(s) => s,
                None => services::loan(&ports.command, &self.command).map_err(|x| e(&x))?,
            };
            services::send_loaned(sample, &self.command).map_err(|x| e(&x))?;
            self.commands_sent += 1;
            // Compute time ends when the command is out; the records and telemetry follow it.
            let t_sent = rt::now_ns();
            self.record(&f, &outcome, t_taken);
            if outcome.stepped {
                self.telemetry.t_wake_ns = wake_ns;
                self.telemetry.t_command_ns = t_sent;
                services::send_copy(&ports.telemetry, &self.telemetry).map_err(|x| e(&x))?;
                self.loans += 1;
            }
            // Loan the next command's sample outside the next cycle's compute time: in timer
            // mode at the pre-warm wake-up, otherwise now.
            if !(self.mode == Mode::Timer && self.prewarm_ns > 0) {
                loaned = Some(services::loan(&ports.command, &self.command).map_err(|x| e(&x))?);
                self.loans += 1;
            }
            let compute_ns = t_sent.saturating_sub(t_taken);
            self.compute.record(compute_ns as i64);
            self.compute_max_ns = self.compute_max_ns.max(compute_ns);
            self.status.compute_last_ns = compute_ns;
            self.step_time.record(t_stepped as i64 - t_taken as i64);
            self.busy.record(rt::now_ns() as i64 - t_taken as i64);
            self.age.record(t_sent as i64 - f.t_sample_ns as i64);
            if t_sent > f.t_sample_ns + self.budget_ns && self.mode != Mode::Lockstep {
                self.counters.deadline_misses += 1;
            }
            let overran = deadline_ns.is_some_and(|d| t_sent > d + period_ns);
            if overran {
                self.counters.overruns += 1;
            }
            if self.mode != Mode::Lockstep {
                self.supervisor.on_overrun(overran, self.counters.cycles);
            }
            self.counters.cycles += 1;
            self.after_cycle(ports);
            idle_since = rt::now_ns();
            if outcome.end_of_run {
                break;
            }
        }
        Ok(RunStats {
            counters: self.counters,
            loans: self.loans,
        })
    }

    /// Publish a command frame that answers no sample: the safe command (outside Running)
    /// with the state and fault code, on a state change that no frame brought.
    fn announce(&mut self, ports: &Ports) -> Result<(), services::SendError> {
        let state = self.supervisor.state();
        if state != ControllerState::Running {
            let safe = self.smc.safe_command_v;
            for a in self.command.axes.iter_mut() {
                a.u_v = safe;
            }
        }
        self.command.layout_version = LAYOUT_VERSION;
        self.command.axis_count = self.command.axis_count.clamp(1, MAX_AXES as u32);
        self.command.controller_state = state as u32;
        self.command.fault_code = self.supervisor.fault() as u32;
        self.command.sample_seq = NO_SAMPLE;
        self.command.t_command_ns = rt::now_ns();
        self.commands_sent += 1;
        self.loans += 1;
        services::send_copy(&ports.command, &self.command).map(|_| ())
    }

    /// Publish a status frame on a state change and every `status_every_cycles` cycles.
    #[inline]
    fn after_cycle(&mut self, ports: &Ports) {
        if self.supervisor.take_changed() || self.counters.cycles.is_multiple_of(self.status_every)
        {
            self.publish_status(ports);
        }
    }

    /// The summary so far.
    pub fn summary(&self) -> ControllerSummary {
        ControllerSummary {
            mode: self.mode,
            state: self.supervisor.state().into(),
            fault: self.supervisor.fault(),
            counters: self.counters,
            supervisor: *self.supervisor.counters(),
            transitions: self.supervisor.transitions().copied().collect(),
            wake_lateness: self.wake.percentiles(),
            compute: self.compute.percentiles(),
            pipeline_step: self.step_time.percentiles(),
            cycle_busy: self.busy.percentiles(),
            sample_age: self.age.percentiles(),
            rejections: *self.validator.counts(),
            input_tripped: self.validator.tripped(),
            commands_sent: self.commands_sent,
            commands_out_of_limits: self.commands_bad,
            status_sent: self.status_sent,
            requests: self.requests,
            injected_overruns: self.injected_cycles,
            loans: self.loans,
            trace_dropped: self.trace.dropped(),
            rt: self
                .rt_report
                .as_ref()
                .map(|r| vec![r.summary()])
                .unwrap_or_default(),
        }
    }

    /// Write `controller_summary.json`, `controller_trace.csv`, the `.hgrm` files and the
    /// cyclictest-style wake-up histogram into `dir`.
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
        self.trace.write_csv(&p).map_err(w(p.clone()))?;
        for (name, h) in [
            ("wake_lateness", &self.wake),
            ("compute", &self.compute),
            ("sample_age", &self.age),
        ] {
            let p = dir.join(format!("{name}.hgrm"));
            let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
            h.write_hgrm(std::io::BufWriter::new(f))
                .map_err(w(p.clone()))?;
        }
        let p = dir.join("wake_lateness_histogram.txt");
        let f = std::fs::File::create(&p).map_err(w(p.clone()))?;
        self.wake
            .write_cyclictest_histogram(std::io::BufWriter::new(f), 20_000)
            .map_err(w(p.clone()))?;
        Ok(())
    }

    /// The wake-up lateness histogram (for the latency benchmark).
    pub fn wake_histogram(&self) -> &LatencyHistogram {
        &self.wake
    }
}
