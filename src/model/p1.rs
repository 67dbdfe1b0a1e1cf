//! The simulated P1 rig: P1's fifth-order EHA (P1 eqs. (1)–(6), Table 1) with
//! everything the paper leaves to the rig made explicit and configurable (docs/maths.md §1.8, §1.9):
//! viscous `b`, Stribeck or LuGre friction, a valve dead zone in `Ψ`, a spool bias `v_e0`,
//! the paper's or the physical flow law, optional leakage, the visco-elastic load of the
//! isolator under test, stroke limits and seeded Gaussian sensor noise.
//!
//! Integration: fixed-step RK4 with sub-steps (default 0.1 ms) under a zero-order-held input
//! (docs/maths.md §5). The LuGre bristle state rides inside RK4 while `h·σ₀|ẏ|/g(ẏ) < 2.5` and takes
//! the exact exponential update otherwise (docs/maths.md §5).
//!
//! Pure: no I/O, no clock, no allocation.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use super::eha::{EhaParams, Measurement, State5, ix};
use super::friction::Friction;
use super::integrate::{rk4_step, substeps};
use super::noise::GaussianNoise;
use crate::math::{sign, sqrt_pos};

/// Plant state: P1's five states plus the LuGre bristle deflection `z` \[m\].
pub type RigState = SVector<f64, 6>;
const Z: usize = 5;

/// How the simulated valve's flow depends on the load pressure.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowLaw {
    /// P1 eq. (1): `√(P_s − |P_L|)` for both flow directions.
    Paper,
    /// The orifice law of a critically lapped valve: `√(P_s − sign(v)·P_L)` (docs/maths.md §1.6.7).
    Physical,
}

/// The visco-elastic load of the isolator under test: `F_ext = k·y + c·ẏ` (docs/maths.md §1.8).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IsolatorLoad {
    /// Stiffness `k` [N/m]. docs/maths.md §1.8 example: 2e5.
    pub stiffness_n_per_m: f64,
    /// Damping `c` [N·s/m]. docs/maths.md §1.8 example: 5e3.
    pub damping_n_s_per_m: f64,
}

/// Standard deviation of the Gaussian noise on each measured channel (docs/maths.md §1.8).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Position noise, 1σ \[m\]. Default 1e-6.
    pub y_m: f64,
    /// Load-pressure noise, 1σ \[Pa\]. Default 2e3.
    pub p_l_pa: f64,
    /// Spool-signal noise, 1σ \[V\]. Default 0.02.
    pub v_e_v: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        Self {
            y_m: 1e-6,
            p_l_pa: 2e3,
            v_e_v: 0.02,
        }
    }
}

/// The rig's state at t = 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// Position \[m\].
    pub y_m: f64,
    /// Velocity [m/s].
    pub y_dot_m_s: f64,
    /// Load pressure \[Pa\].
    pub p_l_pa: f64,
    /// Spool signal \[V\].
    pub v_e_v: f64,
    /// Spool-signal rate [V/s].
    pub v_e_dot_v_s: f64,
}

/// Everything the simulated P1 rig needs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct P1RigParams {
    /// The actuator's physics (P1 Table 1 and `b`).
    pub actuator: EhaParams,
    /// Friction law (docs/maths.md §1.8). Default LuGre.
    pub friction: Friction,
    /// Half-width of the valve dead zone in `Ψ(v_e) = k_q·dz(v_e)` \[V\]. docs/maths.md §1.8: 0.2.
    pub dead_zone_v: f64,
    /// Spool-signal bias `v_e0` \[V\] (P1 eq. 1). docs/maths.md §1.8: 0.05.
    pub spool_bias_v: f64,
    /// Flow law of the simulated valve. Default `physical` (docs/maths.md §1.9).
    pub flow_law: FlowLaw,
    /// Internal leakage coefficient `C_L` in `−(2β/V_0)·C_L·P_L` [m³/(s·Pa)]. docs/maths.md §1.8: 1e-10; 0 is P1 exact.
    pub leakage_m3_per_s_pa: f64,
    /// The isolator under test.
    pub load: IsolatorLoad,
    /// Lower end of the stroke \[m\]: the piston stops there.
    pub stroke_min_m: f64,
    /// Upper end of the stroke \[m\].
    pub stroke_max_m: f64,
    /// RK4 sub-step \[s\]; the config requires it to divide the sample period (a period is
    /// taken in [`substeps`] equal steps of at most this). docs/maths.md §5: 1e-4.
    pub substep_s: f64,
    /// Sensor noise.
    pub noise: SensorNoise,
    /// Initial state.
    pub initial: InitialState,
}

