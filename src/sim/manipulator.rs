//! `ehactl sim manipulator`: P3's arms under BSMC or OBSMC with the ANDO estimating their
//! payload, offline and deterministic (P3 §§ "Simulation example",
//! "Experimental comparisons", docs/maths.md §3.6–3.8).
//!
//! Per sample `k` of a case:
//! 1. the plant gives `θ_k`, `θ̇_k` and the acceleration at the end of the last hold, `θ̈_k⁻`;
//! 2. the ANDO's estimate `Δ̂_k = z_k + l_kM(θ_k)θ̇_k` (eq. 8);
//! 3. the controller's torque: BSMC (eq. 6) or OBSMC (eq. 33) with `Jᵀ(θ_k, θ̇_k, θ̈_k⁻)`;
//! 4. the ANDO advances with that torque and `Jᵀ(θ_k, θ̇_k, θ̈_k⁺)`, `θ̈_k⁺` the plant's
//!    acceleration under the new torque ("in simulation, take θ̈ from the plant", docs/maths.md
//!    §3.8.1), and `J̇ᵀ` by backward difference;
//! 5. the plant integrates the held torque over the period (RK4 sub-steps), its payload the
//!    one of `[[payload]]` at the middle of the period, `t_k + T_s/2`: a change at `t_c` applies
//!    from the nearest sample, whatever the rounding of `k·T_s` (the rule of `math::samples`).
//!
//! Scores: ISTE and ISCT are left Riemann sums, `Σ_{k<n} |e_k|²·T_s`; the ANDO's `J̇ᵀ` is the
//! backward difference, `0` on the first step (no earlier `Jᵀ`).
//!
//! The optional frequency study (P3 Fig. 10) runs Chen's NDO and the ANDO side by side on a
//! lumped disturbance, the arm under eq. (33) in the lumped form `τ = Φ − M·d̂_NDO` (so both
//! see the same, smooth motion; under P3's BSMC the torque chatters at the sample rate and the
//! Euler steps of both observers pick that up).

use nalgebra::SVector;

pub use crate::model::perturb::Perturbation;
use serde::Serialize;

use super::budget::{Plan, row_bytes, steps};
use super::closed_loop::indexmap_like::OrderedMap;
use super::trace::Trace;
use crate::config::manipulator::{
    ArmCase, ArmConfig, ManipulatorConfig, SineReference, SwitchKind,
};
use crate::control::obsmc::{
    ArmControl, ArmLaw, Bsmc, JointReference, Obsmc, Switch, phi, sliding,
};
use crate::metrics::Rms;
use crate::model::manipulator::{ArmPlant, JointMatrix, Manipulator};
use crate::observer::ando::{Ando, AndoInput, AndoParams, ChenNdo, SingularGuard};

// This file: the result types and the simulation; `output`: writing the results and plots.
mod output;

pub use output::{plot, write_outputs};

/// The settling of one joint's estimate after one change of the true payload.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Settling {
    /// When the payload changed \[s\] (0 = the start).
    pub start_s: f64,
    /// The joint (0-based).
    pub joint: usize,
    /// The true payload before \[kg\] (0 at the start).
    pub from_kg: f64,
    /// The true payload after \[kg\].
    pub to_kg: f64,
    /// From the change until the estimate stays within the band until the next change \[s\];
    /// `null` if it never does.
    pub settle_time_s: Option<f64>,
    /// The estimation error at the end of the segment \[kg\].
    pub final_error_kg: f64,
}

/// How well the payload was estimated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Estimation {
    /// RMS of `Δ̂ − Δ` per joint over the run \[kg\].
    pub rms_error_kg: Vec<f64>,
    /// RMS of `Δ̂ − Δ` per joint after the transient \[kg\].
    pub rms_error_after_transient_kg: Vec<f64>,
    /// Largest `|Δ̂ − Δ|` over the joints after the transient \[kg\] (P3: "ultimately bounded
    /// by 0.003").
    pub max_abs_error_after_transient_kg: f64,
    /// `Δ̂ − Δ` per joint at the end \[kg\].
    pub final_error_kg: Vec<f64>,
    /// Largest `|Δ̂ − Δ|` over the joints over the last 10 % of each payload segment \[kg\].
    pub max_segment_end_error_kg: f64,
    /// Every joint's settling after every change (band `scoring.settle_band`).
    pub settling: Vec<Settling>,
    /// The longest settle time after a change at t > 0 \[s\] (`null` if one never settles).
    pub max_settle_time_after_change_s: Option<f64>,
}

