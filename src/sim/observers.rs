//! `ehactl sim observers`: one simulated P1 rig trajectory, the HSMO, AHSMO and A+HSMO on
//! the same samples and the same noise (P1 §4, docs/maths.md §1.9).
//!
//! The excitation's drift loop reads the *measured* position, never an observer, so the
//! trajectory is the same for all three observers and for both readings.

use std::path::Path;

use serde::Serialize;

use super::budget::{Plan, steps};
use super::trace::Trace;
use crate::config::observers::ObserverStudyConfig;
use crate::metrics::{ConvergenceClock, GainTrajectory, Mean, Rms};
use crate::model::eha::{Measurement, State5, ix};
use crate::model::p1::P1Rig;
use crate::observer::{EhaObserver, HsmoEstimate};
use crate::telemetry::plot::{Panel, PlotError, Series, plot_panels};

/// RMS of each state's estimation error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StateRms {
    /// \[m\]
    pub y_m: f64,
    /// [m/s]
    pub y_dot_m_s: f64,
    /// \[Pa\]
    pub p_l_pa: f64,
    /// \[V\]
    pub v_e_v: f64,
    /// [V/s]
    pub v_e_dot_v_s: f64,
}

/// RMS of `σ_0 − z`, the output-tracking error P1's Tables 4–5 most likely report (docs/maths.md §1.2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OutputRms {
    /// \[m\]
    pub y_m: f64,
    /// \[Pa\]
    pub p_l_pa: f64,
    /// \[V\]
    pub v_e_v: f64,
}

/// Gain trajectories per channel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Gains {
    /// Channel {1}, m/s³.
    pub y: GainTrajectory,
    /// Channel {2}, Pa/s².
    pub p_l: GainTrajectory,
    /// Channel {3}, V/s³.
    pub v_e: GainTrajectory,
}

/// Time for each channel's estimate to enter and hold its tolerance around the true state.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ConvergenceTimes {
    /// \[s\], `null` if never.
    pub y_m: Option<f64>,
    /// \[s\]
    pub p_l_pa: Option<f64>,
    /// \[s\]
    pub v_e_v: Option<f64>,
    /// The slowest of the three \[s\].
    pub all: Option<f64>,
}

/// Disturbance-estimate errors (after the transient).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DisturbanceErrors {
    /// RMS of `φ̂₂ − φ₂` [m/s²].
    pub phi2_m_s2: f64,
    /// RMS of `φ̂₃ − φ₃` [Pa/s].
    pub phi3_pa_s: f64,
    /// RMS of `φ̂₅ − φ₅` [V/s²].
    pub phi5_v_s2: f64,
    /// RMS of `F̂ − (F_f + F_ext)` \[N\].
    pub friction_force_n: f64,
    /// Mean of the raw `v̂_e0` over the last half \[V\].
    pub spool_bias_mean_v: f64,
    /// `(mean v̂_e0 − v_e0)/v_e0` over the last half (NaN when the true bias is 0).
    pub spool_bias_rel_error: f64,
}

/// One observer's scores.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ObserverScore {
    /// `x̂ − x` after the transient.
    pub rms_after_transient: StateRms,
    /// `x̂ − x` over the whole run.
    pub rms_from_start: StateRms,
    /// `σ_0 − z` after the transient (P1's Tables 4–5 quantity).
    pub rms_output_tracking: OutputRms,
    /// Gain trajectories.
    pub gains: Gains,
    /// Convergence from the configured initial error.
    pub convergence_time_s: ConvergenceTimes,
    /// Disturbance estimates.
    pub disturbance: DisturbanceErrors,
    /// Samples the observer reported diverged.
    pub diverged_samples: u64,
    /// Samples the observer rejected.
    pub rejected_samples: u64,
}

/// The three observers.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ObserverScores {
    /// Fixed gains.
    pub hsmo: ObserverScore,
    /// Constant-rate gains.
    pub ahsmo: ObserverScore,
    /// Error-proportional gains.
    pub aplus: ObserverScore,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StudySummary {
    /// The reading the observers ran in.
    pub form: crate::observer::Form,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Samples simulated.
    pub samples: u64,
    /// Noise seed.
    pub seed: u64,
    /// The true spool bias \[V\].
    pub true_spool_bias_v: f64,
    /// Scores.
    pub observers: ObserverScores,
}

/// The study's result: its summary and its per-sample trace.
#[derive(Clone, Debug)]
pub struct StudyResult {
    /// Scores.
    pub summary: StudySummary,
    /// Per-sample values (every `trace_every`-th sample).
    pub trace: Trace,
}

