//! The controller's state machine (docs/design.md §4).
//!
//! `Starting → Armed → Running → SafeHold(reason, latched) → Armed → …`
//!
//! When it runs: the controller's loop reports every cycle to it — a cycle without a new
//! sensor frame ([`Supervisor::on_stale_cycle`]), a refused frame ([`Supervisor::on_rejected`]),
//! a valid one ([`Supervisor::on_valid_frame`], which says what to do with it), a fault found
//! while computing ([`Supervisor::trip`]), whether the cycle overran
//! ([`Supervisor::on_overrun`]) — and forwards operator requests read at the cycle boundary
//! ([`Supervisor::request_rearm`], [`Supervisor::request_stop`]). Pure: no I/O, no clock, no
//! allocation; time is counted in cycles.
//!
//! What belongs here: which state the loop is in and why, the thresholds of the stale and
//! overrun detectors, the latch, re-arming and the record of transitions. What does not: the
//! frame checks ([`crate::safety::validate`]), the limits' arithmetic
//! ([`AxisLimits::check_measurement`], [`AxisLimits::check_command`]), and what the loop
//! publishes in each state (always the safe command outside `Running`).

use serde::Serialize;

use super::validate::AxisLimits;
use crate::model::eha::Measurement;
use crate::wire::{ControllerState, FaultCode};

/// The thresholds of the state machine, in cycles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorConfig {
    /// Cycles in a row without a new `seq` that trip [`FaultCode::SensorStale`] (≥ 1).
    pub stale_after_cycles: u32,
    /// Overruns in a row that trip [`FaultCode::Overruns`] (≥ 1).
    pub overrun_trip_after: u32,
    /// Cycles in SafeHold after which it re-arms by itself; 0 = never (explicit re-arm only).
    /// Never after [`FaultCode::OperatorStop`].
    pub auto_rearm_after_cycles: u64,
}

/// What the loop must do with a valid frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Publish the safe command; the pipelines do not see the frame.
    Hold,
    /// Leave `Armed` for `Running` on this frame: (re-)initialise the observers from it and
    /// start the reference, then step. `first` is the first start of this process.
    Start {
        /// The first start since the process began.
        first: bool,
    },
    /// Step the pipelines and publish their command.
    Run,
}

/// One state change, for the summary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Transition {
    /// The loop cycle it happened in.
    pub cycle: u64,
    /// `seq` of the last sensor frame taken (valid or not) when it happened.
    pub sample_seq: u64,
    /// The state before.
    pub from: StateName,
    /// The state after.
    pub to: StateName,
    /// The SafeHold reason (entering SafeHold), otherwise `none`.
    pub fault: FaultCode,
}

/// [`ControllerState`] for serialising.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StateName {
    /// See [`ControllerState::Starting`].
    Starting,
    /// See [`ControllerState::Armed`].
    Armed,
    /// See [`ControllerState::Running`].
    Running,
    /// See [`ControllerState::SafeHold`].
    SafeHold,
    /// See [`ControllerState::Stopped`].
    Stopped,
}

impl From<ControllerState> for StateName {
    fn from(s: ControllerState) -> Self {
        match s {
            ControllerState::Starting => Self::Starting,
            ControllerState::Armed => Self::Armed,
            ControllerState::Running => Self::Running,
            ControllerState::SafeHold => Self::SafeHold,
            ControllerState::Stopped => Self::Stopped,
        }
    }
}

/// Transitions kept for the summary (the first ones; later ones are only counted).
pub const TRANSITION_LOG: usize = 64;

/// Counters of the state machine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct SupervisorCounters {
    /// State transitions.
    pub state_changes: u64,
    /// Entries into SafeHold.
    pub safe_holds: u64,
    /// Re-arms (operator and automatic).
    pub rearms: u64,
    /// Of those, automatic.
    pub auto_rearms: u64,
}

