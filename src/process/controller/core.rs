//! The controller's core: validation, the state machine, the pipelines and the frames it
//! answers with — no iceoryx2, no clock, no OS.
//!
//! The shell ([`super::Controller`]) waits, receives, hands every event to the core and sends
//! what the core filled in. Time comes in as arguments (`t_taken_ns`, `t_command_ns`, …); the
//! core never reads a clock, so a test drives it frame by frame (`tests/controller_core.rs`).
//!
//! Every method's doc says where it runs: **real-time path** methods allocate nothing and
//! make no system call; the others run before or after the loop.
//!
//! # What the core publishes
//!
//! * For every frame taken, one answer ([`ControllerCore::on_frame`]): in `Running` the
//!   pipelines' command, or for a refused frame the previous command held; in `Armed` and
//!   `SafeHold` the safe command with the fault code.
//! * For every state change that no answer carries (arming, a stale trip, an automatic or
//!   operator re-arm, an operator stop, an overrun trip, the lockstep input timeout) one
//!   announcement ([`ControllerCore::announce`]): the safe command, `sample_seq` =
//!   [`NO_SAMPLE`]. The shell decides *when* it goes out (see the shell's docs).
//! * At the end one `Stopped` frame ([`ControllerCore::finish`]).
//!
//! Command `seq` counts every command frame filled (+1 each, answers, announcements and
//! `Stopped` alike); telemetry and status frames have their own `seq`, +1 per frame. Axis
//! slots at and above `axis_count` are zero in every frame.

use crate::config::controller::CoreSettings;
use crate::config::live::ParamChange;
use crate::control::SmcParams;
use crate::control::reference::{LiveReference, RefSample};
use crate::metrics::instruments::LoopInstruments;
use crate::metrics::latency::LoopCounters;
use crate::model::eha::Measurement;
use crate::observer::ObserverParams;
use crate::pipeline::AxisPipeline;
use crate::safety::state::SupervisorCounters;
use crate::safety::{Action, RejectionCounts, Supervisor, Validator};
use crate::telemetry::records::Recorder;
use crate::wire::{
    CommandAxis, CommandFrame, ControlFrame, ControlRequest, ControllerState, FaultCode,
    JOURNAL_CONNECTED, JOURNAL_FINISHED, JOURNAL_FRAME, JOURNAL_INPUT_TIMEOUT, JOURNAL_OVERRAN,
    JOURNAL_OVERRUN_CHECKED, JOURNAL_PARAMS, JOURNAL_REQUESTS, JOURNAL_REQUESTS_OVERFLOW,
    JOURNAL_STALE, JournalFrame, LAYOUT_VERSION, MAX_AXES, NO_AXIS, NO_SAMPLE, RecorderAck,
    STATUS_END_OF_RUN, SensorAxis, SensorFrame, StatusAxis, StatusFrame, TelemetryAxis,
    TelemetryFrame,
};

use super::CONTROLLER_COLS;
use super::recording::RecorderLink;

/// Request ids remembered: a request whose `request_id` is among the last this many acted
/// on is ignored.
pub const REQUEST_IDS_REMEMBERED: usize = 8;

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

/// What the cycle in progress did with its frame.
#[derive(Clone, Copy, Debug, Default)]
struct Cycle {
    /// The plant flagged the frame as its last.
    end_of_run: bool,
    /// The pipelines ran (the command is theirs).
    stepped: bool,
    /// Axes in the command.
    n: usize,
    /// `seq` and `t_sample_ns` of the frame.
    sample_seq: u64,
    t_sample_ns: u64,
    /// When the frame was taken [ns].
    t_taken_ns: u64,
}

/// Operator requests seen on the control service.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RequestCounts {
    /// Acted on (re-arm or stop; acting may change nothing, e.g. a re-arm outside SafeHold).
    pub acted: u64,
    /// Ignored: the `request_id` was among the last [`REQUEST_IDS_REMEMBERED`] acted on.
    pub repeated: u64,
    /// Dropped: another `layout_version`.
    pub wrong_version: u64,
    /// Ignored: an unknown `request` code (the id is remembered).
    pub unknown: u64,
}

