//! The simulated P2 plant: a single-rod, double-acting electro-hydraulic cylinder driven by
//! a critically lapped servo valve (P2 §4 and Table 1; equations rebuilt in
//! docs/maths.md §2.1–2.3, all \[R\] because P2's equations were lost in extraction).
//!
//! * Force balance and chamber continuity, P2 eqs. (1)–(2) / docs/maths.md §2.2:
//!   `m v̇ = A₁p₁ − A₂p₂ − F_f − F_d`,
//!   `ṗ₁ = β/V₁·(Q₁ − A₁v − C_tl(p₁−p₂))`, `ṗ₂ = β/V₂·(A₂v − Q₂ + C_tl(p₁−p₂))`,
//!   `V₁ = V_i1 + A₁x_p`, `V₂ = V_i2 − A₂x_p` (x_p = 0 is mid-stroke).
//! * Static valve `x_v = k_a·u` and the orifice law `Q_i = C_d w_i x_v √(2Δp_i/ρ)` with
//!   `(Δp₁, Δp₂) = (p_s − p₁, p₂ − p_t)` for `x_v ≥ 0` and `(p₁ − p_t, p_s − p₂)` for
//!   `x_v < 0` (docs/maths.md §2.2 with a tank pressure `p_t`, default 0). Negative drops are clamped
//!   to zero flow by [`sqrt_pos`] (no back-flow through a metering edge).
//! * LuGre friction plus viscous, docs/maths.md §2.3: `ż = v − σ₀|v|z/g(v)`,
//!   `F_f = σ₀z + σ₁ż + k_v v`.
//! * The load spring `F_d = k_df·x_p` ("proportionally changed to the piston position", P2 §4).
//! * End stops at `±stroke/2` that absorb the outward velocity (as in `model::p1`) and then
//!   hold the piston, `x_p` and `v_p` frozen over a sub-step, while the net force pushes
//!   it outward; the chamber pressures keep evolving meanwhile.
//!
//! Integration: fixed-step RK4 sub-steps (default 0.1 ms) under a zero-order-held input
//! (docs/maths.md §5). The bristle state rides inside RK4 while `h·σ₀|v|/g(v) < 2.5` and takes the
//! exact exponential update otherwise. After every sub-step the chamber pressures are
//! clamped to `[0, PRESSURE_CEILING_FACTOR·p_s]`: 0 Pa absolute is the cavitation floor
//! (RK4 can step a draining chamber slightly below zero, because `√p` has an unbounded
//! slope there), `1.5·p_s` stands for a relief valve.
//!
//! For the controller this module also gives the third-order model of P2 eq. (1) / docs/maths.md
//! §2.2, §2.4 — [`P2Cylinder::model_f_g`] — and the true lumped disturbance
//! `D = ȧ_p − f − g·u` that P2's NDO (docs/maths.md §2.7) should estimate —
//! [`P2Cylinder::lumped_disturbance`].
//!
//! Pure: no I/O, no clock, no allocation.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::math::{sign, sqrt_pos};
use crate::model::friction::LugreParams;
use crate::model::integrate::{rk4_step, substeps};

/// The plant state `[x_p, v_p, p₁, p₂, z]` in m, m/s, Pa, Pa, m (see [`ix`]).
pub type P2Vector = SVector<f64, 5>;

/// Index of each state in [`P2Vector`].
pub mod ix {
    /// Piston position `x_p` from mid-stroke \[m\], positive = extending (chamber 1 grows).
    pub const X_P: usize = 0;
    /// Piston velocity `v_p` [m/s].
    pub const V_P: usize = 1;
    /// Cap-side (chamber 1, area `A₁`) pressure `p₁` \[Pa\].
    pub const P1: usize = 2;
    /// Rod-side (chamber 2, area `A₂`) pressure `p₂` \[Pa\].
    pub const P2: usize = 3;
    /// LuGre bristle deflection `z` \[m\].
    pub const Z: usize = 4;
}

