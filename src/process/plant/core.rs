//! The plant's core: the simulated P1 rig, the injected faults and the command watchdog, one
//! period at a time. No iceoryx2, no clock: every instant is an argument, and what to publish
//! or apply is returned to the shell ([`super::Plant`]).
//!
//! A period, in order: [`PlantCore::sample`] (the sensor frame of sample k, faults applied),
//! then for each command frame received while waiting [`PlantCore::offer`] (is it the answer?
//! apply it), [`PlantCore::missed`] if none came in time, and [`PlantCore::end_period`] (the
//! watchdog, then the command zero-order-held over `[t_k, t_{k+1})`). All four run on the
//! real-time path: no allocation, no system call.

use crate::config::io_nodes::PlantSettings;
use crate::config::realtime::Mode;
use crate::faults::{Publish, SensorFaults};
use crate::model::p1::P1Rig;
use crate::safety::CommandWatchdog;
use crate::wire::{
    CommandFrame, ControllerState, LAYOUT_VERSION, MAX_AXES, STATUS_END_OF_RUN,
    STATUS_SAFE_COMMAND_LATCHED, STATUS_SIMULATED, SensorFrame,
};

/// What a command frame offered to [`PlantCore::offer`] was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Offered {
    /// Not the answer to the current sample (another `seq`, e.g. [`crate::wire::NO_SAMPLE`],
    /// or another layout): ignored, keep waiting.
    Ignored,
    /// A Running controller's finite command for this sample: applied, fresh for the watchdog.
    Fresh,
    /// An answer from a controller that is not Running (or not finite): the plant's safe
    /// command applies.
    Safe,
}

/// The counters of a run so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlantCounts {
    /// Samples published.
    pub published: u64,
    /// Samples whose command did not arrive in time.
    pub late: u64,
    /// Samples answered by a controller that was not Running.
    pub not_running: u64,
    /// Longest time from the last fresh command to the watchdog latching \[ns\].
    pub watchdog_worst_ns: u64,
    /// Commands applied that were not finite or outside ±`u_max_v`.
    pub bad: u64,
}

/// The plant without its ports: the rig, its faults and its watchdog.
#[derive(Clone, Debug)]
pub struct PlantCore {
    lockstep: bool,
    samples: u64,
    ts: f64,
    safe_u: f64,
    u_max: [f64; MAX_AXES],
    /// One simulated rig per axis (`run.axes`, each with its own payload and noise seed).
    rigs: Vec<P1Rig>,
    faults: SensorFaults,
    watchdog: CommandWatchdog,
    frame: SensorFrame,
    y_true: [f64; MAX_AXES],
    u_v: [f64; MAX_AXES],
    fresh: bool,
    last_fresh_ns: u64,
    counts: PlantCounts,
}

impl PlantCore {
    /// A core for `samples` samples. Not real-time (it builds the rig).
    pub fn new(s: &PlantSettings, samples: u64) -> Self {
        let rigs: Vec<P1Rig> = s
            .rigs
            .iter()
            .take(MAX_AXES)
            .map(|(p, seed)| P1Rig::new(*p, s.sample_period_s, *seed))
            .collect();
        let mut frame = SensorFrame::zeroed();
        frame.axis_count = rigs.len() as u32;
        let mut u_max = [0.0; MAX_AXES];
        for (m, v) in u_max.iter_mut().zip(&s.u_max_v) {
            *m = *v;
        }
        Self {
            lockstep: s.mode == Mode::Lockstep,
            samples,
            ts: s.sample_period_s,
            safe_u: s.safe_command_v,
            u_max,
            rigs,
            faults: SensorFaults::new(&s.faults, s.sample_period_s),
            watchdog: CommandWatchdog::new(s.watchdog_periods),
            frame,
            y_true: [0.0; MAX_AXES],
            u_v: [0.0; MAX_AXES],
            fresh: false,
            last_fresh_ns: 0,
            counts: PlantCounts::default(),
        }
    }

    /// The run starts at `now_ns` (the watchdog's worst case counts from here until the first
    /// fresh command). Real-time path.
    pub fn start(&mut self, now_ns: u64) {
        self.last_fresh_ns = now_ns;
    }