/// The adaptive gain.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GainFigures {
    /// `‖l·Jᵀ − ηI‖_F` at t = 0 [1/s].
    pub gain_error_start_per_s: f64,
    /// `‖l·Jᵀ − ηI‖_F` at the end [1/s].
    pub gain_error_final_per_s: f64,
    /// Largest `‖l·Jᵀ − ηI‖_F` after the transient [1/s].
    pub gain_error_max_after_transient_per_s: f64,
    /// Samples with the gain frozen by the guard.
    pub frozen_samples: u64,
    /// Times the guard restarted the gain on leaving the frozen window.
    pub reseeds: u64,
    /// Sign changes of `det Jᵀ` (of the observer's `Jᵀ`).
    pub det_sign_changes: u64,
    /// Smallest `|det Jᵀ|`.
    pub min_abs_det_jt: f64,
    /// Largest entry `|l_ij|` of the gain.
    pub max_abs_gain: f64,
}

/// One case's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaseSummary {
    /// `bsmc` or `obsmc`.
    pub law: ArmLaw,
    /// P3 eq. (46): `∫‖e‖²dt` over the run [rad²·s].
    pub iste_rad2_s: f64,
    /// P3 eq. (46): `∫‖τ‖²dt` over the run [N²m²·s].
    pub isct_n2m2_s: f64,
    /// Chattering: total variation of the torque per second, `Σ_k ‖τ_k − τ_{k−1}‖₁ / T` [N·m/s].
    pub chattering_nm_per_s: f64,
    /// RMS of `τ_k − τ_{k−1}` over joints and samples [N·m].
    pub torque_increment_rms_nm: f64,
    /// Largest `|τ_i|` [N·m].
    pub peak_abs_tau_nm: f64,
    /// RMS tracking error per joint after the transient \[rad\].
    pub rms_error_after_transient_rad: Vec<f64>,
    /// Largest `|e_i|` after the transient \[rad\].
    pub peak_error_after_transient_rad: f64,
    /// Largest `‖switch argument‖_∞` (`s` for BSMC, `Js` for OBSMC) after the transient.
    pub max_switch_arg_after_transient: f64,
    /// Fraction of the samples after the transient with `‖switch argument‖_∞ ≤ ε`.
    pub fraction_in_layer_after_transient: f64,
    /// The payload estimate.
    pub estimation: Estimation,
    /// The adaptive gain.
    pub gain: GainFigures,
}

/// One frequency of the frequency study.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrequencyCase {
    /// `ω` [rad/s].
    pub omega_rad_s: f64,
    /// Largest `|d − d̂|` of Chen's NDO in the steady window [rad/s²].
    pub ndo_max_error_rad_s2: f64,
    /// Largest `|d − Δ̂|` of the ANDO in the steady window [rad/s²].
    pub ando_max_error_rad_s2: f64,
    /// `A·ω/√(ω² + L²)`, the steady amplitude of `L/(s+L)`'s error [rad/s²].
    pub ndo_theory_rad_s2: f64,
    /// `A·ω/√(ω² + η²)`, the same for the converged ANDO (docs/maths.md §3.8.4) [rad/s²].
    pub ando_theory_rad_s2: f64,
    /// Largest `|d̂_NDO − Δ̂_ANDO|` in the steady window [rad/s²].
    pub max_ndo_ando_difference_rad_s2: f64,
}

/// P3 Fig. 10.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrequencySummary {
    /// Chen's NDO gain `L` [1/s].
    pub ndo_gain_per_s: f64,
    /// The ANDO's `η` [1/s].
    pub eta_per_s: f64,
    /// The ANDO's `μ` [1/s].
    pub mu_per_s: f64,
    /// The amplitude `A` [rad/s²].
    pub amplitude_rad_s2: f64,
    /// The steady window starts here \[s\].
    pub steady_from_s: f64,
    /// Per frequency.
    pub cases: Vec<FrequencyCase>,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ManipulatorSummary {
    /// `two_link` or `single_link`.
    pub plant: &'static str,
    /// The number of joints.
    pub joints: usize,
    /// Simulated time per case \[s\].
    pub duration_s: f64,
    /// Samples per case.
    pub samples: u64,
    /// Per case, in config order.
    pub cases: OrderedMap<CaseSummary>,
    /// The frequency study, if configured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frequency: Option<FrequencySummary>,
}

