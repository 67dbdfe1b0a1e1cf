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

/// How a change of parameters while running is applied (docs/parameters.md, "bumpless").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RampRule {
    /// A change whose command at its first sample differs from the old parameters' command by
    /// more than this is ramped \[V\].
    pub max_step_v: f64,
    /// The ramp's length when one is needed, at least \[samples\] (the changed parameters'
    /// longest declared `ramp_s`).
    pub min_samples: u64,
    /// The longest ramp \[samples\].
    pub max_samples: u64,
}

/// `a + λ(b − a)`, exactly `a` when `a == b` (so unchanged fields stay bit-identical).
#[inline]
fn lerp(a: f64, b: f64, lambda: f64) -> f64 {
    if a == b { a } else { a + lambda * (b - a) }
}

/// `from`'s gains blended towards `to`'s by `λ ∈ [0, 1]`: every numeric field of the gain
/// laws, thresholds, caps and divergence limits; the rest is `to`'s (equal in a live change).
fn blend_observer(from: &ObserverParams, to: &ObserverParams, lambda: f64) -> ObserverParams {
    use crate::observer::GainLaw;
    let mut p = *to;
    for (g, (a, b)) in p.gains.iter_mut().zip(from.gains.iter().zip(&to.gains)) {
        g.m0 = lerp(a.m0, b.m0, lambda);
        g.m_max = lerp(a.m_max, b.m_max, lambda);
        g.delta = lerp(a.delta, b.delta, lambda);
        g.law = match (a.law, b.law) {
            (GainLaw::ConstantRate { rate_per_s: x }, GainLaw::ConstantRate { rate_per_s: y }) => {
                GainLaw::ConstantRate {
                    rate_per_s: lerp(x, y, lambda),
                }
            }
            (
                GainLaw::ErrorProportional { k_a_per_s: x },
                GainLaw::ErrorProportional { k_a_per_s: y },
            ) => GainLaw::ErrorProportional {
                k_a_per_s: lerp(x, y, lambda),
            },
            (_, law) => law,
        };
    }
    for (d, (a, b)) in p
        .divergence_limit
        .iter_mut()
        .zip(from.divergence_limit.iter().zip(&to.divergence_limit))
    {
        *d = lerp(*a, *b, lambda);
    }
    p
}

/// `from`'s controller blended towards `to` by `λ ∈ [0, 1]`: `K`, `η`, `D̄`, `L` and the NDO's
/// rates, the boundary layer's widths, thresholds and dwell; the rest is `to`'s.
fn blend_smc(from: &SmcParams, to: &SmcParams, lambda: f64) -> SmcParams {
    use crate::control::ndo::NdoGain;
    use crate::control::smc::BoundaryLayer;
    let mut p = *to;
    p.k_per_s = lerp(from.k_per_s, to.k_per_s, lambda);
    p.eta_m_s3 = lerp(from.eta_m_s3, to.eta_m_s3, lambda);
    p.d_bar_m_s3 = lerp(from.d_bar_m_s3, to.d_bar_m_s3, lambda);
    p.ndo_gain_per_s = lerp(from.ndo_gain_per_s, to.ndo_gain_per_s, lambda);
    if let (
        NdoGain::Adaptive {
            eta_per_s: e0,
            mu_per_s: m0,
        },
        NdoGain::Adaptive {
            eta_per_s: e1,
            mu_per_s: m1,
        },
    ) = (from.ndo, to.ndo)
    {
        p.ndo = NdoGain::Adaptive {
            eta_per_s: lerp(e0, e1, lambda),
            mu_per_s: lerp(m0, m1, lambda),
        };
    }
    p.boundary_layer = match (from.boundary_layer, to.boundary_layer) {
        (BoundaryLayer::Fixed { phi_m_s2: a }, BoundaryLayer::Fixed { phi_m_s2: b }) => {
            BoundaryLayer::Fixed {
                phi_m_s2: lerp(a, b, lambda),
            }
        }
        (
            BoundaryLayer::Varying {
                phi_m_s2: pa,
                eps_m_s3: ea,
                dwell_s: da,
            },
            BoundaryLayer::Varying {
                phi_m_s2: pb,
                eps_m_s3: eb,
                dwell_s: db,
            },
        ) => BoundaryLayer::Varying {
            phi_m_s2: [0, 1, 2].map(|i| lerp(pa[i], pb[i], lambda)),
            eps_m_s3: [0, 1].map(|i| lerp(ea[i], eb[i], lambda)),
            dwell_s: lerp(da, db, lambda),
        },
        (_, b) => b,
    };
    p
}

