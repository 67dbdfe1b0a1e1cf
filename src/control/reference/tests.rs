//! Tests of the references: every kind's derivatives against finite differences, continuity
//! and endpoints, evaluation details and validation, the CSV tables, and the TOML form.

use super::table::{Table, parse_table, to_csv};
use super::*;
use serde::Deserialize;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn build(toml_text: &str) -> Reference {
    let cfg: ReferenceConfig = toml::from_str(toml_text).expect("toml");
    cfg.build(Path::new(".")).expect("build")
}

fn p2p(from: f64, to: f64, start: f64, dur: f64, profile: Profile) -> Reference {
    ReferenceConfig::PointToPoint {
        from_m: from,
        to_m: to,
        start_s: start,
        duration_s: dur,
        profile,
    }
    .build(Path::new("."))
    .unwrap()
}

fn sine(offset: f64, amp: f64, f: f64, start: f64, fade: f64) -> ReferenceConfig {
    ReferenceConfig::Sine {
        offset_m: offset,
        amplitude_m: amp,
        frequency_hz: f,
        start_s: start,
        fade_in_s: fade,
    }
}

/// The docs/maths.md §4.4 example, made C³: septic 0→50 mm in 1 s, hold, ±20 mm at 0.5 Hz from 4 s
/// with a 1 s fade-in.
fn rig_default() -> ReferenceConfig {
    ReferenceConfig::Sum {
        parts: vec![
            ReferenceConfig::PointToPoint {
                from_m: 0.0,
                to_m: 0.05,
                start_s: 0.0,
                duration_s: 1.0,
                profile: Profile::Septic,
            },
            sine(0.0, 0.02, 0.5, 4.0, 1.0),
        ],
    }
}

fn segments_cfg() -> ReferenceConfig {
    ReferenceConfig::Segments {
        start_m: 0.01,
        start_s: 0.5,
        segments: vec![
            Segment {
                to_m: 0.05,
                duration_s: 1.0,
                hold_s: 0.0,
                profile: Profile::Septic,
            },
            Segment {
                to_m: -0.02,
                duration_s: 0.7,
                hold_s: 0.3,
                profile: Profile::Septic,
            },
            Segment {
                to_m: 0.0,
                duration_s: 0.4,
                hold_s: 1.0,
                profile: Profile::Septic,
            },
        ],
    }
}

fn unique_temp(name: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!(
        "ehactl-reference-test-{}-{n}-{name}.csv",
        std::process::id()
    ))
}

/// Central differences of each channel, on a dense grid over `[t0, t1]` that stays `10h`
/// away from the points in `avoid`, agree with the next channel within `rel_tol` of that
/// channel's largest magnitude on the grid (plus `abs_tol`).
fn check_derivatives(
    r: &Reference,
    t0: f64,
    t1: f64,
    h: f64,
    avoid: &[f64],
    rel_tol: f64,
    abs_tol: f64,
) {
    let n = 3000;
    let grid: Vec<f64> = (0..n)
        .map(|i| t0 + (t1 - t0) * (i as f64 + 0.371) / n as f64)
        .filter(|t| avoid.iter().all(|b| (t - b).abs() > 10.0 * h))
        .collect();
    let chan = |s: RefSample| [s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3];
    let mut scale = [0.0_f64; 4];
    for &t in &grid {
        for (k, v) in chan(r.at(t)).into_iter().enumerate() {
            scale[k] = scale[k].max(v.abs());
        }
    }
    let mut checked = 0;
    for &t in &grid {
        let (m, c, p) = (chan(r.at(t - h)), chan(r.at(t)), chan(r.at(t + h)));
        for k in 0..3 {
            let fd = (p[k] - m[k]) / (2.0 * h);
            let tol = rel_tol * scale[k + 1] + abs_tol;
            assert!(
                (fd - c[k + 1]).abs() <= tol,
                "t={t}: d/dt of channel {k}: fd {fd} vs analytic {} (tol {tol})",
                c[k + 1]
            );
        }
        checked += 1;
    }
    assert!(checked > n / 2);
}

