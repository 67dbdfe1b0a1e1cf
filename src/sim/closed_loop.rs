//! `ehactl sim closed-loop`: the controller closing the loop on a simulated plant, offline
//! and deterministic (docs/maths.md §4).
//!
//! * P1 rig: sample → A+HSMO → mapping (docs/maths.md §4.1–4.2) → NDO-SMC → command, through
//!   [`AxisPipeline::step`], the function the real-time loop calls.
//! * P2 cylinder: the controller sees the true state `[x_p, v_p, a_p]` and P2's model `f(x)`,
//!   `g(x)` (as P2 assumes measured states).

use std::path::Path;

use serde::Serialize;

use super::budget::{OverBudget, Plan, row_bytes, steps};
use super::observers::WriteError;
use super::trace::Trace;
use crate::config::closed_loop::{ClosedLoopConfig, PlantConfig, VariantConfig};
use crate::config::live::prepared_schedule;
use crate::control::reference::{LiveReference, RefSample, ReferenceError};
use crate::control::{ControlInput, ControlOutput, NdoSmc};
use crate::model::p1::P1Rig;
use crate::model::p2::P2Cylinder;
pub use crate::model::perturb::Perturbation;
use crate::pipeline::AxisPipeline;
use crate::telemetry::plot::{Panel, Series, plot_panels};

/// Tracking figures of one variant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Tracking {
    /// RMS of `y − y_d` after the transient \[m\].
    pub rms_error_m: f64,
    /// Largest `|y − y_d|` after the transient \[m\].
    pub peak_error_m: f64,
    /// RMS of `y − y_d` over the whole run \[m\].
    pub rms_error_from_start_m: f64,
    /// Largest `|u|` over the whole run \[V\].
    pub peak_abs_u_v: f64,
    /// Chattering: total variation of `u` per second, `Σ|u_k − u_{k−1}|/T` [V/s].
    pub chattering_v_per_s: f64,
    /// Samples whose command hit the limit.
    pub saturated_samples: u64,
    /// Samples with a non-finite input (safe command sent).
    pub invalid_samples: u64,
}

/// One variant's results.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VariantSummary {
    /// Tracking.
    pub tracking: Tracking,
    /// P2 eq. (40): `Σ (y_d − y)²` over all samples, positions in mm \[mm²\].
    pub sste: f64,
    /// P2 eq. (41): `Σ u²` over all samples \[V²\].
    pub ssci: f64,
    /// Mean switching gain `Q` [m/s³].
    pub mean_q_m_s3: f64,
    /// Mean boundary layer `φ` [m/s²].
    pub mean_phi_m_s2: f64,
    /// RMS of `D̂` [m/s³].
    pub rms_d_hat_m_s3: f64,
    /// Mean filtered spool-bias estimate over the last half \[V\] (P1 rig; NaN otherwise).
    pub spool_bias_estimate_v: f64,
    /// Samples the observer flagged diverged (P1 rig).
    pub observer_diverged_samples: u64,
    /// Largest |D| of the true lumped disturbance (P2 cylinder; 0 on the P1 rig) [m/s³].
    pub max_abs_true_disturbance_m_s3: f64,
    /// RMS of the true lumped disturbance (P2 cylinder; 0 on the P1 rig) [m/s³].
    pub rms_true_disturbance_m_s3: f64,
    /// Largest `|ẽ_D| = |D_f − D̂|`, the measurable proxy of the NDO's error that drives the
    /// varying layer (docs/maths.md §2.7) [m/s³].
    pub max_abs_proxy_ndo_error_m_s3: f64,
    /// Largest true NDO error `|D + (g − ĝ)·u − D̂|` (what the NDO built on `ĝ` should
    /// estimate, minus its estimate; P2 cylinder, 0 on the P1 rig) [m/s³].
    pub max_abs_true_ndo_error_m_s3: f64,
    /// Share of the samples whose true NDO error exceeds `η`, where eq. (38)'s condition
    /// `η > sup|e_D|` fails (P2 cylinder, 0 on the P1 rig).
    pub true_ndo_error_above_eta_share: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClosedLoopSummary {
    /// `p1` or `p2`.
    pub plant: &'static str,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Samples per variant.
    pub samples: u64,
    /// The first variant's tracking (the default reference).
    pub tracking: Tracking,
    /// Per variant, in config order.
    pub variants: indexmap_like::OrderedMap<VariantSummary>,
}

