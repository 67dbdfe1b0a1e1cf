//! P2's sliding-mode position controller with switching-gain adaptation on the NDO and
//! varying boundary layers (P2 eqs. (8)–(39), rebuilt in docs/maths.md §2.5–2.9),
//! with docs/maths.md's generalised surface and composite law for the P1 rig (§4.3).
//!
//! For `ẋ₃ = f̂ + g·u + D`, errors `e = x₁ − y_d`, `ė`, `ë`:
//!
//! ```text
//! S = ë + c₁·ė + c₀·e                    P2 eq. (9): c₁ = 2λ, c₀ = λ²; docs/maths.md §4.3: c₀ = ω̂_h², c₁ small
//! w = −y_d''' + c₁·ë + c₀·ė              eq. (12)
//! paper:     u = [−f̂ − w − Q·sat(S/φ) − K·S]/ĝ           eq. (13), (16)
//! composite: u = [−f̂ − w − D̂ − Q·sat(S/φ) − K·S]/ĝ       docs/maths.md §4.3
//! Q: conventional β(D̄+η) + (β−1)|f̂+w|                    eq. (18)
//!    NDO         β(|w|+|f̂|+η+|D̂|) − |w| − |f̂|            eq. (36)
//!    NDO bound   β(|D̂|+η) + (β−1)|f̂+w|                   eq. (32)
//!    composite   βη + (β−1)|f̂+w+D̂|                       docs/maths.md §4.3
//! ĝ = √(g_min·g_max), β = √(g_max/g_min)                  eqs. (7), (19)
//! ```
//!
//! The command is saturated to `±u_max`, and the NDO and `G_f` filter are advanced with the
//! saturated command (anti-windup). A non-finite reference or estimate yields the safe command
//! and leaves every state untouched. Pure: no I/O, no allocation.

use serde::{Deserialize, Serialize};

use super::ndo::{EhaNdo, NdoGain, ReferenceFilter};
use super::reference::RefSample;
use crate::math::sat;

/// The sliding surface `S = ë + c₁ė + c₀e`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Surface {
    /// P2 eq. (9): `S = (d/dt + λ)²e`, i.e. `c₁ = 2λ`, `c₀ = λ²`.
    Paper {
        /// `λ` [1/s]. P2: 2300.
        lambda_per_s: f64,
    },
    /// docs/maths.md §4.3: `S = ë + c₁ė + c₀e`.
    General {
        /// `c₀` [1/s²]. docs/maths.md §4.4: `ω̂_h² = 1.136e5`.
        c0_per_s2: f64,
        /// `c₁` [1/s]. docs/maths.md §4.4: 0 (0–34 with known damping).
        c1_per_s: f64,
    },
}

impl Surface {
    /// `(c₀, c₁)`.
    pub fn coefficients(&self) -> (f64, f64) {
        match *self {
            Surface::Paper { lambda_per_s: l } => (l * l, 2.0 * l),
            Surface::General {
                c0_per_s2,
                c1_per_s,
            } => (c0_per_s2, c1_per_s),
        }
    }
}

/// How the switching gain `Q` is set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchingGain {
    /// P2 eq. (18): a constant disturbance bound `D̄`.
    Conventional,
    /// P2 eq. (36): the NDO's `|D̂|` in place of `D̄`.
    Ndo,
    /// P2 eq. (32), the bound (36) was derived to exceed: `β(|D̂|+η) + (β−1)|f̂+w|`.
    NdoBound,
    /// docs/maths.md §4.3: `D̂` fed forward, `Q` covers the remaining mismatch.
    Composite,
}

/// Which control law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// P2 exactly: `D̂` only in the gain (eq. 13).
    Paper,
    /// docs/maths.md §4.3: `D̂` also fed forward.
    Composite,
}

