//! The per-axis cycle: A+HSMO observer, then NDO-SMC controller, as one pure,
//! allocation-free step `(sensor sample, reference) → command` (docs/design.md §2; docs/maths.md §4.1–4.2).
//!
//! The real-time loop, the offline simulation, the lockstep soak and log replay all call
//! [`AxisPipeline::step`], so the same inputs give bit-identical commands everywhere.
//!
//! Per tick (docs/maths.md §4.1):
//! 1. the observer takes the sample and the command applied during the last period;
//! 2. its estimates map onto the third-order position model (docs/maths.md §4.2):
//!    `x̂₃ = (A_p·P̂_L − b·ŷ̇)/m + LPF₁₀₀(φ̂₂)` (acceleration from the estimated pressure, with
//!    the friction estimate low-passed), `v̂_e0ᶠ = LPF₀.₅(φ̂₅/ω_nv²)`,
//!    `f̂ = −(b/m)·x̂₃ − ω̂_h²·x̂₂ + g_v(P̂_L)·v̂_e0ᶠ`, `g = k_e·g_v(P̂_L)`,
//!    `g_v(P) = 2βA_pk_q/(mV₀)·√(P_s − |P|)`;
//! 3. the controller computes `u`, saturated, and advances its NDO with it (anti-windup).
//!
//! The bias estimate is low-passed because `φ̂₅` contains `−ω²k_e·u_{k−1}`: fed back raw it
//! closes an algebraic loop of gain ≈ 1.03 (docs/maths.md §4.1 "critical pitfall").

use serde::{Deserialize, Serialize};

use crate::control::reference::RefSample;
use crate::control::{ControlInput, ControlOutput, NdoSmc, SmcParams};
use crate::model::eha::{EhaParams, Measurement, ix};
use crate::observer::{EhaObserver, HsmoEstimate, ObserverParams, Rejected};

/// How the observer's estimates feed the controller (docs/maths.md §4.1–4.2, §4.4).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MappingParams {
    /// Corner of the low-pass on `φ̂₂` in `x̂₃` [rad/s]. docs/maths.md §4.4: 100.
    pub friction_lpf_rad_s: f64,
    /// Corner of the low-pass on `φ̂₅/ω_nv²` [rad/s]. docs/maths.md §4.4: 0.5 (≤ 0.5–5).
    pub bias_lpf_rad_s: f64,
    /// Compensate the filtered spool bias in `f̂`. Default true.
    pub bias_compensation: bool,
}

impl Default for MappingParams {
    fn default() -> Self {
        Self {
            friction_lpf_rad_s: 100.0,
            bias_lpf_rad_s: 0.5,
            bias_compensation: true,
        }
    }
}

/// Everything one step produced (telemetry).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisTelemetry {
    /// The observer's estimate.
    pub observer: HsmoEstimate,
    /// `[x̂₁, x̂₂, x̂₃]` fed to the controller.
    pub x: [f64; 3],
    /// `LPF(φ̂₂)` [m/s²].
    pub friction_lpf_m_s2: f64,
    /// `v̂_e0ᶠ` \[V\].
    pub spool_bias_filtered_v: f64,
    /// `f̂` [m/s³].
    pub f_hat: f64,
    /// `g(x̂)` [m/s³/V].
    pub g_model: f64,
    /// The controller's intermediates, with the command `control.u_v`.
    pub control: ControlOutput,
    /// Set when the sample was rejected (the safe command was sent, no state changed).
    pub rejected: Option<Rejected>,
}

/// One axis: observer + controller.
#[derive(Clone, Copy, Debug)]
pub struct AxisPipeline {
    observer: EhaObserver,
    controller: NdoSmc,
    model: EhaParams,
    mapping: MappingParams,
    dt: f64,
    friction_lp: f64,
    bias_lp: f64,
    tel: AxisTelemetry,
}