/// `at(t + ε) − at(t − ε)` per channel.
fn jump(r: &Reference, t: f64) -> [f64; 4] {
    let eps = 1e-9;
    let (a, b) = (r.at(t - eps), r.at(t + eps));
    [
        b.y_m - a.y_m,
        b.y_dot_m_s - a.y_dot_m_s,
        b.y_ddot_m_s2 - a.y_ddot_m_s2,
        b.y_dddot_m_s3 - a.y_dddot_m_s3,
    ]
}

fn assert_continuous(r: &Reference, t: f64, tol: f64) {
    let j = jump(r, t);
    assert!(j.iter().all(|d| d.abs() <= tol), "jump at t={t}: {j:?}");
}

// ----- finite-difference checks, one per kind -----

#[test]
fn hold_derivatives() {
    let r = build("kind = \"hold\"\ny_m = 0.03");
    check_derivatives(&r, -1.0, 1.0, 1e-5, &[], 0.0, 0.0);
    assert_eq!(r.at(123.0), RefSample::at_rest(0.03));
}

#[test]
fn septic_point_to_point_derivatives() {
    let r = p2p(0.01, 0.06, 0.5, 1.0, Profile::Septic);
    check_derivatives(&r, 0.0, 2.0, 1e-5, &[0.5, 1.5], 1e-6, 1e-12);
}

#[test]
fn quintic_point_to_point_derivatives() {
    let r = p2p(0.05, -0.02, -0.3, 0.8, Profile::Quintic);
    check_derivatives(&r, -0.5, 1.0, 1e-5, &[-0.3, 0.5], 1e-6, 1e-12);
}

#[test]
fn sine_derivatives() {
    for fade in [0.0, 0.7] {
        let r = sine(0.01, 0.02, 0.5, 4.0, fade)
            .build(Path::new("."))
            .unwrap();
        check_derivatives(&r, 3.0, 8.0, 1e-5, &[4.0, 4.0 + fade], 1e-6, 1e-12);
    }
    // A faster sine with a short fade (large blend derivatives).
    let r = sine(0.0, 0.005, 7.0, 0.1, 0.05)
        .build(Path::new("."))
        .unwrap();
    check_derivatives(&r, 0.0, 0.4, 1e-6, &[0.1, 0.15], 1e-5, 1e-12);
}

#[test]
fn segments_derivatives() {
    let r = segments_cfg().build(Path::new(".")).unwrap();
    let joints = [0.5, 1.5, 2.2, 2.5, 2.9, 3.9];
    check_derivatives(&r, 0.0, 4.5, 1e-5, &joints, 1e-6, 1e-12);
}

#[test]
fn sum_derivatives() {
    let r = rig_default().build(Path::new(".")).unwrap();
    check_derivatives(&r, -0.5, 7.0, 1e-5, &[0.0, 1.0, 4.0, 5.0], 1e-6, 1e-12);
}

#[test]
fn table_derivatives() {
    // A densely tabulated faded sine: the interpolated columns are each other's
    // derivatives up to the interpolation error (difference step spans several rows).
    let exact = sine(0.0, 0.02, 0.5, 0.5, 1.0)
        .build(Path::new("."))
        .unwrap();
    let rows = (0..=4000).map(|i| {
        let t = i as f64 * 1e-3;
        let s = exact.at(t);
        [t, s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3]
    });
    let path = unique_temp("fd");
    std::fs::write(&path, to_csv(&[0, 1, 2, 3, 4], rows)).unwrap();
    let r = ReferenceConfig::Table {
        path: path.to_string_lossy().into_owned(),
    }
    .build(Path::new("/nonexistent-base"))
    .unwrap();
    std::fs::remove_file(&path).unwrap();
    check_derivatives(&r, 0.1, 3.9, 3e-3, &[0.5, 1.5], 1e-3, 1e-9);
}

// ----- continuity -----

#[test]
fn septic_move_is_c3_at_both_ends() {
    let r = p2p(0.0, 0.05, 1.0, 1.0, Profile::Septic);
    for t in [1.0, 2.0] {
        assert_continuous(&r, t, 1e-6);
    }
}