/// The controller's logic between one frame taken and one command sent.
pub struct ControllerCore {
    s: CoreSettings,
    origin: RefOrigin,
    pipes: [Option<AxisPipeline>; MAX_AXES],
    u_applied: [f64; MAX_AXES],
    validator: Validator,
    supervisor: Supervisor,
    /// This cycle's reference per axis, kept from the step until it goes into telemetry.
    refs: [RefSample; MAX_AXES],
    /// The last valid frame's `seq` and first axis (the status's `last_sample_seq`, the
    /// pre-warm's input).
    last_frame: Option<(u64, SensorAxis)>,
    cycles: u64,
    stale_cycles: u64,
    command_seq: u64,
    telemetry_seq: u64,
    status_seq: u64,
    cycle: Cycle,
    pending_announcement: bool,
    request_ids: [Option<u64>; REQUEST_IDS_REMEMBERED],
    request_next: usize,
    requests: RequestCounts,
    commands_out_of_limits: u64,
    trace: Recorder<13>,
    command: CommandFrame,
    telemetry: TelemetryFrame,
    status: StatusFrame,
    /// What this step gave the core so far (for the journal); once taken
    /// ([`ControllerCore::take_journal`] returns it in place), emptied when the next step
    /// first writes to it ([`ControllerCore::journal`]), so taking it copies nothing.
    journal: JournalFrame,
    /// The journal was taken and is not yet emptied.
    journal_taken: bool,
    /// Sensor axis slots of the journal frame that may be non-zero; above 0 exactly when its
    /// `sensor` and `command` hold a frame's values (overwritten by the next frame, zeroed
    /// when a step without one is taken): a copy always marks at least one slot.
    journal_sensor_used: usize,
    journal_seq: u64,
    recorder: RecorderLink,
    params: LiveParams,
    /// The axis that caused the latched (or last) SafeHold, or [`NO_AXIS`].
    fault_axis: u32,
    /// SafeHolds each axis caused.
    axis_faults: [u32; MAX_AXES],
    /// Largest `|y_ref − y|` per axis since the last status frame \[m\].
    err_abs_max_m: [f64; MAX_AXES],
    /// Axis slots of the telemetry frame that may be non-zero (the last frame's `axis_count`).
    telemetry_axes_used: usize,
}

/// The parameters in force and the changes taken (docs/parameters.md).
struct LiveParams {
    observer: [ObserverParams; MAX_AXES],
    smc: [SmcParams; MAX_AXES],
    reference: LiveReference,
    version: u32,
    changes: u64,
    /// The next `[[schedule]]` entry.
    next_scheduled: usize,
    /// The crossfade of a reference change starts at the next frame.
    blend_pending: bool,
    /// The next frame is the first computed with the version in force.
    first_pending: bool,
    outcome: Option<ParamOutcome>,
    /// `seq` of the last frame taken.
    last_seq: u64,
}

/// A change taken, and the first frame computed with it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamOutcome {
    /// The version it made active.
    pub version: u32,
    /// `seq` of the first sensor frame computed with it.
    pub first_seq: u64,
    /// When that frame was taken \[ns\].
    pub t_first_ns: u64,
}

/// Why the core refused a change ([`ControllerCore::take_change`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ChangeRefused {
    /// Not connected yet, or ending.
    #[error("the controller is {0:?}: no change now")]
    State(ControllerState),
    /// Another change was taken since this one was checked.
    #[error(
        "the parameter set changed (version {now}) since this change was checked against version {checked}; send it again"
    )]
    Stale {
        /// The version it was checked against.
        checked: u32,
        /// The version in force.
        now: u32,
    },
    /// The last change is still ramping or blending.
    #[error("the last change is still ramping ({0} samples left)")]
    Ramping(u64),
}