    /// Sample `k`, taken at `t_sample_ns`: fill the sensor frame (true state plus the rig's
    /// noise; simulated, end of run on the last sample, the watchdog's latch) and apply the
    /// faults. Returns when to publish [`PlantCore::frame`]; a frame not withheld counts as
    /// published. Real-time path.
    pub fn sample(&mut self, k: u64, t_sample_ns: u64) -> Publish {
        let f = &mut self.frame;
        f.layout_version = LAYOUT_VERSION;
        f.axis_count = self.rigs.len() as u32;
        f.seq = k;
        f.t_sample_ns = t_sample_ns;
        let status = STATUS_SIMULATED
            | if k + 1 == self.samples {
                STATUS_END_OF_RUN
            } else {
                0
            }
            | if self.watchdog.latched() {
                STATUS_SAFE_COMMAND_LATCHED
            } else {
                0
            };
        for (i, rig) in self.rigs.iter_mut().enumerate() {
            let z = rig.measure();
            let a = &mut f.axes[i];
            a.y_m = z.y_m;
            a.p_l_pa = z.p_l_pa;
            a.v_e_v = z.v_e_v;
            a.status = status;
            self.y_true[i] = rig.state()[0];
        }
        self.fresh = false;
        let publish = self.faults.apply(k, &mut self.frame);
        if publish != Publish::Never {
            self.counts.published += 1;
        }
        publish
    }

    /// The sensor frame of the current sample (after the faults).
    pub fn frame(&self) -> &SensorFrame {
        &self.frame
    }

    /// A command frame received at `now_ns` while waiting for the answer to the current
    /// sample. The answer is the frame whose `sample_seq` is this sample's `seq` (as
    /// published, faults included), or the controller's last frame (Stopped, which may have
    /// overwritten the answer in the latest-value buffer). A Running controller's finite
    /// command is applied and is fresh; any other answer gets the plant's safe command now.
    /// Real-time path.
    pub fn offer(&mut self, c: &CommandFrame, now_ns: u64) -> Offered {
        if c.layout_version != LAYOUT_VERSION
            || (c.sample_seq != self.frame.seq
                && c.controller_state != ControllerState::Stopped as u32)
        {
            return Offered::Ignored;
        }
        let n = self.rigs.len();
        let running = c.controller_state == ControllerState::Running as u32
            && c.axis_count as usize == n
            && c.axes[..n].iter().all(|a| a.u_v.is_finite());
        if running {
            for (u, a) in self.u_v.iter_mut().zip(&c.axes[..n]) {
                *u = a.u_v;
            }
            self.fresh = true;
            self.last_fresh_ns = now_ns;
            Offered::Fresh
        } else {
            self.u_v = [self.safe_u; MAX_AXES];
            self.counts.not_running += 1;
            Offered::Safe
        }
    }

    /// No answer came in time (timer and triggered modes; lockstep ends the run instead): the
    /// previous command is held. Real-time path.
    pub fn missed(&mut self) {
        self.counts.late += 1;
    }

    /// End the period at `now_ns`: the watchdog (no fresh command for `watchdog_periods`
    /// periods → the safe command, latched and flagged in the next frames, until a Running
    /// controller answers again; lockstep has no clock, so its periods always count as
    /// fresh), then step the rig with the command. Returns the `plant_trace.csv` row
    /// ([`super::PLANT_COLS`]). Real-time path.
    pub fn end_period(&mut self, k: u64, now_ns: u64) -> [f64; 5] {
        let trips = self.watchdog.trips();
        if self.watchdog.period(self.fresh || self.lockstep) {
            self.u_v = [self.safe_u; MAX_AXES];
            if self.watchdog.trips() > trips {
                self.counts.watchdog_worst_ns = self
                    .counts
                    .watchdog_worst_ns
                    .max(now_ns.saturating_sub(self.last_fresh_ns));
            }
        }
        let n = self.rigs.len();
        for (u, m) in self.u_v[..n].iter().zip(&self.u_max) {
            if !(u.is_finite() && u.abs() <= *m) {
                self.counts.bad += 1;
            }
        }
        let row = [
            k as f64,
            k as f64 * self.ts,
            self.y_true[0],
            self.u_v[0],
            f64::from(u8::from(self.watchdog.latched())),
        ];
        for (rig, u) in self.rigs.iter_mut().zip(&self.u_v) {
            rig.step(*u);
        }
        row
    }

    /// Axes simulated.
    pub fn axes(&self) -> usize {
        self.rigs.len()
    }

    /// The command applied to axis `i` in the last period (or to be applied) \[V\].
    pub fn u_applied_v(&self, i: usize) -> f64 {
        self.u_v.get(i).copied().unwrap_or(0.0)
    }

    /// The true position of axis `i` at the current sample \[m\].
    pub fn y_true_m(&self, i: usize) -> f64 {
        self.y_true.get(i).copied().unwrap_or(0.0)
    }

    /// The watchdog.
    pub fn watchdog(&self) -> &CommandWatchdog {
        &self.watchdog
    }

    /// Frames a fault changed or withheld so far.
    pub fn faults_injected(&self) -> u64 {
        self.faults.injected()
    }

    /// The counters so far.
    pub fn counts(&self) -> PlantCounts {
        self.counts
    }
}