/// A change of parameters in progress on one axis.
#[derive(Clone, Copy, Debug)]
enum Retune {
    /// Nothing in progress.
    Settled,
    /// Taken, to be decided at the next step: step at once, or ramp.
    Pending {
        from: (ObserverParams, SmcParams),
        to: (ObserverParams, SmcParams),
        rule: RampRule,
    },
    /// Ramping: sample `k` of `n` runs with the parameters blended by `k/n`.
    Ramping {
        from: (ObserverParams, SmcParams),
        to: (ObserverParams, SmcParams),
        k: u64,
        n: u64,
    },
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
    retune: Retune,
    /// `|u_new − u_old|` at the first sample of the last change \[V\] (0 before any).
    last_jump_v: f64,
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
            retune: Retune::Settled,
            last_jump_v: 0.0,
        }
    }

    /// The parameters in force (the observer's and the controller's).
    pub fn params(&self) -> (ObserverParams, SmcParams) {
        (*self.observer.params(), *self.controller.params())
    }

    /// Take new parameters while running (docs/parameters.md). The next [`AxisPipeline::step`]
    /// decides: it computes the command with the old and with the new parameters on copies;
    /// if they differ by at most `rule.max_step_v` the new ones are taken at once, otherwise
    /// they are ramped in over `n = max(rule.min_samples, ⌈|Δu|/max_step_v⌉)` samples (at most
    /// `rule.max_samples`), every blended field moving by `1/n` of its change per sample, so
    /// that the command's step from the change is about `|Δu|/n ≤ max_step_v`. A change taken
    /// during a ramp starts from the blend in force. No allocation. Real-time path.
    pub fn retune(&mut self, observer: &ObserverParams, smc: &SmcParams, rule: RampRule) {
        self.retune = Retune::Pending {
            from: self.params(),
            to: (*observer, *smc),
            rule,
        };
    }

    /// Samples left in the change in progress (0: settled). Real-time path.
    pub fn ramp_left(&self) -> u64 {
        match self.retune {
            Retune::Settled => 0,
            Retune::Pending { rule, .. } => rule.min_samples.max(1),
            Retune::Ramping { k, n, .. } => n - k,
        }
    }

    /// `|u_new − u_old|` at the first sample of the last change \[V\] (0 before any).
    pub fn last_jump_v(&self) -> f64 {
        self.last_jump_v
    }

    /// Put `(observer, smc)` in force on the running state.
    #[inline]
    fn apply(&mut self, p: &(ObserverParams, SmcParams)) {
        self.observer.retune(&p.0);
        self.controller.retune(&p.1, self.tel.x[2]);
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
    /// A change taken by [`AxisPipeline::retune`] is decided and ramped here.
    #[inline]
    pub fn step(
        &mut self,
        z: &Measurement,
        r: &RefSample,
        u_applied_prev_v: f64,
    ) -> &AxisTelemetry {
        match self.retune {
            Retune::Settled => {}
            Retune::Pending { from, to, rule } => {
                self.retune = Retune::Settled;
                let mut with_new = *self;
                with_new.apply(&to);
                let u_new = with_new.step_settled(z, r, u_applied_prev_v).control.u_v;
                let mut with_old = *self;
                let u_old = with_old.step_settled(z, r, u_applied_prev_v).control.u_v;
                let jump = (u_new - u_old).abs();
                self.last_jump_v = jump;
                // NaN (a refused sample) takes the new values at once, as a small step does.
                if jump > rule.max_step_v {
                    // `as` saturates: an infinite step asks for the longest ramp.
                    let by_step = (jump / rule.max_step_v).ceil() as u64;
                    let n = rule
                        .min_samples
                        .max(by_step)
                        .clamp(1, rule.max_samples.max(1));
                    if n > 1 {
                        self.retune = Retune::Ramping { from, to, k: 1, n };
                        self.apply(&(
                            blend_observer(&from.0, &to.0, 1.0 / n as f64),
                            blend_smc(&from.1, &to.1, 1.0 / n as f64),
                        ));
                        return self.step_settled(z, r, u_applied_prev_v);
                    }
                }
                *self = with_new;
                return &self.tel;
            }
            Retune::Ramping { from, to, k, n } => {
                let k = k + 1;
                if k >= n {
                    self.retune = Retune::Settled;
                    self.apply(&to);
                } else {
                    self.retune = Retune::Ramping { from, to, k, n };
                    let lambda = k as f64 / n as f64;
                    self.apply(&(
                        blend_observer(&from.0, &to.0, lambda),
                        blend_smc(&from.1, &to.1, lambda),
                    ));
                }
            }
        }
        self.step_settled(z, r, u_applied_prev_v)
    }

    /// One cycle with the parameters in force.
    #[inline]
    fn step_settled(
        &mut self,
        z: &Measurement,
        r: &RefSample,
        u_applied_prev_v: f64,
    ) -> &AxisTelemetry {
        // The estimate goes straight into the telemetry (one copy of it per step).
        match self.observer.step(z, u_applied_prev_v) {
            Ok(e) => self.tel.observer = *e,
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
        }
        let est = &self.tel.observer;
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
        self.tel.control = self.controller.step(&ControlInput {
            x: xs,
            f_hat,
            g_model,
            reference: *r,
        });
        let t = &mut self.tel;
        t.x = xs;
        t.friction_lpf_m_s2 = self.friction_lp;
        t.spool_bias_filtered_v = self.bias_lp;
        t.f_hat = f_hat;
        t.g_model = g_model;
        t.rejected = None;
        &self.tel
    }
}
