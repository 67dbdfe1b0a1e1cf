//! The NDO-SMC on known plants: properties that fail if the maths is wrong
//! (P2 eqs. 9–39, docs/maths.md §2.5–2.9, §4.3).

use ehactl::control::reference::RefSample;
use ehactl::control::smc::{
    BandSelector, BoundaryLayer, Law, Surface, SwitchingGain, switching_gain,
};
use ehactl::control::{ControlInput, NdoSmc, SmcParams};

fn params(law: Law, gain: SwitchingGain, bl: BoundaryLayer) -> SmcParams {
    SmcParams {
        surface: Surface::General {
            c0_per_s2: 400.0,
            c1_per_s: 40.0,
        },
        law,
        switching_gain: gain,
        boundary_layer: bl,
        k_per_s: 5.0,
        eta_m_s3: 50.0,
        d_bar_m_s3: 30.0,
        g_min_factor: 0.75,
        g_max_factor: 1.25,
        ndo_gain_per_s: 20.0,
        ndo: Default::default(),
        filter_tau_s: 0.02,
        u_max_v: 1e9,
        safe_command_v: 0.0,
    }
}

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

/// `Q` always covers its bound: eq. (18) for the conventional gain, eq. (32) for the NDO
/// gain of eq. (36), and the composite bound of docs/maths.md §4.3.
#[test]
fn the_switching_gain_always_covers_its_bound() {
    let mut rng = Lcg(1);
    for _ in 0..100_000 {
        let (f, w, d) = (1e4 * rng.next(), 1e4 * rng.next(), 1e3 * rng.next());
        for gain in [
            SwitchingGain::Conventional,
            SwitchingGain::Ndo,
            SwitchingGain::NdoBound,
            SwitchingGain::Composite,
        ] {
            let p = params(Law::Paper, gain, BoundaryLayer::None);
            let b = p.beta();
            let q = switching_gain(&p, f, w, d);
            let bound = match gain {
                SwitchingGain::Conventional => {
                    b * (p.d_bar_m_s3 + p.eta_m_s3) + (b - 1.0) * (f + w).abs()
                }
                SwitchingGain::Ndo | SwitchingGain::NdoBound => {
                    b * (d.abs() + p.eta_m_s3) + (b - 1.0) * (f + w).abs()
                }
                SwitchingGain::Composite => b * p.eta_m_s3 + (b - 1.0) * (f + w + d).abs(),
            };
            assert!(
                q >= bound * (1.0 - 1e-12),
                "{gain:?}: Q {q} below {bound} (f {f}, w {w}, D̂ {d})"
            );
            assert!(q > 0.0);
        }
    }
}

/// The reaching condition (eq. 17, 38): outside the boundary layer `S·Ṡ ≤ −(η − |e_D|)·|S|`
/// for every true gain `g ∈ [g_min, g_max]` and disturbance `D = D̂ + e_D` with `|e_D| < η`.
#[test]
fn outside_the_layer_the_surface_is_attracted_for_any_gain_in_its_bounds() {
    let mut rng = Lcg(7);
    for (law, gain) in [
        (Law::Paper, SwitchingGain::Ndo),
        (Law::Paper, SwitchingGain::NdoBound),
        (Law::Composite, SwitchingGain::Composite),
    ] {
        let p = params(law, gain, BoundaryLayer::Fixed { phi_m_s2: 1.0 });
        let (c0, c1) = p.surface.coefficients();
        for _ in 0..20_000 {
            let mut ctrl = NdoSmc::new(p, 1e-3);
            let g_model = 10.0 + 5.0 * rng.next().abs();
            let x = [0.1 * rng.next(), rng.next(), 10.0 * rng.next()];
            let reference = RefSample {
                y_m: 0.1 * rng.next(),
                y_dot_m_s: rng.next(),
                y_ddot_m_s2: 10.0 * rng.next(),
                y_dddot_m_s3: 100.0 * rng.next(),
            };
            let f_hat = 100.0 * rng.next();
            let out = ctrl.step(&ControlInput {
                x,
                f_hat,
                g_model,
                reference,
            });
            if out.s.abs() <= 1.0 {
                continue;
            }
            // The true plant: ẋ₃ = f̂ + g·u + D, with D = D̂ + e_D.
            let g_true = g_model * (0.75 + 0.5 * (0.5 + 0.5 * rng.next()));
            let e_d = 0.9 * p.eta_m_s3 * rng.next();
            let x3_dot = f_hat + g_true * out.u_v + out.d_hat + e_d;
            let s_dot = x3_dot - reference.y_dddot_m_s3 + c1 * out.e[2] + c0 * out.e[1];
            let margin = (p.eta_m_s3 - e_d.abs()) * out.s.abs();
            assert!(
                out.s * s_dot <= -margin * (1.0 - 1e-9),
                "{law:?}: S {} Ṡ {s_dot}, margin {margin}",
                out.s
            );
        }
    }
}

