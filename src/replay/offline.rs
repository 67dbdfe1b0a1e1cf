//! The controller's pipeline run offline over recorded samples: pure, no I/O, no clock.
//!
//! [`OfflineRunner::step`] takes one sample `(y, P_L, v_e, u_applied)` per sample period and
//! steps the same [`AxisPipeline`] the controller steps, built from the controller's own
//! settings ([`CoreSettings`]). Two choices make it a replay of the rig rather than a new
//! closed loop:
//!
//! * the command fed to the observer as `u_{k−1}` is the one the rig **recorded** as applied
//!   after the previous sample, not the command this pipeline computed (the rig responded to
//!   what it applied);
//! * the first sample initialises exactly as the controller's first start at sample 0: the
//!   pipeline built on that sample's measurement, stepped with `u_{−1} = 0`, the reference at
//!   `k·T_s` with `k = 0` on the first replayed sample.
//!
//! So a log written from a `sim closed-loop` run of the same config gives back that run's
//! commands (to the rounding of the log's units).

use crate::config::controller::CoreSettings;
use crate::control::reference::RefSample;
use crate::model::eha::Measurement;
use crate::pipeline::{AxisPipeline, AxisTelemetry};

/// One sample period's input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayInput {
    /// Measured position `y` \[m\].
    pub y_m: f64,
    /// Measured load pressure `P_L` \[Pa\].
    pub p_l_pa: f64,
    /// Measured spool signal `v_e` \[V\].
    pub v_e_v: f64,
    /// The command the rig applied after this sample \[V\].
    pub u_recorded_v: f64,
    /// The log's own reference `y_d` \[m\] (derivatives taken as zero), or `None` for the
    /// config's reference.
    pub reference_m: Option<f64>,
}

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReplayStep {
    /// The period index from the first replayed sample.
    pub k: u64,
    /// The reference's time `k·T_s` \[s\].
    pub t_s: f64,
    /// The reference used.
    pub reference: RefSample,
    /// The pipeline's telemetry (estimates, controller intermediates, our command).
    pub tel: AxisTelemetry,
    /// Our command \[V\].
    pub u_new_v: f64,
    /// The recorded one \[V\].
    pub u_recorded_v: f64,
    /// `u_new − u_recorded` \[V\].
    pub du_v: f64,
    /// The measurement is outside the controller's limits (it would have tripped).
    pub measurement_out_of_limits: bool,
    /// Our command is outside the controller's limits (it would have tripped).
    pub command_out_of_limits: bool,
}

/// The figures accumulated over a replay.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct ReplayScore {
    /// Sample periods stepped (held ones included).
    pub samples: u64,
    /// Of which held (the last good sample repeated).
    pub held_samples: u64,
    /// RMS of `u_new − u_recorded` \[V\].
    pub rms_command_difference_v: f64,
    /// Largest `|u_new − u_recorded|` \[V\].
    pub peak_command_difference_v: f64,
    /// The period index of that largest difference.
    pub peak_command_difference_k: u64,
    /// Largest `|u_recorded|` \[V\].
    pub peak_abs_recorded_command_v: f64,
    /// RMS of the logged tracking error `y − y_d` \[m\].
    pub rms_tracking_error_m: f64,
    /// RMS of `y − y_d` from `transient_s` after the first sample on \[m\] (`None` for a
    /// log shorter than that).
    pub rms_tracking_error_after_transient_m: Option<f64>,
    /// Largest `|y − y_d|` \[m\].
    pub peak_tracking_error_m: f64,
    /// RMS of `ŷ − y`, the position estimate against the logged position \[m\].
    pub rms_position_estimate_error_m: f64,
    /// Samples the observer rejected (the safe command was computed).
    pub observer_rejected_samples: u64,
    /// Samples whose measurement is outside the controller's `[safety]` limits.
    pub measurement_out_of_limits_samples: u64,
    /// Samples whose new command is outside the controller's limits.
    pub command_out_of_limits_samples: u64,
}

/// Sums behind a [`ReplayScore`].
#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    du2: f64,
    e2: f64,
    e2_after: f64,
    n_after: u64,
    ey2: f64,
}

/// The pipeline over a sequence of samples, one per period.
pub struct OfflineRunner<'a> {
    s: &'a CoreSettings,
    transient_s: f64,
    pipe: Option<AxisPipeline>,
    u_prev: f64,
    k: u64,
    score: ReplayScore,
    sums: Sums,
}

impl<'a> OfflineRunner<'a> {
    /// A runner with the controller's settings `s`; the tracking error after `transient_s`
    /// is scored apart.
    pub fn new(s: &'a CoreSettings, transient_s: f64) -> Self {
        Self {
            s,
            transient_s,
            pipe: None,
            u_prev: 0.0,
            k: 0,
            score: ReplayScore::default(),
            sums: Sums::default(),
        }
    }

