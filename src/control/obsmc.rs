//! P3's sliding-mode controllers for manipulators (P3 eqs. (2)–(7), (33)–(37),
//! rebuilt in docs/maths.md §3.1, §3.5): the basic SMC (BSMC) and the observer-based SMC
//! (OBSMC), generic over the number of joints.
//!
//! ```text
//! (2)  e = θ − θ_d,  s = ė + Λe,  θ̇_r = θ̇_d − Λe,  θ̈_r = θ̈_d − Λė
//! (3)  Φ = M(θ)θ̈_r + C(θ,θ̇)θ̇_r + G(θ)
//! (6)  BSMC:   τ = Φ − ρ₀·sw(s)
//! (33) OBSMC:  τ = Φ − Jᵀ(Δ̂ + γ·sw(J s))        (docs/maths.md §3.5: sgn(sᵀJᵀ)ᵀ = sgn(Js))
//! ```
//!
//! `sw` is `sign` (eqs. 6, 33 as written) or, as P3 uses in its experiments, the smooth
//! `x/(|x| + ε)` element by element. With (1) `Mθ̈ + Cθ̇ + G = τ + JᵀΔ`, OBSMC gives
//! `Mṡ + Cs = JᵀΔ̃ − γJᵀsw(Js)` and `V̇ = (Js)ᵀΔ̃ − γ(Js)ᵀsw(Js)` (eq. 37): the switching gain
//! only has to cover the estimation error `Δ̃ = Δ − Δ̂`.
//!
//! Pure and stateless: no I/O, no allocation.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::math::sign;
use crate::model::manipulator::Manipulator;

type Vector<const N: usize> = SVector<f64, N>;
type Matrix<const N: usize> = SMatrix<f64, N, N>;

/// The switching function `sw` of eqs. (6) and (33).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Switch {
    /// `sign(x)` (with `sign(0) = 0`).
    Sign,
    /// `x/(|x| + ε)` with `ε > 0` in the unit of `x` (P3's experiments).
    Smooth(f64),
}

impl Switch {
    /// `sw(x)` element by element.
    #[inline]
    pub fn apply<const N: usize>(&self, x: &Vector<N>) -> Vector<N> {
        match *self {
            Switch::Sign => x.map(sign),
            Switch::Smooth(eps) => x.map(|v| v / (v.abs() + eps)),
        }
    }
}

/// Which controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmLaw {
    /// P3 eq. (6): `τ = Φ − ρ₀·sw(s)`.
    Bsmc,
    /// P3 eq. (33): `τ = Φ − Jᵀ(Δ̂ + γ·sw(Js))`.
    Obsmc,
}

/// The reference and its first two derivatives, per joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointReference<const N: usize> {
    /// `θ_d` \[rad\].
    pub theta_rad: Vector<N>,
    /// `θ̇_d` [rad/s].
    pub theta_dot_rad_s: Vector<N>,
    /// `θ̈_d` [rad/s²].
    pub theta_ddot_rad_s2: Vector<N>,
}

/// The errors, sliding variable and reference velocity of eq. (2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sliding<const N: usize> {
    /// `e = θ − θ_d` \[rad\].
    pub e_rad: Vector<N>,
    /// `ė` [rad/s].
    pub e_dot_rad_s: Vector<N>,
    /// `s = ė + Λe` [rad/s].
    pub s_rad_s: Vector<N>,
    /// `θ̇_r = θ̇_d − Λe` [rad/s].
    pub theta_dot_r_rad_s: Vector<N>,
    /// `θ̈_r = θ̈_d − Λė` [rad/s²].
    pub theta_ddot_r_rad_s2: Vector<N>,
}

/// Eq. (2) with `Λ = diag(lambda_per_s)`.
#[inline]
pub fn sliding<const N: usize>(
    lambda_per_s: &Vector<N>,
    theta_rad: &Vector<N>,
    theta_dot_rad_s: &Vector<N>,
    r: &JointReference<N>,
) -> Sliding<N> {
    let e = theta_rad - r.theta_rad;
    let e_dot = theta_dot_rad_s - r.theta_dot_rad_s;
    Sliding {
        e_rad: e,
        e_dot_rad_s: e_dot,
        s_rad_s: e_dot + lambda_per_s.component_mul(&e),
        theta_dot_r_rad_s: r.theta_dot_rad_s - lambda_per_s.component_mul(&e),
        theta_ddot_r_rad_s2: r.theta_ddot_rad_s2 - lambda_per_s.component_mul(&e_dot),
    }
}

