//! P3's manipulators (P3, rebuilt in docs/maths.md §3.1, §3.6, §3.7): the rigid
//! arm of eq. (1),
//!
//! ```text
//! (1)  M(θ)θ̈ + C(θ,θ̇)θ̇ + G(θ) = τ + Jᵀ·Δ
//! ```
//!
//! with `Δ` an unknown payload, as a trait generic over the number of joints `N`, and two
//! arms:
//!
//! * [`TwoLink`]: the two-link arm of eqs. (38)–(42) with point masses at the link ends and
//!   the mass-matrix correction of docs/maths.md §3.6 (`2m₂r₁r₂cos θ₂`, not the OCR's `2m₁m₂cos θ₂`).
//!   Its payload `Δ = [Δm₁, Δm₂]` is a real mass increment of each link: the arm with
//!   masses `m + Δm` obeys `Y_m(θ,θ̇,θ̈)Φ_m(m + Δm) = τ`, so in (1) `Jᵀ = −Y_mΦ_m`
//!   (docs/maths.md §3.6 "pick one convention": we keep (1) as written and flip P3's sign of Jᵀ, so the
//!   estimate is the mass increment itself, positive for a heavier arm).
//! * [`SingleLink`]: the single-link arm of eq. (43), `Mθ̈ + mgL·cos θ = τ + Δ_m·gL·sin θ`,
//!   `Jᵀ = gL·sin θ`, with docs/maths.md §3.7's assumptions `M = (m_link/3 + m_load)L²` and
//!   `m = m_link/2 + m_load`. The payload enters through `sin θ` where the link's own
//!   gravity has `cos θ`: that mismatch is P3's (docs/maths.md §3.7 flags it) and kept as written.
//!
//! [`ArmPlant`] integrates an arm carrying its true payload with fixed-step RK4 sub-steps
//! under a zero-order-held torque (docs/maths.md §5), with an optional additive acceleration
//! disturbance (the lumped `d` of eq. 44). Pure: no I/O, no clock, no allocation.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// A joint-space vector [rad, rad/s, N·m, … per joint].
pub type Joint<const N: usize> = SVector<f64, N>;
/// A joint-space matrix.
pub type JointMatrix<const N: usize> = SMatrix<f64, N, N>;

/// A rigid manipulator in the form of P3 eq. (1).
pub trait Manipulator<const N: usize> {
    /// The inertia matrix `M(θ)` [kg·m²] (eq. 1; eq. 38 for the two-link arm).
    fn mass_matrix(&self, theta_rad: &Joint<N>) -> JointMatrix<N>;

    /// `Ṁ(θ, θ̇) = Σ_j ∂M/∂θ_j·θ̇_j` [kg·m²/s], the term `l(t)Ṁ(θ)θ̇` of P3 eq. (8) needs.
    fn mass_matrix_dot(&self, theta_rad: &Joint<N>, theta_dot_rad_s: &Joint<N>) -> JointMatrix<N>;

    /// The Coriolis and centrifugal matrix `C(θ, θ̇)` [kg·m²/s] with `Ṁ − 2C` skew (eq. 39).
    fn coriolis(&self, theta_rad: &Joint<N>, theta_dot_rad_s: &Joint<N>) -> JointMatrix<N>;

    /// The gravity torque `G(θ)` [N·m] (eq. 40).
    fn gravity(&self, theta_rad: &Joint<N>) -> Joint<N>;

    /// `Jᵀ(θ, θ̇, θ̈)`, the map from the payload `Δ` to joint torques in eq. (1) (eq. 41 for
    /// the two-link arm, eq. 43 for the single link) [N·m per payload unit].
    fn payload_jt(
        &self,
        theta_rad: &Joint<N>,
        theta_dot_rad_s: &Joint<N>,
        theta_ddot_rad_s2: &Joint<N>,
    ) -> JointMatrix<N>;