/// Chamber pressures are clamped to `[0, PRESSURE_CEILING_FACTOR·p_s]` after each sub-step
/// (a relief valve at 1.5 `p_s`; \[A\]).
pub const PRESSURE_CEILING_FACTOR: f64 = 1.5;

/// The cylinder's state at t = 0.
///
/// Pressures left out (`None`) are filled in so that the piston starts in force balance,
/// `A₁p₁ − A₂p₂ = F_d(x_p) + F_f,ss(v_p)`: see [`P2CylinderParams::balanced_pressures_pa`].
/// If only one pressure is given, the other follows from that balance.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct P2InitialState {
    /// Position from mid-stroke \[m\]. P2 §4: the piston starts in the middle, 0.
    pub x_p_m: f64,
    /// Velocity [m/s]. Default 0. The bristle starts at its steady deflection for it.
    pub v_p_m_s: f64,
    /// Chamber-1 pressure \[Pa\]; `None` = balanced (default).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p1_pa: Option<f64>,
    /// Chamber-2 pressure \[Pa\]; `None` = balanced (default).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub p2_pa: Option<f64>,
}

/// Everything the simulated P2 cylinder needs. Default = P2 Table 1 (docs/maths.md §2.1) plus the
/// \[A\] choices documented per field.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct P2CylinderParams {
    /// Supply pressure `p_s` \[Pa\]. Table 1: 7.5e6.
    pub supply_pressure_pa: f64,
    /// Tank pressure `p_t` \[Pa\]. docs/maths.md §2.2: 0.
    pub tank_pressure_pa: f64,
    /// Chamber-1 volume `V_i1` at mid-stroke (`x_p = 0`) \[m³\]. Table 1: 0.602e-3.
    pub volume1_m3: f64,
    /// Chamber-2 volume `V_i2` at mid-stroke \[m³\]. Table 1: 0.496e-3.
    pub volume2_m3: f64,
    /// Cap-side piston area `A₁` \[m²\]. Table 1: 2.29e-3.
    pub area1_m2: f64,
    /// Rod-side annulus area `A₂` \[m²\]. Table 1: 1.58e-3.
    pub area2_m2: f64,
    /// Total stroke `x_L` \[m\]; the piston is stopped at `±x_L/2`. Table 1: 0.3.
    /// Both volumes must stay positive there (`V_i1 > A₁x_L/2`, `V_i2 > A₂x_L/2`).
    pub stroke_m: f64,
    /// Moving mass `m` (piston and load) \[kg\]. Table 1: 20.
    pub mass_kg: f64,
    /// Effective bulk modulus `β_e` \[Pa\]. Table 1: 1e9.
    pub bulk_modulus_pa: f64,
    /// Oil density `ρ` [kg/m³] (Table 1 says kg/m²). Table 1: 850.
    pub density_kg_m3: f64,
    /// Discharge coefficient `C_d` [-]. Table 1: 0.6.
    pub discharge_coefficient: f64,
    /// Area gradient of the metering edge of chamber 1, `w₁` \[m\] (Table 1 says m²). Table 1: 0.02.
    pub area_gradient1_m: f64,
    /// Area gradient of the metering edge of chamber 2, `w₂` \[m\]. Table 1: 0.02.
    pub area_gradient2_m: f64,
    /// Spool-position gain `k_a` in `x_v = k_a·u` [m/V] (static valve, docs/maths.md §2.2). Table 1: 2.54e-4.
    pub spool_gain_m_per_v: f64,
    /// Viscous friction `k_v` [N·s/m], separate from the LuGre part. Table 1: 110.
    pub viscous_n_s_per_m: f64,
    /// LuGre friction (docs/maths.md §2.3). Table 1: `F_s` 420 N, `F_c` 310 N, `σ₀` 1.4e6 N/m,
    /// `σ₁` 490 N·s/m, `v_s` 0.02 m/s. `σ₀ = σ₁ = 0` removes it (keep `F_c > 0`).
    pub friction: LugreParams,
    /// Load spring `k_df` in `F_d = k_df·x_p` [N/m]. Table 1: 33 300.
    pub load_stiffness_n_per_m: f64,
    /// Internal (cross-piston) leakage `C_tl` [m³/(s·Pa)]. Not in P2; default 0.
    pub leakage_m3_per_s_pa: f64,
    /// RK4 sub-step \[s\]; should divide the sample period. docs/maths.md §5: 1e-4.
    pub substep_s: f64,
    /// Initial state. Default: at rest at mid-stroke, pressures balanced.
    pub initial: P2InitialState,
}