#[test]
fn quintic_jerk_steps_at_both_ends() {
    let (delta, dur) = (0.05, 0.8);
    let r = p2p(0.0, delta, 1.0, dur, Profile::Quintic);
    let expected = 60.0 * delta / (dur * dur * dur);
    for t in [1.0, 1.0 + dur] {
        let j = jump(&r, t);
        assert!(j[..3].iter().all(|d| d.abs() < 1e-6), "t={t}: {j:?}");
        assert!(
            (j[3].abs() - expected).abs() < 1e-6 * expected,
            "t={t}: {j:?}"
        );
    }
    // Jerk jumps from 0 up to +60Δ/T³ at the start and from +60Δ/T³ down to 0 at the end.
    assert!(jump(&r, 1.0)[3] > 0.0 && jump(&r, 1.0 + dur)[3] < 0.0);
}

#[test]
fn segment_joints_are_c3() {
    let r = segments_cfg().build(Path::new(".")).unwrap();
    // Start, joint without hold (1.5), then move ends / starts around holds.
    for t in [0.5, 1.5, 2.2, 2.5, 2.9, 3.9] {
        assert_continuous(&r, t, 1e-6);
    }
    // Positions at the joints are the targets, exactly.
    assert_eq!(r.at(1.5).y_m, 0.05);
    assert_eq!(r.at(2.3).y_m, -0.02);
    assert_eq!(r.at(10.0), RefSample::at_rest(0.0));
    assert_eq!(r.at(0.2), RefSample::at_rest(0.01));
}

#[test]
fn faded_sine_is_c3_and_unfaded_is_not() {
    let faded = sine(0.01, 0.02, 0.5, 4.0, 1.0)
        .build(Path::new("."))
        .unwrap();
    for t in [4.0, 5.0] {
        assert_continuous(&faded, t, 1e-6);
    }
    assert_eq!(faded.at(4.0), RefSample::at_rest(0.01));
    let plain = sine(0.01, 0.02, 0.5, 4.0, 0.0)
        .build(Path::new("."))
        .unwrap();
    let j = jump(&plain, 4.0);
    let w = PI;
    assert!(j[0].abs() < 1e-9);
    assert!((j[1] - 0.02 * w).abs() < 1e-9, "{j:?}");
    assert!((j[3] + 0.02 * w * w * w).abs() < 1e-6, "{j:?}");
    // After the fade the faded sine is the plain one.
    for t in [5.0, 6.3, 9.9] {
        let (a, b) = (faded.at(t), plain.at(t));
        assert!((a.y_m - b.y_m).abs() < 1e-15 && (a.y_dddot_m_s3 - b.y_dddot_m_s3).abs() < 1e-12);
    }
}

#[test]
fn rig_default_is_c3_everywhere() {
    let r = rig_default().build(Path::new(".")).unwrap();
    for t in [0.0, 1.0, 4.0, 5.0] {
        assert_continuous(&r, t, 1e-6);
    }
    assert_eq!(r.at(2.5), RefSample::at_rest(0.05));
    assert_eq!(r.at(4.0), RefSample::at_rest(0.05));
    // Past the fade: trough at 4 + 1.5 s, crest at 4 + 2.5 s (period 2 s, phase 0 at 4 s).
    assert!((r.at(5.5).y_m - 0.03).abs() < 1e-12);
    assert!((r.at(6.5).y_m - 0.07).abs() < 1e-12);
    assert_eq!(r.duration_hint_s(), None);
}

// ----- endpoints -----

#[test]
fn endpoints_are_exact() {
    for profile in [Profile::Quintic, Profile::Septic] {
        for (from, to, start, dur) in [
            (0.0, 0.05, 0.0, 1.0),
            (0.1, 0.3, 0.7, 0.3),
            (-0.013, 0.0271, 3.3, 1.7),
            (0.05, 0.05, 1.0, 1.0),
        ] {
            let r = p2p(from, to, start, dur, profile);
            assert_eq!(r.at(start), RefSample::at_rest(from), "{profile:?}");
            assert_eq!(r.at(start - 1.0), RefSample::at_rest(from));
            assert_eq!(r.at(start + dur + 1e-12), RefSample::at_rest(to));
            let end = r.at(start + dur);
            assert_eq!(end.y_m, to, "{profile:?} {from}->{to}");
            assert!(end.y_dot_m_s.abs() < 1e-15 && end.y_ddot_m_s2.abs() < 1e-12);
            let mid = r.at(start + 0.5 * dur);
            assert!((mid.y_m - 0.5 * (from + to)).abs() < 1e-15);
            assert!(mid.y_ddot_m_s2.abs() < 1e-12);
        }
    }
    let r = p2p(0.0, 0.05, 0.0, 1.0, Profile::Septic);
    let e = r.at(1.0);
    assert_eq!(e, RefSample::at_rest(0.05));
    // Peak velocity of the septic: s′(½) = 140/64.
    assert!((r.at(0.5).y_dot_m_s - 0.05 * 140.0 / 64.0).abs() < 1e-15);
}

