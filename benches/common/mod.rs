//! Shared setup of the `observer_step` and `instructions` benches: the `p1-tuned` preset, a
//! pre-recorded measurement sequence of the simulated P1 rig, and observers and rigs warmed
//! up to the start of the timed window. Nothing here is timed or counted.
//!
//! The recording replays what `ehactl::sim::observers::run` does: the rig is driven by the
//! preset's excitation `cfg.input.command_v(t, z.y_m)` (its drift loop reads the *measured*
//! position), and sample `k ≥ 1` is the pair `(z_k, u_{k−1})` the observer consumes at `t_k`.

#![allow(dead_code)] // each bench uses its own subset

use std::path::Path;

use ehactl::config::observers::ObserverStudyConfig;
use ehactl::model::eha::Measurement;
use ehactl::model::p1::P1Rig;
use ehactl::observer::{EhaObserver, Form};

/// The preset the benches run.
pub const PRESET: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/config/p1-tuned.toml"));

/// Samples before the timed window: the 2 s transient of the preset (initial error, gain
/// adaptation), so the window is the observer's steady-state work.
pub const WARMUP: usize = 2000;

/// Length of the timed window (a power of two), 4.096 s of the run.
pub const WINDOW: usize = 4096;

/// The three variants, in the study's order.
pub const VARIANTS: [&str; 3] = ["hsmo", "ahsmo", "aplus"];

/// `p1-tuned.toml` as it is.
pub fn preset() -> ObserverStudyConfig {
    ehactl::config::from_str(Path::new("config/p1-tuned.toml"), PRESET)
        .unwrap_or_else(|e| panic!("config/p1-tuned.toml does not parse: {e}"))
}

/// `p1-tuned.toml` with the observer reading set to `form`.
pub fn config(form: Form) -> ObserverStudyConfig {
    let mut cfg = preset();
    cfg.observer.form = form;
    cfg
}

/// The reading's name as used in the bench ids.
pub fn form_name(form: Form) -> &'static str {
    match form {
        Form::Differentiator => "differentiator",
        Form::Model => "model",
    }
}

/// One observer input: the measurement `z_k` and the command applied during `[t_{k−1}, t_k)`.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// `z_k`.
    pub z: Measurement,
    /// `u_{k−1}` [V].
    pub u_applied_v: f64,
}

/// A recorded run of the rig.
#[derive(Clone, Debug)]
pub struct Recording {
    /// The first measurement, `z_0`, which the observers are initialised on.
    pub z0: Measurement,
    /// `samples[k − 1]` is what the observer is fed at `t_k`, `k = 1 … n`.
    pub samples: Vec<Sample>,
    /// The rig at the start of the timed window (after `WARMUP` periods).
    pub rig_at_window: P1Rig,
}

impl Recording {
    /// The timed window, `WINDOW` samples after the warm-up.
    pub fn window(&self) -> &[Sample] {
        &self.samples[WARMUP..WARMUP + WINDOW]
    }

    /// The warm-up samples.
    pub fn warmup(&self) -> &[Sample] {
        &self.samples[..WARMUP]
    }
}

/// Record `WARMUP + WINDOW` periods of the rig as `run` drives it.
pub fn record(cfg: &ObserverStudyConfig) -> Recording {
    let ts = cfg.run.sample_period_s;
    let mut rig = P1Rig::new(cfg.plant, ts, cfg.run.seed);
    let z0 = rig.measure();
    let mut z = z0;
    let mut samples = Vec::with_capacity(WARMUP + WINDOW);
    let mut rig_at_window = None;
    for k in 0..WARMUP + WINDOW {
        if k == WARMUP {
            rig_at_window = Some(rig.clone());
        }
        let u = cfg.input.command_v(k as f64 * ts, z.y_m);
        rig.step(u);
        z = rig.measure();
        samples.push(Sample { z, u_applied_v: u });
    }
    Recording {
        z0,
        samples,
        rig_at_window: rig_at_window.expect("WINDOW > 0"),
    }
}