/// A tiny insertion-ordered map that serialises as a JSON object.
pub mod indexmap_like {
    use serde::ser::{Serialize, SerializeMap, Serializer};

    /// `(key, value)` pairs in insertion order.
    #[derive(Clone, Debug, PartialEq, Default)]
    pub struct OrderedMap<V>(pub Vec<(String, V)>);

    impl<V> OrderedMap<V> {
        /// The value of `key`.
        pub fn get(&self, key: &str) -> Option<&V> {
            self.0.iter().find(|(k, _)| k == key).map(|(_, v)| v)
        }
    }

    impl<V: Serialize> Serialize for OrderedMap<V> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            let mut m = s.serialize_map(Some(self.0.len()))?;
            for (k, v) in &self.0 {
                m.serialize_entry(k, v)?;
            }
            m.end()
        }
    }
}

/// The result: summary and trace.
#[derive(Clone, Debug)]
pub struct ClosedLoopResult {
    /// Scores.
    pub summary: ClosedLoopSummary,
    /// Per-sample values, columns prefixed by the variant's name.
    pub trace: Trace,
    /// Variant names in order.
    pub names: Vec<String>,
}

/// Why the simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    /// A reference could not be built (e.g. its CSV file).
    #[error("variant `{variant}`: {source}")]
    Reference {
        /// The variant.
        variant: String,
        /// The cause.
        source: ReferenceError,
    },
    /// The P1 rig needs an observer section.
    #[error("the P1 rig needs an [observer] section")]
    NoObserver,
    /// The run would allocate more than the limit (checked before anything is allocated).
    #[error(transparent)]
    Memory(#[from] OverBudget),
    /// A `[[schedule]]` entry does not check (`load` refuses it first).
    #[error("{0}")]
    Schedule(String),
}

const COLS: [&str; 13] = [
    "ref_y_m",
    "y_m",
    "y_hat_m",
    "e_m",
    "u_v",
    "s_m_s2",
    "q_m_s3",
    "phi_m_s2",
    "d_hat_m_s3",
    "d_f_m_s3",
    "x3_hat_m_s2",
    "bias_filtered_v",
    "d_true_m_s3",
];

/// One variant's trace row, in the order of `COLS`: `y` is the true position, `y_hat` what
/// the controller saw, `x3` its acceleration input.
fn row(
    r: &RefSample,
    y: f64,
    y_hat: f64,
    c: &ControlOutput,
    x3: f64,
    bias: f64,
    d_true: f64,
) -> [f64; 13] {
    [
        r.y_m,
        y,
        y_hat,
        y - r.y_m,
        c.u_v,
        c.s,
        c.q,
        c.phi,
        c.d_hat,
        c.d_f,
        x3,
        bias,
        d_true,
    ]
}

/// Accumulates a variant's figures.
#[derive(Default)]
struct Score {
    after_sq: f64,
    after_n: u64,
    all_sq: f64,
    all_n: u64,
    peak_after: f64,
    peak_u: f64,
    tv: f64,
    sat: u64,
    invalid: u64,
    sste: f64,
    ssci: f64,
    q: f64,
    phi: f64,
    dhat_sq: f64,
    bias: f64,
    bias_n: u64,
    diverged: u64,
    d_true_max: f64,
    d_true_sq: f64,
    proxy_max: f64,
    e_d_true_max: f64,
    e_d_above_eta: u64,
    u_prev: Option<f64>,
}

impl Score {
    fn push(&mut self, after: bool, last_half: bool, err_m: f64, c: &ControlOutput, bias: f64) {
        self.all_sq += err_m * err_m;
        self.all_n += 1;
        if after {
            self.after_sq += err_m * err_m;
            self.after_n += 1;
            self.peak_after = self.peak_after.max(err_m.abs());
        }
        self.peak_u = self.peak_u.max(c.u_v.abs());
        if let Some(p) = self.u_prev {
            self.tv += (c.u_v - p).abs();
        }
        self.u_prev = Some(c.u_v);
        self.sat += u64::from(c.saturated);
        self.invalid += u64::from(!c.valid);
        self.sste += (err_m * 1e3).powi(2);
        self.ssci += c.u_v * c.u_v;
        self.q += c.q;
        self.phi += c.phi;
        self.dhat_sq += c.d_hat * c.d_hat;
        self.proxy_max = self.proxy_max.max(c.e_d.abs());
        if last_half && bias.is_finite() {
            self.bias += bias;
            self.bias_n += 1;
        }
    }