    /// The true arm's acceleration when it carries the payload `delta`: the solution `θ̈` of
    /// eq. (1), `M θ̈ + C θ̇ + G = τ + Jᵀ(θ,θ̇,θ̈)Δ`. `None` when the inertia is singular.
    fn acceleration(
        &self,
        theta_rad: &Joint<N>,
        theta_dot_rad_s: &Joint<N>,
        tau_nm: &Joint<N>,
        delta: &Joint<N>,
    ) -> Option<Joint<N>>;

    /// `f(t) = τ − C(θ,θ̇)θ̇ − G(θ)` of P3 eq. (8) [N·m].
    #[inline]
    fn f_term(
        &self,
        theta_rad: &Joint<N>,
        theta_dot_rad_s: &Joint<N>,
        tau_nm: &Joint<N>,
    ) -> Joint<N> {
        tau_nm
            - self.coriolis(theta_rad, theta_dot_rad_s) * theta_dot_rad_s
            - self.gravity(theta_rad)
    }
}

/// The two-link arm of P3 eqs. (38)–(42), point masses at the link ends.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwoLink {
    /// Length of link 1, `r₁` \[m\]. P3: 0.4.
    pub r1_m: f64,
    /// Length of link 2, `r₂` \[m\]. P3: 0.3.
    pub r2_m: f64,
    /// Nominal mass at the end of link 1, `m₁` \[kg\]. P3: 2.2.
    pub m1_kg: f64,
    /// Nominal mass at the end of link 2, `m₂` \[kg\]. P3: 1.6.
    pub m2_kg: f64,
    /// Gravitational acceleration `g` [m/s²]. P3: 9.81.
    pub g_m_s2: f64,
}

impl Default for TwoLink {
    fn default() -> Self {
        Self {
            r1_m: 0.4,
            r2_m: 0.3,
            m1_kg: 2.2,
            m2_kg: 1.6,
            g_m_s2: 9.81,
        }
    }
}

impl TwoLink {
    /// The arm with its masses increased by `delta_kg` (the true plant of a payload).
    pub fn with_payload(&self, delta_kg: &Joint<2>) -> Self {
        Self {
            m1_kg: self.m1_kg + delta_kg[0],
            m2_kg: self.m2_kg + delta_kg[1],
            ..*self
        }
    }

    /// The mass parameters `π = [(m₁+m₂)r₁², m₂r₂², m₂r₁r₂]` [kg·m²] that the dynamics are
    /// linear in (docs/maths.md §3.6): `Y_m·π = Mθ̈ + Cθ̇ + G`.
    pub fn mass_parameters(&self) -> SVector<f64, 3> {
        let (r1, r2) = (self.r1_m, self.r2_m);
        SVector::<f64, 3>::new(
            (self.m1_kg + self.m2_kg) * r1 * r1,
            self.m2_kg * r2 * r2,
            self.m2_kg * r1 * r2,
        )
    }

    /// The regressor `Y_m(θ, θ̇, θ̈)` of eq. (41)–(42) as docs/maths.md §3.6 corrects it [rad/s² and
    /// (g/r₁)·cos terms, 1/s²].
    pub fn regressor(
        &self,
        theta_rad: &Joint<2>,
        theta_dot_rad_s: &Joint<2>,
        theta_ddot_rad_s2: &Joint<2>,
    ) -> SMatrix<f64, 2, 3> {
        let (q1, q2) = (theta_rad[0], theta_rad[1]);
        let (w1, w2) = (theta_dot_rad_s[0], theta_dot_rad_s[1]);
        let (a1, a2) = (theta_ddot_rad_s2[0], theta_ddot_rad_s2[1]);
        let (s2, c2) = q2.sin_cos();
        let g_r1 = self.g_m_s2 / self.r1_m;
        let c1 = q1.cos();
        let c12 = (q1 + q2).cos();
        let y11 = a1 + g_r1 * c1;
        let y12 = a1 + a2;
        let y13 = (2.0 * a1 + a2) * c2 - w1 * w2 * s2 - (w1 + w2) * w2 * s2 + g_r1 * c12;
        let y23 = w1 * w1 * s2 + a1 * c2 + g_r1 * c12;
        SMatrix::<f64, 2, 3>::new(y11, y12, y13, 0.0, y12, y23)
    }

