//! P1's high-order sliding-mode observer for the EHA (P1 eqs. (7)–(15),
//! docs/maths.md §1.3–1.9): three Levant channels on the measured outputs
//! `z = [y, P_L, v_e]` of relative degrees 2, 1, 2, each with its own gain law.
//!
//! Two readings (docs/maths.md §1.3, §1.9):
//! * [`Form::Differentiator`] (reading A, recommended): pure differentiators on the outputs,
//!   then the algebraic reconstruction of eq. (13), `φ̂ = σ − f(x̂) − g·u`.
//! * [`Form::Model`] (reading B): the nominal model's known part of `z_i^{(r_i)}` injected
//!   into each channel's second-highest integrator; the top integrator then *is* the
//!   disturbance estimate and (13) is not applied again. Stepped with [`Stepping::Euler`] or
//!   [`Stepping::GaussSeidel`] (y and v_e channels first, then P_L with the new ŷ̇, v̂_e).
//!
//! `u` in every formula is the command **applied** during the previous period, after
//! saturation (docs/maths.md §1.3, §4.1). Pure: no I/O, no allocation.

use serde::{Deserialize, Serialize};

use super::gain::{AdaptiveGain, GainSchedule};
use super::levant::{Discretisation, Levant};
use crate::model::eha::{EhaParams, Measurement, State5, ix};

/// Which reading of P1's observer (docs/maths.md §1.3, §1.9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Form {
    /// Reading A: differentiators on the outputs plus the algebraic eq. (13).
    Differentiator,
    /// Reading B: the nominal model injected into the channels.
    Model,
}

/// How reading B orders the channel updates within one sample (docs/maths.md §1.9).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stepping {
    /// All channels from the previous estimates (diverges for reading B, docs/maths.md §1.9).
    Euler,
    /// y and v_e first, then P_L using their new estimates.
    GaussSeidel,
}

/// The three measured channels, in P1's index order {1}, {2}, {3}.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    /// {1}: piston position, r = 2.
    Y,
    /// {2}: load pressure, r = 1.
    PL,
    /// {3}: spool signal, r = 2.
    VE,
}

impl Channel {
    /// All three, in index order.
    pub const ALL: [Channel; 3] = [Channel::Y, Channel::PL, Channel::VE];

    /// The config/summary name of the channel.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Y => "y",
            Channel::PL => "p_l",
            Channel::VE => "v_e",
        }
    }
}

/// Everything the observer needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObserverParams {
    /// The nominal model `f(x)`, `g(x)` (P1 Table 1).
    pub nominal: EhaParams,
    /// Reading A or B.
    pub form: Form,
    /// Update order for reading B.
    pub stepping: Stepping,
    /// Euler (P1) or Livne–Levant Taylor steps for every channel.
    pub discretisation: Discretisation,
    /// `ν` of the y channel (P1 eq. 12: `[3, 1.5, 1.1]`).
    pub nu_y: [f64; 3],
    /// `ν` of the P_L channel (P1 eq. 12: `[1.5, 1.1]`).
    pub nu_p_l: [f64; 2],
    /// `ν` of the v_e channel (P1 eq. 12: `[3, 1.5, 1.1]`).
    pub nu_v_e: [f64; 3],
    /// Gain law of each channel, in [`Channel::ALL`] order.
    pub gains: [GainSchedule; 3],
    /// Sample period `T_s` \[s\].
    pub sample_period_s: f64,
    /// `|σ_0 − z|` beyond which a channel counts as diverged, per channel [m, Pa, V].
    pub divergence_limit: [f64; 3],
}

/// Why a sample was not used. The observer's state is untouched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Rejected {
    /// A measured channel was NaN or infinite.
    #[error("non-finite measurement on channel {}", .0.name())]
    NonFiniteMeasurement(Channel),
    /// The applied command was NaN or infinite.
    #[error("non-finite applied command")]
    NonFiniteInput,
}

