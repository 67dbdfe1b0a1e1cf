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
//! Everything that allocates is built in [`Controller::new`]; the loop itself allocates
//! nothing but iceoryx2 0.10's one small allocation per loaned sample (two per cycle), which
//! [`ControllerSummary::loans`] counts.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::Serialize;

use super::Mode;
use super::trace::Recorder;
use crate::config::closed_loop::ClosedLoopConfig;
use crate::control::reference::{Reference, ReferenceError};
use crate::control::smc::SmcParams;
use crate::ipc::services::{self, IpcConfig};
use crate::ipc::wire::{
    CommandFrame, ControllerState, LAYOUT_VERSION, MAX_AXES, STATUS_END_OF_RUN, SensorFrame,
    TelemetryFrame,
};
use crate::metrics::latency::{LatencyHistogram, LoopCounters, Percentiles};
use crate::model::eha::Measurement;
use crate::observer::ObserverParams;
use crate::pipeline::{AxisPipeline, MappingParams};
use crate::rt::{self, RtReport, Ticker};
use crate::safety::{RejectionCounts, Validator};

/// Why the controller could not run.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The P1 rig (with an observer) is the only plant the loop drives.
    #[error("the controller needs the P1 rig with an [observer] section")]
    NoObserver,
    /// The reference could not be built.
    #[error("reference: {0}")]
    Reference(#[from] ReferenceError),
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
    /// Event counters.
    pub counters: LoopCounters,
    /// Wake-up lateness: actual wake − deadline (timer), or wake − sample time (triggered) [ns].
    pub wake_lateness: Percentiles,
    /// Compute time: frame taken → command sent [ns].
    pub compute: Percentiles,
    /// The part of it spent validating and stepping the pipelines (before the send) [ns].
    pub pipeline_step: Percentiles,
    /// Sample age: command sent − sample timestamp [ns].
    pub sample_age: Percentiles,
    /// Refused frames per class (`counters.rejected_frames` is their total).
    pub rejections: RejectionCounts,
    /// Whether the input validation tripped (that many refusals in a row) at the end.
    pub input_tripped: bool,
    /// iceoryx2 samples loaned (each allocates once in 0.10).
    pub loans: u64,
    /// Trace rows that did not fit the pre-sized buffer.
    pub trace_dropped: u64,
    /// What the real-time setup achieved.
    pub rt: Vec<String>,
}

/// Column names of `controller_trace.csv` (axis 0).
pub const CONTROLLER_COLS: [&str; 11] = [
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
];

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
    pipes: [Option<AxisPipeline>; MAX_AXES],
    u_applied: [f64; MAX_AXES],
    validator: Validator,
    last_frame: Option<SensorFrame>,
    cycles: u64,
    wake: LatencyHistogram,
    compute: LatencyHistogram,
    step_time: LatencyHistogram,
    age: LatencyHistogram,
    counters: LoopCounters,
    trace: Recorder<11>,
    loans: u64,
    rt_report: Option<RtReport>,
    telemetry: TelemetryFrame,
    command: CommandFrame,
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
    listener: iceoryx2::port::listener::Listener<iceoryx2::service::ipc::Service>,
}