impl AxisPipeline {
    /// A pipeline started on the measurement `z0`.
    pub fn new(
        observer: ObserverParams,
        controller: SmcParams,
        mapping: MappingParams,
        z0: &Measurement,
    ) -> Self {
        let dt = observer.sample_period_s;
        let obs = EhaObserver::new(observer, z0);
        Self {
            observer: obs,
            controller: NdoSmc::new(controller, dt),
            model: observer.nominal,
            mapping,
            dt,
            friction_lp: 0.0,
            bias_lp: 0.0,
            tel: AxisTelemetry {
                observer: *obs.estimate(),
                x: [z0.y_m, 0.0, 0.0],
                friction_lpf_m_s2: 0.0,
                spool_bias_filtered_v: 0.0,
                f_hat: 0.0,
                g_model: 0.0,
                control: ControlOutput::default(),
                rejected: None,
            },
        }
    }

    /// The observer.
    pub fn observer(&self) -> &EhaObserver {
        &self.observer
    }

    /// The last step's telemetry.
    pub fn telemetry(&self) -> &AxisTelemetry {
        &self.tel
    }

    /// Re-initialise the observer from `z` (gains back to `M(0)`) and restart the controller's
    /// NDO and filters (a re-arm).
    pub fn reinit(&mut self, z: &Measurement) {
        self.observer.reinit(z, true);
        self.friction_lp = 0.0;
        self.bias_lp = 0.0;
        self.controller.reset(0.0);
    }

    /// One cycle. `u_applied_prev_v` is the command that was really applied during the last
    /// period (the one this pipeline returned, or the safe command if something overrode it).
    #[inline]
    pub fn step(
        &mut self,
        z: &Measurement,
        r: &RefSample,
        u_applied_prev_v: f64,
    ) -> &AxisTelemetry {
        let est = match self.observer.step(z, u_applied_prev_v) {
            Ok(e) => *e,
            Err(why) => {
                let safe = self.controller.params().safe_command_v;
                self.tel.rejected = Some(why);
                self.tel.control = ControlOutput {
                    u_v: safe,
                    u_unsat_v: safe,
                    valid: false,
                    ..Default::default()
                };
                return &self.tel;
            }
        };
        let m = &self.model;
        let map = &self.mapping;
        let x = est.x_hat;
        // docs/maths.md §4.1 step 3: acceleration from the estimated pressure, plus the low-passed
        // friction estimate; the bias estimate low-passed hard.
        self.friction_lp +=
            self.dt * map.friction_lpf_rad_s * (est.phi_hat[ix::Y_DOT] - self.friction_lp);
        self.bias_lp += self.dt * map.bias_lpf_rad_s * (est.spool_bias_v - self.bias_lp);
        let inv_m = 1.0 / m.mass_kg;
        let x3 = (m.piston_area_m2 * x[ix::P_L] - m.viscous_n_s_per_m * x[ix::Y_DOT]) * inv_m
            + self.friction_lp;
        // docs/maths.md §4.2: the third-order model.
        let omega_h2 = m.hydraulic_stiffness_n_per_m() * inv_m;
        let g_v = m.hydraulic_capacitance_inv()
            * m.piston_area_m2
            * m.kq_m3_per_s_v_sqrt_pa
            * inv_m
            * m.paper_sqrt(x[ix::P_L]);
        let bias = if map.bias_compensation {
            self.bias_lp
        } else {
            0.0
        };
        let f_hat = -m.viscous_n_s_per_m * inv_m * x3 - omega_h2 * x[ix::Y_DOT] + g_v * bias;
        let g_model = m.ke_v_per_v * g_v;
        let xs = [x[ix::Y], x[ix::Y_DOT], x3];
        let control = self.controller.step(&ControlInput {
            x: xs,
            f_hat,
            g_model,
            reference: *r,
        });
        self.tel = AxisTelemetry {
            observer: est,
            x: xs,
            friction_lpf_m_s2: self.friction_lp,
            spool_bias_filtered_v: self.bias_lp,
            f_hat,
            g_model,
            control,
            rejected: None,
        };
        &self.tel
    }
}