/// An observer of `variant` set up as `run` sets it up at t = 0: initialised on `z_0`, then
/// offset by the preset's initial error.
pub fn fresh_observer(cfg: &ObserverStudyConfig, variant: &str, rec: &Recording) -> EhaObserver {
    let v = cfg
        .variants
        .iter()
        .into_iter()
        .find(|(name, _)| *name == variant)
        .unwrap_or_else(|| panic!("no variant {variant}"))
        .1;
    let mut obs = EhaObserver::new(cfg.observer_params(v), &rec.z0);
    let e = cfg.observer.initial_error;
    obs.offset_outputs(&Measurement {
        y_m: e.y_m,
        p_l_pa: e.p_l_pa,
        v_e_v: e.v_e_v,
    });
    obs
}

/// [`fresh_observer`] stepped through the warm-up: the state at the start of the window.
pub fn warmed_observer(cfg: &ObserverStudyConfig, variant: &str, rec: &Recording) -> EhaObserver {
    let mut obs = fresh_observer(cfg, variant, rec);
    for s in rec.warmup() {
        obs.step(&s.z, s.u_applied_v)
            .expect("recorded samples are finite");
    }
    obs
}

/// What the observer does over a run of samples, so a bench can say which path it measured.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepStats {
    /// Samples at which at least one channel's gain `M` changed (its roots are recomputed).
    pub gain_changes: usize,
    /// Samples the observer reported a diverged channel.
    pub diverged: usize,
}

/// Step a copy of `obs` through `samples` and count what happened.
pub fn step_stats(obs: &EhaObserver, samples: &[Sample]) -> StepStats {
    let mut o = *obs;
    let mut st = StepStats::default();
    let mut gains = o.estimate().gains;
    for s in samples {
        let e = o
            .step(&s.z, s.u_applied_v)
            .expect("recorded samples are finite");
        if e.gains != gains {
            st.gain_changes += 1;
            gains = e.gains;
        }
        if e.diverged.is_some() {
            st.diverged += 1;
        }
    }
    st
}

/// The closed-loop preset the pipeline benches run (the default the real-time loop runs).
pub const RIG: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/config/rig.toml"));

/// One pipeline input: the sample, the reference and the command applied over the last period.
#[derive(Clone, Copy, Debug)]
pub struct LoopSample {
    /// `z_k`.
    pub z: Measurement,
    /// The reference at `t_k`.
    pub r: ehactl::control::reference::RefSample,
    /// `u_{k−1}` [V].
    pub u_applied_v: f64,
}

/// The closed loop of `config/rig.toml` recorded: the pipeline as it is at the start of the
/// window (after `WARMUP` periods) and the `WINDOW` inputs it then sees.
pub fn record_loop() -> (ehactl::pipeline::AxisPipeline, Vec<LoopSample>) {
    use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
    let cfg: ClosedLoopConfig = ehactl::config::from_str(Path::new("config/rig.toml"), RIG)
        .unwrap_or_else(|e| panic!("config/rig.toml does not parse: {e}"));
    let PlantConfig::P1(p) = cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    let ts = cfg.run.sample_period_s;
    let reference = cfg
        .reference
        .build(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config")))
        .unwrap();
    let mut rig = P1Rig::new(p, ts, cfg.run.seed);
    let mut z = rig.measure();
    let v = &cfg.variants()[0];
    let mut pipe = ehactl::pipeline::AxisPipeline::new(
        cfg.observer_params().unwrap(),
        cfg.controller_for(v),
        cfg.mapping,
        &z,
    );
    let mut u = 0.0;
    let mut at_window = pipe;
    let mut window = Vec::with_capacity(WINDOW);
    for k in 0..WARMUP + WINDOW {
        if k == WARMUP {
            at_window = pipe;
        }
        let r = reference.at(k as f64 * ts);
        if k >= WARMUP {
            window.push(LoopSample {
                z,
                r,
                u_applied_v: u,
            });
        }
        u = pipe.step(&z, &r, u).control.u_v;
        rig.step(u);
        z = rig.measure();
    }
    (at_window, window)
}