const NAMES: [&str; 3] = ["hsmo", "ahsmo", "aplus"];
const STATE_COLS: [&str; 5] = ["y_m", "y_dot_m_s", "p_l_pa", "v_e_v", "v_e_dot_v_s"];
const PHI_COLS: [(usize, &str); 3] = [(1, "phi2_m_s2"), (2, "phi3_pa_s"), (4, "phi5_v_s2")];

fn column_names() -> Vec<String> {
    let mut n: Vec<String> = vec!["t_s".into(), "u_v".into()];
    n.extend(STATE_COLS.iter().map(|s| format!("true_{s}")));
    n.extend(["meas_y_m", "meas_p_l_pa", "meas_v_e_v"].map(String::from));
    n.extend(PHI_COLS.iter().map(|(_, s)| format!("true_{s}")));
    n.push("true_friction_force_n".into());
    for o in NAMES {
        n.extend(STATE_COLS.iter().map(|s| format!("{o}_{s}")));
        n.extend(PHI_COLS.iter().map(|(_, s)| format!("{o}_{s}")));
        n.push(format!("{o}_friction_force_n"));
        n.push(format!("{o}_spool_bias_v"));
        n.extend(["m_y", "m_p_l", "m_v_e"].map(|s| format!("{o}_{s}")));
    }
    n
}

/// The rig's true values at one sample.
struct Truth {
    x: State5,
    phi: State5,
    force_n: f64,
}

/// Running scores of one observer.
struct Scorer {
    after: [Rms; 5],
    all: [Rms; 5],
    out: [Rms; 3],
    phi: [Rms; 3],
    force: Rms,
    bias: Mean,
    clocks: [ConvergenceClock; 3],
    gains_start: [f64; 3],
    gains_mid: [f64; 3],
    diverged: u64,
    rejected: u64,
}