impl Default for P1RigParams {
    fn default() -> Self {
        Self {
            actuator: EhaParams::default(),
            friction: Friction::default(),
            dead_zone_v: 0.2,
            spool_bias_v: 0.05,
            flow_law: FlowLaw::Physical,
            leakage_m3_per_s_pa: 1e-10,
            load: IsolatorLoad::default(),
            stroke_min_m: -0.2,
            stroke_max_m: 0.2,
            substep_s: 1e-4,
            noise: SensorNoise::default(),
            initial: InitialState::default(),
        }
    }
}

/// The valve dead zone `dz(v)` of docs/maths.md §1.8: `v ∓ v_dz` outside `±v_dz`, 0 inside.
#[inline]
pub fn dead_zone(v: f64, half_width: f64) -> f64 {
    if v > half_width {
        v - half_width
    } else if v < -half_width {
        v + half_width
    } else {
        0.0
    }
}

/// How the bristle state is advanced over one sub-step (docs/maths.md §5).
#[derive(Clone, Copy)]
enum Bristle {
    /// `z` is an RK4 state.
    InRk4,
    /// `z(τ) = z_ss + (z₀ − z_ss)·e^{−aτ}`, frozen `a` and `z_ss` from the sub-step start.
    Exponential { z0: f64, z_ss: f64, a: f64 },
}

/// Coefficients of [`P1Rig::rhs`] computed once, so the inner loop has no divisions by
/// parameters.
#[derive(Clone, Copy, Debug)]
struct Coeffs {
    inv_mass: f64,
    c_h: f64,
    w2: f64,
    two_zeta_w: f64,
}

impl Coeffs {
    fn new(a: &EhaParams) -> Self {
        let w = a.valve_omega_rad_s;
        Self {
            inv_mass: 1.0 / a.mass_kg,
            c_h: a.hydraulic_capacitance_inv(),
            w2: w * w,
            two_zeta_w: 2.0 * a.valve_zeta * w,
        }
    }
}

/// The simulated P1 rig.
#[derive(Clone, Debug)]
pub struct P1Rig {
    p: P1RigParams,
    k: Coeffs,
    x: RigState,
    noise: GaussianNoise,
    substeps: usize,
    h: f64,
}

impl P1Rig {
    /// A rig at `p.initial`, advanced in periods of `sample_period_s` split into
    /// [`substeps`]`(sample_period_s, p.substep_s)` equal RK4 steps (`T_s/h` when `h` divides
    /// the period, as the config requires; never a step longer than `h`), with sensor noise
    /// fixed by `seed`.
    pub fn new(p: P1RigParams, sample_period_s: f64, seed: u64) -> Self {
        let substeps = substeps(sample_period_s, p.substep_s);
        let i = p.initial;
        let mut x = RigState::zeros();
        x[ix::Y] = i.y_m;
        x[ix::Y_DOT] = i.y_dot_m_s;
        x[ix::P_L] = i.p_l_pa;
        x[ix::V_E] = i.v_e_v;
        x[ix::V_E_DOT] = i.v_e_dot_v_s;
        if let Friction::Lugre(l) = p.friction {
            x[Z] = l.steady_deflection_m(i.y_dot_m_s);
        }
        Self {
            k: Coeffs::new(&p.actuator),
            p,
            x,
            noise: GaussianNoise::new(seed),
            substeps,
            h: sample_period_s / substeps as f64,
        }
    }