/// What the observer exports after each sample (docs/maths.md §1.7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HsmoEstimate {
    /// `x̂ = [ŷ, ŷ̇, P̂_L, v̂_e, v̂̇_e]`.
    pub x_hat: State5,
    /// `σ ≈ ẋ`: `[σ¹₁, σ¹₂, σ²₁, σ³₁, σ³₂]` for reading A, `f(x̂) + g·u + φ̂` for reading B.
    pub x_dot_hat: State5,
    /// `φ̂` (eq. 13), rows 1 and 4 zero.
    pub phi_hat: State5,
    /// `F̂_f + F̂_ext = −m·φ̂₂` \[N\] ("estimated friction", P1 Figs. 4c/8c).
    pub friction_force_n: f64,
    /// `φ̂₃` [Pa/s] ("effect of the dead zone", P1 Figs. 5b/9b).
    pub dead_zone_effect_pa_per_s: f64,
    /// `v̂_e0 = φ̂₅/ω_nv²` \[V\] ("input bias", P1 Figs. 6c/10c), unfiltered.
    pub spool_bias_v: f64,
    /// The gains `M` after this sample, in [`Channel::ALL`] order.
    pub gains: [f64; 3],
    /// `e_0 = σ_0 − z` of each channel at this sample.
    pub e0: [f64; 3],
    /// The first channel found diverged at this sample, if any.
    pub diverged: Option<Channel>,
}

/// P1's EHA observer (HSMO, AHSMO or A+HSMO according to the gain laws).
#[derive(Clone, Copy, Debug)]
pub struct EhaObserver {
    p: ObserverParams,
    y: Levant<3>,
    pl: Levant<2>,
    ve: Levant<3>,
    m: [AdaptiveGain; 3],
    /// The sample at the start of the period not yet integrated over.
    pending: Option<Measurement>,
    est: HsmoEstimate,
}

impl EhaObserver {
    /// An observer initialised on the measurement `z0` (docs/maths.md §1.3 \[A\]).
    pub fn new(p: ObserverParams, z0: &Measurement) -> Self {
        let mut o = Self {
            p,
            y: Levant::with_discretisation(p.nu_y, p.discretisation),
            pl: Levant::with_discretisation(p.nu_p_l, p.discretisation),
            ve: Levant::with_discretisation(p.nu_v_e, p.discretisation),
            m: p.gains.map(AdaptiveGain::new),
            pending: None,
            est: HsmoEstimate {
                x_hat: State5::zeros(),
                x_dot_hat: State5::zeros(),
                phi_hat: State5::zeros(),
                friction_force_n: 0.0,
                dead_zone_effect_pa_per_s: 0.0,
                spool_bias_v: 0.0,
                gains: p.gains.map(|g| g.m0),
                e0: [0.0; 3],
                diverged: None,
            },
        };
        o.reinit(z0, true);
        o
    }

    /// The parameters.
    pub fn params(&self) -> &ObserverParams {
        &self.p
    }

    /// Take new parameters while running (docs/parameters.md): the gain laws, thresholds and
    /// caps of every channel (P1 eqs. 14–15) and the divergence limits. The channels' states and
    /// the gains `M` are kept (each capped at its new `M_max`); `ν`, the model, the form, the
    /// discretisation and `T_s` are not live and must be unchanged (the caller's validation
    /// guarantees it). No allocation. Real-time path.
    #[inline]
    pub fn retune(&mut self, p: &ObserverParams) {
        self.p = *p;
        for (m, s) in self.m.iter_mut().zip(p.gains) {
            m.set_schedule(s);
        }
    }

    /// The latest estimate.
    pub fn estimate(&self) -> &HsmoEstimate {
        &self.est
    }

    /// The channels' integrator states `(σ¹, σ², σ³)`.
    pub fn channels(&self) -> (&Levant<3>, &Levant<2>, &Levant<3>) {
        (&self.y, &self.pl, &self.ve)
    }