impl Scorer {
    fn new(cfg: &ObserverStudyConfig, g0: [f64; 3]) -> Self {
        let s = &cfg.scoring;
        let t = &s.convergence_tolerance;
        // The hold in whole samples (math::samples: rounded to nearest).
        let hold_samples = crate::math::samples(s.convergence_hold_s, cfg.run.sample_period_s);
        Self {
            after: [Rms::default(); 5],
            all: [Rms::default(); 5],
            out: [Rms::default(); 3],
            phi: [Rms::default(); 3],
            force: Rms::default(),
            bias: Mean::default(),
            clocks: [t.y_m, t.p_l_pa, t.v_e_v].map(|tol| ConvergenceClock::new(tol, hold_samples)),
            gains_start: g0,
            gains_mid: g0,
            diverged: 0,
            rejected: 0,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        t: f64,
        after: bool,
        last_half: bool,
        e: &HsmoEstimate,
        truth: &Truth,
        z: &Measurement,
    ) {
        let (x, phi, force_true) = (&truth.x, &truth.phi, truth.force_n);
        for i in 0..5 {
            let d = e.x_hat[i] - x[i];
            self.all[i].push(d);
            if after {
                self.after[i].push(d);
            }
        }
        for (c, (i, zi)) in [(ix::Y, z.y_m), (ix::P_L, z.p_l_pa), (ix::V_E, z.v_e_v)]
            .into_iter()
            .enumerate()
        {
            self.clocks[c].push(t, e.x_hat[i] - x[i]);
            if after {
                self.out[c].push(e.x_hat[i] - zi);
            }
        }
        if after {
            for (k, (i, _)) in PHI_COLS.iter().enumerate() {
                self.phi[k].push(e.phi_hat[*i] - phi[*i]);
            }
            self.force.push(e.friction_force_n - force_true);
        }
        if last_half {
            self.bias.push(e.spool_bias_v);
        }
        if e.diverged.is_some() {
            self.diverged += 1;
        }
    }

    fn finish(&self, end: [f64; 3], duration_s: f64, true_bias: f64) -> ObserverScore {
        let rms5 = |r: &[Rms; 5]| StateRms {
            y_m: r[0].value(),
            y_dot_m_s: r[1].value(),
            p_l_pa: r[2].value(),
            v_e_v: r[3].value(),
            v_e_dot_v_s: r[4].value(),
        };
        let g = |i: usize| {
            GainTrajectory::new(self.gains_start[i], self.gains_mid[i], end[i], duration_s)
        };
        let conv = self.clocks.map(|c| c.converged_at());
        let all = conv.iter().try_fold(0.0f64, |acc, c| c.map(|c| acc.max(c)));
        let bias = self.bias.value();
        ObserverScore {
            rms_after_transient: rms5(&self.after),
            rms_from_start: rms5(&self.all),
            rms_output_tracking: OutputRms {
                y_m: self.out[0].value(),
                p_l_pa: self.out[1].value(),
                v_e_v: self.out[2].value(),
            },
            gains: Gains {
                y: g(0),
                p_l: g(1),
                v_e: g(2),
            },
            convergence_time_s: ConvergenceTimes {
                y_m: conv[0],
                p_l_pa: conv[1],
                v_e_v: conv[2],
                all,
            },
            disturbance: DisturbanceErrors {
                phi2_m_s2: self.phi[0].value(),
                phi3_pa_s: self.phi[1].value(),
                phi5_v_s2: self.phi[2].value(),
                friction_force_n: self.force.value(),
                spool_bias_mean_v: bias,
                spool_bias_rel_error: if true_bias == 0.0 {
                    f64::NAN
                } else {
                    (bias - true_bias) / true_bias
                },
            },
            diverged_samples: self.diverged,
            rejected_samples: self.rejected,
        }
    }
}

/// What [`run`] (and each run of the sweep) will allocate for `cfg`: the trace, by column,
/// planned before anything is allocated.
pub fn memory_bytes(cfg: &ObserverStudyConfig) -> Plan {
    let n = steps(cfg.run.duration_s, cfg.run.sample_period_s);
    let rows = n / u64::from(cfg.run.trace_every.max(1)) + 1;
    let columns = column_names().len() as u64;
    Plan {
        rows,
        columns,
        extra: String::new(),
        bytes: rows.saturating_mul(columns * 8),
    }
}

/// Run the comparison. Deterministic: the same config gives a bit-identical result. The
/// caller checks [`memory_bytes`] first (as `ehactl sim observers` does).
pub fn run(cfg: &ObserverStudyConfig) -> StudyResult {
    run_perturbed(cfg, crate::model::perturb::Perturbation::NONE)
}

/// [`run`] with the rig's initial state moved by `perturb` (the round-off sensitivity study;
/// [`Perturbation::NONE`](crate::model::perturb::Perturbation::NONE) is [`run`] bit for bit).
pub fn run_perturbed(
    cfg: &ObserverStudyConfig,
    perturb: crate::model::perturb::Perturbation,
) -> StudyResult {
    let ts = cfg.run.sample_period_s;
    let n = steps(cfg.run.duration_s, ts);
    let mid = n / 2;
    let transient_k = steps(cfg.run.transient_s, ts);
    let every = u64::from(cfg.run.trace_every.max(1));
    let mut rig = P1Rig::new(cfg.plant, ts, cfg.run.seed);
    rig.perturb(perturb);
    let z0 = rig.measure();
    let e = cfg.observer.initial_error;
    let mut error = Measurement {
        y_m: e.y_m,
        p_l_pa: e.p_l_pa,
        v_e_v: e.v_e_v,
    };
    // The observers start at `z₀ + error`: an ulp of `z₀` vanishes in that sum, so the study
    // moves the error, the observers' own initial state.
    P1Rig::perturb_measurement(&mut error, perturb);
    let variants = cfg.variants.iter();
    let mut obs = variants.map(|(_, v)| {
        let mut o = EhaObserver::new(cfg.observer_params(v), &z0);
        o.offset_outputs(&error);
        o
    });
    let mut scorers = obs.each_ref().map(|o| Scorer::new(cfg, o.estimate().gains));
    let names = column_names();
    let rows = usize::try_from(n / every + 1).unwrap_or(usize::MAX);
    let mut trace = Trace::new(names.iter().cloned(), rows);
    let mut row = Vec::with_capacity(names.len());
    let mut u_prev = 0.0;
    let mut z = z0;
    for k in 0..=n {
        let t = k as f64 * ts;
        if k > 0 {
            for (o, s) in obs.iter_mut().zip(scorers.iter_mut()) {
                if o.step(&z, u_prev).is_err() {
                    s.rejected += 1;
                }
            }
        }
        let truth = Truth {
            x: rig.state(),
            phi: rig.true_disturbance(),
            force_n: rig.friction_force_n() + rig.load_force_n(),
        };
        for (o, s) in obs.iter().zip(scorers.iter_mut()) {
            s.push(t, k >= transient_k, k >= mid, o.estimate(), &truth, &z);
            if k == mid {
                s.gains_mid = o.estimate().gains;
            }
        }
        let u = cfg.input.command_v(t, z.y_m);
        if k.is_multiple_of(every) {
            row.clear();
            row.extend([t, u]);
            row.extend(truth.x.iter());
            row.extend([z.y_m, z.p_l_pa, z.v_e_v]);
            row.extend(PHI_COLS.iter().map(|(i, _)| truth.phi[*i]));
            row.push(truth.force_n);
            for o in &obs {
                let e = o.estimate();
                row.extend(e.x_hat.iter());
                row.extend(PHI_COLS.iter().map(|(i, _)| e.phi_hat[*i]));
                row.extend([e.friction_force_n, e.spool_bias_v]);
                row.extend(e.gains);
            }
            trace.push(&row);
        }
        if k == n {
            break;
        }
        rig.step(u);
        u_prev = u;
        z = rig.measure();
    }
    let d = cfg.run.duration_s;
    let bias = cfg.plant.spool_bias_v;
    let [hsmo, ahsmo, aplus] =
        [0, 1, 2].map(|i| scorers[i].finish(obs[i].estimate().gains, d, bias));
    StudyResult {
        summary: StudySummary {
            form: cfg.observer.form,
            duration_s: d,
            samples: n + 1,
            seed: cfg.run.seed,
            true_spool_bias_v: bias,
            observers: ObserverScores { hsmo, ahsmo, aplus },
        },
        trace,
    }
}

/// Why the outputs could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file could not be created or written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Write `summary.json`, `trace.csv` and the PNG plots into `dir` (created if missing).
pub fn write_outputs(result: &StudyResult, dir: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let p = dir.join("summary.json");
    crate::telemetry::write_json(&p, &result.summary).map_err(io_err(&p))?;
    let p = dir.join("trace.csv");
    let f = std::fs::File::create(&p).map_err(io_err(&p))?;
    result.trace.write_csv(f).map_err(io_err(&p))?;
    plot_study(&result.trace, dir)?;
    Ok(())
}

/// The three figures: states against estimates, gains, disturbances.
pub fn plot_study(trace: &Trace, dir: &Path) -> Result<(), PlotError> {
    let t = trace.col("t_s").unwrap_or(&[]);
    let col = |name: &str| trace.col(name).unwrap_or(&[]);
    let panel = |title: &'static str,
                 unit: &'static str,
                 truth: Option<String>,
                 suffix: &str,
                 log_y: bool| {
        let mut series: Vec<Series<'_>> = Vec::new();
        if let Some(name) = truth {
            series.push(Series {
                name: "true",
                t_s: t,
                values: col(&name),
            });
        }
        for o in NAMES {
            let name = format!("{o}_{suffix}");
            let values = col(&name);
            series.push(Series {
                name: o,
                t_s: t,
                values,
            });
        }
        Panel {
            title,
            y_label: unit,
            series,
            log_y,
        }
    };
    let states = [
        ("piston position y", "m", "y_m"),
        ("piston velocity dy/dt", "m/s", "y_dot_m_s"),
        ("load pressure P_L", "Pa", "p_l_pa"),
        ("spool signal v_e", "V", "v_e_v"),
        ("spool rate dv_e/dt", "V/s", "v_e_dot_v_s"),
    ]
    .map(|(title, unit, s)| panel(title, unit, Some(format!("true_{s}")), s, false));
    plot_panels(
        &dir.join("states.png"),
        "P1 rig: true states and observer estimates",
        "t [s]",
        &states,
    )?;
    let gains = [
        ("gain M_1 (y channel)", "m/s^3", "m_y"),
        ("gain M_2 (P_L channel)", "Pa/s^2", "m_p_l"),
        ("gain M_3 (v_e channel)", "V/s^3", "m_v_e"),
    ]
    .map(|(title, unit, s)| panel(title, unit, None, s, true));
    plot_panels(&dir.join("gains.png"), "Observer gains", "t [s]", &gains)?;
    let dist = [
        ("phi_2: friction and load / m", "m/s^2", "phi2_m_s2"),
        ("phi_3: dead zone, flow law, leakage", "Pa/s", "phi3_pa_s"),
        ("phi_5: spool bias x w_nv^2", "V/s^2", "phi5_v_s2"),
        ("friction + load force", "N", "friction_force_n"),
    ]
    .map(|(title, unit, s)| panel(title, unit, Some(format!("true_{s}")), s, false));
    plot_panels(
        &dir.join("disturbances.png"),
        "Disturbances: true and estimated",
        "t [s]",
        &dist,
    )
}