impl Default for P2CylinderParams {
    fn default() -> Self {
        Self {
            supply_pressure_pa: 7.5e6,
            tank_pressure_pa: 0.0,
            volume1_m3: 0.602e-3,
            volume2_m3: 0.496e-3,
            area1_m2: 2.29e-3,
            area2_m2: 1.58e-3,
            stroke_m: 0.3,
            mass_kg: 20.0,
            bulk_modulus_pa: 1e9,
            density_kg_m3: 850.0,
            discharge_coefficient: 0.6,
            area_gradient1_m: 0.02,
            area_gradient2_m: 0.02,
            spool_gain_m_per_v: 2.54e-4,
            viscous_n_s_per_m: 110.0,
            friction: LugreParams {
                coulomb_n: 310.0,
                static_n: 420.0,
                stribeck_velocity_m_s: 0.02,
                sigma0_n_per_m: 1.4e6,
                sigma1_n_s_per_m: 490.0,
            },
            load_stiffness_n_per_m: 33_300.0,
            leakage_m3_per_s_pa: 0.0,
            substep_s: 1e-4,
            initial: P2InitialState::default(),
        }
    }
}

impl P2CylinderParams {
    /// Chamber volumes `(V₁, V₂) = (V_i1 + A₁x_p, V_i2 − A₂x_p)` \[m³\] (docs/maths.md §2.2).
    #[inline]
    pub fn chamber_volumes_m3(&self, x_p_m: f64) -> (f64, f64) {
        (
            self.volume1_m3 + self.area1_m2 * x_p_m,
            self.volume2_m3 - self.area2_m2 * x_p_m,
        )
    }

    /// Hydraulic natural frequency `ω_h = √((β_e/m)(A₁²/V₁ + A₂²/V₂))` [rad/s] at `x_p`
    /// (docs/maths.md §2.2: ≈ 829 rad/s at mid-stroke).
    pub fn hydraulic_omega_rad_s(&self, x_p_m: f64) -> f64 {
        (self.hydraulic_stiffness_n_per_m(x_p_m) / self.mass_kg).sqrt()
    }

    /// Hydraulic stiffness `K_h = β_e(A₁²/V₁ + A₂²/V₂)` [N/m] at `x_p`.
    #[inline]
    pub fn hydraulic_stiffness_n_per_m(&self, x_p_m: f64) -> f64 {
        let (v1, v2) = self.chamber_volumes_m3(x_p_m);
        self.bulk_modulus_pa
            * (self.area1_m2 * self.area1_m2 / v1 + self.area2_m2 * self.area2_m2 / v2)
    }

    /// The end stops `(−x_L/2, +x_L/2)` \[m\].
    #[inline]
    pub fn stroke_limits_m(&self) -> (f64, f64) {
        (-0.5 * self.stroke_m, 0.5 * self.stroke_m)
    }

