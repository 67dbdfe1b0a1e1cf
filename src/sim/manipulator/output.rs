//! Writing a [`ManipulatorResult`]: the summary, the traces and the plots.

use std::path::Path;

use super::{FrequencyCase, ManipulatorResult};
use crate::sim::observers::WriteError;
use crate::telemetry::plot::{Panel, Series, plot_panels};

/// Write `summary.json`, `trace.csv`, `frequency.csv` (if any) and the plots into `dir`.
pub fn write_outputs(r: &ManipulatorResult, dir: &Path) -> Result<(), WriteError> {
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
    if let Some(ft) = &r.frequency_trace {
        let p = dir.join("frequency.csv");
        let f = std::fs::File::create(&p).map_err(io(&p))?;
        ft.write_csv(f).map_err(io(&p))?;
    }
    plot(r, dir)?;
    Ok(())
}

/// `payload.png`, `tracking.png` and, with the frequency study, `frequency.png` and
/// `frequency_max_error.png`.
pub fn plot(r: &ManipulatorResult, dir: &Path) -> Result<(), WriteError> {
    let trace = &r.trace;
    let names = &r.names;
    let n = r.summary.joints;
    let t = trace.col("t_s").unwrap_or(&[]);
    let col = |name: String| trace.col(&name).unwrap_or(&[]);
    let titles: Vec<(String, String, String)> = (1..=n)
        .flat_map(|i| {
            [
                (
                    format!("payload {i}: true and estimate"),
                    "kg".to_string(),
                    format!("delta_hat_kg_{i}"),
                ),
                (
                    format!("payload {i}: estimation error"),
                    "kg".to_string(),
                    format!("delta_error_{i}"),
                ),
            ]
        })
        .chain([
            (
                "||l J^T - eta I||_F (eq. 30)".to_string(),
                "1/s".to_string(),
                "gain_error_per_s".to_string(),
            ),
            ("det J^T".to_string(), "".to_string(), "det_jt".to_string()),
        ])
        .collect();
    // Estimation errors are derived columns.
    let errors: Vec<Vec<Vec<f64>>> = names
        .iter()
        .map(|name| {
            (1..=n)
                .map(|i| {
                    let e = col(format!("{name}_delta_hat_kg_{i}"));
                    let d = col(format!("{name}_delta_kg_{i}"));
                    e.iter().zip(d).map(|(a, b)| a - b).collect()
                })
                .collect()
        })
        .collect();
    let mut panels = Vec::new();
    for (title, unit, c) in &titles {
        let mut series = Vec::new();
        if let Some(i) = c.strip_prefix("delta_hat_kg_") {
            series.push(Series {
                name: "true",
                t_s: t,
                values: col(format!("{}_delta_kg_{i}", names[0])),
            });
        }
        for (ci, name) in names.iter().enumerate() {
            let values: &[f64] = if let Some(i) = c.strip_prefix("delta_error_") {
                let i: usize = i.parse().unwrap_or(1);
                &errors[ci][i - 1]
            } else {
                col(format!("{name}_{c}"))
            };
            series.push(Series {
                name,
                t_s: t,
                values,
            });
        }
        panels.push(Panel {
            title,
            y_label: unit,
            series,
            log_y: c == "gain_error_per_s",
        });
    }
    plot_panels(
        &dir.join("payload.png"),
        "P3: payload estimation by the ANDO",
        "t [s]",
        &panels,
    )?;
    let specs: Vec<(String, &str, String)> = (1..=n)
        .flat_map(|i| {
            [
                (format!("joint {i}: theta"), "rad", format!("theta_rad_{i}")),
                (
                    format!("joint {i}: tracking error"),
                    "rad",
                    format!("e_rad_{i}"),
                ),
                (format!("joint {i}: torque"), "N m", format!("tau_nm_{i}")),
                (
                    format!("joint {i}: switch argument (s or Js)"),
                    "",
                    format!("switch_arg_{i}"),
                ),
            ]
        })
        .collect();
    let panels: Vec<Panel<'_>> = specs
        .iter()
        .map(|(title, unit, c)| {
            let mut series = Vec::new();
            if let Some(i) = c.strip_prefix("theta_rad_") {
                series.push(Series {
                    name: "reference",
                    t_s: t,
                    values: col(format!("{}_theta_d_rad_{i}", names[0])),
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
        &dir.join("tracking.png"),
        "P3: tracking under BSMC / OBSMC",
        "t [s]",
        &panels,
    )?;
    if let (Some(fs), Some(ft)) = (&r.summary.frequency, &r.frequency_trace) {
        let tf = ft.col("t_s").unwrap_or(&[]);
        let titles: Vec<String> = fs
            .cases
            .iter()
            .map(|c| format!("d = sin({} t): estimation error", c.omega_rad_s))
            .collect();
        let panels: Vec<Panel<'_>> = titles
            .iter()
            .enumerate()
            .map(|(wi, title)| {
                let c = |s: &str| ft.col(&format!("w{}_{s}", wi + 1)).unwrap_or(&[]);
                Panel {
                    title,
                    y_label: "rad/s^2",
                    series: vec![
                        Series {
                            name: "Chen NDO",
                            t_s: tf,
                            values: c("ndo_error_rad_s2"),
                        },
                        Series {
                            name: "ANDO",
                            t_s: tf,
                            values: c("ando_error_rad_s2"),
                        },
                    ],
                    log_y: false,
                }
            })
            .collect();
        plot_panels(
            &dir.join("frequency.png"),
            "P3 Fig. 10: estimation error against disturbance frequency",
            "t [s]",
            &panels,
        )?;
        let w: Vec<f64> = fs.cases.iter().map(|c| c.omega_rad_s).collect();
        let pick = |f: fn(&FrequencyCase) -> f64| fs.cases.iter().map(f).collect::<Vec<f64>>();
        let (a, b, c, d) = (
            pick(|c| c.ndo_max_error_rad_s2),
            pick(|c| c.ando_max_error_rad_s2),
            pick(|c| c.ndo_theory_rad_s2),
            pick(|c| c.ando_theory_rad_s2),
        );
        plot_panels(
            &dir.join("frequency_max_error.png"),
            "P3 Fig. 10: steady maximum estimation error",
            "omega [rad/s]",
            &[Panel {
                title: "max |d - d_hat| in the steady window",
                y_label: "rad/s^2",
                series: vec![
                    Series {
                        name: "Chen NDO",
                        t_s: &w,
                        values: &a,
                    },
                    Series {
                        name: "ANDO",
                        t_s: &w,
                        values: &b,
                    },
                    Series {
                        name: "A w / sqrt(w^2 + L^2)",
                        t_s: &w,
                        values: &c,
                    },
                    Series {
                        name: "A w / sqrt(w^2 + eta^2)",
                        t_s: &w,
                        values: &d,
                    },
                ],
                log_y: false,
            }],
        )?;
    }
    Ok(())
}