    /// Move the state by whole ulps (before the first step: the round-off sensitivity study,
    /// [`Perturbation`](super::perturb::Perturbation)); components in the order
    /// `[y, ẏ, P_L, v_e, v̇_e, z]`.
    pub fn perturb(&mut self, p: super::perturb::Perturbation) {
        p.apply(self.x.as_mut_slice());
    }

    /// The observers' start (the first measurement in the closed loop, the initial error
    /// added to it in `sim observers`), moved by the components 6, 7, 8 of `p` (`y`, `P_L`,
    /// `v_e`): the rig's own initial state is exactly zero by default, and one ulp of zero
    /// (5e-324) vanishes at the first addition, so the study moves the observers' start too.
    pub fn perturb_measurement(z: &mut Measurement, p: super::perturb::Perturbation) {
        let mut v = [z.y_m, z.p_l_pa, z.v_e_v];
        p.after(6).apply(&mut v);
        [z.y_m, z.p_l_pa, z.v_e_v] = v;
    }

    /// The parameters.
    pub fn params(&self) -> &P1RigParams {
        &self.p
    }

    /// The true state `[y, ẏ, P_L, v_e, v̇_e]`.
    pub fn state(&self) -> State5 {
        self.x.fixed_rows::<5>(0).into_owned()
    }

    /// The full state including the bristle deflection.
    pub fn rig_state(&self) -> &RigState {
        &self.x
    }

    /// Advance one sample period with `u_v` held constant (ZOH).
    pub fn step(&mut self, u_v: f64) {
        for _ in 0..self.substeps {
            self.substep(u_v);
        }
    }

    fn substep(&mut self, u_v: f64) {
        let h = self.h;
        let bristle = match self.p.friction {
            Friction::Lugre(l) => {
                let v = self.x[ix::Y_DOT];
                let a = l.relaxation_rate_per_s(v);
                if a * h < 2.5 {
                    Bristle::InRk4
                } else {
                    Bristle::Exponential {
                        z0: self.x[Z],
                        z_ss: l.steady_deflection_m(v),
                        a,
                    }
                }
            }
            _ => Bristle::InRk4,
        };
        let mut x = rk4_step(&self.x, h, |tau, x| self.rhs(tau, x, u_v, bristle));
        if let Bristle::Exponential { z0, z_ss, a } = bristle {
            x[Z] = z_ss + (z0 - z_ss) * (-a * h).exp();
        }
        // Stroke limits: a hard end stop that absorbs the outward velocity.
        if x[ix::Y] > self.p.stroke_max_m {
            x[ix::Y] = self.p.stroke_max_m;
            x[ix::Y_DOT] = x[ix::Y_DOT].min(0.0);
        } else if x[ix::Y] < self.p.stroke_min_m {
            x[ix::Y] = self.p.stroke_min_m;
            x[ix::Y_DOT] = x[ix::Y_DOT].max(0.0);
        }
        self.x = x;
    }

    /// Friction force [N] and bristle rate for the state `x` at sub-step time `tau`.
    #[inline]
    fn friction(&self, tau: f64, x: &RigState, bristle: Bristle) -> (f64, f64) {
        let v = x[ix::Y_DOT];
        match self.p.friction {
            Friction::None => (0.0, 0.0),
            Friction::Stribeck(s) => (s.force_n(v), 0.0),
            Friction::Lugre(l) => match bristle {
                Bristle::InRk4 => {
                    let (z_dot, f) = l.rate_and_force(v, x[Z]);
                    (f, z_dot)
                }
                Bristle::Exponential { z0, z_ss, a } => {
                    let z = z_ss + (z0 - z_ss) * (-a * tau).exp();
                    (l.rate_and_force(v, z).1, 0.0)
                }
            },
        }
    }