    /// The chamber pressures `(p₁, p₂)` \[Pa\] that hold the net hydraulic force
    /// `A₁p₁ − A₂p₂ = force_n` with equal pressure drops over both metering edges,
    /// `p_s − p₁ = p₂ − p_t` (equivalently `p₁ + p₂ = p_s + p_t`):
    ///
    /// `p₁ = (force_n + A₂(p_s + p_t))/(A₁ + A₂)`, `p₂ = p_s + p_t − p₁`,
    /// each clamped to `[0, p_s + p_t]`.
    ///
    /// Why this pair \[A\]: a critically lapped valve at `x_v = 0` passes no flow at any
    /// pressures, so a piston at rest is in equilibrium on the whole line
    /// `A₁p₁ − A₂p₂ = F`; one more condition is needed. "Equal metering drops" is the
    /// single-rod generalisation of the double-rod null `p₁ = p₂ = p_s/2` (same mean
    /// pressure `(p_s + p_t)/2`), and it makes `Δp₁ = Δp₂` for *both* spool signs, so both
    /// chambers start well away from the rails. With Table 1 and `F = 0`:
    /// `p₁ = A₂p_s/(A₁+A₂) ≈ 3.062 MPa`, `p₂ = A₁p_s/(A₁+A₂) ≈ 4.438 MPa`, where
    /// `g ≈ 1.09e5` (spool `+`) and `0.90e5` m/s³/V (spool `−`). Other points of the line are
    /// as valid (e.g. the limit of a slow steady extension, `p₁ = p_s/(1 + (A₁/A₂)³)`); pass
    /// [`P2InitialState::p1_pa`] / `p2_pa` to start elsewhere.
    pub fn balanced_pressures_pa(&self, force_n: f64) -> (f64, f64) {
        let sum = self.supply_pressure_pa + self.tank_pressure_pa;
        let p1 =
            ((force_n + self.area2_m2 * sum) / (self.area1_m2 + self.area2_m2)).clamp(0.0, sum);
        (p1, (sum - p1).clamp(0.0, sum))
    }

    /// The force `F_d + F_f,ss` [N] the pressures must hold at `x_p`, `v_p` when the bristle
    /// sits at its steady deflection: `k_df x_p + sign(v)g(v) + k_v v`.
    fn steady_load_n(&self, x_p_m: f64, v_p_m_s: f64) -> f64 {
        let friction = if self.friction.sigma0_n_per_m > 0.0 {
            sign(v_p_m_s) * self.friction.g_n(v_p_m_s)
        } else {
            self.friction.sigma1_n_s_per_m * v_p_m_s
        };
        self.load_stiffness_n_per_m * x_p_m + friction + self.viscous_n_s_per_m * v_p_m_s
    }

    /// The initial state vector from [`Self::initial`] (see [`P2InitialState`]).
    pub fn initial_state(&self) -> P2Vector {
        let i = self.initial;
        let force = self.steady_load_n(i.x_p_m, i.v_p_m_s);
        let (p1, p2) = match (i.p1_pa, i.p2_pa) {
            (Some(p1), Some(p2)) => (p1, p2),
            (Some(p1), None) => (p1, (self.area1_m2 * p1 - force) / self.area2_m2),
            (None, Some(p2)) => ((force + self.area2_m2 * p2) / self.area1_m2, p2),
            (None, None) => self.balanced_pressures_pa(force),
        };
        let z = if self.friction.sigma0_n_per_m > 0.0 {
            self.friction.steady_deflection_m(i.v_p_m_s)
        } else {
            0.0
        };
        P2Vector::new(i.x_p_m, i.v_p_m_s, p1, p2, z)
    }
}

/// The physical state the simulation reports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct P2State {
    /// Piston position from mid-stroke \[m\].
    pub x_p_m: f64,
    /// Piston velocity [m/s].
    pub v_p_m_s: f64,
    /// Piston acceleration [m/s²] from the force balance at the current state (0 while the
    /// piston is pressed against an end stop).
    pub a_p_m_s2: f64,
    /// Chamber-1 pressure \[Pa\].
    pub p1_pa: f64,
    /// Chamber-2 pressure \[Pa\].
    pub p2_pa: f64,
}

