//! `ehactl sim …`: the offline, deterministic studies (observers, the observer sweep, the
//! closed loop, the manipulator).

use std::path::PathBuf;
use std::time::Instant;

use super::plan::Overrides;
use super::{
    Context, MANIPULATOR, OBSERVERS, RIG, load_closed_loop, load_or, over_budget, parse_duration,
};
use crate::cli::CliError;
use crate::config::manipulator::ManipulatorConfig;
use crate::config::observers::ObserverStudyConfig;
use crate::observer::Form;
use crate::sim;

/// The simulations.
#[derive(clap::Subcommand)]
pub enum SimCommand {
    /// P1's HSMO, AHSMO and A+HSMO on one simulated rig trajectory.
    Observers(ObserversArgs),
    /// Sweep the A+HSMO's M(0) per channel (the evidence for p1-tuned.toml).
    ObserverSweep(ObserversArgs),
    /// The NDO-SMC closing the loop on the P1 rig (through the A+HSMO) or P2's cylinder.
    ClosedLoop(ClosedLoopArgs),
    /// P3's ANDO, BSMC and OBSMC on its two-link or single-link arm.
    Manipulator(ManipulatorArgs),
}

/// The observer's reading, as `--form` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormArg {
    /// Reading A: differentiators on the outputs plus the algebraic eq. (13).
    Differentiator,
    /// Reading B: the nominal model injected into the channels.
    Model,
}

impl From<FormArg> for Form {
    fn from(f: FormArg) -> Self {
        match f {
            FormArg::Differentiator => Form::Differentiator,
            FormArg::Model => Form::Model,
        }
    }
}

/// The round-off sensitivity options every study takes (`--perturb-ulp`, `--perturb-index`,
/// `--ulp-spread`).
#[derive(clap::Args, Debug)]
pub struct PerturbArgs {
    /// Start the plant with its initial state moved by this many ulps (the round-off
    /// sensitivity study of the reproduction reports; 0, the default, is the unperturbed run
    /// bit for bit).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub perturb_ulp: i64,
    /// With `--perturb-ulp`: move only this component of the initial state (the plant's
    /// state order: P1 rig `y, ẏ, P_L, v_e, v̇_e, z`, then the observers' start `y, P_L, v_e`
    /// (first measurement, or initial error in `sim observers`); P2 `x_p, v_p, p₁, p₂, z`; arm `θ…, θ̇…`);
    /// without it, every component.
    #[arg(long)]
    pub perturb_index: Option<usize>,
    /// Also run the study with the initial state moved by ±1 ulp (each component, then all)
    /// and write `spread.json`: every number of `summary.json` with its range over those runs
    /// (the digits that survive round-off, as the reproduction reports quote them).
    #[arg(long)]
    pub ulp_spread: bool,
}

impl PerturbArgs {
    /// The initial-state perturbation of `--perturb-ulp` and `--perturb-index`.
    fn perturbation(&self) -> sim::closed_loop::Perturbation {
        sim::closed_loop::Perturbation {
            ulps: self.perturb_ulp,
            index: self.perturb_index,
        }
    }
}