    /// The true right-hand side: P1 eq. (1) with the rig's friction, dead zone, flow law,
    /// leakage, load and bias.
    #[inline]
    fn rhs(&self, tau: f64, x: &RigState, u_v: f64, bristle: Bristle) -> RigState {
        let a = &self.p.actuator;
        let y = x[ix::Y];
        let y_dot = x[ix::Y_DOT];
        let p_l = x[ix::P_L];
        let v_e = x[ix::V_E];
        let v_e_dot = x[ix::V_E_DOT];
        let (f_f, z_dot) = self.friction(tau, x, bristle);
        let f_ext = self.p.load.stiffness_n_per_m * y + self.p.load.damping_n_s_per_m * y_dot;
        let opening = dead_zone(v_e, self.p.dead_zone_v);
        let root = match self.p.flow_law {
            FlowLaw::Paper => a.paper_sqrt(p_l),
            FlowLaw::Physical => sqrt_pos(a.supply_pressure_pa - sign(opening) * p_l),
        };
        let k = &self.k;
        let mut d = RigState::zeros();
        d[ix::Y] = y_dot;
        d[ix::Y_DOT] =
            (a.piston_area_m2 * p_l - a.viscous_n_s_per_m * y_dot - f_f - f_ext) * k.inv_mass;
        d[ix::P_L] = k.c_h
            * (-a.piston_area_m2 * y_dot + a.kq_m3_per_s_v_sqrt_pa * opening * root
                - self.p.leakage_m3_per_s_pa * p_l);
        d[ix::V_E] = v_e_dot;
        d[ix::V_E_DOT] = -k.w2 * v_e - k.two_zeta_w * v_e_dot
            + k.w2 * (a.ke_v_per_v * u_v + self.p.spool_bias_v);
        d[Z] = z_dot;
        d
    }

    /// The true derivative of P1's five states at the current instant under input `u_v`.
    pub fn state_derivative(&self, u_v: f64) -> State5 {
        self.rhs(0.0, &self.x, u_v, Bristle::InRk4)
            .fixed_rows::<5>(0)
            .into_owned()
    }

    /// The true disturbance `φ(x, t)` of P1 eq. (6): everything in `ẋ` that the nominal
    /// model `f(x) + g·u` (eq. 4–5, built from the rig's own Table 1 values) does not
    /// explain — friction and load in row 2, dead zone, flow law and leakage in row 3,
    /// the spool bias `ω_nv²·v_e0` in row 5. Independent of `u`.
    pub fn true_disturbance(&self) -> State5 {
        self.state_derivative(0.0) - self.p.actuator.nominal_rhs(&self.state(), 0.0)
    }

    /// Friction force `F_f` \[N\] at the current instant (0 without friction).
    pub fn friction_force_n(&self) -> f64 {
        self.friction(0.0, &self.x, Bristle::InRk4).0
    }

    /// The isolator's force `F_ext` \[N\] at the current instant.
    pub fn load_force_n(&self) -> f64 {
        self.p.load.stiffness_n_per_m * self.x[ix::Y]
            + self.p.load.damping_n_s_per_m * self.x[ix::Y_DOT]
    }