/// How the bristle state is advanced over one sub-step (docs/maths.md §5), as in `model::p1`.
#[derive(Clone, Copy)]
enum Bristle {
    /// `z` is an RK4 state.
    InRk4,
    /// `z(τ) = z_ss + (z₀ − z_ss)·e^{−aτ}`, frozen `a` and `z_ss` from the sub-step start.
    Exponential { z0: f64, z_ss: f64, a: f64 },
}

/// Coefficients computed once, so the inner loop has no divisions by parameters.
#[derive(Clone, Copy, Debug)]
struct Coeffs {
    inv_mass: f64,
    /// `√(2/ρ)` [√(m³/kg)].
    sqrt_2_over_rho: f64,
    /// `C_d w₁ k_a` [m²/V] and `C_d w₂ k_a`: `Q_i = c_i·u·√(2Δp_i/ρ)`.
    c1: f64,
    c2: f64,
    x_min: f64,
    x_max: f64,
    p_max: f64,
}

impl Coeffs {
    fn new(p: &P2CylinderParams) -> Self {
        let (x_min, x_max) = p.stroke_limits_m();
        let cdka = p.discharge_coefficient * p.spool_gain_m_per_v;
        Self {
            inv_mass: 1.0 / p.mass_kg,
            sqrt_2_over_rho: (2.0 / p.density_kg_m3).sqrt(),
            c1: cdka * p.area_gradient1_m,
            c2: cdka * p.area_gradient2_m,
            x_min,
            x_max,
            p_max: PRESSURE_CEILING_FACTOR * p.supply_pressure_pa,
        }
    }
}

/// The simulated P2 cylinder.
#[derive(Clone, Debug)]
pub struct P2Cylinder {
    p: P2CylinderParams,
    k: Coeffs,
    x: P2Vector,
    substeps: usize,
    h: f64,
}

impl P2Cylinder {
    /// A cylinder at `p.initial`, advanced in periods of `sample_period_s` split into
    /// [`substeps`]`(sample_period_s, p.substep_s)` equal RK4 sub-steps (`T_s/h` when `h`
    /// divides the period, as the config requires; never a step longer than `h`).
    pub fn new(p: P2CylinderParams, sample_period_s: f64) -> Self {
        let substeps = substeps(sample_period_s, p.substep_s);
        Self {
            k: Coeffs::new(&p),
            x: p.initial_state(),
            p,
            substeps,
            h: sample_period_s / substeps as f64,
        }
    }

    /// Move the state by whole ulps (before the first step: the round-off sensitivity study,
    /// [`Perturbation`](super::perturb::Perturbation)); components in the order
    /// `[x_p, v_p, p₁, p₂, z]`.
    pub fn perturb(&mut self, p: super::perturb::Perturbation) {
        p.apply(self.x.as_mut_slice());
    }

    /// The parameters.
    pub fn params(&self) -> &P2CylinderParams {
        &self.p
    }

    /// The full state vector `[x_p, v_p, p₁, p₂, z]`.
    pub fn plant_state(&self) -> &P2Vector {
        &self.x
    }

    /// The physical state, with `a_p` from the force balance (docs/maths.md §2.2).
    pub fn state(&self) -> P2State {
        P2State {
            x_p_m: self.x[ix::X_P],
            v_p_m_s: self.x[ix::V_P],
            a_p_m_s2: self.acceleration_m_s2(),
            p1_pa: self.x[ix::P1],
            p2_pa: self.x[ix::P2],
        }
    }

    /// Advance one sample period with `u_v` held constant (ZOH).
    pub fn step(&mut self, u_v: f64) {
        for _ in 0..self.substeps {
            self.substep(u_v);
        }
    }