// ----- evaluation details -----

#[test]
fn non_finite_time_gives_nan() {
    let r = rig_default().build(Path::new(".")).unwrap();
    for t in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let s = r.at(t);
        assert!(!s.is_finite());
        assert!(s.y_m.is_nan() && s.y_dot_m_s.is_nan());
        assert!(s.y_ddot_m_s2.is_nan() && s.y_dddot_m_s3.is_nan());
    }
    assert!(Reference::constant(1.0).at(f64::NAN).y_m.is_nan());
    assert!(r.at(0.3).is_finite());
}

#[test]
fn offsets_shift_everything() {
    let r = rig_default().build(Path::new(".")).unwrap();
    let s = r.clone().with_offset(0.002);
    for t in [-1.0, 0.4, 2.0, 4.6] {
        let (a, b) = (r.at(t), s.at(t));
        assert!((b.y_m - a.y_m - 0.002).abs() < 1e-15);
        assert_eq!(
            (a.y_dot_m_s, a.y_ddot_m_s2, a.y_dddot_m_s3),
            (b.y_dot_m_s, b.y_ddot_m_s2, b.y_dddot_m_s3)
        );
    }
    let st = r.starting_at(0.0, 0.0123);
    assert!((st.at(0.0).y_m - 0.0123).abs() < 1e-15);
    assert!((st.at(2.0).y_m - 0.0623).abs() < 1e-15);
}

#[test]
fn nested_sums_flatten() {
    let nested = ReferenceConfig::Sum {
        parts: vec![
            ReferenceConfig::Hold { y_m: 0.001 },
            ReferenceConfig::Sum {
                parts: vec![
                    rig_default(),
                    segments_cfg(),
                    ReferenceConfig::Sum { parts: vec![] },
                ],
            },
        ],
    };
    let r = nested.build(Path::new(".")).unwrap();
    assert_eq!(r.parts.len(), 3);
    let a = rig_default().build(Path::new(".")).unwrap();
    let b = segments_cfg().build(Path::new(".")).unwrap();
    for t in [-1.0, 0.3, 1.2, 2.6, 4.4, 7.0] {
        let (x, ya, yb) = (r.at(t), a.at(t), b.at(t));
        assert!((x.y_m - (0.001 + ya.y_m + yb.y_m)).abs() < 1e-15);
        assert!((x.y_dddot_m_s3 - (ya.y_dddot_m_s3 + yb.y_dddot_m_s3)).abs() < 1e-12);
    }
    let empty = ReferenceConfig::Sum { parts: vec![] }
        .build(Path::new("."))
        .unwrap();
    assert_eq!(empty.at(1.0), RefSample::default());
}

#[test]
fn duration_hints() {
    let b = |c: ReferenceConfig| c.build(Path::new(".")).unwrap().duration_hint_s();
    assert_eq!(b(ReferenceConfig::Hold { y_m: 1.0 }), Some(0.0));
    assert_eq!(b(segments_cfg()), Some(0.5 + 1.0 + 0.7 + 0.3 + 0.4 + 1.0));
    let p = ReferenceConfig::PointToPoint {
        from_m: 0.0,
        to_m: 1.0,
        start_s: 2.0,
        duration_s: 1.5,
        profile: Profile::Quintic,
    };
    assert_eq!(b(p.clone()), Some(3.5));
    assert_eq!(b(rig_default()), None);
    // A sine with zero amplitude is a constant.
    let quiet = ReferenceConfig::Sum {
        parts: vec![p, sine(0.01, 0.0, 1.0, 0.0, 0.0)],
    };
    assert_eq!(b(quiet), Some(3.5));
}

