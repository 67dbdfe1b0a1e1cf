//! `ehactl sim observer-sweep`: the evidence behind `config/p1-tuned.toml`.
//!
//! Under reading A the three channels are decoupled (each differentiator sees only its own
//! measurement), so a one-dimensional sweep of each channel's `M(0)` for the A+HSMO maps
//! that channel's RMS errors exactly; the other channels keep their configured gains.

use std::path::Path;

use serde::Serialize;

use super::observers::{StateRms, WriteError, run_perturbed};
use crate::config::observers::{GainConfig, ObserverStudyConfig};
use crate::model::perturb::Perturbation;
use crate::telemetry::plot::{Panel, Series, plot_panels};

/// One point of the sweep.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SweepPoint {
    /// `y`, `p_l` or `v_e`.
    pub channel: &'static str,
    /// The A+HSMO's `M(0)` on that channel.
    pub m0: f64,
    /// The A+HSMO's RMS errors after the transient.
    pub rms: StateRms,
    /// The A+HSMO's gain at the end of the run on that channel.
    pub m_end: f64,
}

/// The `M(0)` grid: `m0·10^(d/per_decade)` for `d` in `lo·per_decade ..= hi·per_decade`.
pub fn grid(m0: f64, lo_decades: i32, hi_decades: i32, per_decade: i32) -> Vec<f64> {
    (lo_decades * per_decade..=hi_decades * per_decade)
        .map(|d| m0 * 10f64.powf(f64::from(d) / f64::from(per_decade)))
        .collect()
}

fn channel_mut<'a>(cfg: &'a mut ObserverStudyConfig, channel: &str) -> &'a mut GainConfig {
    let v = &mut cfg.variants.aplus;
    match channel {
        "y" => &mut v.y,
        "p_l" => &mut v.p_l,
        _ => &mut v.v_e,
    }
}

/// Sweep each channel's A+HSMO `M(0)` over `m0·10^[-2, +5]`, 2 points per decade, calling
/// `progress(done, total)` after each run.
pub fn sweep(cfg: &ObserverStudyConfig, progress: impl FnMut(usize, usize)) -> Vec<SweepPoint> {
    sweep_perturbed(cfg, Perturbation::NONE, progress)
}

/// [`sweep`] with every run's initial state (the rig's, then the observers' start) moved by
/// `perturb`: the round-off sensitivity of the sweep (`--ulp-spread`;
/// [`Perturbation::NONE`] is [`sweep`] bit for bit).
pub fn sweep_perturbed(
    cfg: &ObserverStudyConfig,
    perturb: Perturbation,
    mut progress: impl FnMut(usize, usize),
) -> Vec<SweepPoint> {
    let channels = ["y", "p_l", "v_e"];
    let grids: Vec<(&'static str, Vec<f64>)> = channels
        .iter()
        .map(|&c| {
            let mut probe = cfg.clone();
            (c, grid(channel_mut(&mut probe, c).m0, -2, 5, 2))
        })
        .collect();
    let total: usize = grids.iter().map(|(_, g)| g.len()).sum();
    let mut out = Vec::with_capacity(total);
    for (c, g) in grids {
        for m0 in g {
            let mut cfg = cfg.clone();
            let gc = channel_mut(&mut cfg, c);
            let ratio = gc.m_max.map_or(1e3, |mx| mx / gc.m0);
            gc.m0 = m0;
            gc.m_max = Some(m0 * ratio.max(1.0));
            let r = run_perturbed(&cfg, perturb);
            let s = r.summary.observers.aplus;
            let m_end = match c {
                "y" => s.gains.y.end,
                "p_l" => s.gains.p_l.end,
                _ => s.gains.v_e.end,
            };
            out.push(SweepPoint {
                channel: c,
                m0,
                rms: s.rms_after_transient,
                m_end,
            });
            progress(out.len(), total);
        }
    }
    out
}

/// Write `sweep.csv` and `sweep.png` (RMS against log10 M(0), one panel per state).
pub fn write_sweep(points: &[SweepPoint], dir: &Path) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut csv = String::from(
        "channel,m0,m_end,rms_y_m,rms_y_dot_m_s,rms_p_l_pa,rms_v_e_v,rms_v_e_dot_v_s\n",
    );
    for p in points {
        let r = p.rms;
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            p.channel, p.m0, p.m_end, r.y_m, r.y_dot_m_s, r.p_l_pa, r.v_e_v, r.v_e_dot_v_s
        ));
    }
    let path = dir.join("sweep.csv");
    std::fs::write(&path, csv).map_err(|source| WriteError::Io { path, source })?;
    let pick = |c: &str, f: fn(&StateRms) -> f64| -> (Vec<f64>, Vec<f64>) {
        points
            .iter()
            .filter(|p| p.channel == c)
            .map(|p| (p.m0.log10(), f(&p.rms)))
            .unzip()
    };
    let data = [
        ("y channel: RMS y error", "m", pick("y", |r| r.y_m)),
        (
            "y channel: RMS dy/dt error",
            "m/s",
            pick("y", |r| r.y_dot_m_s),
        ),
        (
            "P_L channel: RMS P_L error",
            "Pa",
            pick("p_l", |r| r.p_l_pa),
        ),
        ("v_e channel: RMS v_e error", "V", pick("v_e", |r| r.v_e_v)),
        (
            "v_e channel: RMS dv_e/dt error",
            "V/s",
            pick("v_e", |r| r.v_e_dot_v_s),
        ),
    ];
    let panels: Vec<Panel<'_>> = data
        .iter()
        .map(|(title, unit, (x, y))| Panel {
            title,
            y_label: unit,
            series: vec![Series {
                name: "A+HSMO",
                t_s: x,
                values: y,
            }],
            log_y: true,
        })
        .collect();
    plot_panels(
        &dir.join("sweep.png"),
        "A+HSMO: RMS error against M(0) of its channel",
        "log10 M(0)",
        &panels,
    )?;
    Ok(())
}
