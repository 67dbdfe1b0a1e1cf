//! P3's maths on known trajectories: properties that fail if the maths is wrong
//! (P3 eqs. 1–45, docs/maths.md §3).

use ehactl::control::obsmc::{JointReference, Obsmc, Switch};
use ehactl::model::manipulator::{ArmPlant, Joint, JointMatrix, Manipulator, SingleLink, TwoLink};
use ehactl::observer::ando::{Ando, AndoInput, AndoParams, ChenNdo, SingularGuard};
use nalgebra::{SMatrix, SVector};

/// A small deterministic generator for property tests.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / (a.abs().max(b.abs()).max(1e-300))
}

/// docs/maths.md §3.6: `Y_m·π = Mθ̈ + Cθ̇ + G` with the corrected mass matrix, and the payload form of
/// eq. (1): the arm with masses `m + Δm` is the nominal arm with `JᵀΔ`, `Jᵀ = −Y_mΦ_m` — both
/// to rounding, on random states and masses. Also `Ṁ − 2C` is skew and `Ṁ` is `dM/dt`.
#[test]
fn the_two_link_regressor_identity_holds_to_rounding() {
    let mut g = Lcg(7);
    for _ in 0..2000 {
        let arm = TwoLink {
            r1_m: 0.2 + 0.5 * (g.next() + 1.0),
            r2_m: 0.1 + 0.4 * (g.next() + 1.0),
            m1_kg: 0.5 + 2.0 * (g.next() + 1.0),
            m2_kg: 0.5 + 2.0 * (g.next() + 1.0),
            g_m_s2: 9.81,
        };
        let q = Joint::<2>::new(3.0 * g.next(), 3.0 * g.next());
        let w = Joint::<2>::new(4.0 * g.next(), 4.0 * g.next());
        let a = Joint::<2>::new(20.0 * g.next(), 20.0 * g.next());
        let lhs = arm.regressor(&q, &w, &a) * arm.mass_parameters();
        let rhs = arm.mass_matrix(&q) * a + arm.coriolis(&q, &w) * w + arm.gravity(&q);
        let scale = rhs.abs().max() + 1.0;
        assert!(
            (lhs - rhs).abs().max() < 1e-13 * scale,
            "Y_m·π = {lhs:?} vs Mθ̈+Cθ̇+G = {rhs:?}"
        );
        // The payload form of eq. (1).
        let dm = Joint::<2>::new(0.7 * (g.next() + 1.0), 0.7 * (g.next() + 1.0));
        let heavy = arm.with_payload(&dm);
        let truth = heavy.mass_matrix(&q) * a + heavy.coriolis(&q, &w) * w + heavy.gravity(&q);
        let nominal = rhs - arm.payload_jt(&q, &w, &a) * dm;
        assert!((truth - nominal).abs().max() < 1e-13 * scale);
        // Skew symmetry of Ṁ − 2C (eq. 5) and Ṁ = dM/dt along θ̇ (central difference).
        let n = arm.mass_matrix_dot(&q, &w) - arm.coriolis(&q, &w) * 2.0;
        assert!((n + n.transpose()).abs().max() < 1e-13 * scale);
        let h = 1e-6;
        let fd = (arm.mass_matrix(&(q + w * h)) - arm.mass_matrix(&(q - w * h))) / (2.0 * h);
        assert!((fd - arm.mass_matrix_dot(&q, &w)).abs().max() < 1e-6 * scale);
    }
    // The forward dynamics solve eq. (1) with the payload.
    let arm = TwoLink::default();
    let (q, w, tau) = (
        Joint::<2>::new(0.3, -0.8),
        Joint::<2>::new(1.0, 2.0),
        Joint::<2>::new(5.0, -1.0),
    );
    let dm = Joint::<2>::new(0.4, 0.25);
    let a = arm.acceleration(&q, &w, &tau, &dm).unwrap();
    let res = arm.mass_matrix(&q) * a + arm.coriolis(&q, &w) * w + arm.gravity(&q)
        - tau
        - arm.payload_jt(&q, &w, &a) * dm;
    assert!(res.abs().max() < 1e-12, "residual {res:?}");
}

/// The two-link arm along a known trajectory: `θ₁ = 0.6 sin 2t`, `θ₂ = 0.2 sin t`, and its
/// `Jᵀ(θ, θ̇, θ̈)`, which stays well away from singular there.
fn known_jt(t: f64) -> JointMatrix<2> {
    let arm = TwoLink::default();
    let q = Joint::<2>::new(0.6 * (2.0 * t).sin(), 0.2 * t.sin());
    let w = Joint::<2>::new(1.2 * (2.0 * t).cos(), 0.2 * t.cos());
    let a = Joint::<2>::new(-2.4 * (2.0 * t).sin(), -0.2 * t.sin());
    arm.payload_jt(&q, &w, &a)
}