/// The third-order test plant `ẋ₃ = f + g·u + D` with a gain the controller only knows within
/// its bounds and a time-varying disturbance, integrated with small sub-steps.
struct ThirdOrder {
    x: [f64; 3],
}

impl ThirdOrder {
    fn f(&self) -> f64 {
        -30.0 * self.x[2] - 200.0 * self.x[1]
    }
    fn step(&mut self, u: f64, g: f64, d: f64, dt: f64) {
        let n = 20;
        let h = dt / n as f64;
        for _ in 0..n {
            let x3_dot = self.f() + g * u + d;
            self.x[0] += h * self.x[1];
            self.x[1] += h * self.x[2];
            self.x[2] += h * x3_dot;
        }
    }
}

/// The sliding variable enters the boundary layer in finite time (about |S₀|/η) and stays.
#[test]
fn the_sliding_variable_enters_the_boundary_layer_in_finite_time() {
    let dt = 1e-3;
    for (law, gain) in [
        (Law::Paper, SwitchingGain::Ndo),
        (Law::Composite, SwitchingGain::Composite),
    ] {
        let phi = 2.0;
        let p = params(law, gain, BoundaryLayer::Fixed { phi_m_s2: phi });
        let mut ctrl = NdoSmc::new(p, dt);
        let mut plant = ThirdOrder {
            x: [0.05, 0.0, 0.0],
        };
        let g_model = 20.0;
        let mut entered = None;
        let mut s0 = None;
        for k in 0..5000 {
            let t = k as f64 * dt;
            let out = ctrl.step(&ControlInput {
                x: plant.x,
                f_hat: plant.f(),
                g_model,
                reference: RefSample::default(),
            });
            let s0 = *s0.get_or_insert(out.s.abs());
            match entered {
                None if out.s.abs() <= phi => entered = Some(t),
                Some(t0) if t > t0 + 0.05 => {
                    assert!(
                        out.s.abs() <= 1.5 * phi,
                        "{law:?}: left the layer at {t}: S {}",
                        out.s
                    )
                }
                _ => {}
            }
            let d = 20.0 * (3.0 * t).sin();
            plant.step(out.u_v, 1.2 * g_model, d, dt);
            if k == 4999 {
                let t0 = entered.expect("never entered the layer");
                // Reaching time bound |S₀|/η (eq. 17), with the K·S term only helping.
                assert!(
                    t0 <= s0 / p.eta_m_s3 + 0.01,
                    "{law:?}: entered at {t0}, bound {}",
                    s0 / p.eta_m_s3
                );
                // Inside the layer the error obeys ë + c₁ė + c₀e = S with |S| ≤ 1.5φ, so in steady
                // state |e| ≤ 1.5φ/c₀ (from the 50 mm initial error).
                let (c0, _) = p.surface.coefficients();
                assert!(
                    plant.x[0].abs() <= 1.5 * phi / c0,
                    "{law:?}: position error {}",
                    plant.x[0]
                );
            }
        }
    }
}

/// The varying boundary layer switches at the thresholds (after its dwell) and never between.
#[test]
fn the_varying_boundary_layer_switches_at_the_thresholds_and_not_in_between() {
    let eps = [0.15, 0.5];
    let (dt, dwell) = (1e-3, 0.02);
    let mut b = BandSelector::default();
    // A slow ramp of |ẽ_D| from 0 to 1 over 10 s: band 0 until ε₁ (+dwell), 1 until ε₂, then 2.
    let mut changes = Vec::new();
    let mut last = b.band();
    for k in 0..10_000 {
        let e = k as f64 * 1e-4;
        let band = b.update(e, eps, dwell, dt);
        if band != last {
            changes.push((e, band));
            last = band;
        }
    }
    assert_eq!(changes.len(), 3, "{changes:?}"); // 1 → 0 at the start, then 0 → 1, 1 → 2
    assert_eq!(changes[0].1, 0);
    assert!(changes[0].0 <= eps[0]);
    let (e1, b1) = changes[1];
    assert_eq!(b1, 1);
    assert!(
        e1 > eps[0] && e1 <= eps[0] + 1e-4 * (dwell / dt + 1.0),
        "0 → 1 at {e1}"
    );
    let (e2, b2) = changes[2];
    assert_eq!(b2, 2);
    assert!(
        e2 >= eps[1] && e2 <= eps[1] + 1e-4 * (dwell / dt + 1.0),
        "1 → 2 at {e2}"
    );
    // Noise across a threshold that never holds for the dwell does not toggle the band.
    let mut b = BandSelector::default();
    for _ in 0..100 {
        b.update(0.3, eps, dwell, dt);
    }
    assert_eq!(b.band(), 1);
    for k in 0..10_000 {
        let e = if (k / 10) % 2 == 0 { 0.49 } else { 0.51 }; // 10 ms above, 10 ms below ε₂
        assert_eq!(b.update(e, eps, dwell, dt), 1, "toggled at sample {k}");
    }
}