/// `sim observers` and `sim observer-sweep`.
#[derive(clap::Args, Debug)]
pub struct ObserversArgs {
    /// Config file; without it the embedded config/p1-tuned.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/observers")]
    pub out: PathBuf,
    /// Override the config's observer reading.
    #[arg(long, value_enum)]
    pub form: Option<FormArg>,
    /// The round-off sensitivity options.
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

impl ObserversArgs {
    /// The config, with `--form` applied, its memory checked.
    fn load(&self) -> Result<ObserverStudyConfig, CliError> {
        let mut cfg: ObserverStudyConfig = load_or(self.config.as_deref(), OBSERVERS)?;
        if let Some(f) = self.form {
            Overrides::new(&mut cfg).set("--form", &format!("{f:?}").to_lowercase(), |c| {
                c.observer.form = f.into();
            })?;
        }
        sim::observers::memory_bytes(&cfg)
            .check()
            .map_err(|e| over_budget(&e, None, self.config.as_deref(), OBSERVERS))?;
        Ok(cfg)
    }
}

/// `sim closed-loop`.
#[derive(clap::Args, Debug)]
pub struct ClosedLoopArgs {
    /// Config file; without it the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/closed-loop")]
    pub out: PathBuf,
    /// Override `run.duration_s`, e.g. `10s` (its range; and the run's trace must fit in the
    /// memory limit of a simulation, 2 GiB).
    #[arg(long, allow_negative_numbers = true, value_parser = parse_duration)]
    pub duration: Option<f64>,
    /// The round-off sensitivity options.
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

/// `sim manipulator`.
#[derive(clap::Args, Debug)]
pub struct ManipulatorArgs {
    /// Config file; without it the embedded config/p3-two-link.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/manipulator")]
    pub out: PathBuf,
    /// The round-off sensitivity options.
    #[command(flatten)]
    pub perturb: PerturbArgs,
}

/// `--ulp-spread`: the study again under [`sim::spread::one_ulp_set`] of a plant with `dim`
/// state components, and `spread.json` beside `summary.json` in `out`.
fn write_spread<S: serde::Serialize>(
    out: &std::path::Path,
    nominal: &S,
    dim: usize,
    run: impl Fn(sim::closed_loop::Perturbation) -> Result<S, CliError>,
) -> Result<(), CliError> {
    let set = sim::spread::one_ulp_set(dim);
    let mut runs = Vec::with_capacity(set.len());
    for (i, p) in set.iter().enumerate() {
        eprint!("\rulp spread: {}/{} runs", i + 1, set.len());
        runs.push((*p, run(*p)?));
    }
    eprintln!();
    let s = sim::spread::spread(nominal, &runs);
    let p = out.join("spread.json");
    crate::telemetry::write_json(&p, &s).context(format!("writing {}", p.display()))?;
    println!("wrote {} ({} perturbed runs)", p.display(), runs.len());
    Ok(())
}

/// Run one simulation.
pub fn run(c: SimCommand) -> Result<(), CliError> {
    match c {
        SimCommand::Observers(a) => observers(&a),
        SimCommand::ObserverSweep(a) => sweep(&a),
        SimCommand::ClosedLoop(a) => closed_loop(&a),
        SimCommand::Manipulator(a) => manipulator(&a),
    }
}

fn observers(args: &ObserversArgs) -> Result<(), CliError> {
    let cfg = args.load()?;
    let started = Instant::now();
    let result = sim::observers::run_perturbed(&cfg, args.perturb.perturbation());
    let compute_s = started.elapsed().as_secs_f64();
    sim::observers::write_outputs(&result, &args.out)
        .context(format!("writing the results into {}", args.out.display()))?;
    if args.perturb.ulp_spread {
        // The rig's state (y, ẏ, P_L, v_e, v̇_e, z), then the observers' first measurement.
        write_spread(&args.out, &result.summary, 9, |p| {
            Ok(sim::observers::run_perturbed(&cfg, p).summary)
        })?;
    }
    let total_s = started.elapsed().as_secs_f64();
    let s = &result.summary;
    println!(
        "simulated {:.1} s ({} samples, {:?} reading) in {:.3} s compute ({:.0}× real time), {:.3} s with outputs",
        s.duration_s,
        s.samples,
        s.form,
        compute_s,
        s.duration_s / compute_s,
        total_s
    );
    println!(
        "{:<6} {:>11} {:>11} {:>11} {:>11} {:>11}   (RMS after transient)",
        "", "y [m]", "ẏ [m/s]", "P_L [Pa]", "v_e [V]", "v̇_e [V/s]"
    );
    for (name, o) in [
        ("hsmo", &s.observers.hsmo),
        ("ahsmo", &s.observers.ahsmo),
        ("aplus", &s.observers.aplus),
    ] {
        let r = o.rms_after_transient;
        println!(
            "{name:<6} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e} {:>11.3e}",
            r.y_m, r.y_dot_m_s, r.p_l_pa, r.v_e_v, r.v_e_dot_v_s
        );
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, states.png, gains.png, disturbances.png}}",
        args.out.display()
    );
    Ok(())
}