/// The result: summary and traces.
#[derive(Clone, Debug)]
pub struct ManipulatorResult {
    /// Scores.
    pub summary: ManipulatorSummary,
    /// Per-sample values (every `run.trace_every`-th), columns prefixed by the case's name.
    pub trace: Trace,
    /// The frequency study's trace (`frequency.csv`), if configured.
    pub frequency_trace: Option<Trace>,
    /// Case names in order.
    pub names: Vec<String>,
}

/// The per-joint column names of a case (after `{case}_`).
fn joint_columns(n: usize) -> Vec<String> {
    let mut cols = Vec::new();
    for i in 1..=n {
        for c in [
            "theta_d_rad",
            "theta_rad",
            "e_rad",
            "tau_nm",
            "switch_arg",
            "delta_kg",
            "delta_hat_kg",
        ] {
            cols.push(format!("{c}_{i}"));
        }
    }
    cols.extend(["gain_error_per_s", "det_jt", "frozen"].map(String::from));
    cols
}

fn vector<const N: usize>(xs: &[f64]) -> SVector<f64, N> {
    SVector::<f64, N>::from_fn(|i, _| xs.get(i).copied().unwrap_or(0.0))
}

fn reference_at<const N: usize>(r: &SineReference, t: f64) -> JointReference<N> {
    let mut out = JointReference {
        theta_rad: SVector::<f64, N>::zeros(),
        theta_dot_rad_s: SVector::<f64, N>::zeros(),
        theta_ddot_rad_s2: SVector::<f64, N>::zeros(),
    };
    for i in 0..N {
        let (q, w, a) = r.at(i, t);
        out.theta_rad[i] = q;
        out.theta_dot_rad_s[i] = w;
        out.theta_ddot_rad_s2[i] = a;
    }
    out
}

/// The switches of the two laws.
fn switches(cfg: &ManipulatorConfig) -> (Switch, Switch) {
    let c = &cfg.controller;
    match c.switching {
        SwitchKind::Sign => (Switch::Sign, Switch::Sign),
        SwitchKind::Smooth => (
            Switch::Smooth(c.epsilon_s_rad_s),
            Switch::Smooth(c.epsilon_js_nm_rad_per_kg_s),
        ),
    }
}

/// One case's samples (every sample, for scoring) and trace rows.
struct CaseRun {
    summary: CaseSummary,
    rows: Vec<Vec<f64>>,
}

/// The scoring of the estimates against the payload's segments.
fn settling(
    cfg: &ManipulatorConfig,
    n_joints: usize,
    est: &[Vec<f64>],
    truth: &[Vec<f64>],
    ts: f64,
) -> (Vec<Settling>, f64) {
    let band = cfg.scoring.settle_band;
    let samples = est.len();
    // Segment boundaries as sample indices.
    let mut starts: Vec<(f64, usize)> = vec![(0.0, 0)];
    for p in &cfg.payload {
        let k = usize::try_from(steps(p.start_s, ts)).unwrap_or(usize::MAX);
        if k == 0 {
            continue;
        }
        if k < samples {
            starts.push((k as f64 * ts, k));
        }
    }
    let mut out = Vec::new();
    let mut end_err: f64 = 0.0;
    for (si, &(start_s, k0)) in starts.iter().enumerate() {
        let k1 = starts.get(si + 1).map_or(samples, |s| s.1);
        for j in 0..n_joints {
            let to = truth[k0][j];
            let from = if k0 == 0 { 0.0 } else { truth[k0 - 1][j] };
            if si > 0 && from == to {
                continue;
            }
            let tol = band * to.abs().max(1e-3);
            let last_out = (k0..k1).rev().find(|&k| (est[k][j] - to).abs() > tol);
            let settle_time_s = match last_out {
                None => Some(0.0),
                Some(k) if k + 1 < k1 => Some((k + 1 - k0) as f64 * ts),
                Some(_) => None,
            };
            let tail = k1 - (k1 - k0) / 10;
            for k in tail..k1 {
                end_err = end_err.max((est[k][j] - truth[k][j]).abs());
            }
            out.push(Settling {
                start_s,
                joint: j,
                from_kg: from,
                to_kg: to,
                settle_time_s,
                final_error_kg: est[k1 - 1][j] - to,
            });
        }
    }
    (out, end_err)
}