/// With the command saturated for a long time, the NDO (fed the applied command) keeps
/// estimating the true disturbance instead of winding up.
#[test]
fn saturation_with_anti_windup_does_not_wind_up_the_ndo() {
    let dt = 1e-3;
    let mut p = params(
        Law::Composite,
        SwitchingGain::Composite,
        BoundaryLayer::Fixed { phi_m_s2: 1.0 },
    );
    p.u_max_v = 0.5;
    let mut ctrl = NdoSmc::new(p, dt);
    let mut plant = ThirdOrder { x: [0.0; 3] };
    let g_model = 20.0;
    let d_true = 8.0;
    let far = RefSample {
        y_m: 1.0,
        ..Default::default()
    };
    let mut saturated = 0;
    for k in 0..4000 {
        let out = ctrl.step(&ControlInput {
            x: plant.x,
            f_hat: plant.f(),
            g_model,
            reference: far,
        });
        saturated += usize::from(out.saturated);
        if k > 1000 {
            // The NDO sees ĝ·u with ĝ = 0.968·g; the plant's g = g_model, so the estimate is
            // D + (g − ĝ)·u, bounded by the saturated u.
            let expected = d_true + (g_model - out.g_hat) * out.u_v;
            assert!(
                (out.d_hat - expected).abs() < 0.05 * d_true,
                "D̂ {} vs {expected}",
                out.d_hat
            );
        }
        plant.step(out.u_v, g_model, d_true, dt);
    }
    assert!(
        saturated > 3500,
        "the command was saturated only {saturated} samples"
    );
}

/// A NaN or infinite reference or estimate never produces a non-finite command, and does not
/// poison the controller's state.
#[test]
fn a_nan_reference_or_estimate_never_produces_a_non_finite_command() {
    let p = params(
        Law::Composite,
        SwitchingGain::Composite,
        BoundaryLayer::Varying {
            phi_m_s2: [1.0, 2.0, 3.0],
            eps_m_s3: [1.0, 5.0],
            dwell_s: 0.01,
        },
    );
    let good = ControlInput {
        x: [0.01, 0.0, 0.0],
        f_hat: 1.0,
        g_model: 20.0,
        reference: RefSample::default(),
    };
    let mut ctrl = NdoSmc::new(p, 1e-3);
    let reference_out = {
        let mut c = ctrl;
        c.step(&good)
    };
    let bad_values = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
    for (i, bad) in bad_values.iter().cycle().take(27).enumerate() {
        let mut inp = good;
        match i % 9 {
            0 => inp.x[0] = *bad,
            1 => inp.x[1] = *bad,
            2 => inp.x[2] = *bad,
            3 => inp.f_hat = *bad,
            4 => inp.g_model = *bad,
            5 => inp.reference.y_m = *bad,
            6 => inp.reference.y_dot_m_s = *bad,
            7 => inp.reference.y_ddot_m_s2 = *bad,
            _ => inp.reference.y_dddot_m_s3 = *bad,
        }
        let out = ctrl.step(&inp);
        assert!(out.u_v.is_finite(), "case {i}");
        assert_eq!(out.u_v, p.safe_command_v);
        assert!(!out.valid);
    }
    // State untouched: the next good step equals a fresh controller's first step.
    let out = ctrl.step(&good);
    assert_eq!(out, reference_out);
    // A zero or negative model gain is refused too (it would divide by zero).
    let mut inp = good;
    inp.g_model = 0.0;
    assert!(ctrl.step(&inp).u_v.is_finite());
}