    fn finish(&self, duration_s: f64) -> VariantSummary {
        let n = self.all_n.max(1) as f64;
        VariantSummary {
            tracking: Tracking {
                rms_error_m: (self.after_sq / self.after_n.max(1) as f64).sqrt(),
                peak_error_m: self.peak_after,
                rms_error_from_start_m: (self.all_sq / n).sqrt(),
                peak_abs_u_v: self.peak_u,
                chattering_v_per_s: self.tv / duration_s,
                saturated_samples: self.sat,
                invalid_samples: self.invalid,
            },
            sste: self.sste,
            ssci: self.ssci,
            mean_q_m_s3: self.q / n,
            mean_phi_m_s2: self.phi / n,
            rms_d_hat_m_s3: (self.dhat_sq / n).sqrt(),
            spool_bias_estimate_v: if self.bias_n > 0 {
                self.bias / self.bias_n as f64
            } else {
                f64::NAN
            },
            observer_diverged_samples: self.diverged,
            max_abs_true_disturbance_m_s3: self.d_true_max,
            rms_true_disturbance_m_s3: (self.d_true_sq / n).sqrt(),
            max_abs_proxy_ndo_error_m_s3: self.proxy_max,
            max_abs_true_ndo_error_m_s3: self.e_d_true_max,
            true_ndo_error_above_eta_share: self.e_d_above_eta as f64 / n,
        }
    }
}

/// The trace's column names for the variants `names` (`t_s`, then `{name}_{column}`).
pub fn column_names(names: &[String]) -> Vec<String> {
    let mut cols = vec!["t_s".to_string()];
    for name in names {
        cols.extend(COLS.iter().map(|c| format!("{name}_{c}")));
    }
    cols
}

/// The name under which axis `axis` of a several-axis run appears in the trace and the
/// summary, in the variants' place: `default` for axis 0 (so a one-axis file reads as before),
/// `axis{i}` for the others.
pub fn axis_name(axis: usize) -> String {
    if axis == 0 {
        "default".into()
    } else {
        format!("axis{axis}")
    }
}

/// The runs of `cfg`: every variant on axis 0, or (several axes, which allow no variants) the
/// one controller on every axis, each with its own config ([`ClosedLoopConfig::axis_config`]).
fn runs(cfg: &ClosedLoopConfig) -> Vec<(String, VariantConfig, usize)> {
    let variants = cfg.variants();
    if cfg.axes() > 1 {
        (0..cfg.axes())
            .map(|i| (axis_name(i), variants[0].clone(), i))
            .collect()
    } else {
        variants
            .into_iter()
            .map(|v| (v.name.clone(), v, 0))
            .collect()
    }
}

/// What [`run`] will allocate for `cfg`: the trace's rows twice (built per row over the
/// variants, then stored by column), planned before anything is allocated.
pub fn memory_bytes(cfg: &ClosedLoopConfig) -> Plan {
    let n = steps(cfg.run.duration_s, cfg.run.sample_period_s);
    let rows = n / u64::from(cfg.run.trace_every.max(1)) + 1;
    let columns = 1 + COLS.len() as u64 * runs(cfg).len() as u64;
    Plan {
        rows,
        columns,
        extra: String::new(),
        bytes: row_bytes(rows, columns).saturating_add(rows.saturating_mul(columns * 8)),
    }
}

/// Run every variant. Deterministic. Refuses, before allocating, a run whose
/// [`memory_bytes`] are over [`MAX_SIM_BYTES`](super::budget::MAX_SIM_BYTES).
pub fn run(cfg: &ClosedLoopConfig, base_dir: &Path) -> Result<ClosedLoopResult, ClosedLoopError> {
    run_perturbed(cfg, base_dir, Perturbation::NONE)
}