    /// `Φ_m` of eq. (41): `π(m + Δm) − π(m) = Φ_m·Δm` \[m²\].
    pub fn phi_m(&self) -> SMatrix<f64, 3, 2> {
        let (r1, r2) = (self.r1_m, self.r2_m);
        SMatrix::<f64, 3, 2>::new(r1 * r1, r1 * r1, 0.0, r2 * r2, 0.0, r1 * r2)
    }
}

impl Manipulator<2> for TwoLink {
    /// Eq. (38) with docs/maths.md §3.6's correction.
    fn mass_matrix(&self, theta_rad: &Joint<2>) -> JointMatrix<2> {
        let [a1, a2, a3] = self.mass_parameters().into();
        let c2 = theta_rad[1].cos();
        let m12 = a2 + a3 * c2;
        JointMatrix::<2>::new(a1 + a2 + 2.0 * a3 * c2, m12, m12, a2)
    }

    /// `∂M/∂θ₂·θ̇₂` of eq. (38).
    fn mass_matrix_dot(&self, theta_rad: &Joint<2>, theta_dot_rad_s: &Joint<2>) -> JointMatrix<2> {
        let a3 = self.mass_parameters()[2];
        let d = -a3 * theta_rad[1].sin() * theta_dot_rad_s[1];
        JointMatrix::<2>::new(2.0 * d, d, d, 0.0)
    }

    /// Eq. (39).
    fn coriolis(&self, theta_rad: &Joint<2>, theta_dot_rad_s: &Joint<2>) -> JointMatrix<2> {
        let h = self.mass_parameters()[2] * theta_rad[1].sin();
        let (w1, w2) = (theta_dot_rad_s[0], theta_dot_rad_s[1]);
        JointMatrix::<2>::new(-h * w2, -h * (w1 + w2), h * w1, 0.0)
    }

    /// Eq. (40).
    fn gravity(&self, theta_rad: &Joint<2>) -> Joint<2> {
        let g = self.g_m_s2;
        let c1 = theta_rad[0].cos();
        let c12 = (theta_rad[0] + theta_rad[1]).cos();
        let g2 = self.m2_kg * g * self.r2_m * c12;
        Joint::<2>::new((self.m1_kg + self.m2_kg) * g * self.r1_m * c1 + g2, g2)
    }

    /// `Jᵀ = −Y_m(θ,θ̇,θ̈)Φ_m` (eq. 41 with the sign of docs/maths.md §3.6: `Δ` = mass increment).
    fn payload_jt(
        &self,
        theta_rad: &Joint<2>,
        theta_dot_rad_s: &Joint<2>,
        theta_ddot_rad_s2: &Joint<2>,
    ) -> JointMatrix<2> {
        -(self.regressor(theta_rad, theta_dot_rad_s, theta_ddot_rad_s2) * self.phi_m())
    }

    /// The arm with masses `m + Δm`: `θ̈ = M(m+Δm)⁻¹(τ − C(m+Δm)θ̇ − G(m+Δm))`, which is the
    /// solution of eq. (1) with `Jᵀ = −Y_mΦ_m` because the dynamics are linear in `π`.
    fn acceleration(
        &self,
        theta_rad: &Joint<2>,
        theta_dot_rad_s: &Joint<2>,
        tau_nm: &Joint<2>,
        delta: &Joint<2>,
    ) -> Option<Joint<2>> {
        let truth = self.with_payload(delta);
        let rhs = truth.f_term(theta_rad, theta_dot_rad_s, tau_nm);
        truth.mass_matrix(theta_rad).lu().solve(&rhs)
    }
}