/// The boundary layer of `sat(S/φ)` (eq. 16, 39).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BoundaryLayer {
    /// `sign(S)` (eq. 13 as written).
    None,
    /// `sat(S/φ)` with a constant `φ` [m/s²].
    Fixed {
        /// `φ` [m/s²].
        phi_m_s2: f64,
    },
    /// Eq. (39) with `ε₁ < ε₂` (docs/maths.md §2.9): `φ₁` while `|ẽ_D| ≤ ε₁`, `φ₃` while `|ẽ_D| ≥ ε₂`,
    /// `φ₂` between; a new band is taken only once it has held for `dwell_s`.
    Varying {
        /// `[φ₁, φ₂, φ₃]` [m/s²], increasing.
        phi_m_s2: [f64; 3],
        /// `[ε₁, ε₂]` [m/s³], increasing.
        eps_m_s3: [f64; 2],
        /// Dwell before a band change takes effect \[s\]. docs/maths.md §2.9: 10–50 ms.
        dwell_s: f64,
    },
}

/// The controller's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmcParams {
    /// The sliding surface.
    pub surface: Surface,
    /// `paper` or `composite`.
    pub law: Law,
    /// `conventional`, `ndo` or `composite`.
    pub switching_gain: SwitchingGain,
    /// The boundary layer.
    pub boundary_layer: BoundaryLayer,
    /// Proportional reaching gain `K` [1/s] (eq. 10).
    pub k_per_s: f64,
    /// Reaching margin `η` [m/s³] (eq. 17); must dominate `sup|e_D|` (docs/maths.md §2.8).
    pub eta_m_s3: f64,
    /// Constant disturbance bound `D̄` of the conventional gain (eq. 18) [m/s³].
    #[serde(default)]
    pub d_bar_m_s3: f64,
    /// `g_min = g_min_factor·g(x)` (P2: 0.75).
    pub g_min_factor: f64,
    /// `g_max = g_max_factor·g(x)` (P2: 1.25).
    pub g_max_factor: f64,
    /// NDO gain `L` [1/s] (eq. 25); with the adaptive law, its start `l(0)`.
    pub ndo_gain_per_s: f64,
    /// The NDO's gain law, `[controller.ndo]`: P2's fixed `L` (default) or P3's adaptive law.
    #[serde(default)]
    pub ndo: NdoGain,
    /// Time constant `τ` of `G_f` (eq. 26) \[s\]; `τ < 1/L`.
    pub filter_tau_s: f64,
    /// Command limit \[V\].
    pub u_max_v: f64,
    /// The command when an input is not finite \[V\].
    #[serde(default)]
    pub safe_command_v: f64,
}

impl SmcParams {
    /// `β = √(g_max/g_min)` (eq. 19).
    pub fn beta(&self) -> f64 {
        (self.g_max_factor / self.g_min_factor).sqrt()
    }

    /// `ĝ/g = √(g_min·g_max)/g` (eq. 7).
    pub fn g_hat_factor(&self) -> f64 {
        (self.g_min_factor * self.g_max_factor).sqrt()
    }
}

/// What the controller needs at one sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlInput {
    /// `[x₁, x₂, x₃]`: position \[m\], velocity [m/s], acceleration [m/s²].
    pub x: [f64; 3],
    /// The known dynamics `f̂(x)` [m/s³].
    pub f_hat: f64,
    /// The model's input gain `g(x)` [m/s³/V] (before the bounds of eq. 6–7).
    pub g_model: f64,
    /// The reference and its derivatives.
    pub reference: RefSample,
}

/// Every intermediate of one controller step (telemetry).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// The command sent \[V\] (saturated).
    pub u_v: f64,
    /// The command before saturation \[V\].
    pub u_unsat_v: f64,
    /// `[e, ė, ë]`.
    pub e: [f64; 3],
    /// The sliding variable `S` [m/s²].
    pub s: f64,
    /// `w` [m/s³].
    pub w: f64,
    /// The switching gain `Q` [m/s³].
    pub q: f64,
    /// The boundary layer `φ` [m/s²] (0 for sign).
    pub phi: f64,
    /// `ĝ` [m/s³/V].
    pub g_hat: f64,
    /// The NDO estimate `D̂` [m/s³].
    pub d_hat: f64,
    /// The reference disturbance `D_f` [m/s³].
    pub d_f: f64,
    /// `ẽ_D = D_f − D̂` [m/s³].
    pub e_d: f64,
    /// True when the command hit `±u_max`.
    pub saturated: bool,
    /// False when an input was not finite and the safe command was sent.
    pub valid: bool,
}