fn sweep(args: &ObserversArgs) -> Result<(), CliError> {
    let cfg = args.load()?;
    let points = sim::sweep::sweep_perturbed(&cfg, args.perturb.perturbation(), |done, total| {
        eprint!("\rsweep: {done}/{total} runs");
        if done == total {
            eprintln!();
        }
    });
    sim::sweep::write_sweep(&points, &args.out)
        .context(format!("writing the sweep into {}", args.out.display()))?;
    if args.perturb.ulp_spread {
        // As `sim observers`: the rig's state, then the observers' first measurement; each
        // perturbed run is a whole sweep, and a figure's path starts with its `sweep.csv` row.
        write_spread(&args.out, &points, 9, |p| {
            Ok(sim::sweep::sweep_perturbed(&cfg, p, |_, _| {}))
        })?;
    }
    for c in ["y", "p_l", "v_e"] {
        let best = points.iter().filter(|p| p.channel == c).min_by(|a, b| {
            let key = |p: &sim::sweep::SweepPoint| match c {
                "y" => p.rms.y_dot_m_s,
                "p_l" => p.rms.p_l_pa,
                _ => p.rms.v_e_dot_v_s,
            };
            key(a).total_cmp(&key(b))
        });
        if let Some(b) = best {
            println!("{c:>4}: best M(0) = {:.3e}  (RMS {:?})", b.m0, b.rms);
        }
    }
    println!("wrote {}/{{sweep.csv, sweep.png}}", args.out.display());
    Ok(())
}

fn closed_loop(args: &ClosedLoopArgs) -> Result<(), CliError> {
    let (mut cfg, base) = load_closed_loop(args.config.as_deref())?;
    if let Some(d) = args.duration {
        Overrides::new(&mut cfg).set("--duration", &format!("{d}s"), |c| {
            c.run.duration_s = d;
            c.run.transient_s = c.run.transient_s.min(0.5 * d);
        })?;
    }
    sim::closed_loop::memory_bytes(&cfg)
        .check()
        .map_err(|e| over_budget(&e, args.duration, args.config.as_deref(), RIG))?;
    let started = Instant::now();
    let r = sim::closed_loop::run_perturbed(&cfg, &base, args.perturb.perturbation())
        .context("running the closed loop")?;
    let compute_s = started.elapsed().as_secs_f64();
    sim::closed_loop::write_outputs(&r, &args.out)
        .context(format!("writing the results into {}", args.out.display()))?;
    if args.perturb.ulp_spread {
        let dim = match cfg.plant {
            crate::config::closed_loop::PlantConfig::P1(_) => 9,
            crate::config::closed_loop::PlantConfig::P2(_) => 5,
        };
        write_spread(&args.out, &r.summary, dim, |p| {
            Ok(sim::closed_loop::run_perturbed(&cfg, &base, p)
                .context("running the closed loop")?
                .summary)
        })?;
    }
    let s = &r.summary;
    let sim_s = s.duration_s * s.variants.0.len() as f64;
    println!(
        "simulated {} variant(s) × {:.1} s on the {} plant in {:.3} s ({:.0}× real time)",
        s.variants.0.len(),
        s.duration_s,
        s.plant,
        compute_s,
        sim_s / compute_s
    );
    println!(
        "{:<14} {:>12} {:>12} {:>10} {:>12} {:>12} {:>12}",
        "variant",
        "rms e [mm]",
        "peak e [mm]",
        "peak|u| V",
        "TV(u) [V/s]",
        "SSTE [mm²]",
        "SSCI [V²]"
    );
    for (name, v) in &s.variants.0 {
        let t = &v.tracking;
        println!(
            "{name:<14} {:>12.4} {:>12.4} {:>10.3} {:>12.2} {:>12.4e} {:>12.4e}",
            t.rms_error_m * 1e3,
            t.peak_error_m * 1e3,
            t.peak_abs_u_v,
            t.chattering_v_per_s,
            v.sste,
            v.ssci
        );
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, closed_loop.png}}",
        args.out.display()
    );
    Ok(())
}

