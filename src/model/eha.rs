//! P1's nominal EHA model (P1 eqs. (1)–(5), docs/maths.md §1.1–1.2).
//!
//! State `x = [y, ẏ, P_L, v_e, v̇_e]` in m, m/s, Pa, V, V/s; input `u` in V; measured
//! outputs `z = [y, P_L, v_e]`.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::math::sqrt_pos;

/// The five-element state (or state derivative) of P1's model.
pub type State5 = SVector<f64, 5>;

/// Index of each state in [`State5`].
pub mod ix {
    /// Piston position `y` \[m\].
    pub const Y: usize = 0;
    /// Piston velocity `ẏ` [m/s].
    pub const Y_DOT: usize = 1;
    /// Load pressure `P_L` \[Pa\].
    pub const P_L: usize = 2;
    /// Spool signal `v_e` \[V\].
    pub const V_E: usize = 3;
    /// Spool signal rate `v̇_e` [V/s].
    pub const V_E_DOT: usize = 4;
}

/// One sample of the measured outputs `z = h(x) = [y, P_L, v_e]` (P1 eq. 5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    /// Piston position \[m\].
    pub y_m: f64,
    /// Load pressure \[Pa\].
    pub p_l_pa: f64,
    /// Spool position signal \[V\].
    pub v_e_v: f64,
}

impl Measurement {
    /// True when every channel is a finite number.
    pub fn is_finite(&self) -> bool {
        self.y_m.is_finite() && self.p_l_pa.is_finite() && self.v_e_v.is_finite()
    }
}

/// P1 Table 1 (plus the viscous coefficient `b`, which P1 omits; docs/maths.md §1.8 proposes
/// 3000 N·s/m). Used both as the simulated rig's physics and as the observer's nominal model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EhaParams {
    /// Moving mass `m` (piston and table) \[kg\]. Table 1: 440.
    pub mass_kg: f64,
    /// Piston area `A_p`, each side \[m²\]. Table 1: 0.01.
    pub piston_area_m2: f64,
    /// Chamber volume `V_0` with the piston centred \[m³\]. Table 1: 0.004.
    pub chamber_volume_m3: f64,
    /// Effective bulk modulus `β` \[Pa\]. Table 1: 1e9.
    pub bulk_modulus_pa: f64,
    /// Nominal valve flow gain `k_q` [m³/(s·V·√Pa)]. Table 1: 6e-7.
    pub kq_m3_per_s_v_sqrt_pa: f64,
    /// Valve input gain `k_e` [V/V]. Table 1: 0.49.
    pub ke_v_per_v: f64,
    /// Valve natural frequency `ω_nv` [rad/s]. Table 1: 152.
    pub valve_omega_rad_s: f64,
    /// Valve damping ratio `ε_v` [-]. Table 1: 0.92.
    pub valve_zeta: f64,
    /// Supply pressure `P_s` \[Pa\]. Table 1: 1e7.
    pub supply_pressure_pa: f64,
    /// Viscous coefficient `b` [N·s/m]. Not in P1; docs/maths.md §1.8: 3000.
    pub viscous_n_s_per_m: f64,
}

impl Default for EhaParams {
    fn default() -> Self {
        Self {
            mass_kg: 440.0,
            piston_area_m2: 0.01,
            chamber_volume_m3: 0.004,
            bulk_modulus_pa: 1e9,
            kq_m3_per_s_v_sqrt_pa: 6e-7,
            ke_v_per_v: 0.49,
            valve_omega_rad_s: 152.0,
            valve_zeta: 0.92,
            supply_pressure_pa: 1e7,
            viscous_n_s_per_m: 3000.0,
        }
    }
}

impl EhaParams {
    /// `2β/V_0` [Pa/m³], the pressure-rate coefficient of P1 eq. (1).
    #[inline]
    pub fn hydraulic_capacitance_inv(&self) -> f64 {
        2.0 * self.bulk_modulus_pa / self.chamber_volume_m3
    }

    /// Hydraulic stiffness `K_h = 2βA_p²/V_0` [N/m] (docs/maths.md §1.2).
    pub fn hydraulic_stiffness_n_per_m(&self) -> f64 {
        self.hydraulic_capacitance_inv() * self.piston_area_m2 * self.piston_area_m2
    }

    /// Hydraulic natural frequency `ω_h = √(2βA_p²/(mV_0))` [rad/s] (docs/maths.md §1.2).
    pub fn hydraulic_omega_rad_s(&self) -> f64 {
        (self.hydraulic_stiffness_n_per_m() / self.mass_kg).sqrt()
    }

    /// Input gain of the fifth row, `g_5 = ω_nv² k_e` (P1 eq. 5).
    #[inline]
    pub fn input_gain(&self) -> f64 {
        self.valve_omega_rad_s * self.valve_omega_rad_s * self.ke_v_per_v
    }

    /// The nominal drift `f(x)` of P1 eq. (4): eq. (1) without friction and bias, with
    /// `Ψ(v_e) → k_q v_e` and the paper's `√(P_s − |P_L|)` (clamped at zero).
    #[inline]
    pub fn nominal_drift(&self, x: &State5) -> State5 {
        let y_dot = x[ix::Y_DOT];
        let p_l = x[ix::P_L];
        let v_e = x[ix::V_E];
        let v_e_dot = x[ix::V_E_DOT];
        let w2 = self.valve_omega_rad_s * self.valve_omega_rad_s;
        let c = self.hydraulic_capacitance_inv();
        State5::new(
            y_dot,
            (-self.viscous_n_s_per_m * y_dot + self.piston_area_m2 * p_l) / self.mass_kg,
            c * (-self.piston_area_m2 * y_dot
                + self.kq_m3_per_s_v_sqrt_pa * v_e * self.paper_sqrt(p_l)),
            v_e_dot,
            -w2 * v_e - 2.0 * self.valve_zeta * self.valve_omega_rad_s * v_e_dot,
        )
    }

    /// `f(x) + g(x)·u` of P1 eqs. (2)–(5).
    #[inline]
    pub fn nominal_rhs(&self, x: &State5, u_v: f64) -> State5 {
        let mut d = self.nominal_drift(x);
        d[ix::V_E_DOT] += self.input_gain() * u_v;
        d
    }

    /// The paper's flow square root `√(P_s − |P_L|)`, clamped at zero (P1 eq. 1, docs/maths.md §1.6.7).
    #[inline]
    pub fn paper_sqrt(&self, p_l_pa: f64) -> f64 {
        sqrt_pos(self.supply_pressure_pa - p_l_pa.abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_numbers_match_spec_1_2() {
        let p = EhaParams::default();
        assert!((p.hydraulic_stiffness_n_per_m() - 5.0e7).abs() < 1.0);
        assert!((p.hydraulic_omega_rad_s() - 337.1).abs() < 0.1);
        // No-load velocity gain k_q k_e √P_s / A_p = 0.093 (m/s)/V (docs/maths.md §1.2).
        let kv =
            p.kq_m3_per_s_v_sqrt_pa * p.ke_v_per_v * p.supply_pressure_pa.sqrt() / p.piston_area_m2;
        assert!((kv - 0.093).abs() < 5e-4);
    }

    #[test]
    fn nominal_equilibrium_at_rest() {
        let p = EhaParams::default();
        let d = p.nominal_rhs(&State5::zeros(), 0.0);
        assert_eq!(d, State5::zeros());
    }
}