fn run_case<const N: usize, A: Manipulator<N> + Copy>(
    arm: A,
    cfg: &ManipulatorConfig,
    case: &ArmCase,
    perturb: Perturbation,
) -> CaseRun {
    let run = &cfg.run;
    let ts = run.sample_period_s;
    let n = steps(run.duration_s, ts);
    // The transient in whole samples, by the rule of every duration (math::samples).
    let transient_k = steps(run.transient_s, ts);
    let every = u64::from(run.trace_every.max(1));
    let reference = case.reference.as_ref().unwrap_or(&cfg.reference);
    let law = case.law.unwrap_or(cfg.controller.law);
    let params = AndoParams {
        guard: case.guard.unwrap_or(cfg.observer.guard),
        ..cfg.observer
    };
    let lambda = vector::<N>(&cfg.controller.lambda_per_s);
    let (sw_b, sw_o) = switches(cfg);
    let bsmc = Bsmc {
        lambda_per_s: lambda,
        rho0_nm: cfg.controller.rho0_nm,
        switch: sw_b,
    };
    let obsmc = Obsmc {
        lambda_per_s: lambda,
        gamma: cfg.controller.gamma_kg,
        switch: sw_o,
    };
    let eps = match (law, sw_b, sw_o) {
        (ArmLaw::Bsmc, Switch::Smooth(e), _) | (ArmLaw::Obsmc, _, Switch::Smooth(e)) => e,
        _ => 0.0,
    };
    let r0 = reference_at::<N>(reference, 0.0);
    let theta0 = r0.theta_rad + vector::<N>(&cfg.initial.error_rad);
    let theta_dot0 = r0.theta_dot_rad_s + vector::<N>(&cfg.initial.error_rate_rad_s);
    let mut plant = ArmPlant::new(arm, theta0, theta_dot0, ts, run.substep_s);
    plant.perturb(perturb);
    let mut ando = Ando::<N>::new(params, JointMatrix::<N>::zeros());
    let zero = SVector::<f64, N>::zeros();

    let mut rows = Vec::with_capacity((n / every + 1) as usize);
    let mut est = Vec::with_capacity(n as usize + 1);
    let mut truth = Vec::with_capacity(n as usize + 1);
    let (mut iste, mut isct, mut tv) = (0.0, 0.0, 0.0);
    let mut dtau = Rms::default();
    let mut peak_tau: f64 = 0.0;
    let mut e_rms: Vec<Rms> = vec![Rms::default(); N];
    let mut est_rms: Vec<Rms> = vec![Rms::default(); N];
    let mut est_rms_after: Vec<Rms> = vec![Rms::default(); N];
    let mut peak_e: f64 = 0.0;
    let mut est_max_after: f64 = 0.0;
    let (mut max_arg, mut in_layer, mut after_n): (f64, u64, u64) = (0.0, 0, 0);
    let mut tau_prev: Option<SVector<f64, N>> = None;
    let mut gain = GainFigures {
        gain_error_start_per_s: f64::NAN,
        gain_error_final_per_s: f64::NAN,
        gain_error_max_after_transient_per_s: 0.0,
        frozen_samples: 0,
        reseeds: 0,
        det_sign_changes: 0,
        min_abs_det_jt: f64::INFINITY,
        max_abs_gain: 0.0,
    };
    let mut det_prev: Option<f64> = None;
    for k in 0..=n {
        let t = k as f64 * ts;
        let after = k >= transient_k;
        let r = reference_at::<N>(reference, t);
        let delta = SVector::<f64, N>::from_fn(|i, _| cfg.payload_at(i, t + 0.5 * ts));
        let (q, w) = (*plant.theta_rad(), *plant.theta_dot_rad_s());
        let m = arm.mass_matrix(&q);
        let d_hat = ando.estimate(&m, &w);
        let c: ArmControl<N> = match law {
            ArmLaw::Bsmc => bsmc.torque(&arm, &q, &w, &r),
            ArmLaw::Obsmc => {
                let jt = arm.payload_jt(&q, &w, plant.theta_ddot_rad_s2());
                obsmc.torque(&arm, &q, &w, &r, &jt, &d_hat)
            }
        };
        let tau = c.tau_nm;
        let a_next = plant.acceleration_under(&tau, &delta, &zero);
        let jt = arm.payload_jt(&q, &w, &a_next);
        let gain_error = ando.gain_error(&jt);
        let st = ando.update(
            &AndoInput {
                m,
                m_dot: arm.mass_matrix_dot(&q, &w),
                theta_dot: w,
                f: arm.f_term(&q, &w, &tau),
                jt,
                jt_dot: None,
            },
            ts,
        );
        // Scores.
        if k < n {
            iste += c.sliding.e_rad.norm_squared() * ts;
            isct += tau.norm_squared() * ts;
        }
        if let Some(p) = tau_prev {
            let d = tau - p;
            tv += d.abs().sum();
            for x in d.iter() {
                dtau.push(*x);
            }
        }
        tau_prev = Some(tau);
        peak_tau = peak_tau.max(tau.abs().max());
        for i in 0..N {
            est_rms[i].push(d_hat[i] - delta[i]);
            if after {
                e_rms[i].push(c.sliding.e_rad[i]);
                est_rms_after[i].push(d_hat[i] - delta[i]);
            }
        }
        if after {
            peak_e = peak_e.max(c.sliding.e_rad.abs().max());
            est_max_after = est_max_after.max((d_hat - delta).abs().max());
            let arg = c.switch_arg.abs().max();
            max_arg = max_arg.max(arg);
            in_layer += u64::from(arg <= eps);
            after_n += 1;
            gain.gain_error_max_after_transient_per_s =
                gain.gain_error_max_after_transient_per_s.max(gain_error);
        }
        if k == 0 {
            gain.gain_error_start_per_s = gain_error;
        }
        gain.gain_error_final_per_s = gain_error;
        gain.frozen_samples += u64::from(st.frozen);
        gain.reseeds += u64::from(st.reseeded);
        gain.min_abs_det_jt = gain.min_abs_det_jt.min(st.det_jt.abs());
        if let Some(p) = det_prev
            && p * st.det_jt < 0.0
        {
            gain.det_sign_changes += 1;
        }
        det_prev = Some(st.det_jt);
        gain.max_abs_gain = gain.max_abs_gain.max(ando.gain().abs().max());
        est.push(d_hat.iter().copied().collect::<Vec<_>>());
        truth.push(delta.iter().copied().collect::<Vec<_>>());
        if k.is_multiple_of(every) {
            let mut row = Vec::with_capacity(7 * N + 3);
            for i in 0..N {
                row.extend([
                    r.theta_rad[i],
                    q[i],
                    c.sliding.e_rad[i],
                    tau[i],
                    c.switch_arg[i],
                    delta[i],
                    d_hat[i],
                ]);
            }
            row.extend([gain_error, st.det_jt, f64::from(u8::from(st.frozen))]);
            rows.push(row);
        }
        if k == n {
            break;
        }
        plant.step(&tau, &delta, |_| zero);
    }
    let (settling, max_end) = settling(cfg, N, &est, &truth, ts);
    let max_settle = settling
        .iter()
        .filter(|s| s.start_s > 0.0)
        .map(|s| s.settle_time_s.unwrap_or(f64::INFINITY))
        .fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))));
    let last = est.last().cloned().unwrap_or_default();
    let last_truth = truth.last().cloned().unwrap_or_default();
    CaseRun {
        summary: CaseSummary {
            law,
            iste_rad2_s: iste,
            isct_n2m2_s: isct,
            chattering_nm_per_s: tv / run.duration_s,
            torque_increment_rms_nm: dtau.value(),
            peak_abs_tau_nm: peak_tau,
            rms_error_after_transient_rad: e_rms.iter().map(Rms::value).collect(),
            peak_error_after_transient_rad: peak_e,
            max_switch_arg_after_transient: max_arg,
            fraction_in_layer_after_transient: in_layer as f64 / after_n.max(1) as f64,
            estimation: Estimation {
                rms_error_kg: est_rms.iter().map(Rms::value).collect(),
                rms_error_after_transient_kg: est_rms_after.iter().map(Rms::value).collect(),
                max_abs_error_after_transient_kg: est_max_after,
                final_error_kg: last.iter().zip(&last_truth).map(|(a, b)| a - b).collect(),
                max_segment_end_error_kg: max_end,
                settling,
                max_settle_time_after_change_s: max_settle.filter(|x| x.is_finite()),
            },
            gain,
        },
        rows,
    }
}

