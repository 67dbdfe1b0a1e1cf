//! Tests of the plots: rendering into PNG files (panels, log axes, NaN gaps, edge cases), the
//! errors, decimation, the tick labels, and the time a large render takes.

use super::*;

/// A unique, freshly created directory under the system temp dir.
fn temp_dir(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!(
        "ehactl-plot-{tag}-{}-{nanos}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Removes a test directory unless `EHACTL_KEEP_PLOTS` is set (then the
/// path is printed so the PNG can be inspected).
fn cleanup(dir: &Path) {
    if std::env::var_os("EHACTL_KEEP_PLOTS").is_some() {
        println!("kept plot output in {}", dir.display());
    } else {
        let _ = std::fs::remove_dir_all(dir);
    }
}

fn assert_png(path: &Path, min_len: usize) {
    let bytes = std::fs::read(path).unwrap();
    assert!(
        bytes.starts_with(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]),
        "not a PNG"
    );
    assert!(
        bytes.len() > min_len,
        "PNG too small: {} bytes",
        bytes.len()
    );
}

#[test]
fn renders_two_panels_with_log_nan_and_negative() {
    let dir = temp_dir("two");
    let path = dir.join("two_panels.png");
    let t: Vec<f64> = (0..2000).map(|i| i as f64 * 0.01).collect();
    let truth: Vec<f64> = t.iter().map(|t| (t * 1.3).sin() * 2.0e8).collect();
    let mut est: Vec<f64> = t
        .iter()
        .map(|t| (t * 1.3).sin() * 2.0e8 + (t * 17.0).cos() * 1.0e7)
        .collect();
    // A visible gap: the line must not be connected across it.
    est[500..540].fill(f64::NAN);
    let mut err: Vec<f64> = t.iter().map(|t| 1e-7 * (1.0 + t * t * 50.0)).collect();
    err[100] = f64::NAN;
    // Non-positive values break the line on the log axis.
    err[300..340].fill(-1.0);
    err[700] = 0.0;
    err[900] = f64::INFINITY;
    // Shorter values than times: must be tolerated.
    let err2: Vec<f64> = err.iter().take(1500).map(|e| e * 3.0).collect();
    let panels = [
        Panel {
            title: "Position",
            y_label: "x [m]",
            series: vec![
                Series {
                    name: "true",
                    t_s: &t,
                    values: &truth,
                },
                Series {
                    name: "estimate",
                    t_s: &t,
                    values: &est,
                },
            ],
            log_y: false,
        },
        Panel {
            title: "Error",
            y_label: "|e|",
            series: vec![
                Series {
                    name: "error a",
                    t_s: &t,
                    values: &err,
                },
                Series {
                    name: "error b",
                    t_s: &t,
                    values: &err2,
                },
            ],
            log_y: true,
        },
    ];
    plot_panels(&path, "Two panel test", "time [s]", &panels).unwrap();
    assert_png(&path, 8 * 1024);
    cleanup(&dir);
}

#[test]
fn empty_panel_list_is_no_data() {
    let dir = temp_dir("empty");
    let path = dir.join("empty.png");
    let r = plot_panels(&path, "empty", "t", &[]);
    assert!(matches!(r, Err(PlotError::NoData)), "{r:?}");
    assert!(!path.exists());
    cleanup(&dir);
}

#[test]
fn constant_series_renders() {
    let dir = temp_dir("const");
    let path = dir.join("const.png");
    let t: Vec<f64> = (0..100).map(f64::from).collect();
    let v = vec![42.0; 100];
    let z = vec![0.0; 100];
    let panels = [
        Panel {
            title: "Constant",
            y_label: "v",
            series: vec![Series {
                name: "flat",
                t_s: &t,
                values: &v,
            }],
            log_y: false,
        },
        Panel {
            title: "Constant zero on log axis (falls back to linear)",
            y_label: "z",
            series: vec![Series {
                name: "zero",
                t_s: &t,
                values: &z,
            }],
            log_y: true,
        },
    ];
    plot_panels(&path, "Constant", "t [s]", &panels).unwrap();
    assert_png(&path, 2 * 1024);
    cleanup(&dir);
}

#[test]
fn edge_cases_render() {
    let dir = temp_dir("edge");
    let path = dir.join("edge.png");
    // Absolute (UNIX-like) times over a short window.
    let t: Vec<f64> = (0..600).map(|i| 1.7e9 + f64::from(i) * 0.1).collect();
    let narrow: Vec<f64> = t.iter().map(|t| 1.1 + 1e-3 * (t * 0.3).sin()).collect();
    let all_nan = vec![f64::NAN; 600];
    let mut spiky = vec![0.0; 600];
    spiky[321] = 5.0;
    spiky[322] = f64::NEG_INFINITY;
    let panels = [
        Panel {
            title: "Narrow log range",
            y_label: "ratio",
            series: vec![
                Series {
                    name: "narrow",
                    t_s: &t,
                    values: &narrow,
                },
                Series {
                    name: "all NaN",
                    t_s: &t,
                    values: &all_nan,
                },
            ],
            log_y: true,
        },
        Panel {
            title: "",
            y_label: "",
            series: vec![],
            log_y: false,
        },
        Panel {
            title: "Spike and empty series",
            y_label: "v",
            series: vec![
                Series {
                    name: "empty",
                    t_s: &[],
                    values: &[],
                },
                Series {
                    name: "spike",
                    t_s: &t,
                    values: &spiky,
                },
            ],
            log_y: false,
        },
    ];
    plot_panels(&path, "", "", &panels).unwrap();
    assert_png(&path, 4 * 1024);
    cleanup(&dir);
}

#[test]
fn missing_directory_is_backend_error_with_path() {
    let dir = temp_dir("missing");
    let path = dir.join("does-not-exist").join("x.png");
    let t = [0.0, 1.0];
    let v = [1.0, 2.0];
    let panels = [Panel {
        title: "p",
        y_label: "y",
        series: vec![Series {
            name: "s",
            t_s: &t,
            values: &v,
        }],
        log_y: false,
    }];
    match plot_panels(&path, "t", "x", &panels) {
        Err(PlotError::Backend { path: p, .. }) => assert_eq!(p, path),
        other => panic!("expected backend error, got {other:?}"),
    }
    cleanup(&dir);
}

#[test]
fn decimation_keeps_envelope_and_breaks_at_nan() {
    let n = 20_000;
    let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let mut v: Vec<f64> = (0..n).map(|i| (i % 7) as f64).collect();
    v[12_345] = 1000.0;
    v[5_000] = f64::NAN;
    let p = prepare(
        &Series {
            name: "s",
            t_s: &t,
            values: &v,
        },
        false,
    );
    assert_eq!(p.segments.len(), 2);
    let pts: usize = p.segments.iter().map(Vec::len).sum();
    assert!(pts <= 2 * (MAX_BUCKETS + 2), "{pts}");
    let max = p
        .segments
        .iter()
        .flatten()
        .map(|p| p.1)
        .fold(f64::MIN, f64::max);
    assert_eq!(max, 1000.0);
    assert!(p.segments.iter().flatten().all(|p| p.1.is_finite()));
}

#[test]
fn log_axis_ticks_are_readable() {
    let wide = LogAxis::new(1e-7, 1e8).ticks(6);
    assert!((2..=6).contains(&wide.len()), "{wide:?}");
    let decades = LogAxis::new(1e-7, 1e-2).ticks(6);
    assert_eq!(decades.len(), 6, "{decades:?}");
    let narrow = LogAxis::new(0.4, 2.6).ticks(6);
    assert!(narrow.len() >= 3, "{narrow:?}");
    let tiny = LogAxis::new(1.10, 1.12).ticks(6);
    assert!(tiny.len() >= 3, "{tiny:?}");
    let huge = LogAxis::new(1e-300, 1e300).ticks(6);
    assert!((2..=7).contains(&huge.len()), "{huge:?}");
    for t in [&wide, &decades, &narrow, &tiny, &huge] {
        assert!(t.windows(2).all(|w| w[0] < w[1]), "{t:?}");
    }
}

#[test]
fn tick_format_is_compact() {
    assert_eq!(format_tick(1e8, 1e8), "1e8");
    assert_eq!(format_tick(1.5e8, 1e8), "1.5e8");
    assert_eq!(format_tick(1e-7, 1e-6), "1e-7");
    assert_eq!(format_tick(0.25, 1.0), "0.25");
    assert_eq!(format_tick(12.0, 10.0), "12");
    assert_eq!(format_tick(1e-17, 1.0), "0");
    assert_eq!(format_tick(-0.0, 1.0), "0");
    assert_eq!(format_tick(1e-7, 0.0), "1e-7");
    // Large offsets with a small span keep neighbouring ticks distinct.
    let t0 = 1.7e9;
    assert_ne!(format_tick(t0 + 20.0, 100.0), format_tick(t0 + 30.0, 100.0));
    assert_ne!(format_tick(1000.0002, 0.001), format_tick(1000.0004, 0.001));
}

/// Timing check for the large case; run with
/// `cargo test --release -- --ignored --nocapture`.
#[test]
#[ignore]
fn large_render_timing() {
    let dir = temp_dir("large");
    let path = dir.join("large.png");
    let n = 20_000;
    let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.001).collect();
    let data: Vec<Vec<f64>> = (0..4)
        .map(|k| {
            t.iter()
                .map(|t| (t * (1.0 + k as f64)).sin() + 0.1 * (t * 300.0).sin() + 1.5)
                .collect()
        })
        .collect();
    let names = ["true", "a", "b", "c"];
    let panels: Vec<Panel<'_>> = (0..5)
        .map(|p| Panel {
            title: "panel",
            y_label: "y",
            series: (0..4)
                .map(|k| Series {
                    name: names[k],
                    t_s: &t,
                    values: &data[k],
                })
                .collect(),
            log_y: p % 2 == 1,
        })
        .collect();
    let start = std::time::Instant::now();
    plot_panels(&path, "large", "t [s]", &panels).unwrap();
    let el = start.elapsed();
    println!("20k x 4 x 5 render: {el:?}");
    assert_png(&path, 8 * 1024);
    cleanup(&dir);
}