/// [`run`] with every variant's plant started from its initial state moved by `perturb` (the
/// round-off sensitivity study; [`Perturbation::NONE`] is [`run`] bit for bit).
pub fn run_perturbed(
    cfg: &ClosedLoopConfig,
    base_dir: &Path,
    perturb: Perturbation,
) -> Result<ClosedLoopResult, ClosedLoopError> {
    memory_bytes(cfg).check()?;
    let ts = cfg.run.sample_period_s;
    let n = steps(cfg.run.duration_s, ts);
    // The transient in whole samples, by the rule of every duration (math::samples).
    let transient_k = steps(cfg.run.transient_s, ts);
    let every = u64::from(cfg.run.trace_every.max(1));
    let runs = runs(cfg);
    let names: Vec<String> = runs.iter().map(|(n, _, _)| n.clone()).collect();
    let cols = column_names(&names);
    // Within the memory check, so the row count fits a `usize`.
    let trace_rows = usize::try_from(n / every + 1).unwrap_or(usize::MAX);
    let mut trace = Trace::new(cols.iter().cloned(), trace_rows);
    let mut rows: Vec<Vec<f64>> = (0..trace_rows)
        .map(|_| Vec::with_capacity(cols.len()))
        .collect();
    let mut summaries = Vec::new();
    for (vi, (name, v, axis)) in runs.iter().enumerate() {
        let axis = *axis;
        let own = cfg
            .axis_config(axis)
            .map_err(|e| ClosedLoopError::Schedule(e.to_string()))?;
        let cfg_base = cfg;
        let cfg = &own;
        let reference =
            cfg.reference_for(v)
                .build(base_dir)
                .map_err(|source| ClosedLoopError::Reference {
                    variant: name.clone(),
                    source,
                })?;
        let mut score = Score::default();
        let mut rec = |k: u64, vals: [f64; 13]| {
            if k.is_multiple_of(every) {
                let row = &mut rows[(k / every) as usize];
                if vi == 0 {
                    row.push(k as f64 * ts);
                }
                row.extend(vals);
            }
        };
        match &cfg.plant {
            PlantConfig::P1(p) => {
                let mut op = cfg.observer_params().ok_or(ClosedLoopError::NoObserver)?;
                let mut smc = cfg.controller_for(v);
                let mut schedule =
                    prepared_schedule(cfg_base, base_dir).map_err(ClosedLoopError::Schedule)?;
                let mut next = 0;
                let mut reference = LiveReference::new(reference.clone());
                let mut rig = P1Rig::new(*p, ts, cfg.run.seed);
                rig.perturb(perturb);
                let mut z = rig.measure();
                let mut pipe: Option<AxisPipeline> = None;
                let mut u_prev = 0.0;
                for k in 0..=n {
                    let t = k as f64 * ts;
                    // `[[schedule]]`, as the controller's core applies it (docs/parameters.md):
                    // before the sample; before the first, the pipeline starts with it.
                    while let Some(c) = schedule.get_mut(next)
                        && c.at_seq <= k
                    {
                        next += 1;
                        if c.axes_changed & (1 << axis) != 0 {
                            (op, smc) = (c.observer[axis], c.smc[axis]);
                            if let Some(p) = pipe.as_mut() {
                                p.retune(&op, &smc, c.rule);
                            }
                        }
                        if let Some(r) = c.reference.as_mut() {
                            reference.switch(r, k, c.blend_samples);
                        }
                    }
                    let pipe = pipe.get_or_insert_with(|| {
                        let mut z_start = z;
                        P1Rig::perturb_measurement(&mut z_start, perturb);
                        AxisPipeline::new(op, smc, cfg.mapping, &z_start)
                    });
                    let r = reference.at(k, t, ts);
                    let tel = *pipe.step(&z, &r, u_prev);
                    let c = tel.control;
                    let y = rig.state()[0];
                    let err = y - r.y_m;
                    score.push(
                        k >= transient_k,
                        k >= n / 2,
                        err,
                        &c,
                        tel.spool_bias_filtered_v,
                    );
                    score.diverged += u64::from(tel.observer.diverged.is_some());
                    rec(
                        k,
                        row(
                            &r,
                            y,
                            tel.x[0],
                            &c,
                            tel.x[2],
                            tel.spool_bias_filtered_v,
                            f64::NAN,
                        ),
                    );
                    if k == n {
                        break;
                    }
                    rig.step(c.u_v);
                    u_prev = c.u_v;
                    z = rig.measure();
                }
            }
            PlantConfig::P2(p) => {
                let mut cyl = P2Cylinder::new(*p, ts);
                cyl.perturb(perturb);
                let mut ctrl = NdoSmc::new(cfg.controller_for(v), ts);
                for k in 0..=n {
                    let t = k as f64 * ts;
                    let r = reference.at(t);
                    let s = cyl.state();
                    // g(x) on both spool directions; the controller takes the branch of the
                    // command it computes (NdoSmc::step_by_direction, docs/maths.md §2.2).
                    let (f, g_pos) = cyl.model_f_g(1.0);
                    let (_, g_neg) = cyl.model_f_g(-1.0);
                    let c = ctrl.step_by_direction(
                        &ControlInput {
                            x: [s.x_p_m, s.v_p_m_s, s.a_p_m_s2],
                            f_hat: f,
                            g_model: g_pos,
                            reference: r,
                        },
                        g_neg,
                    );
                    let err = s.x_p_m - r.y_m;
                    score.push(k >= transient_k, k >= n / 2, err, &c, f64::NAN);
                    let d_true = cyl.lumped_disturbance(c.u_v);
                    score.d_true_max = score.d_true_max.max(d_true.abs());
                    score.d_true_sq += d_true * d_true;
                    // The NDO on ĝ estimates D + (g − ĝ)·u (docs/maths.md §2.7 eq. 21), g of
                    // the command's branch; eq. (38) wants η above its error.
                    let gp = ctrl.params();
                    let g_true = c.g_hat / gp.g_hat_factor();
                    let e_d_true = (d_true + (g_true - c.g_hat) * c.u_v - c.d_hat).abs();
                    score.e_d_true_max = score.e_d_true_max.max(e_d_true);
                    score.e_d_above_eta += u64::from(e_d_true > gp.eta_m_s3);
                    rec(
                        k,
                        row(&r, s.x_p_m, s.x_p_m, &c, s.a_p_m_s2, f64::NAN, d_true),
                    );
                    if k == n {
                        break;
                    }
                    cyl.step(c.u_v);
                }
            }
        }
        summaries.push((name.clone(), score.finish(cfg.run.duration_s)));
    }
    for row in &rows {
        trace.push(row);
    }
    let plant = match cfg.plant {
        PlantConfig::P1(_) => "p1",
        PlantConfig::P2(_) => "p2",
    };
    Ok(ClosedLoopResult {
        summary: ClosedLoopSummary {
            plant,
            duration_s: cfg.run.duration_s,
            samples: n + 1,
            tracking: summaries[0].1.tracking,
            variants: indexmap_like::OrderedMap(summaries),
        },
        trace,
        names,
    })
}