    /// True when the last sample found a channel beyond its divergence limit or non-finite.
    pub fn is_diverged(&self) -> bool {
        self.est.diverged.is_some()
    }

    /// Re-initialise from a measurement: `σ_0 = z`, higher states 0, optionally gains back to
    /// `M(0)`. This is how a diverged observer is recovered.
    pub fn reinit(&mut self, z: &Measurement, reset_gains: bool) {
        self.y.reset(z.y_m);
        self.pl.reset(z.p_l_pa);
        self.ve.reset(z.v_e_v);
        if reset_gains {
            self.m.iter_mut().for_each(AdaptiveGain::reset);
        }
        self.pending = Some(*z);
        self.est.e0 = [0.0; 3];
        self.est.diverged = None;
        self.refresh_estimate(0.0);
    }

    /// Shift the output estimates `σ_0` by `error` (an initial-error experiment: start the
    /// observer off the measurement).
    pub fn offset_outputs(&mut self, error: &Measurement) {
        self.y.sigma[0] += error.y_m;
        self.pl.sigma[0] += error.p_l_pa;
        self.ve.sigma[0] += error.v_e_v;
        self.refresh_estimate(0.0);
    }

    /// One sample: `z` is the measurement at `t_k`, `u_applied_v` the command applied during
    /// `[t_{k−1}, t_k)`. Returns the estimate *at* `t_k`.
    ///
    /// Time alignment (see [`super::levant`]): the channels are first advanced over
    /// `[t_{k−1}, t_k)` with the previous sample `z_{k−1}` and the input that was really
    /// applied over that interval, then read at `t_k`; so `x̂_k` is Levant's discrete estimate
    /// at `t_k` (no `T_s·ẋ` lag) and reading B's model injection sees the right input.
    /// `e_0 = σ_0(t_k) − z_k` is reported with it and drives the gains at the next advance.
    ///
    /// A non-finite input is rejected and leaves the state as it was.
    pub fn step(&mut self, z: &Measurement, u_applied_v: f64) -> Result<&HsmoEstimate, Rejected> {
        for (c, v) in Channel::ALL.into_iter().zip([z.y_m, z.p_l_pa, z.v_e_v]) {
            if !v.is_finite() {
                return Err(Rejected::NonFiniteMeasurement(c));
            }
        }
        if !u_applied_v.is_finite() {
            return Err(Rejected::NonFiniteInput);
        }
        if let Some(prev) = self.pending {
            // What `advance` changes: the integrator states and the gains (the channels' root
            // caches stay consistent with their own key, so they need no copy).
            let saved = (
                self.y.sigma,
                self.pl.sigma,
                self.ve.sigma,
                self.m.map(|g| g.m),
            );
            self.advance(&prev, u_applied_v);
            // A sum of all states is finite iff every state is (an inf or NaN propagates);
            // one pass of adds instead of eight branches.
            let s = self.y.sigma.sum() + self.pl.sigma.sum() + self.ve.sigma.sum();
            let finite = s.is_finite() || self.all_states_finite();
            if !finite {
                (self.y.sigma, self.pl.sigma, self.ve.sigma) = (saved.0, saved.1, saved.2);
                for (g, m) in self.m.iter_mut().zip(saved.3) {
                    g.m = m;
                }
                self.est.diverged = Some(Channel::Y);
                return Ok(&self.est);
            }
        }
        self.pending = Some(*z);
        let e0 = [
            self.y.sigma[0] - z.y_m,
            self.pl.sigma[0] - z.p_l_pa,
            self.ve.sigma[0] - z.v_e_v,
        ];
        self.est.e0 = e0;
        self.est.diverged = Channel::ALL
            .into_iter()
            .zip(e0)
            .zip(self.p.divergence_limit)
            .find(|((_, e), lim)| e.abs() > *lim)
            .map(|((c, _), _)| c);
        self.refresh_estimate(u_applied_v);
        Ok(&self.est)
    }