#[test]
fn invalid_numbers_are_rejected_with_their_key() {
    let err = |c: ReferenceConfig| match c.build(Path::new(".")) {
        Err(ReferenceError::Invalid { key, message }) => format!("{key}: {message}"),
        other => panic!("{other:?}"),
    };
    let mut seg = segments_cfg();
    if let ReferenceConfig::Segments { segments, .. } = &mut seg {
        segments[1].hold_s = -1.0;
    }
    let sum = ReferenceConfig::Sum {
        parts: vec![ReferenceConfig::Hold { y_m: 0.0 }, seg],
    };
    assert_eq!(
        err(sum),
        "parts[1].segments[1].hold_s: must be finite and ≥ 0 (got -1)"
    );
    let p = ReferenceConfig::PointToPoint {
        from_m: 0.0,
        to_m: 1.0,
        start_s: 0.0,
        duration_s: 0.0,
        profile: Profile::Septic,
    };
    assert_eq!(err(p), "duration_s: must be finite and > 0 (got 0)");
    assert_eq!(
        err(sine(0.0, f64::NAN, 1.0, 0.0, 0.0)),
        "amplitude_m: must be finite (got NaN)"
    );
    assert_eq!(
        err(sine(0.0, 1.0, -1.0, 0.0, 0.0)),
        "frequency_hz: must be finite and ≥ 0 (got -1)"
    );
    // TOML can spell NaN and infinity.
    let cfg: ReferenceConfig = toml::from_str("kind = \"hold\"\ny_m = inf").unwrap();
    let e = cfg.build(Path::new(".")).unwrap_err();
    assert_eq!(
        e.to_string(),
        "reference key `y_m`: must be finite (got inf)"
    );
}

// ----- CSV tables -----

fn table_at(text: &str) -> Result<Table, ReferenceError> {
    parse_table(text, Path::new("ref.csv"))
}

#[test]
fn csv_round_trip_with_all_columns() {
    let text = "# a ramp and back\n\
                    t_s, y_m, y_dot_m_s, y_ddot_m_s2, y_dddot_m_s3\n\
                    \n\
                    1.0, 0.0, 0.0, 0.0, 0.0\n\
                    2.0, 0.1, 0.2, 0.3, 0.4\n\
                      # comment in between\n\
                    4.0, 0.3, 0.0, -0.3, 0.8\n";
    let path = unique_temp("all");
    std::fs::write(&path, text).unwrap();
    let dir = path.parent().unwrap();
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    let r = ReferenceConfig::Table { path: name }.build(dir).unwrap();
    std::fs::remove_file(&path).unwrap();
    assert_eq!(r.at(0.0), RefSample::at_rest(0.0));
    assert_eq!(r.at(1.0), RefSample::at_rest(0.0));
    let s = r.at(1.5);
    assert!((s.y_m - 0.05).abs() < 1e-15 && (s.y_dddot_m_s3 - 0.2).abs() < 1e-15);
    let s = r.at(3.0);
    assert!((s.y_m - 0.2).abs() < 1e-15 && (s.y_dot_m_s - 0.1).abs() < 1e-15);
    assert!((s.y_ddot_m_s2 - 0.0).abs() < 1e-15 && (s.y_dddot_m_s3 - 0.6).abs() < 1e-15);
    assert_eq!(
        r.at(4.0),
        RefSample {
            y_m: 0.3,
            y_dot_m_s: 0.0,
            y_ddot_m_s2: -0.3,
            y_dddot_m_s3: 0.8
        }
    );
    assert_eq!(r.at(4.0 + 1e-9), RefSample::at_rest(0.3));
    assert_eq!(r.duration_hint_s(), Some(4.0));
}