/// Eq. (30): `‖l(t)Jᵀ(t) − ηI‖_F = e^{−μt}‖l(0)Jᵀ(0) − ηI‖_F` on a known trajectory, with
/// `J̇ᵀ` given exactly and with the backward difference the simulations use. Stepped at
/// 10 kHz: explicit Euler leaves a floor `≈ l·J̈ᵀ·T_s/(2μ)` (2e-3 of the start at 1 kHz), so
/// the rate is checked over the first 1.2 s, where the error is still far above it.
#[test]
fn the_gain_error_decays_at_rate_mu() {
    let (eta, mu, dt) = (10.0, 5.0, 1e-4);
    for backward in [false, true] {
        // Eq. (22) exactly: the plain inverse (the trajectory is regular).
        let params = AndoParams {
            eta_per_s: eta,
            mu_per_s: mu,
            guard: SingularGuard {
                damping: 0.0,
                det_min: 0.0,
                reseed_on_exit: false,
            },
        };
        let mut o = Ando::<2>::new(params, JointMatrix::<2>::zeros());
        let e0 = o.gain_error(&known_jt(0.0));
        assert!((e0 - eta * 2f64.sqrt()).abs() < 1e-12);
        let mut worst: f64 = 0.0;
        let mut final_ratio = f64::NAN;
        let m = TwoLink::default().mass_matrix(&Joint::<2>::zeros());
        for k in 0..=30_000 {
            let t = k as f64 * dt;
            let jt = known_jt(t);
            let e = o.gain_error(&jt);
            if k % 1000 == 0 && k > 0 && t <= 1.2 + 1e-9 {
                let ratio = (e / e0) / (-mu * t).exp();
                worst = worst.max((ratio - 1.0).abs());
            }
            final_ratio = e / e0;
            let jt_dot = (known_jt(t + 1e-6) - known_jt(t - 1e-6)) / 2e-6;
            o.update(
                &AndoInput {
                    m,
                    m_dot: JointMatrix::<2>::zeros(),
                    theta_dot: Joint::<2>::zeros(),
                    f: Joint::<2>::zeros(),
                    jt,
                    jt_dot: if backward { None } else { Some(jt_dot) },
                },
                dt,
            );
            assert!(!o.frozen(), "the trajectory is regular");
        }
        println!(
            "backward difference {backward}: worst |ratio − 1| over 0.1..1.2 s = {worst:.2e}, \
             ‖lJᵀ − ηI‖(3 s)/‖·‖(0) = {final_ratio:.2e}"
        );
        let tol = if backward { 0.03 } else { 0.01 };
        assert!(worst < tol, "‖lJᵀ − ηI‖ off e^(−μt) by {worst}");
        assert!(final_ratio < 1e-4, "not converged: {final_ratio}");
    }
}

/// The closed loop of eq. (33) on the two-link arm, the ANDO estimating the payload.
struct TwoLinkRun {
    delta_hat: Vec<Joint<2>>,
    js: Vec<Joint<2>>,
    frozen: usize,
    max_gain: f64,
}

fn run_two_link(
    delta: Joint<2>,
    theta0: Joint<2>,
    amplitude2: f64,
    seconds: f64,
    eps: f64,
) -> TwoLinkRun {
    let (ts, arm) = (1e-3, TwoLink::default());
    let mut plant = ArmPlant::new(arm, theta0, Joint::<2>::new(2.0, 0.0), ts, 1e-4);
    let mut ando = Ando::<2>::new(
        AndoParams {
            eta_per_s: 10.0,
            mu_per_s: 5.0,
            guard: SingularGuard::default(),
        },
        JointMatrix::<2>::zeros(),
    );
    let ctrl = Obsmc {
        lambda_per_s: Joint::<2>::new(10.0, 10.0),
        gamma: 0.35,
        switch: Switch::Smooth(eps),
    };
    let zero = Joint::<2>::zeros();
    let mut out = TwoLinkRun {
        delta_hat: Vec::new(),
        js: Vec::new(),
        frozen: 0,
        max_gain: 0.0,
    };
    let n = (seconds / ts) as usize;
    for k in 0..=n {
        let t = k as f64 * ts;
        let r = JointReference {
            theta_rad: Joint::<2>::new((2.0 * t).sin(), amplitude2 * (2.0 * t).sin()),
            theta_dot_rad_s: Joint::<2>::new(
                2.0 * (2.0 * t).cos(),
                2.0 * amplitude2 * (2.0 * t).cos(),
            ),
            theta_ddot_rad_s2: Joint::<2>::new(
                -4.0 * (2.0 * t).sin(),
                -4.0 * amplitude2 * (2.0 * t).sin(),
            ),
        };
        let (q, w) = (*plant.theta_rad(), *plant.theta_dot_rad_s());
        let m = arm.mass_matrix(&q);
        let d_hat = ando.estimate(&m, &w);
        let jt_ctrl = arm.payload_jt(&q, &w, plant.theta_ddot_rad_s2());
        let c = ctrl.torque(&arm, &q, &w, &r, &jt_ctrl, &d_hat);
        let a_next = plant.acceleration_under(&c.tau_nm, &delta, &zero);
        let st = ando.update(
            &AndoInput {
                m,
                m_dot: arm.mass_matrix_dot(&q, &w),
                theta_dot: w,
                f: arm.f_term(&q, &w, &c.tau_nm),
                jt: arm.payload_jt(&q, &w, &a_next),
                jt_dot: None,
            },
            ts,
        );
        out.frozen += usize::from(st.frozen);
        out.max_gain = out.max_gain.max(ando.gain().abs().max());
        out.delta_hat.push(d_hat);
        out.js.push(c.switch_arg);
        plant.step(&c.tau_nm, &delta, |_| zero);
    }
    out
}