/// The single-link arm of P3 eq. (43) with docs/maths.md §3.7's assumptions.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SingleLink {
    /// Arm length `L` \[m\]. P3: 18.6 cm (19.8 cm in eq. 44's text; docs/maths.md §3.7).
    pub length_m: f64,
    /// Link mass \[kg\]. P3: 0.225.
    pub link_mass_kg: f64,
    /// Load mass at the end \[kg\]. P3: 0.298.
    pub load_mass_kg: f64,
    /// Gravitational acceleration `g` [m/s²]. P3: 9.8.
    pub g_m_s2: f64,
}

impl Default for SingleLink {
    fn default() -> Self {
        Self {
            length_m: 0.186,
            link_mass_kg: 0.225,
            load_mass_kg: 0.298,
            g_m_s2: 9.8,
        }
    }
}

impl SingleLink {
    /// `M = (m_link/3 + m_load)L²` [kg·m²] (docs/maths.md §3.7 \[A\]: a uniform rod plus an end mass).
    pub fn inertia_kg_m2(&self) -> f64 {
        (self.link_mass_kg / 3.0 + self.load_mass_kg) * self.length_m * self.length_m
    }

    /// `m = m_link/2 + m_load` \[kg\], the mass of `mgL·cos θ` (docs/maths.md §3.7 \[A\]).
    pub fn gravity_mass_kg(&self) -> f64 {
        self.link_mass_kg / 2.0 + self.load_mass_kg
    }
}

impl Manipulator<1> for SingleLink {
    fn mass_matrix(&self, _theta_rad: &Joint<1>) -> JointMatrix<1> {
        JointMatrix::<1>::new(self.inertia_kg_m2())
    }

    fn mass_matrix_dot(&self, _: &Joint<1>, _: &Joint<1>) -> JointMatrix<1> {
        JointMatrix::<1>::zeros()
    }

    fn coriolis(&self, _: &Joint<1>, _: &Joint<1>) -> JointMatrix<1> {
        JointMatrix::<1>::zeros()
    }

    /// `mgL·cos θ` (eq. 43).
    fn gravity(&self, theta_rad: &Joint<1>) -> Joint<1> {
        Joint::<1>::new(self.gravity_mass_kg() * self.g_m_s2 * self.length_m * theta_rad[0].cos())
    }

    /// `Jᵀ = gL·sin θ` (eq. 43 as written; docs/maths.md §3.7 flags the sin/cos mismatch).
    fn payload_jt(&self, theta_rad: &Joint<1>, _: &Joint<1>, _: &Joint<1>) -> JointMatrix<1> {
        JointMatrix::<1>::new(self.g_m_s2 * self.length_m * theta_rad[0].sin())
    }

    /// Eq. (43) solved for `θ̈`.
    fn acceleration(
        &self,
        theta_rad: &Joint<1>,
        theta_dot_rad_s: &Joint<1>,
        tau_nm: &Joint<1>,
        delta: &Joint<1>,
    ) -> Option<Joint<1>> {
        let zero = Joint::<1>::zeros();
        let rhs = self.f_term(theta_rad, theta_dot_rad_s, tau_nm)
            + self.payload_jt(theta_rad, theta_dot_rad_s, &zero) * delta;
        let m = self.inertia_kg_m2();
        (m > 0.0).then(|| rhs / m)
    }
}

/// One arm carrying its true payload, stepped with RK4 sub-steps under a held torque.
#[derive(Clone, Copy, Debug)]
pub struct ArmPlant<const N: usize, A: Manipulator<N>> {
    arm: A,
    theta: Joint<N>,
    theta_dot: Joint<N>,
    theta_ddot: Joint<N>,
    samples: u64,
    sample_period_s: f64,
    substeps: usize,
    h_s: f64,
}

impl<const N: usize, A: Manipulator<N> + Copy> ArmPlant<N, A> {
    /// An arm in the state `(θ₀, θ̇₀)` at t = 0, stepped every `sample_period_s` with RK4
    /// sub-steps of about `substep_s` (rounded to a whole number per period).
    pub fn new(
        arm: A,
        theta0_rad: Joint<N>,
        theta_dot0_rad_s: Joint<N>,
        sample_period_s: f64,
        substep_s: f64,
    ) -> Self {
        let substeps = (sample_period_s / substep_s).round().max(1.0) as usize;
        Self {
            arm,
            theta: theta0_rad,
            theta_dot: theta_dot0_rad_s,
            theta_ddot: Joint::<N>::zeros(),
            samples: 0,
            sample_period_s,
            substeps,
            h_s: sample_period_s / substeps as f64,
        }
    }