#[test]
fn csv_computed_derivatives_match_a_sampled_sine() {
    let (a, f) = (0.02, 0.5);
    let w = 2.0 * PI * f;
    let dt = 1e-3;
    let rows = (0..=3000).map(|i| {
        let t = i as f64 * dt;
        [t, a * (w * t).sin(), 0.0, 0.0, 0.0]
    });
    let path = unique_temp("sine");
    std::fs::write(&path, to_csv(&[0, 1], rows)).unwrap();
    let r = ReferenceConfig::Table {
        path: path.to_string_lossy().into_owned(),
    }
    .build(Path::new("."))
    .unwrap();
    std::fs::remove_file(&path).unwrap();
    // Between rows and at rows, away from the first/last few rows (one-sided there).
    for i in 0..500 {
        let t = 0.01 + 2.98 * (i as f64 + 0.5) / 500.0;
        let s = r.at(t);
        let (sn, cs) = (w * t).sin_cos();
        let exact = [a * sn, a * w * cs, -a * w * w * sn, -a * w * w * w * cs];
        let got = [s.y_m, s.y_dot_m_s, s.y_ddot_m_s2, s.y_dddot_m_s3];
        for k in 0..4 {
            let scale = a * w.powi(k as i32);
            assert!(
                (got[k] - exact[k]).abs() < 1e-5 * scale,
                "t={t} k={k}: {} vs {}",
                got[k],
                exact[k]
            );
        }
    }
    // The one-sided ends are close too (first/last row).
    for t in [0.0, 3.0] {
        let s = r.at(t);
        let (sn, cs) = (w * t).sin_cos();
        assert!((s.y_dot_m_s - a * w * cs).abs() < 1e-6 * a * w, "{s:?}");
        assert!(
            (s.y_ddot_m_s2 + a * w * w * sn).abs() < 1e-5 * a * w * w,
            "{s:?}"
        );
        assert!(
            (s.y_dddot_m_s3 + a * w * w * w * cs).abs() < 1e-3 * a * w.powi(3),
            "{s:?}"
        );
    }
}

#[test]
fn csv_non_uniform_rows_and_partial_columns() {
    // The five-point rule is exact on quartics, so on a non-uniform grid y = t⁴ gives
    // ẏ = 4t³, ÿ = 12t², y⃛ = 24t up to rounding, ends included.
    let ts: [f64; 8] = [0.0, 0.1, 0.25, 0.3, 0.6, 1.0, 1.05, 1.3];
    let text = to_csv(&[0, 1], ts.iter().map(|&t| [t, t.powi(4), 0.0, 0.0, 0.0]));
    let tb = table_at(&text).unwrap();
    for (i, &t) in ts.iter().enumerate() {
        let c = |k: usize| tb.cols[k][i];
        assert!((c(1) - 4.0 * t.powi(3)).abs() < 1e-12, "{i}: {}", c(1));
        assert!((c(2) - 12.0 * t * t).abs() < 1e-10, "{i}: {}", c(2));
        assert!((c(3) - 24.0 * t).abs() < 1e-7, "{i}: {}", c(3));
    }
    // Given ẏ (columns in another order): ÿ is computed from ẏ, not from y (here y is
    // deliberately inconsistent).
    let text = to_csv(
        &[2, 0, 1],
        ts.iter().map(|&t| [t, 0.0, 3.0 * t * t, 0.0, 0.0]),
    );
    let tb = table_at(&text).unwrap();
    for (i, &t) in ts.iter().enumerate() {
        assert!(
            (tb.cols[2][i] - 6.0 * t).abs() < 1e-12,
            "{i}: {}",
            tb.cols[2][i]
        );
        assert!((tb.cols[3][i] - 6.0).abs() < 1e-9, "{i}: {}", tb.cols[3][i]);
    }
    // Three rows (the minimum when computing): the quadratic through them.
    let tb = table_at("t_s,y_m\n0,0\n1,1\n3,9\n").unwrap();
    let close = |got: &[f64], want: [f64; 3]| {
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12),
            "{got:?}"
        );
    };
    close(&tb.cols[1], [0.0, 2.0, 6.0]);
    close(&tb.cols[2], [2.0, 2.0, 2.0]);
    close(&tb.cols[3], [0.0, 0.0, 0.0]);
}