    /// Advance the channels and gains over one period with the sample `z` taken at the start
    /// of it and the input `u_v` applied during it (P1 eqs. 11, 14–15; docs/maths.md §1.3, §1.9).
    fn advance(&mut self, z: &Measurement, u_v: f64) {
        let dt = self.p.sample_period_s;
        let [my, mp, mv] = self.m.map(|g| g.m);
        let e0 = match self.p.form {
            Form::Differentiator => [
                self.y.step(z.y_m, my, dt, 0.0),
                self.pl.step(z.p_l_pa, mp, dt, 0.0),
                self.ve.step(z.v_e_v, mv, dt, 0.0),
            ],
            Form::Model => {
                let n = &self.p.nominal;
                // Known parts of z_i^(r_i) (docs/maths.md §1.3 reading B): F1 = Φ2, F3 = Φ5 + ω²k_e u.
                let known = n.nominal_rhs(&self.x_hat(), u_v);
                let ey = self.y.step(z.y_m, my, dt, known[ix::Y_DOT]);
                let ev = self.ve.step(z.v_e_v, mv, dt, known[ix::V_E_DOT]);
                // F2 = Φ3, from the previous estimates (Euler) or the fresh ŷ̇, v̂_e (Gauss-Seidel).
                let f2 = match self.p.stepping {
                    Stepping::Euler => known[ix::P_L],
                    Stepping::GaussSeidel => n.nominal_drift(&self.x_hat())[ix::P_L],
                };
                let ep = self.pl.step(z.p_l_pa, mp, dt, f2);
                [ey, ep, ev]
            }
        };
        for (g, e) in self.m.iter_mut().zip(e0) {
            g.update(e, dt);
        }
    }

    /// The slow path of the finiteness check: the sum can overflow to ±inf from finite,
    /// huge states of opposite channels.
    #[cold]
    fn all_states_finite(&self) -> bool {
        self.y
            .sigma
            .iter()
            .chain(self.pl.sigma.iter())
            .chain(self.ve.sigma.iter())
            .all(|v| v.is_finite())
    }

    #[inline]
    fn x_hat(&self) -> State5 {
        State5::new(
            self.y.sigma[0],
            self.y.sigma[1],
            self.pl.sigma[0],
            self.ve.sigma[0],
            self.ve.sigma[1],
        )
    }

    /// Derive `x̂`, `σ`, `φ̂` and the physical exports from the channel states (eq. 13).
    fn refresh_estimate(&mut self, u_applied_v: f64) {
        let n = &self.p.nominal;
        let x_hat = self.x_hat();
        let nominal = n.nominal_rhs(&x_hat, u_applied_v);
        let (x_dot_hat, phi_hat) = match self.p.form {
            Form::Differentiator => {
                let sigma = State5::new(
                    self.y.sigma[1],
                    self.y.sigma[2],
                    self.pl.sigma[1],
                    self.ve.sigma[1],
                    self.ve.sigma[2],
                );
                // Eq. (13): φ̂ = σ − Λx̂ − Φ(x̂) − g·u; rows 1 and 4 cancel exactly.
                let mut phi = sigma - nominal;
                phi[ix::Y] = 0.0;
                phi[ix::V_E] = 0.0;
                (sigma, phi)
            }
            Form::Model => {
                let phi = State5::new(
                    0.0,
                    self.y.sigma[2],
                    self.pl.sigma[1],
                    0.0,
                    self.ve.sigma[2],
                );
                (nominal + phi, phi)
            }
        };
        let w2 = n.valve_omega_rad_s * n.valve_omega_rad_s;
        self.est.x_hat = x_hat;
        self.est.x_dot_hat = x_dot_hat;
        self.est.phi_hat = phi_hat;
        self.est.friction_force_n = -n.mass_kg * phi_hat[ix::Y_DOT];
        self.est.dead_zone_effect_pa_per_s = phi_hat[ix::P_L];
        self.est.spool_bias_v = phi_hat[ix::V_E_DOT] / w2;
        self.est.gains = self.m.map(|g| g.m);
    }
}