    fn substep(&mut self, u_v: f64) {
        let h = self.h;
        let l = &self.p.friction;
        let v = self.x[ix::V_P];
        let a = l.relaxation_rate_per_s(v);
        let bristle = if a * h < 2.5 {
            Bristle::InRk4
        } else {
            Bristle::Exponential {
                z0: self.x[ix::Z],
                z_ss: l.steady_deflection_m(v),
                a,
            }
        };
        // Pinned against an end stop at the start of the sub-step: the stop holds the piston
        // for the whole sub-step (x, v frozen) while the pressures evolve. Without this, the
        // RK4 stages would move the piston into the stop and back each sub-step and pump the
        // closed-in chamber's pressure.
        let pinned = self.pinned();
        let mut x = if pinned {
            let mut x0 = self.x;
            x0[ix::V_P] = 0.0;
            rk4_step(&x0, h, |tau, x| {
                let mut d = self.rhs(tau, x, u_v, bristle);
                d[ix::X_P] = 0.0;
                d[ix::V_P] = 0.0;
                d
            })
        } else {
            rk4_step(&self.x, h, |tau, x| self.rhs(tau, x, u_v, bristle))
        };
        if let Bristle::Exponential { z0, z_ss, a } = bristle {
            x[ix::Z] = z_ss + (z0 - z_ss) * (-a * h).exp();
        }
        // End stops: a hard stop that absorbs the outward velocity.
        if x[ix::X_P] > self.k.x_max {
            x[ix::X_P] = self.k.x_max;
            x[ix::V_P] = x[ix::V_P].min(0.0);
        } else if x[ix::X_P] < self.k.x_min {
            x[ix::X_P] = self.k.x_min;
            x[ix::V_P] = x[ix::V_P].max(0.0);
        }
        // Cavitation floor and relief ceiling.
        x[ix::P1] = x[ix::P1].clamp(0.0, self.k.p_max);
        x[ix::P2] = x[ix::P2].clamp(0.0, self.k.p_max);
        self.x = x;
    }

    /// `(√(2Δp₁/ρ), √(2Δp₂/ρ))` [m/s] for the spool direction `sign(u)` (docs/maths.md §2.2; `u ≥ 0`
    /// and NaN take the `x_v ≥ 0` branch), negative drops clamped to 0.
    #[inline]
    fn metering_roots(&self, p1: f64, p2: f64, u_sign: f64) -> (f64, f64) {
        let ps = self.p.supply_pressure_pa;
        let pt = self.p.tank_pressure_pa;
        let (dp1, dp2) = if u_sign < 0.0 {
            (p1 - pt, ps - p2)
        } else {
            (ps - p1, p2 - pt)
        };
        let s = self.k.sqrt_2_over_rho;
        (s * sqrt_pos(dp1), s * sqrt_pos(dp2))
    }

    /// Valve flows `(Q₁, Q₂)` [m³/s]: `Q₁` into chamber 1, `Q₂` out of chamber 2 (docs/maths.md §2.2).
    #[inline]
    fn flows_m3_s(&self, p1: f64, p2: f64, u_v: f64) -> (f64, f64) {
        let (r1, r2) = self.metering_roots(p1, p2, u_v);
        (self.k.c1 * u_v * r1, self.k.c2 * u_v * r2)
    }

    /// Friction force `F_f = σ₀z + σ₁ż + k_v v` [N] and bristle rate `ż` (0 in the
    /// exponential regime, where `z` is updated outside RK4) at sub-step time `tau`.
    #[inline]
    fn friction(&self, tau: f64, x: &P2Vector, bristle: Bristle) -> (f64, f64) {
        let v = x[ix::V_P];
        let l = &self.p.friction;
        let (z_dot, f_lugre) = match bristle {
            Bristle::InRk4 => l.rate_and_force(v, x[ix::Z]),
            Bristle::Exponential { z0, z_ss, a } => {
                let z = z_ss + (z0 - z_ss) * (-a * tau).exp();
                (0.0, l.rate_and_force(v, z).1)
            }
        };
        (f_lugre + self.p.viscous_n_s_per_m * v, z_dot)
    }