#[test]
fn csv_errors_name_the_line() {
    let e = |text: &str| table_at(text).unwrap_err().to_string();
    assert_eq!(
        e("# c\n\nt_s,y_m,speed\n0,0,0\n"),
        "ref.csv:3: unknown column `speed` (expected t_s, y_m, y_dot_m_s, y_ddot_m_s2, y_dddot_m_s3)"
    );
    assert!(matches!(
        table_at("t_s,y_m,v\n"),
        Err(ReferenceError::UnknownColumn { line: 1, .. })
    ));
    assert_eq!(
        e("t_s,y_m\n0,0\n1,0.1\n\n1,0.2\n"),
        "ref.csv:5: t_s = 1 is not after the previous row's 1"
    );
    assert!(matches!(
        table_at("t_s,y_m\n0,0\n1,0.1\n0.5,0.2\n"),
        Err(ReferenceError::NonMonotonicTime { line: 4, .. })
    ));
    assert_eq!(
        e("t_s,y_m\n0,0\n1,abc\n"),
        "ref.csv:3: `abc` is not a number"
    );
    assert_eq!(e("t_s,y_m\n0,0\n1,NaN\n"), "ref.csv:3: `NaN` is not finite");
    assert_eq!(
        e("t_s,y_m\n0,0\n1,0.1,2\n"),
        "ref.csv:3: expected 2 fields, got 3"
    );
    assert_eq!(e("t_s,y_m\n0,0\n1,\n"), "ref.csv:3: `` is not a number");
    assert_eq!(e("y_m,y_dot_m_s\n"), "ref.csv:1: header lacks column `t_s`");
    assert_eq!(e("t_s,y_m,t_s\n"), "ref.csv:1: column `t_s` appears twice");
    assert_eq!(
        e("t_s,y_m\n0,0\n1,1\n"),
        "ref.csv: 2 data row(s), need at least 3"
    );
    assert_eq!(e("# nothing\n"), "ref.csv: 0 data row(s), need at least 3");
    assert_eq!(
        e("t_s,y_m,y_dot_m_s,y_ddot_m_s2,y_dddot_m_s3\n0,0,0,0,0\n"),
        "ref.csv: 1 data row(s), need at least 2"
    );
    // Two rows suffice when nothing has to be computed; BOM and CRLF are fine.
    let tb = table_at(
        "\u{feff}t_s,y_m,y_dot_m_s,y_ddot_m_s2,y_dddot_m_s3\r\n0,0,0,0,0\r\n1,1,0,0,0\r\n",
    )
    .unwrap();
    assert_eq!(tb.t_s, vec![0.0, 1.0]);
}

#[test]
fn csv_read_failure_names_the_file() {
    let path = unique_temp("missing");
    let cfg = ReferenceConfig::Sum {
        parts: vec![ReferenceConfig::Table {
            path: path.to_string_lossy().into_owned(),
        }],
    };
    match cfg.build(Path::new(".")) {
        Err(e @ ReferenceError::Read { .. }) => {
            assert!(e.to_string().contains(&*path.to_string_lossy()), "{e}");
        }
        other => panic!("{other:?}"),
    }
}

// ----- serde -----

#[test]
fn toml_for_each_kind() {
    let hold: ReferenceConfig = toml::from_str("kind = \"hold\"\ny_m = 0").unwrap();
    assert_eq!(hold, ReferenceConfig::Hold { y_m: 0.0 });

    let p: ReferenceConfig = toml::from_str(
        "kind = \"point_to_point\"\nfrom_m = 0.0\nto_m = 0.05\nstart_s = 0\nduration_s = 1.0",
    )
    .unwrap();
    assert_eq!(
        p,
        ReferenceConfig::PointToPoint {
            from_m: 0.0,
            to_m: 0.05,
            start_s: 0.0,
            duration_s: 1.0,
            profile: Profile::Septic
        }
    );
    let q: ReferenceConfig = toml::from_str(
            "kind = \"point_to_point\"\nfrom_m = 0.0\nto_m = 0.05\nstart_s = 0\nduration_s = 1.0\nprofile = \"quintic\"",
        )
        .unwrap();
    assert!(matches!(
        q,
        ReferenceConfig::PointToPoint {
            profile: Profile::Quintic,
            ..
        }
    ));

    let s: ReferenceConfig = toml::from_str(
        "kind = \"sine\"\noffset_m = 0.0\namplitude_m = 0.02\nfrequency_hz = 0.5\nstart_s = 4.0",
    )
    .unwrap();
    assert_eq!(s, sine(0.0, 0.02, 0.5, 4.0, 0.0));

    let seg: ReferenceConfig = toml::from_str(
        r#"
            kind = "segments"
            start_m = 0.0
            segments = [
                { to_m = 0.05, duration_s = 1.0, hold_s = 2.0 },
                { to_m = 0.01, duration_s = 0.5, profile = "quintic" },
            ]
            "#,
    )
    .unwrap();
    assert_eq!(
        seg,
        ReferenceConfig::Segments {
            start_m: 0.0,
            start_s: 0.0,
            segments: vec![
                Segment {
                    to_m: 0.05,
                    duration_s: 1.0,
                    hold_s: 2.0,
                    profile: Profile::Septic
                },
                Segment {
                    to_m: 0.01,
                    duration_s: 0.5,
                    hold_s: 0.0,
                    profile: Profile::Quintic
                },
            ]
        }
    );

    let t: ReferenceConfig = toml::from_str("kind = \"table\"\npath = \"ref.csv\"").unwrap();
    assert_eq!(
        t,
        ReferenceConfig::Table {
            path: "ref.csv".into()
        }
    );

    // The module docs' rig example, inside a `[reference]` table.
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        reference: ReferenceConfig,
    }
    let f: File = toml::from_str(
        r#"
            [reference]
            kind = "sum"

            [[reference.parts]]
            kind = "point_to_point"
            from_m = 0.0
            to_m = 0.05
            start_s = 0.0
            duration_s = 1.0

            [[reference.parts]]
            kind = "sine"
            offset_m = 0.0
            amplitude_m = 0.02
            frequency_hz = 0.5
            start_s = 4.0
            fade_in_s = 1.0
            "#,
    )
    .unwrap();
    assert_eq!(f.reference, rig_default());

    // Serialising and reading back gives the same configuration.
    for c in [rig_default(), segments_cfg(), hold, t] {
        let text = toml::to_string(&c).unwrap();
        let back: ReferenceConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c, "{text}");
    }
}