/// The frequency study on one arm.
fn run_frequency<const N: usize, A: Manipulator<N> + Copy>(
    arm: A,
    cfg: &ManipulatorConfig,
    perturb: Perturbation,
) -> Option<(FrequencySummary, Trace)> {
    let f = cfg.frequency.as_ref()?;
    let ts = cfg.run.sample_period_s;
    let n = steps(f.duration_s, ts);
    let every = u64::from(cfg.run.trace_every.max(1));
    let mut cols = vec!["t_s".to_string()];
    for (wi, _) in f.omegas_rad_s.iter().enumerate() {
        for c in ["d_rad_s2", "ndo_error_rad_s2", "ando_error_rad_s2"] {
            cols.push(format!("w{}_{c}", wi + 1));
        }
    }
    let mut rows: Vec<Vec<f64>> = (0..=n / every)
        .map(|k| vec![(k * every) as f64 * ts])
        .collect();
    let lambda = vector::<N>(&cfg.controller.lambda_per_s);
    // Jᵀ = M(θ) is positive definite: the guard is not needed.
    let params = AndoParams {
        guard: SingularGuard {
            damping: 0.0,
            det_min: 0.0,
            reseed_on_exit: false,
        },
        ..cfg.observer
    };
    let mut cases = Vec::new();
    let zero = SVector::<f64, N>::zeros();
    for &omega in &f.omegas_rad_s {
        let a = f.amplitude_rad_s2;
        let dist = |t: f64| SVector::<f64, N>::from_element(a * (omega * t).sin());
        let r0 = reference_at::<N>(&cfg.reference, 0.0);
        let mut plant = ArmPlant::new(arm, r0.theta_rad, r0.theta_dot_rad_s, ts, cfg.run.substep_s);
        plant.perturb(perturb);
        let mut ndo = ChenNdo::<N>::new(f.ndo_gain_per_s);
        let mut ando = Ando::<N>::new(params, JointMatrix::<N>::zeros());
        let (mut e_ndo, mut e_ando, mut diff): (f64, f64, f64) = (0.0, 0.0, 0.0);
        for k in 0..=n {
            let t = k as f64 * ts;
            let (q, w) = (*plant.theta_rad(), *plant.theta_dot_rad_s());
            let m = arm.mass_matrix(&q);
            let d = dist(t);
            let dn = ndo.estimate(&w);
            let da = ando.estimate(&m, &w);
            // Eq. (33) in the lumped form (Jᵀ = M, Δ̂ = d̂ of the NDO, γ = 0).
            let sl = sliding(&lambda, &q, &w, &reference_at::<N>(&cfg.reference, t));
            let tau = phi(&arm, &q, &w, &sl) - m * dn;
            let fterm = arm.f_term(&q, &w, &tau);
            let model_accel = m.try_inverse().map_or(zero, |mi| mi * fterm);
            ndo.update(&w, &model_accel, ts);
            let m_dot = arm.mass_matrix_dot(&q, &w);
            ando.update(
                &AndoInput {
                    m,
                    m_dot,
                    theta_dot: w,
                    f: fterm,
                    jt: m,
                    jt_dot: Some(m_dot),
                },
                ts,
            );
            if t >= f.steady_from_s {
                e_ndo = e_ndo.max((d - dn).abs().max());
                e_ando = e_ando.max((d - da).abs().max());
                diff = diff.max((dn - da).abs().max());
            }
            if k.is_multiple_of(every) {
                rows[(k / every) as usize].extend([d[0], d[0] - dn[0], d[0] - da[0]]);
            }
            if k == n {
                break;
            }
            plant.step(&tau, &zero, dist);
        }
        let theory = |l: f64| a * omega / (omega * omega + l * l).sqrt();
        cases.push(FrequencyCase {
            omega_rad_s: omega,
            ndo_max_error_rad_s2: e_ndo,
            ando_max_error_rad_s2: e_ando,
            ndo_theory_rad_s2: theory(f.ndo_gain_per_s),
            ando_theory_rad_s2: theory(cfg.observer.eta_per_s),
            max_ndo_ando_difference_rad_s2: diff,
        });
    }
    let mut trace = Trace::new(cols, rows.len());
    for r in &rows {
        trace.push(r);
    }
    Some((
        FrequencySummary {
            ndo_gain_per_s: f.ndo_gain_per_s,
            eta_per_s: cfg.observer.eta_per_s,
            mu_per_s: cfg.observer.mu_per_s,
            amplitude_rad_s2: f.amplitude_rad_s2,
            steady_from_s: f.steady_from_s,
            cases,
        },
        trace,
    ))
}