/// The state machine.
#[derive(Clone, Copy, Debug)]
pub struct Supervisor {
    cfg: SupervisorConfig,
    state: ControllerState,
    fault: FaultCode,
    stale_run: u32,
    overrun_run: u32,
    held_cycles: u64,
    ever_ran: bool,
    sample_seq: u64,
    counters: SupervisorCounters,
    log: [Option<Transition>; TRANSITION_LOG],
    logged: usize,
    changed: bool,
    rearmed: bool,
}

impl Supervisor {
    /// A state machine in `Starting`.
    pub fn new(cfg: SupervisorConfig) -> Self {
        Self {
            cfg,
            state: ControllerState::Starting,
            fault: FaultCode::None,
            stale_run: 0,
            overrun_run: 0,
            held_cycles: 0,
            ever_ran: false,
            sample_seq: 0,
            counters: SupervisorCounters::default(),
            log: [None; TRANSITION_LOG],
            logged: 0,
            changed: false,
            rearmed: false,
        }
    }

    /// The state now.
    pub fn state(&self) -> ControllerState {
        self.state
    }

    /// The latched SafeHold reason, or the last one after a re-arm (`None` before any).
    pub fn fault(&self) -> FaultCode {
        self.fault
    }

    /// The counters.
    pub fn counters(&self) -> &SupervisorCounters {
        &self.counters
    }

    /// The first [`TRANSITION_LOG`] transitions.
    pub fn transitions(&self) -> impl Iterator<Item = &Transition> {
        self.log.iter().flatten()
    }

    /// True once after every re-arm (the loop then forgets the input's old sequence).
    pub fn take_rearmed(&mut self) -> bool {
        std::mem::take(&mut self.rearmed)
    }

    /// True once after every state change (publish a status frame then).
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    fn go(&mut self, to: ControllerState, fault: FaultCode, cycle: u64) {
        if to == self.state {
            return;
        }
        if self.logged < TRANSITION_LOG {
            self.log[self.logged] = Some(Transition {
                cycle,
                sample_seq: self.sample_seq,
                from: self.state.into(),
                to: to.into(),
                fault,
            });
            self.logged += 1;
        }
        self.counters.state_changes += 1;
        self.state = to;
        self.changed = true;
    }

    /// The services are open: `Starting → Armed`.
    pub fn connected(&mut self, cycle: u64) {
        if self.state == ControllerState::Starting {
            self.go(ControllerState::Armed, FaultCode::None, cycle);
        }
    }

    /// Enter SafeHold with `fault`, latched, from `Armed` or `Running`. In SafeHold the first
    /// reason stays; in `Starting` or `Stopped` nothing happens.
    pub fn trip(&mut self, fault: FaultCode, cycle: u64) {
        if matches!(
            self.state,
            ControllerState::Armed | ControllerState::Running
        ) {
            self.fault = fault;
            self.held_cycles = 0;
            self.counters.safe_holds += 1;
            self.go(ControllerState::SafeHold, fault, cycle);
        }
    }

    /// A cycle without a new sensor frame. Only a Running loop trips on staleness (an Armed
    /// one is waiting for its first frames anyway).
    pub fn on_stale_cycle(&mut self, cycle: u64) {
        self.stale_run = self.stale_run.saturating_add(1);
        self.tick_hold(cycle);
        if self.state == ControllerState::Running && self.stale_run >= self.cfg.stale_after_cycles {
            self.trip(FaultCode::SensorStale, cycle);
        }
    }

    /// A frame with `seq` was refused; `tripped` says the validator has seen `trip_after` in a
    /// row. A refused frame is not a stale cycle (something arrived), but neither is it fresh.
    pub fn on_rejected(&mut self, seq: u64, tripped: bool, cycle: u64) {
        self.sample_seq = seq;
        self.stale_run = 0;
        self.tick_hold(cycle);
        if tripped && self.state == ControllerState::Running {
            self.trip(FaultCode::SensorInvalid, cycle);
        }
    }