/// `Q` for the given law (eqs. 18, 36; docs/maths.md §4.3).
#[inline]
pub fn switching_gain(p: &SmcParams, f_hat: f64, w: f64, d_hat: f64) -> f64 {
    let b = p.beta();
    match p.switching_gain {
        SwitchingGain::Conventional => {
            b * (p.d_bar_m_s3 + p.eta_m_s3) + (b - 1.0) * (f_hat + w).abs()
        }
        SwitchingGain::Ndo => {
            b * (w.abs() + f_hat.abs() + p.eta_m_s3 + d_hat.abs()) - w.abs() - f_hat.abs()
        }
        SwitchingGain::NdoBound => b * (d_hat.abs() + p.eta_m_s3) + (b - 1.0) * (f_hat + w).abs(),
        SwitchingGain::Composite => b * p.eta_m_s3 + (b - 1.0) * (f_hat + w + d_hat).abs(),
    }
}

/// The varying boundary layer's band selector with dwell (eq. 39, docs/maths.md §2.9).
///
/// The dwell is counted in whole samples, `n = math::samples(dwell_s, T_s)` (round to nearest):
/// a new band takes effect at the `n`-th consecutive sample it is seen (at once for `n ≤ 1`),
/// so a dwell of `N` periods lasts exactly `N` samples at every rate. (Summing `T_s` into a
/// float timer made a 20 ms dwell at 10 kHz last 201 samples.)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BandSelector {
    band: usize,
    candidate: usize,
    held: u64,
}

impl Default for BandSelector {
    fn default() -> Self {
        Self {
            band: 1,
            candidate: 1,
            held: 0,
        }
    }
}

impl BandSelector {
    /// The band `|e| ≤ ε₁ → 0`, `≥ ε₂ → 2`, else 1.
    #[inline]
    pub fn band_of(e_abs: f64, eps: [f64; 2]) -> usize {
        if e_abs <= eps[0] {
            0
        } else if e_abs >= eps[1] {
            2
        } else {
            1
        }
    }

    /// Feed `|ẽ_D|` for one sample of period `dt`; returns the active band. The dwell is
    /// `math::samples(dwell_s, dt)` samples (computed here, so a live change of `dwell_s`
    /// applies at the next sample).
    #[inline]
    pub fn update(&mut self, e_abs: f64, eps: [f64; 2], dwell_s: f64, dt: f64) -> usize {
        let b = Self::band_of(e_abs, eps);
        if b == self.band {
            self.candidate = b;
            self.held = 0;
        } else {
            if b != self.candidate {
                self.candidate = b;
                self.held = 0;
            }
            self.held += 1;
            if self.held >= crate::math::samples(dwell_s, dt) {
                self.band = b;
                self.held = 0;
            }
        }
        self.band
    }

    /// The active band.
    pub fn band(&self) -> usize {
        self.band
    }
}

/// The NDO-SMC of P2 (or the composite law of docs/maths.md §4.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NdoSmc {
    p: SmcParams,
    ndo: EhaNdo,
    filter: ReferenceFilter,
    bands: BandSelector,
    dt: f64,
}