    /// The true right-hand side, P2 eqs. (1)–(2) / docs/maths.md §2.2–2.3.
    #[inline]
    fn rhs(&self, tau: f64, x: &P2Vector, u_v: f64, bristle: Bristle) -> P2Vector {
        let p = &self.p;
        let x_p = x[ix::X_P];
        let v = x[ix::V_P];
        let p1 = x[ix::P1];
        let p2 = x[ix::P2];
        let (v1, v2) = p.chamber_volumes_m3(x_p);
        let (f_f, z_dot) = self.friction(tau, x, bristle);
        let (q1, q2) = self.flows_m3_s(p1, p2, u_v);
        let leak = p.leakage_m3_per_s_pa * (p1 - p2);
        let f_d = p.load_stiffness_n_per_m * x_p;
        P2Vector::new(
            v,
            (p.area1_m2 * p1 - p.area2_m2 * p2 - f_f - f_d) * self.k.inv_mass,
            p.bulk_modulus_pa / v1 * (q1 - p.area1_m2 * v - leak),
            p.bulk_modulus_pa / v2 * (p.area2_m2 * v - q2 + leak),
            z_dot,
        )
    }

    /// The free (no end-stop) force-balance acceleration `(A₁p₁ − A₂p₂ − F_f − F_d)/m` [m/s²].
    #[inline]
    fn free_acceleration_m_s2(&self) -> f64 {
        self.rhs(0.0, &self.x, 0.0, Bristle::InRk4)[ix::V_P]
    }

    /// Whether the piston is pinned against an end stop: at a stop, not moving away from
    /// it, and pushed into it by the net force.
    #[inline]
    fn pinned(&self) -> bool {
        let x_p = self.x[ix::X_P];
        let v = self.x[ix::V_P];
        if x_p >= self.k.x_max && v >= 0.0 {
            self.free_acceleration_m_s2() > 0.0
        } else if x_p <= self.k.x_min && v <= 0.0 {
            self.free_acceleration_m_s2() < 0.0
        } else {
            false
        }
    }

    /// Acceleration `a_p` [m/s²] from `m a = A₁p₁ − A₂p₂ − F_f − F_d`, 0 while pinned
    /// against an end stop (the stop takes the net force).
    pub fn acceleration_m_s2(&self) -> f64 {
        if self.pinned() {
            0.0
        } else {
            self.free_acceleration_m_s2()
        }
    }

    /// The true derivative of the full state at the current instant under input `u_v`
    /// (`ẋ_p = v̇_p = 0` while pinned against an end stop).
    pub fn state_derivative(&self, u_v: f64) -> P2Vector {
        let mut d = self.rhs(0.0, &self.x, u_v, Bristle::InRk4);
        if self.pinned() {
            d[ix::X_P] = 0.0;
            d[ix::V_P] = 0.0;
        }
        d
    }

    /// The true jerk `ȧ_p` [m/s³] under input `u_v`, by differentiating the force balance:
    /// `m ȧ = A₁ṗ₁ − A₂ṗ₂ − Ḟ_f − k_df v` with the current `ṗ₁, ṗ₂, v̇, ż` and
    /// `Ḟ_f = σ₀ż + σ₁z̈ + k_v v̇`, `z̈ = v̇ − (∂a/∂v)v̇ z − a ż`, `a(v) = σ₀|v|/g(v)`.
    /// 0 while pinned against an end stop.
    pub fn jerk_m_s3(&self, u_v: f64) -> f64 {
        if self.pinned() {
            return 0.0;
        }
        let p = &self.p;
        let d = self.rhs(0.0, &self.x, u_v, Bristle::InRk4);
        let v = self.x[ix::V_P];
        let v_dot = d[ix::V_P];
        let z = self.x[ix::Z];
        let z_dot = d[ix::Z];
        let l = &p.friction;
        let g = l.g_n(v);
        let vs = l.stribeck_velocity_m_s;
        let r = v / vs;
        // g'(v) = −2v/v_s²·(F_s − F_c)·e^{−(v/v_s)²}
        let g_prime = -2.0 * r / vs * (l.static_n - l.coulomb_n) * (-r * r).exp();
        let a = l.relaxation_rate_per_s(v);
        let a_prime = l.sigma0_n_per_m * (sign(v) * g - v.abs() * g_prime) / (g * g);
        let z_ddot = v_dot - a_prime * v_dot * z - a * z_dot;
        let f_f_dot =
            l.sigma0_n_per_m * z_dot + l.sigma1_n_s_per_m * z_ddot + p.viscous_n_s_per_m * v_dot;
        (p.area1_m2 * d[ix::P1] - p.area2_m2 * d[ix::P2] - f_f_dot - p.load_stiffness_n_per_m * v)
            * self.k.inv_mass
    }