    /// A valid frame with `seq`: what to do with it.
    pub fn on_valid_frame(&mut self, seq: u64, cycle: u64) -> Action {
        self.sample_seq = seq;
        self.stale_run = 0;
        self.tick_hold(cycle);
        match self.state {
            ControllerState::Armed => {
                let first = !self.ever_ran;
                self.ever_ran = true;
                self.go(ControllerState::Running, FaultCode::None, cycle);
                Action::Start { first }
            }
            ControllerState::Running => Action::Run,
            _ => Action::Hold,
        }
    }

    /// Whether this cycle overran (its command went out after the next period began).
    pub fn on_overrun(&mut self, overran: bool, cycle: u64) {
        self.overrun_run = if overran {
            self.overrun_run.saturating_add(1)
        } else {
            0
        };
        if self.overrun_run >= self.cfg.overrun_trip_after {
            self.trip(FaultCode::Overruns, cycle);
        }
    }

    /// Counts cycles in SafeHold and re-arms automatically when configured.
    fn tick_hold(&mut self, cycle: u64) {
        if self.state != ControllerState::SafeHold {
            return;
        }
        self.held_cycles += 1;
        let after = self.cfg.auto_rearm_after_cycles;
        if after > 0 && self.held_cycles >= after && self.fault != FaultCode::OperatorStop {
            self.counters.auto_rearms += 1;
            self.rearm(cycle);
        }
    }

    fn rearm(&mut self, cycle: u64) {
        self.counters.rearms += 1;
        self.rearmed = true;
        self.stale_run = 0;
        self.overrun_run = 0;
        self.go(ControllerState::Armed, FaultCode::None, cycle);
    }

    /// The operator's re-arm: `SafeHold → Armed` (the next valid frame starts the loop with
    /// re-initialised observers). Returns whether it was in SafeHold.
    pub fn request_rearm(&mut self, cycle: u64) -> bool {
        if self.state == ControllerState::SafeHold {
            self.rearm(cycle);
            true
        } else {
            false
        }
    }

    /// The operator's stop: SafeHold with [`FaultCode::OperatorStop`].
    pub fn request_stop(&mut self, cycle: u64) {
        self.trip(FaultCode::OperatorStop, cycle);
    }

    /// The process is ending: `Stopped`.
    pub fn stop(&mut self, cycle: u64) {
        self.go(ControllerState::Stopped, FaultCode::None, cycle);
    }
}

impl AxisLimits {
    /// The fault a measurement of this axis trips, if any (docs/design.md §4 "limit exceeded").
    pub fn check_measurement(&self, z: &Measurement) -> Option<FaultCode> {
        if !(self.y_min_m..=self.y_max_m).contains(&z.y_m) {
            Some(FaultCode::PositionLimit)
        } else if z.p_l_pa.abs() > self.p_l_abs_max_pa {
            Some(FaultCode::PressureLimit)
        } else {
            None
        }
    }