fn manipulator(args: &ManipulatorArgs) -> Result<(), CliError> {
    let cfg: ManipulatorConfig = load_or(args.config.as_deref(), MANIPULATOR)?;
    sim::manipulator::memory_bytes(&cfg)
        .check()
        .map_err(|e| over_budget(&e, None, args.config.as_deref(), MANIPULATOR))?;
    let started = Instant::now();
    let r = sim::manipulator::run_perturbed(&cfg, args.perturb.perturbation());
    let compute_s = started.elapsed().as_secs_f64();
    sim::manipulator::write_outputs(&r, &args.out)
        .context(format!("writing the results into {}", args.out.display()))?;
    if args.perturb.ulp_spread {
        let dim = match cfg.plant {
            crate::config::manipulator::ArmConfig::TwoLink(_) => 4,
            crate::config::manipulator::ArmConfig::SingleLink(_) => 2,
        };
        write_spread(&args.out, &r.summary, dim, |p| {
            Ok(sim::manipulator::run_perturbed(&cfg, p).summary)
        })?;
    }
    let s = &r.summary;
    println!(
        "simulated {} case(s) × {:.1} s on the {} arm in {:.3} s",
        s.cases.0.len(),
        s.duration_s,
        s.plant,
        compute_s
    );
    println!(
        "{:<30} {:>6} {:>11} {:>11} {:>13} {:>11} {:>12} {:>8}",
        "case",
        "law",
        "ISTE rad²s",
        "ISCT N²m²s",
        "TV(τ) N·m/s",
        "max settle",
        "|Δ̃| end kg",
        "frozen"
    );
    for (name, c) in &s.cases.0 {
        let settle = c
            .estimation
            .max_settle_time_after_change_s
            .map_or("-".to_string(), |x| format!("{x:.3} s"));
        let end = c
            .estimation
            .final_error_kg
            .iter()
            .fold(0.0f64, |m, x| m.max(x.abs()));
        println!(
            "{name:<30} {:>6} {:>11.4e} {:>11.4e} {:>13.3} {:>11} {:>12.2e} {:>8}",
            format!("{:?}", c.law).to_lowercase(),
            c.iste_rad2_s,
            c.isct_n2m2_s,
            c.chattering_nm_per_s,
            settle,
            end,
            c.gain.frozen_samples
        );
    }
    if let Some(f) = &s.frequency {
        println!(
            "frequency study (L = {}, η = {}, μ = {}): max |d − d̂| after {} s [rad/s²]",
            f.ndo_gain_per_s, f.eta_per_s, f.mu_per_s, f.steady_from_s
        );
        println!(
            "{:>8} {:>10} {:>10} {:>10} {:>12}",
            "ω rad/s", "NDO", "ANDO", "theory", "|NDO−ANDO|"
        );
        for c in &f.cases {
            println!(
                "{:>8} {:>10.4} {:>10.4} {:>10.4} {:>12.2e}",
                c.omega_rad_s,
                c.ndo_max_error_rad_s2,
                c.ando_max_error_rad_s2,
                c.ndo_theory_rad_s2,
                c.max_ndo_ando_difference_rad_s2
            );
        }
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, payload.png, tracking.png{}}}",
        args.out.display(),
        if s.frequency.is_some() {
            ", frequency.csv, frequency.png, frequency_max_error.png"
        } else {
            ""
        }
    );
    Ok(())
}