/// Write `summary.json`, `trace.csv` and `closed_loop.png` into `dir`.
pub fn write_outputs(r: &ClosedLoopResult, dir: &Path) -> Result<(), WriteError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| WriteError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let p = dir.join("summary.json");
    crate::telemetry::write_json(&p, &r.summary).map_err(io(&p))?;
    let p = dir.join("trace.csv");
    let f = std::fs::File::create(&p).map_err(io(&p))?;
    r.trace.write_csv(f).map_err(io(&p))?;
    plot(&r.trace, &r.names, dir)?;
    Ok(())
}

/// `closed_loop.png` from a trace with the columns of [`run`] for the variants `names`.
pub fn plot(trace: &Trace, names: &[String], dir: &Path) -> Result<(), WriteError> {
    let t = trace.col("t_s").unwrap_or(&[]);
    let col = |name: String| trace.col(&name).unwrap_or(&[]);
    let specs: [(&str, &str, &str); 7] = [
        ("position y and reference", "m", "y_m"),
        ("tracking error y - y_d", "m", "e_m"),
        ("valve command u", "V", "u_v"),
        ("switching gain Q", "m/s^3", "q_m_s3"),
        ("boundary layer phi", "m/s^2", "phi_m_s2"),
        ("disturbance estimate D_hat", "m/s^3", "d_hat_m_s3"),
        ("sliding variable S", "m/s^2", "s_m_s2"),
    ];
    let panels: Vec<Panel<'_>> = specs
        .iter()
        .enumerate()
        .map(|(i, (title, unit, c))| {
            let mut series = Vec::new();
            if i == 0 {
                series.push(Series {
                    name: "reference",
                    t_s: t,
                    values: col(format!("{}_ref_y_m", names[0])),
                });
            }
            for name in names {
                series.push(Series {
                    name,
                    t_s: t,
                    values: col(format!("{name}_{c}")),
                });
            }
            Panel {
                title,
                y_label: unit,
                series,
                log_y: false,
            }
        })
        .collect();
    plot_panels(
        &dir.join("closed_loop.png"),
        "Closed loop: NDO-SMC",
        "t [s]",
        &panels,
    )?;
    Ok(())
}