    /// Step one period on `x`; `held` marks a repeated sample (it counts apart).
    pub fn step(&mut self, x: &ReplayInput, held: bool) -> ReplayStep {
        let z = Measurement {
            y_m: x.y_m,
            p_l_pa: x.p_l_pa,
            v_e_v: x.v_e_v,
        };
        let (k, dt) = (self.k, self.s.sample_period_s);
        let t_s = k as f64 * dt;
        let reference = match x.reference_m {
            Some(y_m) => RefSample {
                y_m,
                ..RefSample::default()
            },
            None => self.s.reference.at(t_s),
        };
        let (op, smc, map) = (self.s.observer[0], self.s.smc[0], self.s.mapping[0]);
        let pipe = self
            .pipe
            .get_or_insert_with(|| AxisPipeline::new(op, smc, map, &z));
        let tel = *pipe.step(&z, &reference, self.u_prev);
        self.u_prev = x.u_recorded_v;
        self.k += 1;
        let u_new_v = tel.control.u_v;
        let du_v = u_new_v - x.u_recorded_v;
        let limits = &self.s.limits[0];
        let step = ReplayStep {
            k,
            t_s,
            reference,
            tel,
            u_new_v,
            u_recorded_v: x.u_recorded_v,
            du_v,
            measurement_out_of_limits: limits.check_measurement(&z).is_some(),
            command_out_of_limits: limits.check_command(u_new_v).is_some(),
        };
        self.score_step(&step, x, held);
        step
    }

    fn score_step(&mut self, st: &ReplayStep, x: &ReplayInput, held: bool) {
        let (sc, su) = (&mut self.score, &mut self.sums);
        sc.samples += 1;
        sc.held_samples += u64::from(held);
        su.du2 += st.du_v * st.du_v;
        if st.du_v.abs() > sc.peak_command_difference_v {
            sc.peak_command_difference_v = st.du_v.abs();
            sc.peak_command_difference_k = st.k;
        }
        sc.peak_abs_recorded_command_v = sc.peak_abs_recorded_command_v.max(x.u_recorded_v.abs());
        let e = x.y_m - st.reference.y_m;
        su.e2 += e * e;
        if st.t_s >= self.transient_s {
            su.e2_after += e * e;
            su.n_after += 1;
        }
        sc.peak_tracking_error_m = sc.peak_tracking_error_m.max(e.abs());
        let ey = st.tel.x[0] - x.y_m;
        su.ey2 += ey * ey;
        sc.observer_rejected_samples += u64::from(st.tel.rejected.is_some());
        sc.measurement_out_of_limits_samples += u64::from(st.measurement_out_of_limits);
        sc.command_out_of_limits_samples += u64::from(st.command_out_of_limits);
    }

    /// The figures so far.
    pub fn score(&self) -> ReplayScore {
        let n = self.score.samples.max(1) as f64;
        let su = &self.sums;
        ReplayScore {
            rms_command_difference_v: (su.du2 / n).sqrt(),
            rms_tracking_error_m: (su.e2 / n).sqrt(),
            rms_tracking_error_after_transient_m: (su.n_after > 0)
                .then(|| (su.e2_after / su.n_after as f64).sqrt()),
            rms_position_estimate_error_m: (su.ey2 / n).sqrt(),
            ..self.score
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;
    use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig};
    use crate::config::controller::ControllerSettings;
    use crate::config::realtime::Mode;
    use crate::model::p1::P1Rig;

    /// Fed a `sim closed-loop` run's own samples and commands in SI (no unit conversion),
    /// the runner gives back that run's commands bit for bit.
    #[test]
    fn the_closed_loop_samples_give_back_its_commands_bit_for_bit() {
        let mut cfg: ClosedLoopConfig = crate::config::from_str(
            Path::new("config/rig.toml"),
            include_str!("../../config/rig.toml"),
        )
        .unwrap();
        cfg.run.duration_s = 2.0;
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let sim = crate::sim::closed_loop::run(&cfg, &base).unwrap();
        let u = sim.trace.col("default_u_v").unwrap();
        let s = ControllerSettings::from_config(&cfg, &base, Mode::Timer)
            .unwrap()
            .core;
        let PlantConfig::P1(p) = cfg.plant else {
            panic!("rig.toml is the P1 rig")
        };
        let mut rig = P1Rig::new(p, cfg.run.sample_period_s, cfg.run.seed);
        let mut runner = OfflineRunner::new(&s, cfg.run.transient_s);
        for (k, &u_k) in u.iter().enumerate() {
            let z = rig.measure();
            let st = runner.step(
                &ReplayInput {
                    y_m: z.y_m,
                    p_l_pa: z.p_l_pa,
                    v_e_v: z.v_e_v,
                    u_recorded_v: u_k,
                    reference_m: None,
                },
                false,
            );
            assert_eq!(st.u_new_v.to_bits(), u_k.to_bits(), "sample {k}");
            assert_eq!(st.k, k as u64);
            rig.step(u_k);
        }
        let sc = runner.score();
        assert_eq!(sc.samples, u.len() as u64);
        assert_eq!(sc.peak_command_difference_v, 0.0);
        assert!(sc.rms_position_estimate_error_m < 1e-4, "{sc:?}");
    }
}