fn run_arm<const N: usize, A: Manipulator<N> + Copy>(
    arm: A,
    cfg: &ManipulatorConfig,
    perturb: Perturbation,
) -> ManipulatorResult {
    let ts = cfg.run.sample_period_s;
    let n = steps(cfg.run.duration_s, ts);
    let every = u64::from(cfg.run.trace_every.max(1));
    let cases = cfg.cases();
    let names: Vec<String> = cases.iter().map(|c| c.name.clone()).collect();
    let mut cols = vec!["t_s".to_string()];
    for name in &names {
        cols.extend(joint_columns(N).iter().map(|c| format!("{name}_{c}")));
    }
    let mut rows: Vec<Vec<f64>> = (0..=n / every)
        .map(|k| vec![(k * every) as f64 * ts])
        .collect();
    let mut summaries = Vec::new();
    for case in &cases {
        let r = run_case::<N, A>(arm, cfg, case, perturb);
        for (row, part) in rows.iter_mut().zip(r.rows) {
            row.extend(part);
        }
        summaries.push((case.name.clone(), r.summary));
    }
    let mut trace = Trace::new(cols, rows.len());
    for r in &rows {
        trace.push(r);
    }
    let (frequency, frequency_trace) = match run_frequency::<N, A>(arm, cfg, perturb) {
        Some((s, t)) => (Some(s), Some(t)),
        None => (None, None),
    };
    ManipulatorResult {
        summary: ManipulatorSummary {
            plant: cfg.plant.name(),
            joints: N,
            duration_s: cfg.run.duration_s,
            samples: n + 1,
            cases: OrderedMap(summaries),
            frequency,
        },
        trace,
        frequency_trace,
        names,
    }
}