    /// The fault a computed command trips, if any: outside ±`u_abs_max_v` or not finite.
    pub fn check_command(&self, u_v: f64) -> Option<FaultCode> {
        if u_v.abs() <= self.u_abs_max_v {
            None
        } else {
            Some(FaultCode::CommandLimit)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: SupervisorConfig = SupervisorConfig {
        stale_after_cycles: 3,
        overrun_trip_after: 2,
        auto_rearm_after_cycles: 0,
    };

    fn running() -> Supervisor {
        let mut s = Supervisor::new(CFG);
        s.connected(0);
        assert_eq!(s.on_valid_frame(0, 1), Action::Start { first: true });
        s
    }

    #[test]
    fn starting_armed_running_on_the_first_valid_frame() {
        let mut s = Supervisor::new(CFG);
        assert_eq!(s.state(), ControllerState::Starting);
        assert_eq!(s.on_valid_frame(0, 0), Action::Hold, "not before connected");
        s.connected(0);
        assert_eq!(s.state(), ControllerState::Armed);
        for c in 0..10 {
            s.on_stale_cycle(c);
        }
        assert_eq!(
            s.state(),
            ControllerState::Armed,
            "Armed waits, never stale"
        );
        assert_eq!(s.on_valid_frame(0, 11), Action::Start { first: true });
        assert_eq!(s.on_valid_frame(1, 12), Action::Run);
        assert_eq!(s.counters().state_changes, 2);
    }

    #[test]
    fn stale_trips_after_exactly_n_cycles_and_latches() {
        let mut s = running();
        s.on_stale_cycle(2);
        s.on_stale_cycle(3);
        assert_eq!(s.state(), ControllerState::Running);
        s.on_stale_cycle(4);
        assert_eq!(s.state(), ControllerState::SafeHold);
        assert_eq!(s.fault(), FaultCode::SensorStale);
        assert_eq!(
            s.on_valid_frame(5, 5),
            Action::Hold,
            "latched: fresh frames do not leave SafeHold"
        );
        assert!(s.request_rearm(6));
        assert_eq!(s.on_valid_frame(6, 7), Action::Start { first: false });
        assert_eq!(s.counters().rearms, 1);
        let t: Vec<_> = s.transitions().copied().collect();
        assert_eq!(t[2].fault, FaultCode::SensorStale);
        assert_eq!((t[2].cycle, t[2].to), (4, StateName::SafeHold));
    }

    #[test]
    fn invalid_overrun_and_operator_stop_trip() {
        let mut s = running();
        s.on_rejected(1, false, 2);
        assert_eq!(s.state(), ControllerState::Running);
        s.on_rejected(2, true, 3);
        assert_eq!(s.fault(), FaultCode::SensorInvalid);

        let mut s = running();
        s.on_overrun(true, 2);
        s.on_overrun(false, 3);
        s.on_overrun(true, 4);
        assert_eq!(s.state(), ControllerState::Running, "not in a row");
        s.on_overrun(true, 5);
        assert_eq!(s.fault(), FaultCode::Overruns);

        let mut s = running();
        s.request_stop(2);
        assert_eq!(s.fault(), FaultCode::OperatorStop);
        s.trip(FaultCode::PositionLimit, 3);
        assert_eq!(s.fault(), FaultCode::OperatorStop, "the first reason stays");
        assert!(!running().request_rearm(3), "re-arm only from SafeHold");
    }

    #[test]
    fn auto_rearm_after_the_configured_cycles_but_never_after_an_operator_stop() {
        let cfg = SupervisorConfig {
            auto_rearm_after_cycles: 5,
            ..CFG
        };
        let mut s = Supervisor::new(cfg);
        s.connected(0);
        s.on_valid_frame(0, 1);
        s.trip(FaultCode::PressureLimit, 2);
        for c in 3..7 {
            assert_eq!(s.on_valid_frame(c, c), Action::Hold);
        }
        assert_eq!(s.on_valid_frame(7, 7), Action::Start { first: false });
        assert_eq!(s.counters().auto_rearms, 1);
        s.request_stop(8);
        for c in 9..100 {
            assert_eq!(s.on_valid_frame(c, c), Action::Hold);
        }
        assert_eq!(s.state(), ControllerState::SafeHold);
    }

    #[test]
    fn limits() {
        let l = AxisLimits::default();
        let z = |y_m, p_l_pa| Measurement {
            y_m,
            p_l_pa,
            v_e_v: 0.0,
        };
        assert_eq!(l.check_measurement(&z(0.0, 0.0)), None);
        assert_eq!(
            l.check_measurement(&z(0.195, 0.0)),
            Some(FaultCode::PositionLimit)
        );
        assert_eq!(
            l.check_measurement(&z(0.0, -9.6e6)),
            Some(FaultCode::PressureLimit)
        );
        assert_eq!(l.check_command(9.99), None);
        assert_eq!(l.check_command(-10.01), Some(FaultCode::CommandLimit));
        assert_eq!(l.check_command(f64::NAN), Some(FaultCode::CommandLimit));
    }
}