/// `Φ = Mθ̈_r + Cθ̇_r + G` (eq. 3) on the nominal model.
#[inline]
pub fn phi<const N: usize, A: Manipulator<N>>(
    arm: &A,
    theta_rad: &Vector<N>,
    theta_dot_rad_s: &Vector<N>,
    s: &Sliding<N>,
) -> Vector<N> {
    arm.mass_matrix(theta_rad) * s.theta_ddot_r_rad_s2
        + arm.coriolis(theta_rad, theta_dot_rad_s) * s.theta_dot_r_rad_s
        + arm.gravity(theta_rad)
}

/// One controller step's output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmControl<const N: usize> {
    /// The torque `τ` [N·m].
    pub tau_nm: Vector<N>,
    /// Eq. (2)'s errors and sliding variable.
    pub sliding: Sliding<N>,
    /// `Φ` [N·m] (eq. 3).
    pub phi_nm: Vector<N>,
    /// The argument of the switch: `s` (BSMC) or `Js` (OBSMC).
    pub switch_arg: Vector<N>,
    /// The switching torque, `ρ₀·sw(s)` or `Jᵀγ·sw(Js)` [N·m].
    pub switching_nm: Vector<N>,
}

/// BSMC, P3 eq. (6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bsmc<const N: usize> {
    /// `Λ` diagonal [1/s].
    pub lambda_per_s: Vector<N>,
    /// `ρ₀` [N·m].
    pub rho0_nm: f64,
    /// `sw`, on `s` [rad/s].
    pub switch: Switch,
}

impl<const N: usize> Bsmc<N> {
    /// `τ = Φ − ρ₀·sw(s)` (eq. 6).
    #[inline]
    pub fn torque<A: Manipulator<N>>(
        &self,
        arm: &A,
        theta_rad: &Vector<N>,
        theta_dot_rad_s: &Vector<N>,
        r: &JointReference<N>,
    ) -> ArmControl<N> {
        let sl = sliding(&self.lambda_per_s, theta_rad, theta_dot_rad_s, r);
        let phi_nm = phi(arm, theta_rad, theta_dot_rad_s, &sl);
        let switching_nm = self.switch.apply(&sl.s_rad_s) * self.rho0_nm;
        ArmControl {
            tau_nm: phi_nm - switching_nm,
            sliding: sl,
            phi_nm,
            switch_arg: sl.s_rad_s,
            switching_nm,
        }
    }
}

/// OBSMC, P3 eq. (33).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obsmc<const N: usize> {
    /// `Λ` diagonal [1/s].
    pub lambda_per_s: Vector<N>,
    /// `γ` [payload unit], to exceed `sup‖Δ̃‖_∞` (Theorem 2).
    pub gamma: f64,
    /// `sw`, on `Js`.
    pub switch: Switch,
}

impl<const N: usize> Obsmc<N> {
    /// `τ = Φ − Jᵀ(Δ̂ + γ·sw(Js))` (eq. 33) for the estimate `Δ̂` and the current `Jᵀ`.
    #[inline]
    pub fn torque<A: Manipulator<N>>(
        &self,
        arm: &A,
        theta_rad: &Vector<N>,
        theta_dot_rad_s: &Vector<N>,
        r: &JointReference<N>,
        jt: &Matrix<N>,
        delta_hat: &Vector<N>,
    ) -> ArmControl<N> {
        let sl = sliding(&self.lambda_per_s, theta_rad, theta_dot_rad_s, r);
        let phi_nm = phi(arm, theta_rad, theta_dot_rad_s, &sl);
        let js = jt.transpose() * sl.s_rad_s;
        let sw = self.switch.apply(&js) * self.gamma;
        let switching_nm = jt * sw;
        ArmControl {
            tau_nm: phi_nm - jt * delta_hat - switching_nm,
            sliding: sl,
            phi_nm,
            switch_arg: js,
            switching_nm,
        }
    }
}