impl NdoSmc {
    /// A controller stepped every `sample_period_s`.
    pub fn new(p: SmcParams, sample_period_s: f64) -> Self {
        Self {
            p,
            ndo: EhaNdo::new(p.ndo_gain_per_s, p.ndo),
            filter: ReferenceFilter::new(p.filter_tau_s),
            bands: BandSelector::default(),
            dt: sample_period_s,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SmcParams {
        &self.p
    }

    /// Take new parameters while running (docs/parameters.md): `K`, `η`, `D̄`, the boundary
    /// layer's widths, thresholds and dwell (eqs. 10, 17, 18, 39) and the NDO's gain (eq. 25,
    /// kept continuous at the last acceleration estimate `x3_last`, see [`EhaNdo::retune`]).
    /// The band selector keeps its band. The kinds (law, switching gain, surface, layer), `τ`
    /// and the limits are not live and must be unchanged (the caller's validation guarantees
    /// it). No allocation. Real-time path.
    #[inline]
    pub fn retune(&mut self, p: &SmcParams, x3_last: f64) {
        self.ndo.retune(p.ndo_gain_per_s, p.ndo, x3_last);
        self.p = *p;
    }

    /// The NDO's current gain [1/s].
    pub fn ndo_gain_per_s(&self) -> f64 {
        self.ndo.gain_per_s()
    }

    /// Restart the NDO at `D̂ = 0` and the filters on their next input (after a re-arm).
    pub fn reset(&mut self, x3: f64) {
        self.ndo.reset(x3, 0.0);
        self.filter.reset();
        self.bands = BandSelector::default();
    }

    /// Every input finite, element by element: the slow path of the check in
    /// [`NdoSmc::step`], when the sum overflows.
    #[cold]
    fn all_finite(i: &ControlInput) -> bool {
        let r = &i.reference;
        i.x.iter().all(|v| v.is_finite())
            && i.f_hat.is_finite()
            && i.g_model.is_finite()
            && r.y_m.is_finite()
            && r.y_dot_m_s.is_finite()
            && r.y_ddot_m_s2.is_finite()
            && r.y_dddot_m_s3.is_finite()
    }

    /// One sample: the command for the input, and every intermediate.
    #[inline]
    pub fn step(&mut self, i: &ControlInput) -> ControlOutput {
        self.step_directed(i, i.g_model)
    }

    /// One sample for a plant whose input gain depends on the direction of the command being
    /// computed (P2's valve, docs/maths.md §2.2 and §2.5): `i.g_model` is `g(x)` on the
    /// `u ≥ 0` branch, `g_model_neg_u` on the `u < 0` branch. The rule is implicit (`g` picks
    /// `u`'s sign and `u` needs `g`), but it needs no iteration: `ĝ > 0` on both branches and
    /// nothing in the numerator of (13)/(16) depends on `g` (`Q` depends on `β` only), so
    /// `sign(u) = sign(numerator)` and the one fixed-point step is exact: the numerator,
    /// then the branch of its sign (`u = 0` takes `u ≥ 0`'s, as the plant does), then
    /// `u = numerator/ĝ`. The saturation keeps the sign, so the NDO and `G_f` are advanced with
    /// the gain of the command really applied. Both gains must be finite and positive.
    #[inline]
    pub fn step_by_direction(&mut self, i: &ControlInput, g_model_neg_u: f64) -> ControlOutput {
        if !(g_model_neg_u.is_finite() && g_model_neg_u > 0.0) {
            return ControlOutput {
                u_v: self.p.safe_command_v,
                u_unsat_v: self.p.safe_command_v,
                valid: false,
                ..Default::default()
            };
        }
        self.step_directed(i, g_model_neg_u)
    }

    /// [`NdoSmc::step`] with the `u < 0` branch's gain `g_neg` (equal to `i.g_model` for a
    /// direction-free gain: then bit for bit the single-gain law).
    #[inline]
    fn step_directed(&mut self, i: &ControlInput, g_neg: f64) -> ControlOutput {
        let p = &self.p;
        let r = &i.reference;
        // A sum of the inputs is finite iff every one is (an inf or NaN propagates); only an
        // overflow of the sum takes the element-wise check.
        let sum = i.x[0]
            + i.x[1]
            + i.x[2]
            + i.f_hat
            + i.g_model
            + r.y_m
            + r.y_dot_m_s
            + r.y_ddot_m_s2
            + r.y_dddot_m_s3;
        let finite = (sum.is_finite() || Self::all_finite(i)) && i.g_model > 0.0;
        if !finite {
            return ControlOutput {
                u_v: p.safe_command_v,
                u_unsat_v: p.safe_command_v,
                valid: false,
                ..Default::default()
            };
        }
        let (c0, c1) = p.surface.coefficients();
        let [x1, x2, x3] = i.x;
        // Eq. (8): errors; eq. (9)/(§4.3): surface; eq. (12): w.
        let e = [x1 - r.y_m, x2 - r.y_dot_m_s, x3 - r.y_ddot_m_s2];
        let s = e[2] + c1 * e[1] + c0 * e[0];
        let w = -r.y_dddot_m_s3 + c1 * e[2] + c0 * e[1];
        let d_hat = self.ndo.estimate(x3);
        let d_f = self.filter.output(x3, i.f_hat);
        let e_d = d_f - d_hat;
        let q = switching_gain(p, i.f_hat, w, d_hat);
        let phi = match p.boundary_layer {
            BoundaryLayer::None => 0.0,
            BoundaryLayer::Fixed { phi_m_s2 } => phi_m_s2,
            BoundaryLayer::Varying {
                phi_m_s2,
                eps_m_s3,
                dwell_s,
            } => phi_m_s2[self.bands.update(e_d.abs(), eps_m_s3, dwell_s, self.dt)],
        };
        let switch = if phi > 0.0 {
            sat(s / phi)
        } else {
            crate::math::sign(s)
        };
        let feedforward = match p.law {
            Law::Paper => 0.0,
            Law::Composite => d_hat,
        };
        // Eq. (13)/(16), or the composite law of docs/maths.md §4.3; `ĝ` of the branch of the
        // command's sign, which is the numerator's ([`NdoSmc::step_by_direction`]).
        let numerator = -i.f_hat - w - feedforward - q * switch - p.k_per_s * s;
        let g_model = if numerator < 0.0 { g_neg } else { i.g_model };
        let g_hat = p.g_hat_factor() * g_model;
        let u_unsat = numerator / g_hat;
        let u = u_unsat.clamp(-p.u_max_v, p.u_max_v);
        // Anti-windup: the observers see the command that is really applied.
        self.ndo.update(x3, i.f_hat, g_hat, u, self.dt);
        self.filter.update(x3, i.f_hat + g_hat * u, self.dt);
        ControlOutput {
            u_v: u,
            u_unsat_v: u_unsat,
            e,
            s,
            w,
            q,
            phi,
            g_hat,
            d_hat,
            d_f,
            e_d,
            saturated: u != u_unsat,
            valid: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> SmcParams {
        SmcParams {
            surface: Surface::Paper {
                lambda_per_s: 100.0,
            },
            law: Law::Paper,
            switching_gain: SwitchingGain::Conventional,
            boundary_layer: BoundaryLayer::Fixed { phi_m_s2: 1.0 },
            k_per_s: 10.0,
            eta_m_s3: 10.0,
            d_bar_m_s3: 100.0,
            g_min_factor: 0.75,
            g_max_factor: 1.25,
            ndo_gain_per_s: 10.0,
            ndo: NdoGain::default(),
            filter_tau_s: 0.05,
            u_max_v: 10.0,
            safe_command_v: 0.0,
        }
    }

    fn input(y_m: f64) -> ControlInput {
        ControlInput {
            x: [0.0, 0.0, 0.0],
            f_hat: 0.0,
            g_model: 100.0,
            reference: RefSample::at_rest(y_m),
        }
    }

    #[test]
    fn the_gain_of_the_commands_own_direction_is_taken() {
        // A reference above the piston asks for u > 0: the u ≥ 0 gain; below, the u < 0 one.
        for (y, g_expected) in [(1e-3, 100.0), (-1e-3, 50.0)] {
            let mut a = NdoSmc::new(params(), 1e-3);
            let d = a.step_by_direction(&input(y), 50.0);
            assert_eq!(d.g_hat, params().g_hat_factor() * g_expected, "y_d = {y}");
            // The same command as the single-gain law given that branch's gain.
            let mut b = NdoSmc::new(params(), 1e-3);
            let i = ControlInput {
                g_model: g_expected,
                ..input(y)
            };
            assert_eq!(b.step(&i), d);
            assert_eq!(d.u_v > 0.0, y > 0.0);
        }
        // Equal gains: bit for bit the single-gain step; a bad second gain: the safe command.
        let mut a = NdoSmc::new(params(), 1e-3);
        let mut b = NdoSmc::new(params(), 1e-3);
        assert_eq!(
            a.step_by_direction(&input(1e-3), 100.0),
            b.step(&input(1e-3))
        );
        assert!(!a.step_by_direction(&input(1e-3), f64::NAN).valid);
        assert!(!a.step_by_direction(&input(1e-3), 0.0).valid);
    }
}