/// Put `c` in force (see [`ControllerCore::take_change`]). Real-time path.
///
/// A running pipeline retunes (and may ramp); outside `Running` the pipelines are rebuilt with
/// the new settings when the loop (re-)starts, so only the settings change.
fn apply_change(
    lp: &mut LiveParams,
    pipes: &mut [Option<AxisPipeline>; MAX_AXES],
    running: bool,
    c: &mut ParamChange,
) {
    for (i, pipe) in pipes.iter_mut().enumerate() {
        if c.axes_changed & (1 << i) == 0 {
            continue;
        }
        lp.observer[i] = c.observer[i];
        lp.smc[i] = c.smc[i];
        if let Some(pipe) = pipe.as_mut().filter(|_| running) {
            pipe.retune(&c.observer[i], &c.smc[i], c.rule);
        }
    }
    if let Some(r) = c.reference.as_mut() {
        lp.reference.switch(r, u64::MAX, c.blend_samples);
        lp.blend_pending = true;
    }
    lp.version += 1;
    lp.changes += 1;
    lp.first_pending = true;
    lp.outcome = None;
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

impl ControllerCore {
    /// A core in `Starting`; `trace_rows` sizes the trace buffer. Allocates (not real-time).
    pub fn new(s: CoreSettings, trace_rows: usize) -> Self {
        let axes = s.axes as u32;
        let params = LiveParams {
            observer: s.observer,
            smc: s.smc,
            reference: LiveReference::new(s.reference.clone()),
            version: 0,
            changes: 0,
            next_scheduled: 0,
            blend_pending: false,
            first_pending: false,
            outcome: None,
            last_seq: 0,
        };
        Self {
            params,
            recorder: RecorderLink::new(s.recorder_lost_after_ns),
            validator: Validator::with_axes(s.safety, s.axes as u32),
            fault_axis: NO_AXIS,
            axis_faults: [0; MAX_AXES],
            err_abs_max_m: [0.0; MAX_AXES],
            telemetry_axes_used: 0,
            supervisor: Supervisor::new(s.supervisor),
            s,
            origin: RefOrigin::Absolute,
            pipes: [None; MAX_AXES],
            u_applied: [0.0; MAX_AXES],
            refs: [RefSample::default(); MAX_AXES],
            last_frame: None,
            cycles: 0,
            stale_cycles: 0,
            command_seq: 0,
            telemetry_seq: 0,
            status_seq: 0,
            cycle: Cycle::default(),
            pending_announcement: false,
            request_ids: [None; REQUEST_IDS_REMEMBERED],
            request_next: 0,
            requests: RequestCounts::default(),
            commands_out_of_limits: 0,
            trace: Recorder::new(CONTROLLER_COLS, trace_rows),
            // Before the first valid frame (announcements, refused frames) the core speaks for
            // every configured axis.
            command: CommandFrame {
                axis_count: axes,
                ..CommandFrame::zeroed()
            },
            telemetry: TelemetryFrame::zeroed(),
            status: StatusFrame::zeroed(),
            journal: JournalFrame::zeroed(),
            journal_taken: false,
            journal_sensor_used: 0,
            journal_seq: 0,
        }
    }

    /// The state machine's state now. Real-time path.
    pub fn state(&self) -> ControllerState {
        self.supervisor.state()
    }

    /// The latched SafeHold reason, or the last one after a re-arm. Real-time path.
    pub fn fault(&self) -> FaultCode {
        self.supervisor.fault()
    }

    /// The axis that caused the latched (or last) SafeHold, `None` for a fault of the whole rig
    /// or none. Real-time path.
    pub fn fault_axis(&self) -> Option<u32> {
        (self.fault_axis != NO_AXIS).then_some(self.fault_axis)
    }

    /// Axes in the loop (`run.axes`). Real-time path.
    pub fn axes(&self) -> usize {
        self.s.axes
    }

    /// Loop cycles so far (frames taken plus stale cycles). Real-time path.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// The services are open: `Starting → Armed`, to be announced. Real-time path.
    pub fn connected(&mut self) {
        self.journal().events |= JOURNAL_CONNECTED;
        let before = self.state();
        self.supervisor.connected(self.cycles);
        self.pending_announcement |= self.state() != before;
    }

    /// The shared programme at sample `seq` and the time it is evaluated at (from the start,
    /// or from the last re-arm).
    #[inline]
    fn reference_base(&self, seq: u64) -> (RefSample, f64) {
        let dt = self.s.sample_period_s;
        let t = match self.origin {
            RefOrigin::Absolute => seq as f64 * dt,
            RefOrigin::Rearmed { seq0, .. } => seq.saturating_sub(seq0) as f64 * dt,
        };
        (self.params.reference.at(seq, t, dt), t)
    }

    /// Axis `axis`'s reference from the shared programme's sample `base` at `t`: the same, or
    /// after a re-arm offset to the axis's measured position and blended in.
    #[inline]
    fn axis_reference(&self, base: RefSample, t: f64, axis: usize) -> RefSample {
        match self.origin {
            RefOrigin::Absolute => base,
            RefOrigin::Rearmed { offset_m, .. } => {
                base.with_fading_offset(offset_m[axis], t, self.s.rearm_blend_s)
            }
        }
    }

    /// The reference of axis `axis` for sample `seq`.
    #[inline]
    fn reference_at(&self, seq: u64, axis: usize) -> RefSample {
        let (base, t) = self.reference_base(seq);
        self.axis_reference(base, t, axis)
    }

    /// (Re-)initialise every axis on frame `f` and start the reference: at `seq·T_s` for the
    /// first start at sample 0 (so a lockstep run reproduces `sim closed-loop`), otherwise
    /// from its own start at the measured position.
    fn start(&mut self, f: &SensorFrame, first: bool) {
        let n = f.axis_count as usize;
        let mut offset_m = [0.0; MAX_AXES];
        let r0 = self.params.reference.active().at(0.0).y_m;
        for (i, a) in f.axes[..n].iter().enumerate() {
            let z = measurement(a);
            self.pipes[i] = Some(AxisPipeline::new(
                self.params.observer[i],
                self.params.smc[i],
                self.s.mapping[i],
                &z,
            ));
            offset_m[i] = a.y_m - r0;
            if !first {
                // What the I/O side applied while the loop was not Running.
                self.u_applied[i] = self.s.smc[i].safe_command_v;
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

    /// Step every axis on the valid frame `f`; returns the fault found and its axis, if any
    /// (the command frame then still holds the pipelines' values, which the caller
    /// overwrites). Every axis's measurement is checked before any pipeline steps, so one
    /// axis's limit stops all of them on the same frame.
    #[inline]
    fn step_axes(&mut self, f: &SensorFrame) -> Option<(FaultCode, usize)> {
        let n = f.axis_count as usize;
        for (i, (a, limits)) in f.axes[..n].iter().zip(&self.s.limits).enumerate() {
            if let Some(fault) = limits.check_measurement(&measurement(a)) {
                return Some((fault, i));
            }
        }
        // The programme is evaluated once per cycle; only a re-arm's offset is per axis.
        let (base, t) = self.reference_base(f.seq);
        for i in 0..n {
            let z = measurement(&f.axes[i]);
            let r = self.axis_reference(base, t, i);
            // The settings are copied only when a pipeline is built (not every step).
            let (params, mapping) = (&self.params, &self.s.mapping);
            let pipe = self.pipes[i].get_or_insert_with(|| {
                AxisPipeline::new(params.observer[i], params.smc[i], mapping[i], &z)
            });
            let tel = pipe.step(&z, &r, self.u_applied[i]);
            if tel.rejected.is_some() {
                return Some((FaultCode::ObserverDiverged, i));
            }
            let c = tel.control;
            if let Some(fault) = self.s.limits[i].check_command(c.u_v) {
                return Some((fault, i));
            }
            self.u_applied[i] = c.u_v;
            self.command.axes[i].u_v = c.u_v;
            self.refs[i] = r;
            let e = (r.y_m - z.y_m).abs();
            if e > self.err_abs_max_m[i] {
                self.err_abs_max_m[i] = e;
            }
        }
        None
    }

    /// SafeHolds entered so far (to tell whether a supervisor call latched a new one).
    #[inline]
    fn safe_holds(&self) -> u64 {
        self.supervisor.counters().safe_holds
    }

    /// After a supervisor call that may have entered SafeHold (`holds_before` =
    /// [`Self::safe_holds`] before it): a new SafeHold records `axis` as its cause
    /// ([`NO_AXIS`] for a fault of the whole rig) and counts it against that axis.
    #[inline]
    fn note_fault_axis(&mut self, holds_before: u64, axis: u32) {
        if self.safe_holds() != holds_before {
            self.fault_axis = axis;
            if let Some(c) = self.axis_faults.get_mut(axis as usize) {
                *c = c.saturating_add(1);
            }
        }
    }

    /// After a re-arm (operator or automatic): a restarted plant counts from 0 again, so the
    /// validator forgets the old sequence.
    #[inline]
    fn after_rearm(&mut self) {
        if self.supervisor.take_rearmed() {
            self.validator.reset_sequence();
        }
    }

    /// The next command `seq` (+1 per command frame filled).
    #[inline]
    fn next_command_seq(&mut self) -> u64 {
        let s = self.command_seq;
        self.command_seq += 1;
        s
    }

    /// Each axis's safe command on axes `..n` (the slots above the command's `axis_count`
    /// are kept zero by [`Self::on_frame`]).
    #[inline]
    fn fill_safe(&mut self, n: usize) {
        for (a, smc) in self.command.axes[..n].iter_mut().zip(&self.s.smc) {
            a.u_v = smc.safe_command_v;
        }
    }

    /// One frame taken at `t_taken_ns`: validate it, let the state machine decide, step the
    /// pipelines or hold, and fill the answer (every field but `t_command_ns`, which
    /// [`ControllerCore::stamp_command`] sets). A refused frame never reaches the pipelines
    /// or the command: in `Running` the previous command is held, outside it the safe
    /// command goes out. Real-time path.
    #[inline]
    pub fn on_frame(&mut self, f: &SensorFrame, t_taken_ns: u64) -> &CommandFrame {
        let used = self.journal_sensor_used;
        let j = self.journal();
        j.events |= JOURNAL_FRAME;
        let used = j.sensor.copy_active_from(f, used);
        j.t_taken_ns = t_taken_ns;
        self.journal_sensor_used = used;
        self.apply_schedule(f.seq);
        let lp = &mut self.params;
        lp.last_seq = f.seq;
        if std::mem::take(&mut lp.blend_pending) {
            lp.reference.begin(f.seq);
        }
        if std::mem::take(&mut lp.first_pending) {
            lp.outcome = Some(ParamOutcome {
                version: lp.version,
                first_seq: f.seq,
                t_first_ns: t_taken_ns,
            });
        }
        let cyc = self.cycles;
        let valid = self.validator.check(f).is_ok();
        let n = if valid {
            f.axis_count as usize
        } else {
            (self.command.axis_count as usize).clamp(1, MAX_AXES)
        };
        let mut stepped = false;
        let holds = self.safe_holds();
        if !valid {
            self.supervisor
                .on_rejected(f.seq, self.validator.tripped(), cyc);
            let axis = self.validator.refused_axis().map_or(NO_AXIS, |i| i as u32);
            self.note_fault_axis(holds, axis);
            self.after_rearm();
            // Running: the previous command is held (already in `self.command`).
        } else {
            self.last_frame = Some((f.seq, f.axes[0]));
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
                    Some((fault, axis)) => {
                        self.supervisor.trip(fault, cyc);
                        self.note_fault_axis(holds, axis as u32);
                    }
                }
            }
        }
        let state = self.supervisor.state();
        if state != ControllerState::Running {
            self.fill_safe(n);
            for (i, u) in self.u_applied[..n].iter_mut().enumerate() {
                *u = self.s.smc[i].safe_command_v;
            }
        }
        // Slots at or above the command's `axis_count` are zero; only those the last command
        // used and this one does not need clearing.
        let used = (self.command.axis_count as usize).min(MAX_AXES);
        if used > n {
            for a in self.command.axes[n..used].iter_mut() {
                *a = CommandAxis::ZERO;
            }
        }
        let seq = self.next_command_seq();
        let cmd = &mut self.command;
        cmd.layout_version = LAYOUT_VERSION;
        cmd.axis_count = n as u32;
        cmd.seq = seq;
        cmd.sample_seq = f.seq;
        cmd.t_sample_ns = f.t_sample_ns;
        cmd.controller_state = state as u32;
        (cmd.fault_code, cmd.fault_axis) = if state == ControllerState::Running {
            (0, NO_AXIS)
        } else {
            (self.supervisor.fault() as u32, self.fault_axis)
        };
        let end_of_run = valid
            && f.axes[..f.axis_count as usize]
                .iter()
                .any(|a| a.status & STATUS_END_OF_RUN != 0);
        self.cycle = Cycle {
            end_of_run,
            stepped,
            n,
            sample_seq: f.seq,
            t_sample_ns: f.t_sample_ns,
            t_taken_ns,
        };
        &self.command
    }

    /// Set the command's `t_command_ns` (the instant taken once, just before the send; the
    /// telemetry frame carries the same value) and return it. Real-time path.
    #[inline]
    pub fn stamp_command(&mut self, t_command_ns: u64) -> &CommandFrame {
        self.command.t_command_ns = t_command_ns;
        &self.command
    }

    /// The command frame as last filled. Real-time path.
    pub fn command(&self) -> &CommandFrame {
        &self.command
    }

    /// The plant flagged the last frame taken as its last. Real-time path.
    pub fn end_of_run(&self) -> bool {
        self.cycle.end_of_run
    }

    /// After the answer is out: count an out-of-limit command, record the trace row, and fill
    /// the telemetry frame if the pipelines ran (`None` otherwise: nothing to publish).
    /// `t_wake_ns` is the cycle's wake-up, `t_command_ns` the command's stamp. Real-time path.
    #[inline]
    pub fn fill_telemetry(&mut self, t_wake_ns: u64, t_command_ns: u64) -> Option<&TelemetryFrame> {
        let c = self.cycle;
        let n = c.n;
        for (i, a) in self.command.axes[..n].iter().enumerate() {
            if self.s.limits[i].check_command(a.u_v).is_some() {
                self.commands_out_of_limits += 1;
            }
        }
        if !c.stepped {
            let nan = f64::NAN;
            self.trace.push([
                c.sample_seq as f64,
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
                self.command.controller_state as f64,
                self.supervisor.fault() as u32 as f64,
            ]);
            return None;
        }
        let tm = &mut self.telemetry;
        tm.layout_version = LAYOUT_VERSION;
        tm.axis_count = n as u32;
        tm.seq = self.telemetry_seq;
        tm.sample_seq = c.sample_seq;
        tm.t_sample_ns = c.t_sample_ns;
        tm.t_wake_ns = t_wake_ns;
        tm.t_taken_ns = c.t_taken_ns;
        tm.t_command_ns = t_command_ns;
        tm.param_version = self.params.version;
        tm.param_changes = self.params.changes.min(u64::from(u32::MAX)) as u32;
        self.telemetry_seq += 1;
        // Only the slots an earlier frame used can be non-zero: the cost stays per active axis.
        let dirty = self.telemetry_axes_used.max(n);
        for t in self.telemetry.axes[n..dirty].iter_mut() {
            *t = TelemetryAxis::ZERO;
        }
        self.telemetry_axes_used = n;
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
                    self.cycle.sample_seq as f64,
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
        Some(&self.telemetry)
    }

    /// A cycle without a new frame (timer and triggered modes). Returns whether the state
    /// changed (SafeHold on staleness, an automatic re-arm): then an announcement is pending
    /// ([`ControllerCore::announce`]). Real-time path.
    #[inline]
    pub fn on_stale_cycle(&mut self) -> bool {
        self.journal().events |= JOURNAL_STALE;
        self.stale_cycles += 1;
        let before = self.state();
        let holds = self.safe_holds();
        self.supervisor.on_stale_cycle(self.cycles);
        self.note_fault_axis(holds, NO_AXIS);
        self.after_rearm();
        let changed = self.state() != before;
        self.pending_announcement |= changed;
        changed
    }

    /// Whether the cycle's command went out after the next period began (timer and triggered
    /// modes; lockstep has no clock). A trip is announced later ([`ControllerCore::announce`]):
    /// the answer just sent must reach the I/O side first. Real-time path.
    #[inline]
    pub fn on_overrun(&mut self, overran: bool) {
        self.journal().events |=
            JOURNAL_OVERRUN_CHECKED | if overran { JOURNAL_OVERRAN } else { 0 };
        let before = self.state();
        let holds = self.safe_holds();
        self.supervisor.on_overrun(overran, self.cycles);
        self.note_fault_axis(holds, NO_AXIS);
        self.pending_announcement |= self.state() != before;
    }

    /// Lockstep: no frame for `lockstep_timeout_s`. SafeHold(sensor_stale) from Armed or
    /// Running (a SafeHold already latched keeps its reason); returns whether the state
    /// changed (an announcement is then pending). Real-time path.
    pub fn on_input_timeout(&mut self) -> bool {
        self.journal().events |= JOURNAL_INPUT_TIMEOUT;
        let before = self.state();
        let holds = self.safe_holds();
        self.supervisor.trip(FaultCode::SensorStale, self.cycles);
        self.note_fault_axis(holds, NO_AXIS);
        let changed = self.state() != before;
        self.pending_announcement |= changed;
        changed
    }

    /// An operator request from the control service. Dropped (and counted) if its
    /// `layout_version` is another; ignored if its `request_id` is among the last
    /// [`REQUEST_IDS_REMEMBERED`] acted on; otherwise acted on — re-arm leaves SafeHold
    /// (nothing elsewhere), stop enters SafeHold(operator_stop) from Armed or Running. Returns
    /// whether the state changed (an announcement is then pending). Real-time path.
    pub fn on_request(&mut self, r: &ControlFrame) -> bool {
        let j = self.journal();
        match j.requests.get_mut(j.request_count as usize) {
            Some(slot) => {
                *slot = *r;
                j.request_count += 1;
            }
            None => j.events |= JOURNAL_REQUESTS_OVERFLOW,
        }
        if r.layout_version != LAYOUT_VERSION {
            self.requests.wrong_version += 1;
            return false;
        }
        if self.request_ids.contains(&Some(r.request_id)) {
            self.requests.repeated += 1;
            return false;
        }
        self.request_ids[self.request_next] = Some(r.request_id);
        self.request_next = (self.request_next + 1) % REQUEST_IDS_REMEMBERED;
        let before = self.state();
        let cyc = self.cycles;
        match ControlRequest::from_u32(r.request) {
            Some(ControlRequest::Rearm) => {
                self.requests.acted += 1;
                self.supervisor.request_rearm(cyc);
            }
            Some(ControlRequest::Stop) => {
                self.requests.acted += 1;
                let holds = self.safe_holds();
                self.supervisor.request_stop(cyc);
                self.note_fault_axis(holds, NO_AXIS);
            }
            None => self.requests.unknown += 1,
        }
        self.after_rearm();
        let changed = self.state() != before;
        self.pending_announcement |= changed;
        changed
    }

    /// Whether a state change waits to be announced. Real-time path.
    pub fn announcement_pending(&self) -> bool {
        self.pending_announcement
    }

    /// The announcement of the pending state change, stamped `t_command_ns`: the safe command
    /// (outside Running) with the state and fault code, `sample_seq` = [`NO_SAMPLE`],
    /// `t_sample_ns` = 0. `None` if nothing is pending. Real-time path.
    #[inline]
    pub fn announce(&mut self, t_command_ns: u64) -> Option<&CommandFrame> {
        if !std::mem::take(&mut self.pending_announcement) {
            return None;
        }
        let state = self.state();
        let n = (self.command.axis_count as usize).clamp(1, MAX_AXES);
        if state != ControllerState::Running {
            self.fill_safe(n);
        }
        let seq = self.next_command_seq();
        let cmd = &mut self.command;
        cmd.layout_version = LAYOUT_VERSION;
        cmd.axis_count = n as u32;
        cmd.seq = seq;
        cmd.controller_state = state as u32;
        cmd.fault_code = self.supervisor.fault() as u32;
        cmd.fault_axis = self.fault_axis;
        cmd.sample_seq = NO_SAMPLE;
        cmd.t_sample_ns = 0;
        cmd.t_command_ns = t_command_ns;
        Some(&self.command)
    }

    /// The end of the run: `Stopped`, and the last command frame — the safe command, the
    /// last SafeHold reason (0 if none), `sample_seq` = [`NO_SAMPLE`], stamped
    /// `t_command_ns`. Supersedes a pending announcement. Real-time path.
    pub fn finish(&mut self, t_command_ns: u64) -> &CommandFrame {
        self.supervisor.stop(self.cycles);
        self.pending_announcement = true;
        self.announce(t_command_ns);
        &self.command
    }

    /// The cycle is over: count it. Returns whether a status frame is due (a state change
    /// since the last one, or every `status_every_cycles` cycles). Real-time path.
    #[inline]
    pub fn end_cycle(&mut self) -> bool {
        self.cycles += 1;
        self.supervisor.take_changed() || self.cycles.is_multiple_of(self.s.status_every_cycles)
    }

    /// True once after every state change (a status frame is due). Real-time path.
    pub fn take_state_changed(&mut self) -> bool {
        self.supervisor.take_changed()
    }

    /// Fill the status frame: the state, the core's counters and `inst`'s, stamped
    /// `t_status_ns`; `seq` +1 per call. Real-time path.
    pub fn fill_status(&mut self, inst: &LoopInstruments, t_status_ns: u64) -> &StatusFrame {
        let counters = self.loop_counters(inst);
        let sc = *self.supervisor.counters();
        let s = &mut self.status;
        s.layout_version = LAYOUT_VERSION;
        s.state = self.supervisor.state() as u32;
        s.fault_code = self.supervisor.fault() as u32;
        s.axis_count = self.command.axis_count;
        s.seq = self.status_seq;
        s.t_status_ns = t_status_ns;
        s.last_sample_seq = self.last_frame.map_or(0, |(seq, _)| seq);
        s.cycles = counters.cycles;
        s.stale_cycles = counters.stale_cycles;
        s.rejected_frames = counters.rejected_frames;
        s.lost_frames = counters.lost_frames;
        s.overruns = counters.overruns;
        s.skipped_periods = counters.skipped_periods;
        s.deadline_misses = counters.deadline_misses;
        s.state_changes = sc.state_changes;
        s.safe_holds = sc.safe_holds;
        s.rearms = sc.rearms;
        s.compute_last_ns = inst.compute_last_ns;
        s.compute_max_ns = inst.compute_max_ns;
        s.wake_late_max_ns = inst.wake_max_ns;
        s.rejections = self.validator.counts().as_array();
        s.recorder = self.recorder.state() as u32;
        s.journal_dropped = self.recorder.dropped();
        let ramp_left = self.ramp_left();
        let s = &mut self.status;
        s.param_version = self.params.version;
        s.param_changes = self.params.changes;
        s.param_ramp_left = ramp_left;
        s.fault_axis = self.fault_axis;
        let n = (self.command.axis_count as usize).min(MAX_AXES);
        for (i, a) in s.axes.iter_mut().enumerate() {
            *a = if i < n {
                StatusAxis {
                    err_abs_max_m: self.err_abs_max_m[i],
                    u_v: self.command.axes[i].u_v,
                    refused: self.validator.axis_refused(i),
                    faults: self.axis_faults[i],
                }
            } else {
                StatusAxis::ZERO
            };
        }
        self.err_abs_max_m = [0.0; MAX_AXES];
        self.status_seq += 1;
        &self.status
    }

    /// The loop's counters: the core's (cycles, stale, refused, lost) and `inst`'s timing
    /// counters. Real-time path.
    pub fn loop_counters(&self, inst: &LoopInstruments) -> LoopCounters {
        LoopCounters {
            cycles: self.cycles,
            overruns: inst.overruns,
            skipped_periods: inst.skipped_periods,
            deadline_misses: inst.deadline_misses,
            stale_cycles: self.stale_cycles,
            rejected_frames: self.validator.counts().total(),
            lost_frames: self.validator.lost(),
        }
    }

    /// Run axis 0's pipeline once on a copy of its state with the last frame and the next
    /// reference, and throw the result away: the cycle that follows finds code and data in
    /// cache. Changes no state. Real-time path.
    pub fn prewarm(&self) {
        if let (Some(pipe), Some((seq, axis0))) = (self.pipes[0], self.last_frame) {
            let mut copy = pipe;
            let z = measurement(&axis0);
            let r = self.reference_at(seq + 1, 0);
            std::hint::black_box(copy.step(&z, &r, self.u_applied[0]).control.u_v);
            std::hint::black_box((&self.command, &self.telemetry));
        }
    }

    /// Whether this step has given the core anything a journal frame must carry (or `finished`,
    /// the last frame, is asked for). Real-time path.
    pub fn journal_pending(&self, finished: bool) -> bool {
        finished
            || (!self.journal_taken
                && (self.journal.events != 0 || self.journal.request_count != 0))
    }

    /// This step's journal frame, emptied first if the last one was taken: the events, the
    /// requests and the per-step fields cleared (`seq`, `cycles` and `t_wake_ns` are set when
    /// it is taken; `sensor` and `command` see `journal_sensor_used`). Real-time
    /// path.
    #[inline]
    fn journal(&mut self) -> &mut JournalFrame {
        let j = &mut self.journal;
        if self.journal_taken {
            self.journal_taken = false;
            let n = (j.request_count as usize).min(JOURNAL_REQUESTS);
            for r in j.requests[..n].iter_mut() {
                *r = ControlFrame::ZERO;
            }
            j.events = 0;
            j.request_count = 0;
            j.param_version = 0;
            j.t_taken_ns = 0;
        }
        j
    }

    /// The `seq` the next journal frame will carry. Real-time path.
    pub fn next_journal_seq(&self) -> u64 {
        self.journal_seq
    }

    /// Close this step's journal frame — `t_wake_ns` of the step, `finished` for the last one,
    /// the answer as sent if a frame was taken — and return it (`None` if nothing reached the
    /// core and it is not the last). The next step starts an empty one. Real-time path.
    #[inline]
    pub fn take_journal(&mut self, t_wake_ns: u64, finished: bool) -> Option<&JournalFrame> {
        if !self.journal_pending(finished) {
            return None;
        }
        let holds_frame = self.journal_sensor_used > 0;
        self.journal();
        let j = &mut self.journal;
        j.layout_version = LAYOUT_VERSION;
        if finished {
            j.events |= JOURNAL_FINISHED;
        }
        j.seq = self.journal_seq;
        j.cycles = self.cycles;
        j.t_wake_ns = t_wake_ns;
        if j.events & JOURNAL_FRAME != 0 {
            j.command = self.command;
        } else {
            j.t_taken_ns = t_wake_ns;
            if holds_frame {
                // A step without a frame carries no sensor or command values.
                j.sensor = JournalFrame::ZERO_SENSOR;
                j.command = JournalFrame::ZERO_COMMAND;
                self.journal_sensor_used = 0;
            }
        }
        debug_assert!(self.journal.request_count as usize <= JOURNAL_REQUESTS);
        self.journal_seq += 1;
        self.journal_taken = true;
        Some(&self.journal)
    }

    /// What the controller knows of the recorder. Real-time path.
    pub fn recorder(&self) -> &RecorderLink {
        &self.recorder
    }

    /// The recorder's acknowledgement, taken at `now_ns`. Real-time path.
    pub fn on_recorder_ack(&mut self, a: &RecorderAck, now_ns: u64) {
        self.recorder.on_ack(a, now_ns);
    }

    /// Lockstep: the wait for the recorder ran out. Real-time path.
    pub fn recorder_wait_given_up(&mut self) {
        self.recorder.give_up();
    }

    /// Journal frame `seq` was published at `now_ns`. Real-time path.
    pub fn journal_published(&mut self, seq: u64, now_ns: u64) {
        self.recorder.on_publish(seq, now_ns);
    }

    /// Hand the core a prepared parameter change at the cycle boundary (docs/parameters.md).
    /// Refused while starting or stopped, while the last change is still ramping or blending,
    /// and if another change was taken since it was checked (`base_version`). Taken: every
    /// changed axis's settings (a running pipeline decides at its next step whether to ramp,
    /// [`AxisPipeline::retune`]), the reference (crossfaded from the next frame on; the old
    /// programme is left in `c.reference`, for the caller to drop off the real-time thread),
    /// the version +1. The next frame's `seq` is the first computed with it
    /// ([`ControllerCore::take_param_outcome`]). No allocation, no free. Real-time path.
    pub fn take_change(&mut self, c: &mut ParamChange) -> Result<u32, ChangeRefused> {
        let state = self.state();
        if matches!(state, ControllerState::Starting | ControllerState::Stopped) {
            return Err(ChangeRefused::State(state));
        }
        if c.base_version != self.params.version {
            return Err(ChangeRefused::Stale {
                checked: c.base_version,
                now: self.params.version,
            });
        }
        let left = self.ramp_left();
        if left > 0 {
            return Err(ChangeRefused::Ramping(left));
        }
        let running = state == ControllerState::Running;
        apply_change(&mut self.params, &mut self.pipes, running, c);
        let version = self.params.version;
        let j = self.journal();
        j.events |= JOURNAL_PARAMS;
        j.param_version = version;
        Ok(self.params.version)
    }

    /// The `[[schedule]]` entries due at frame `seq`, in order (each once). Real-time path.
    #[inline]
    fn apply_schedule(&mut self, seq: u64) {
        while let Some(c) = self.s.schedule.get(self.params.next_scheduled)
            && c.at_seq <= seq
        {
            let i = self.params.next_scheduled;
            self.params.next_scheduled += 1;
            let running = self.supervisor.state() == ControllerState::Running;
            apply_change(
                &mut self.params,
                &mut self.pipes,
                running,
                &mut self.s.schedule[i],
            );
        }
    }

    /// The version of the parameter set in force (0: as started). Real-time path.
    pub fn param_version(&self) -> u32 {
        self.params.version
    }

    /// Scheduled changes still to come. Real-time path.
    pub fn schedule_left(&self) -> usize {
        self.s.schedule.len() - self.params.next_scheduled
    }

    /// Once per change taken, after the first frame computed with it. Real-time path.
    pub fn take_param_outcome(&mut self) -> Option<ParamOutcome> {
        self.params.outcome.take()
    }

    /// Samples left in the ramps and the reference crossfade of the last change. Real-time
    /// path.
    pub fn ramp_left(&self) -> u64 {
        let lp = &self.params;
        let blend = if lp.blend_pending {
            u64::MAX
        } else {
            lp.reference.blend_left(lp.last_seq + 1)
        };
        self.pipes
            .iter()
            .flatten()
            .map(AxisPipeline::ramp_left)
            .fold(blend, u64::max)
    }

    /// Replay with other settings: the command the rig applied over the last period, per axis,
    /// instead of the core's own (the observers' `u_{k−1}`). Real-time path.
    pub fn set_applied(&mut self, u_v: &[f64]) {
        for (a, u) in self.u_applied.iter_mut().zip(u_v) {
            *a = *u;
        }
    }

    /// The state machine's counters (for the summary; allocation-free, usable anywhere).
    pub fn supervisor_counters(&self) -> &SupervisorCounters {
        self.supervisor.counters()
    }

    /// The first state changes (for the summary; allocation-free, usable anywhere).
    pub fn transitions(&self) -> impl Iterator<Item = &crate::safety::state::Transition> {
        self.supervisor.transitions()
    }

    /// Refused frames per class (for the summary; allocation-free, usable anywhere).
    pub fn rejections(&self) -> &RejectionCounts {
        self.validator.counts()
    }

    /// Whether the input validation has tripped (that many refusals in a row). Real-time path.
    pub fn input_tripped(&self) -> bool {
        self.validator.tripped()
    }

    /// Commands filled that were not finite or outside the axis's `u_abs_max_v` (must be 0).
    /// Real-time path.
    pub fn commands_out_of_limits(&self) -> u64 {
        self.commands_out_of_limits
    }

    /// The operator requests seen. Real-time path.
    pub fn requests(&self) -> &RequestCounts {
        &self.requests
    }

    /// The trace rows (`CONTROLLER_COLS`, axis 0, one per answered frame); for writing the
    /// outputs after the loop.
    pub fn trace(&self) -> &Recorder<13> {
        &self.trace
    }
}