    /// The nominal third-order model of P2 eq. (1) / docs/maths.md §2.2 at the current state,
    /// `ȧ_p = f(x) + g(x)·u + D`:
    ///
    /// * `f = −(β_e/m)(A₁²/V₁ + A₂²/V₂)·v_p = −ω_h²·v_p` [m/s³];
    /// * `g = (β_e C_d k_a/m)(A₁w₁/V₁·√(2Δp₁/ρ) + A₂w₂/V₂·√(2Δp₂/ρ))` [m/s³/V],
    ///
    /// with the `Δp` of the spool direction `sign(u_sign)` (`u_sign ≥ 0`: `x_v ≥ 0` branch).
    /// Pass the command the gain is for (or the last applied one).
    pub fn model_f_g(&self, u_sign: f64) -> (f64, f64) {
        let p = &self.p;
        let (v1, v2) = p.chamber_volumes_m3(self.x[ix::X_P]);
        let f = -p.hydraulic_stiffness_n_per_m(self.x[ix::X_P]) * self.k.inv_mass * self.x[ix::V_P];
        let (r1, r2) = self.metering_roots(self.x[ix::P1], self.x[ix::P2], u_sign);
        let g = p.bulk_modulus_pa
            * self.k.inv_mass
            * (self.k.c1 * p.area1_m2 / v1 * r1 + self.k.c2 * p.area2_m2 / v2 * r2);
        (f, g)
    }

    /// The true lumped disturbance `D = ȧ_p − f − g·u` [m/s³] under input `u_v` (docs/maths.md
    /// §2.2 `d`, §2.4 eq. (5)): what P2's NDO (docs/maths.md §2.7) should estimate. It is
    /// `−(Ḟ_f + k_df v)/m − β C_tl(p₁−p₂)(A₁/V₁ + A₂/V₂)/m` on a free piston and
    /// `−f − g·u` while pinned against an end stop. It is relative to the *true* `g`; an NDO
    /// built on the controller's `ĝ` (docs/maths.md §2.4 eq. (7), §2.7 eq. (21)) estimates
    /// `D + (g − ĝ)·u` instead.
    pub fn lumped_disturbance(&self, u_v: f64) -> f64 {
        let (f, g) = self.model_f_g(u_v);
        self.jerk_m_s3(u_v) - f - g * u_v
    }

    /// Hydraulic natural frequency `ω_h` [rad/s] at the current position (docs/maths.md §2.2).
    pub fn hydraulic_omega_rad_s(&self) -> f64 {
        self.p.hydraulic_omega_rad_s(self.x[ix::X_P])
    }

    /// Friction force `F_f = σ₀z + σ₁ż + k_v v` \[N\] at the current instant (docs/maths.md §2.3; it
    /// includes the viscous `k_v v`).
    pub fn friction_force_n(&self) -> f64 {
        self.friction(0.0, &self.x, Bristle::InRk4).0
    }

    /// The load force `F_d = k_df·x_p` \[N\] at the current instant.
    pub fn load_force_n(&self) -> f64 {
        self.p.load_stiffness_n_per_m * self.x[ix::X_P]
    }
}

#[cfg(test)]
mod tests;