/// What [`run`] will allocate for `cfg`, planned before anything is allocated: the trace's
/// rows (built per row over the cases, with room for their growth, then stored by column),
/// one case's own rows and its per-sample estimates and truths, and the frequency study's
/// trace.
pub fn memory_bytes(cfg: &ManipulatorConfig) -> Plan {
    let joints: u64 = match cfg.plant {
        ArmConfig::TwoLink(_) => 2,
        ArmConfig::SingleLink(_) => 1,
    };
    let every = u64::from(cfg.run.trace_every.max(1));
    let n = steps(cfg.run.duration_s, cfg.run.sample_period_s);
    let rows = n / every + 1;
    let per_case = 7 * joints + 3;
    let columns = 1 + per_case * cfg.cases().len() as u64;
    let trace = row_bytes(rows, columns.saturating_mul(2)).saturating_add(rows * columns * 8);
    let case = row_bytes(rows, per_case).saturating_add(row_bytes(n + 1, joints).saturating_mul(2));
    let frequency = cfg.frequency.as_ref().map_or(0, |f| {
        let rows = steps(f.duration_s, cfg.run.sample_period_s) / every + 1;
        let columns = 1 + 3 * f.omegas_rad_s.len() as u64;
        row_bytes(rows, columns).saturating_add(rows.saturating_mul(columns * 8))
    });
    Plan {
        rows,
        columns,
        extra: format!(", plus {} per-sample estimates and truths", 2 * (n + 1)),
        bytes: trace.saturating_add(case).saturating_add(frequency),
    }
}

/// Run every case (and the frequency study). Deterministic. The caller checks
/// [`memory_bytes`] first (as `ehactl sim manipulator` does).
pub fn run(cfg: &ManipulatorConfig) -> ManipulatorResult {
    run_perturbed(cfg, Perturbation::NONE)
}

/// [`run`] with every case's (and frequency's) initial state moved by `perturb` (the
/// round-off sensitivity study; [`Perturbation::NONE`] is [`run`] bit for bit).
pub fn run_perturbed(cfg: &ManipulatorConfig, perturb: Perturbation) -> ManipulatorResult {
    match cfg.plant {
        ArmConfig::TwoLink(a) => run_arm::<2, _>(a, cfg, perturb),
        ArmConfig::SingleLink(a) => run_arm::<1, _>(a, cfg, perturb),
    }
}