/// A constant payload on the two-link arm under OBSMC: the ANDO's estimate converges to it.
#[test]
fn the_payload_estimate_converges_to_a_constant_true_payload() {
    let delta = Joint::<2>::new(0.3, 0.5);
    let r = run_two_link(delta, Joint::<2>::zeros(), 0.0, 6.0, 0.05);
    assert_eq!(r.frozen, 0);
    for (k, d) in r.delta_hat.iter().enumerate().skip(3000) {
        let err = (d - delta).abs().max();
        assert!(err < 0.01 * 0.3, "t = {} s: Δ̂ = {d:?}", k as f64 * 1e-3);
    }
    // Explicit Euler at 1 kHz leaves an O(T_s) error: 1.3e-3 kg here, 1.3e-4 kg at 10 kHz.
    let last = r.delta_hat.last().unwrap();
    assert!((last - delta).abs().max() < 2e-3, "Δ̂(6 s) = {last:?}");
}

/// OBSMC drives the sliding variable into the boundary layer of the smooth switch: from an
/// initial error of 0.3 rad per joint, `|(Js)_i| ≤ ε` once reached, with the payload unknown.
#[test]
fn obsmc_drives_s_to_the_boundary_layer() {
    let eps = 0.05;
    let r = run_two_link(
        Joint::<2>::new(0.3, 0.5),
        Joint::<2>::new(0.3, -0.3),
        0.0,
        8.0,
        eps,
    );
    let start = r.js[0].abs().max();
    assert!(
        start > 20.0 * eps,
        "starts outside the layer: |Js| = {start}"
    );
    let reached =
        r.js.iter()
            .position(|js| js.abs().max() <= eps)
            .expect("reaches the layer");
    println!("reached |Js| ≤ ε after {} s", reached as f64 * 1e-3);
    assert!(reached < 2000, "reached after {} ms", reached);
    let after: f64 = r.js[reached + 500..]
        .iter()
        .map(|js| js.abs().max())
        .fold(0.0, f64::max);
    assert!(after <= eps, "left the layer: max |Js| = {after}");
}