    /// A noisy sample of the measured outputs `z = [y, P_L, v_e]` (draws three normals).
    pub fn measure(&mut self) -> Measurement {
        let n = self.p.noise;
        Measurement {
            y_m: self.x[ix::Y] + self.noise.normal(n.y_m),
            p_l_pa: self.x[ix::P_L] + self.noise.normal(n.p_l_pa),
            v_e_v: self.x[ix::V_E] + self.noise.normal(n.v_e_v),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::friction::StribeckParams;

    fn smooth_params(substep_s: f64) -> P1RigParams {
        P1RigParams {
            friction: Friction::Stribeck(StribeckParams::default()),
            dead_zone_v: 0.0,
            spool_bias_v: 0.05,
            flow_law: FlowLaw::Physical,
            load: IsolatorLoad {
                stiffness_n_per_m: 2e5,
                damping_n_s_per_m: 5e3,
            },
            substep_s,
            initial: InitialState {
                v_e_v: 0.5,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// RK4 shows fourth-order convergence on the rig (smooth configuration: tanh-smoothed
    /// Stribeck friction, no dead zone, spool kept positive so the flow law has no kink).
    #[test]
    fn rk4_shows_fourth_order_convergence_on_the_rig() {
        let period = 1e-3;
        let run = |substep: f64| {
            let mut rig = P1Rig::new(smooth_params(substep), period, 0);
            for _ in 0..30 {
                rig.step(1.0);
            }
            rig.state()
        };
        let reference = run(period / 320.0);
        let err = |s: State5| {
            let d = s - reference;
            // Scale each state to comparable magnitudes.
            (d[0] / 1e-3).abs()
                + (d[1] / 1e-2).abs()
                + (d[2] / 1e5).abs()
                + (d[3] / 1e-1).abs()
                + (d[4] / 1e1).abs()
        };
        let (e1, e2, e3) = (
            err(run(period / 5.0)),
            err(run(period / 10.0)),
            err(run(period / 20.0)),
        );
        let (r1, r2) = (e1 / e2, e2 / e3);
        assert!(
            (12.0..20.0).contains(&r1),
            "h→h/2 error ratio {r1} (e = {e1:e}, {e2:e})"
        );
        assert!(
            (12.0..20.0).contains(&r2),
            "h/2→h/4 error ratio {r2} (e = {e2:e}, {e3:e})"
        );
    }

    #[test]
    fn disturbance_vector_has_the_structure_of_eq_6() {
        let p = P1RigParams {
            initial: InitialState {
                y_m: 0.01,
                y_dot_m_s: 0.05,
                p_l_pa: 1e6,
                v_e_v: 0.1,
                v_e_dot_v_s: 0.0,
            },
            load: IsolatorLoad {
                stiffness_n_per_m: 2e5,
                damping_n_s_per_m: 5e3,
            },
            ..Default::default()
        };
        let rig = P1Rig::new(p, 1e-3, 0);
        let phi = rig.true_disturbance();
        let a = p.actuator;
        assert_eq!(phi[0], 0.0);
        assert_eq!(phi[3], 0.0);
        let want2 = -(rig.friction_force_n() + rig.load_force_n()) / a.mass_kg;
        assert!((phi[1] - want2).abs() < 1e-9 * want2.abs().max(1.0));
        // v_e = 0.1 is inside the 0.2 V dead zone: no flow, so row 3 cancels the nominal flow.
        let nominal_flow =
            a.hydraulic_capacitance_inv() * a.kq_m3_per_s_v_sqrt_pa * 0.1 * a.paper_sqrt(1e6);
        let leak = a.hydraulic_capacitance_inv() * p.leakage_m3_per_s_pa * 1e6;
        assert!((phi[2] + nominal_flow + leak).abs() < 1e-6 * nominal_flow);
        let w2 = a.valve_omega_rad_s.powi(2);
        assert!((phi[4] - w2 * 0.05).abs() < 1e-9);
    }

    #[test]
    fn stroke_limits_hold() {
        let p = P1RigParams {
            stroke_max_m: 0.01,
            noise: SensorNoise {
                y_m: 0.0,
                p_l_pa: 0.0,
                v_e_v: 0.0,
            },
            ..Default::default()
        };
        let mut rig = P1Rig::new(p, 1e-3, 0);
        for _ in 0..2000 {
            rig.step(5.0);
            assert!(rig.state()[0] <= 0.01);
        }
        assert_eq!(rig.state()[0], 0.01);
    }

    #[test]
    fn lugre_stiff_regime_uses_the_exponential_update_and_stays_finite() {
        let mut p = P1RigParams::default();
        if let Friction::Lugre(ref mut l) = p.friction {
            l.sigma0_n_per_m = 1e8;
        }
        p.substep_s = 1e-3;
        let mut rig = P1Rig::new(p, 1e-3, 0);
        for k in 0..3000 {
            rig.step(3.0 * (k as f64 * 0.005).sin());
            assert!(rig.rig_state().iter().all(|v| v.is_finite()));
        }
    }
}