#[test]
fn toml_unknown_fields_and_kinds_are_rejected() {
    let bad = [
        "kind = \"hold\"\ny_m = 0\ny = 1",
        "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0\nduration_s = 1\nduration = 2",
        "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0\nduration_s = 1\nprofile = \"cubic\"",
        "kind = \"sine\"\noffset_m = 0\namplitude_m = 1\nfrequency_hz = 1\nstart_s = 0\nphase = 1",
        "kind = \"segments\"\nstart_m = 0\nsegments = [{ to_m = 1, duration_s = 1, hold = 1 }]",
        "kind = \"sum\"\nparts = [{ kind = \"hold\", y_m = 0, extra = 1 }]",
        "kind = \"table\"\npath = \"a.csv\"\nbase = \".\"",
        "kind = \"ramp\"\ny_m = 0",
        "y_m = 0",
        "kind = \"point_to_point\"\nfrom_m = 0\nto_m = 1\nstart_s = 0",
    ];
    for text in bad {
        assert!(
            toml::from_str::<ReferenceConfig>(text).is_err(),
            "accepted:\n{text}"
        );
    }
    let e = toml::from_str::<ReferenceConfig>("kind = \"hold\"\ny_m = 0\ny = 1")
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown field `y`"), "{e}");
}

#[test]
fn a_fading_offset_starts_at_the_offset_ends_at_zero_and_keeps_the_derivatives() {
    let r = Reference::constant(0.05);
    let at = |t: f64| r.at(t).with_fading_offset(-0.03, t, 1.0);
    assert!(
        (at(0.0).y_m - 0.02).abs() < 1e-15,
        "starts at the measured position"
    );
    assert_eq!(at(0.0).y_dot_m_s, 0.0);
    assert_eq!(at(1.0).y_m, 0.05);
    assert_eq!(at(2.0), RefSample::at_rest(0.05));
    // Derivatives by central differences.
    let h = 1e-5;
    for t in [0.1, 0.37, 0.5, 0.8] {
        let d = |f: &dyn Fn(f64) -> f64| (f(t + h) - f(t - h)) / (2.0 * h);
        assert!((d(&|t| at(t).y_m) - at(t).y_dot_m_s).abs() < 1e-8);
        assert!((d(&|t| at(t).y_dot_m_s) - at(t).y_ddot_m_s2).abs() < 1e-6);
        assert!((d(&|t| at(t).y_ddot_m_s2) - at(t).y_dddot_m_s3).abs() < 1e-4);
    }
    assert!((r.at(3.0).with_fading_offset(0.01, 3.0, 0.0).y_m - 0.06).abs() < 1e-15);
}