/// What one cycle did.
enum Cycle {
    /// A command was sent.
    Sent { end_of_run: bool },
    /// The frame was refused.
    Rejected,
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
        let rc = &cfg.realtime;
        Ok(Self {
            mode,
            dt: cfg.run.sample_period_s,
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
            pipes: [None; MAX_AXES],
            u_applied: [0.0; MAX_AXES],
            validator: Validator::new(cfg.safety),
            last_frame: None,
            cycles: 0,
            wake: LatencyHistogram::new(),
            compute: LatencyHistogram::new(),
            step_time: LatencyHistogram::new(),
            age: LatencyHistogram::new(),
            counters: LoopCounters::default(),
            trace: Recorder::new(CONTROLLER_COLS, trace_rows),
            loans: 0,
            rt_report: None,
            telemetry: TelemetryFrame::zeroed(),
            command: CommandFrame::zeroed(),
        })
    }

    /// Pin and prioritise the calling thread (`[realtime.controller]`); returns the warnings.
    pub fn setup_rt(&mut self) -> Result<Vec<String>, ControllerError> {
        let report = rt::setup_current_thread(&self.mode.rt_config(&self.rt_cfg))?;
        let w = report.warnings();
        self.rt_report = Some(report);
        Ok(w)
    }

    /// One cycle on the newest frame `f` taken at `t_taken`: validate, step, fill the frames.
    /// A refused frame (crate::safety::validate) never reaches the pipeline or the command.
    #[inline]
    fn cycle(&mut self, f: &SensorFrame, t_taken: u64) -> Cycle {
        if self.validator.check(f).is_err() {
            let v = &self.validator;
            self.counters.rejected_frames = v.counts().total();
            return Cycle::Rejected;
        }
        self.counters.lost_frames = self.validator.lost();
        self.last_frame = Some(*f);
        let r = self.reference.at(f.seq as f64 * self.dt);
        let n = f.axis_count as usize;
        for i in 0..n {
            let a = &f.axes[i];
            let z = Measurement {
                y_m: a.y_m,
                p_l_pa: a.p_l_pa,
                v_e_v: a.v_e_v,
            };
            let pipe = self.pipes[i].get_or_insert_with(|| {
                AxisPipeline::new(self.observer, self.smc, self.mapping, &z)
            });
            let tel = pipe.step(&z, &r, self.u_applied[i]);
            let c = tel.control;
            self.u_applied[i] = c.u_v;
            self.command.axes[i].u_v = c.u_v;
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
                ]);
            }
        }
        let cmd = &mut self.command;
        cmd.layout_version = LAYOUT_VERSION;
        cmd.axis_count = f.axis_count;
        cmd.seq = self.cycles;
        cmd.sample_seq = f.seq;
        cmd.t_sample_ns = f.t_sample_ns;
        cmd.controller_state = ControllerState::Running as u32;
        cmd.fault_code = 0;
        let tm = &mut self.telemetry;
        tm.layout_version = LAYOUT_VERSION;
        tm.axis_count = f.axis_count;
        tm.seq = self.cycles;
        tm.sample_seq = f.seq;
        tm.t_sample_ns = f.t_sample_ns;
        tm.t_taken_ns = t_taken;
        self.cycles += 1;
        let end = f.axes[..n]
            .iter()
            .any(|a| a.status & STATUS_END_OF_RUN != 0);
        Cycle::Sent { end_of_run: end }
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
        let summary = self.run_with(&ports, stop, max_cycles);
        self.finish(&ports);
        summary
    }

    /// Publish the safe command (state `Stopped`) on the way out.
    pub fn finish(&mut self, ports: &Ports) {
        let safe = self.smc.safe_command_v;
        for a in self.command.axes.iter_mut() {
            a.u_v = safe;
        }
        self.command.controller_state = ControllerState::Stopped as u32;
        self.command.t_command_ns = rt::now_ns();
        let _ = services::send_copy(&ports.command, &self.command);
        self.loans += 1;
    }

    /// Run axis 0's pipeline once on a copy of its state with the last frame and the next
    /// reference, and throw the result away: the cycle that follows finds code and data in
    /// cache (timer mode wakes `prewarm_us` early for this). Changes no state.
    fn prewarm(&self) {
        if let (Some(pipe), Some(f)) = (self.pipes[0], self.last_frame) {
            let mut copy = pipe;
            let a = &f.axes[0];
            let z = Measurement {
                y_m: a.y_m,
                p_l_pa: a.p_l_pa,
                v_e_v: a.v_e_v,
            };
            let r = self.reference.at((f.seq + 1) as f64 * self.dt);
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
            listener: services::sensor_ready_listener(&node, ipc).map_err(|x| e(&x))?,
            node,
        })
    }

    /// The loop on ports from [`Controller::connect`]; call [`Controller::finish`] after the
    /// last call. It may be called again to continue (e.g. after a warm-up).
    pub fn run_with(
        &mut self,
        ports: &Ports,
        stop: &AtomicBool,
        max_cycles: u64,
    ) -> Result<ControllerSummary, ControllerError> {
        let e = |e: &dyn std::fmt::Display| ControllerError::Ipc(e.to_string());
        let Ports {
            sensor,
            command,
            telemetry,
            listener,
            ..
        } = ports;
        let period_ns = (self.dt * 1e9).round() as u64;
        let mut ticker = Ticker::aligned(period_ns, self.phase_ns)
            .map_err(|x| ControllerError::Ipc(format!("clock: {x}")))?
            .with_overrun_policy(self.overrun);
        let mut idle_since = rt::now_ns();
        let mut stale_run = 0u32;
        let mut idle_spins = 0u32;
        let mut loaned = Some(services::loan(command, &self.command).map_err(|x| e(&x))?);
        self.loans += 1;
        while !stop.load(Ordering::Relaxed) && self.counters.cycles < max_cycles {
            // 1. Wait: for the clock, the event, or (lockstep) the next frame.
            let (wake_ns, deadline_ns) = match self.mode {
                Mode::Timer => {
                    let next = ticker.next_deadline_ns();
                    if self.prewarm_ns > 0 && rt::now_ns() + self.prewarm_ns < next {
                        rt::sleep_until_ns(next - self.prewarm_ns);
                        self.prewarm();
                        // Touch the loaned sample's memory too.
                        if let Some(s) = loaned.as_mut() {
                            s.payload_mut().t_command_ns = 0;
                        }
                    }
                    let t = ticker.wait();
                    self.wake.record(t.lateness_ns);
                    self.counters.skipped_periods += t.skipped;
                    (t.woke_ns, Some(t.deadline_ns))
                }
                Mode::Triggered => {
                    let _ = services::wait_events(listener, std::time::Duration::from_millis(100));
                    (rt::now_ns(), None)
                }
                Mode::Lockstep => (rt::now_ns(), None),
            };
            // 2. Drain to the newest frame.
            let frame = services::receive_latest(sensor).map_err(|x| e(&x))?;
            let t_taken = rt::now_ns();
            let Some(f) = frame else {
                if self.mode != Mode::Lockstep {
                    self.counters.stale_cycles += 1;
                    self.counters.cycles += 1;
                    // The plant has gone: stop after 1000 cycles without frames (10 000 before
                    // the first frame arrives).
                    stale_run += 1;
                    if stale_run >= 1000 && (self.last_frame.is_some() || stale_run >= 10_000) {
                        break;
                    }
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
            stale_run = 0;
            if self.mode == Mode::Triggered {
                self.wake.record(wake_ns as i64 - f.t_sample_ns as i64);
            }
            let outcome = self.cycle(&f, t_taken);
            let t_stepped = rt::now_ns();
            let mut end = false;
            match outcome {
                Cycle::Sent { end_of_run } => {
                    end = end_of_run;
                    self.command.t_command_ns = rt::now_ns();
                    // The command goes out in the sample loaned at the end of the last cycle.
                    let sample = match loaned.take() {
                        Some(s) => s,
                        None => services::loan(command, &self.command).map_err(|x| e(&x))?,
                    };
                    services::send_loaned(sample, &self.command).map_err(|x| e(&x))?;
                    // Compute time ends when the command is out; telemetry follows it.
                    let t_sent = rt::now_ns();
                    self.telemetry.t_wake_ns = wake_ns;
                    self.telemetry.t_command_ns = t_sent;
                    services::send_copy(telemetry, &self.telemetry).map_err(|x| e(&x))?;
                    // Loan the next command's sample now, outside the next cycle's compute time.
                    loaned = Some(services::loan(command, &self.command).map_err(|x| e(&x))?);
                    self.loans += 2;
                    self.compute.record(t_sent as i64 - t_taken as i64);
                    self.step_time.record(t_stepped as i64 - t_taken as i64);
                    self.age.record(t_sent as i64 - f.t_sample_ns as i64);
                    if t_sent > f.t_sample_ns + self.budget_ns && self.mode != Mode::Lockstep {
                        self.counters.deadline_misses += 1;
                    }
                    if let Some(d) = deadline_ns
                        && t_sent > d + period_ns
                    {
                        self.counters.overruns += 1;
                    }
                }
                Cycle::Rejected => {}
            }
            self.counters.cycles += 1;
            idle_since = rt::now_ns();
            if end {
                break;
            }
        }
        Ok(self.summary())
    }

    /// The summary so far.
    pub fn summary(&self) -> ControllerSummary {
        ControllerSummary {
            mode: self.mode,
            counters: self.counters,
            wake_lateness: self.wake.percentiles(),
            compute: self.compute.percentiles(),
            pipeline_step: self.step_time.percentiles(),
            sample_age: self.age.percentiles(),
            rejections: *self.validator.counts(),
            input_tripped: self.validator.tripped(),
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