/// A scalar `Jᵀ(t) = sin t` through zero (as the single link's `gL sin θ` at θ = 0): the guard
/// keeps the gain finite and bounded, and after the window `lJᵀ` is back at η; without the
/// guard the gain blows up.
#[test]
fn the_guard_keeps_the_gain_finite_through_a_singular_jt() {
    let run = |guard: SingularGuard| {
        let mut o = Ando::<1>::new(
            AndoParams {
                eta_per_s: 6.0,
                mu_per_s: 2.0,
                guard,
            },
            SMatrix::<f64, 1, 1>::new(6.0),
        );
        let dt = 1e-3;
        let mut max_l: f64 = 0.0;
        let mut l_jt_after = f64::NAN;
        let mut frozen = 0;
        // t from 1 to 5.5 s: sin t crosses 0 at π.
        for k in 0..4500 {
            let t = 1.0 + k as f64 * dt;
            let jt = SMatrix::<f64, 1, 1>::new(t.sin());
            let st = o.update(
                &AndoInput {
                    m: SMatrix::<f64, 1, 1>::new(1.0),
                    m_dot: SMatrix::<f64, 1, 1>::zeros(),
                    theta_dot: SVector::<f64, 1>::new(0.0),
                    f: SVector::<f64, 1>::new(0.0),
                    jt,
                    jt_dot: None,
                },
                dt,
            );
            frozen += usize::from(st.frozen);
            max_l = max_l.max(o.gain()[0].abs());
            if (t - 4.5).abs() < dt / 2.0 {
                l_jt_after = o.gain()[0] * (t + dt).sin();
            }
        }
        (max_l, l_jt_after, frozen)
    };
    let (max_l, l_jt, frozen) = run(SingularGuard {
        damping: 0.01,
        det_min: 0.1,
        reseed_on_exit: true,
    });
    println!("guarded: max |l| = {max_l}, lJᵀ(4.5 s) = {l_jt}, {frozen} frozen samples");
    assert!(
        max_l.is_finite() && max_l < 6.0 / 0.1 * 1.5,
        "max |l| = {max_l}"
    );
    assert!(frozen > 150 && frozen < 250, "{frozen} frozen samples");
    assert!((l_jt - 6.0).abs() < 0.1, "lJᵀ after the window = {l_jt}");
    // The plain freeze of docs/maths.md §3.8.2: finite, but l·Jᵀ leaves the window near −η and recovers at μ.
    let (max_l, l_jt, _) = run(SingularGuard {
        damping: 0.01,
        det_min: 0.1,
        reseed_on_exit: false,
    });
    println!("frozen only: max |l| = {max_l}, lJᵀ(4.5 s) = {l_jt}");
    assert!(max_l.is_finite() && max_l < 6.0 / 0.1 * 1.5);
    assert!(l_jt < 5.5, "lJᵀ(4.5 s) = {l_jt}: recovers only at rate μ");
    // No guard: (Jᵀ)⁻¹ blows up.
    let (max_l, _, _) = run(SingularGuard {
        damping: 0.0,
        det_min: 0.0,
        reseed_on_exit: false,
    });
    println!("unguarded: max |l| = {max_l}");
    assert!(
        max_l.is_nan() || max_l >= 1e4,
        "unguarded max |l| = {max_l}"
    );
}

/// docs/maths.md §3.8.4: once `lJᵀ = ηI`, the ANDO is Chen's NDO with gain η. On the single link with a
/// lumped acceleration disturbance `d = sin(ωt)` (`Jᵀ = M`, eq. 44), the two estimates agree once
/// the gain has converged, and both have the error amplitude `ω/√(ω² + η²)` of `s/(s+η)`.
#[test]
fn the_converged_ando_is_chens_ndo_with_gain_eta() {
    let arm = SingleLink::default();
    let (ts, eta, omega) = (1e-3, 6.0, 2.0);
    let mut plant = ArmPlant::new(arm, Joint::<1>::zeros(), Joint::<1>::zeros(), ts, 1e-4);
    let mut ndo = ChenNdo::<1>::new(eta);
    // Jᵀ = M is never singular: no guard.
    let mut ando = Ando::<1>::new(
        AndoParams {
            eta_per_s: eta,
            mu_per_s: 2.0,
            guard: SingularGuard {
                damping: 0.0,
                det_min: 0.0,
                reseed_on_exit: false,
            },
        },
        JointMatrix::<1>::zeros(),
    );
    let m = arm.mass_matrix(&Joint::<1>::zeros());
    let zero = Joint::<1>::zeros();
    let (mut diff, mut err_ndo, mut err_ando): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for k in 0..=30_000 {
        let t = k as f64 * ts;
        let (q, w) = (*plant.theta_rad(), *plant.theta_dot_rad_s());
        let d = (omega * t).sin();
        let dn = ndo.estimate(&w)[0];
        let da = ando.estimate(&m, &w)[0];
        // A PD hold on the link (the observers do not care which torque).
        let tau = arm.gravity(&q) - m * (q * 20.0 + w * 8.0);
        let f = arm.f_term(&q, &w, &tau);
        ndo.update(&w, &(m.try_inverse().unwrap() * f), ts);
        ando.update(
            &AndoInput {
                m,
                m_dot: JointMatrix::<1>::zeros(),
                theta_dot: w,
                f,
                jt: m,
                jt_dot: None,
            },
            ts,
        );
        if t > 15.0 {
            diff = diff.max((dn - da).abs());
            err_ndo = err_ndo.max((d - dn).abs());
            err_ando = err_ando.max((d - da).abs());
        }
        plant.step(&tau, &zero, |s| Joint::<1>::new((omega * s).sin()));
    }
    let theory = omega / (omega * omega + eta * eta).sqrt();
    println!(
        "max |d − d̂|: NDO {err_ndo}, ANDO {err_ando}, theory {theory}; |d̂_NDO − d̂_ANDO| ≤ {diff}"
    );
    assert!(rel(err_ndo, theory) < 0.02, "NDO {err_ndo} vs {theory}");
    assert!(rel(err_ando, theory) < 0.02, "ANDO {err_ando} vs {theory}");
    assert!(diff < 1e-4, "ANDO and NDO differ by {diff}");
}