    /// Move the state by whole ulps (before the first step: the round-off sensitivity study,
    /// [`Perturbation`](super::perturb::Perturbation)); components in the order
    /// `[θ₁ … θ_N, θ̇₁ … θ̇_N]`.
    pub fn perturb(&mut self, p: super::perturb::Perturbation) {
        p.apply(self.theta.as_mut_slice());
        // The velocities are components N.. (an index below N names no velocity).
        p.after(N).apply(self.theta_dot.as_mut_slice());
    }

    /// The nominal arm (payload-free model).
    pub fn arm(&self) -> &A {
        &self.arm
    }

    /// Joint angles `θ` \[rad\].
    pub fn theta_rad(&self) -> &Joint<N> {
        &self.theta
    }

    /// Joint rates `θ̇` [rad/s].
    pub fn theta_dot_rad_s(&self) -> &Joint<N> {
        &self.theta_dot
    }

    /// The acceleration at the end of the last step, `θ̈(t_k⁻)` [rad/s²] (zero before the
    /// first step): what a sensor reading at the sample instant gives.
    pub fn theta_ddot_rad_s2(&self) -> &Joint<N> {
        &self.theta_ddot
    }

    /// Simulated time \[s\].
    pub fn time_s(&self) -> f64 {
        self.samples as f64 * self.sample_period_s
    }

    /// `θ̈` now under the torque `τ`, payload `Δ` and additive acceleration `d` (eq. 1, 44).
    /// A singular inertia gives NaN.
    #[inline]
    pub fn acceleration_under(
        &self,
        tau_nm: &Joint<N>,
        delta: &Joint<N>,
        d_rad_s2: &Joint<N>,
    ) -> Joint<N> {
        self.arm
            .acceleration(&self.theta, &self.theta_dot, tau_nm, delta)
            .map_or(Joint::<N>::from_element(f64::NAN), |a| a + d_rad_s2)
    }

    /// Advance one sample period with the held torque `τ` and payload `Δ`; `d(t)` is an
    /// additive acceleration disturbance [rad/s²] evaluated inside the sub-steps (eq. 44).
    pub fn step(&mut self, tau_nm: &Joint<N>, delta: &Joint<N>, d: impl Fn(f64) -> Joint<N>) {
        let arm = self.arm;
        let accel = |t: f64, q: &Joint<N>, w: &Joint<N>| {
            arm.acceleration(q, w, tau_nm, delta)
                .map_or(Joint::<N>::from_element(f64::NAN), |a| a + d(t))
        };
        let h = self.h_s;
        let t0 = self.time_s();
        for i in 0..self.substeps {
            let (t, q, w) = (t0 + i as f64 * h, self.theta, self.theta_dot);
            let k1v = accel(t, &q, &w);
            let k1q = w;
            let k2q = w + k1v * (0.5 * h);
            let k2v = accel(t + 0.5 * h, &(q + k1q * (0.5 * h)), &k2q);
            let k3q = w + k2v * (0.5 * h);
            let k3v = accel(t + 0.5 * h, &(q + k2q * (0.5 * h)), &k3q);
            let k4q = w + k3v * h;
            let k4v = accel(t + h, &(q + k3q * h), &k4q);
            self.theta = q + (k1q + (k2q + k3q) * 2.0 + k4q) * (h / 6.0);
            self.theta_dot = w + (k1v + (k2v + k3v) * 2.0 + k4v) * (h / 6.0);
        }
        self.samples += 1;
        self.theta_ddot = accel(self.time_s(), &self.theta, &self.theta_dot);
    }
}
