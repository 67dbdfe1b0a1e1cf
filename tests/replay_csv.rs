//! `ehactl replay --csv`: a foreign CSV log (its own column names, order and units, forged by
//! `tests/forge/foreign_log.py` from a `sim closed-loop` run) through the controller's
//! pipeline, run as the real binary. A clean log gives back the run's commands; each class of
//! bad row refuses the file with exit 65 and the row named, or is held and listed; a bad
//! `--columns` is a usage error (64). Needs `python3` (standard library only).

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use ehactl::config::closed_loop::PlantConfig;
use ehactl::model::p1::P1Rig;
use ehactl::telemetry::records::read_csv;

/// The `--columns` of the forged log.
const COLUMNS: &str = "time=time_ms:ms,position=pos_mm:mm,pressure=p_load_bar:bar,\
                       spool=spool_mV:mV,command=valve_cmd_mV:mV";

/// Seconds of the `sim closed-loop` run the logs are made from.
const DURATION_S: f64 = 3.0;

/// Rows of that run (`k = 0 … 3000` at 1 kHz).
const ROWS: u64 = 3001;

/// `ehactl sim closed-loop` of `config/rig.toml` for [`DURATION_S`] into `dir/closed-loop`,
/// then the rig's measurements regenerated under the run's own commands (the rig is
/// deterministic for its seed), written in SI as `dir/si.csv` (`t_s,y_m,p_l_pa,v_e_v,u_v`).
/// Returns the run's commands.
fn sim_log(dir: &Path) -> Vec<f64> {
    let cl = dir.join("closed-loop");
    let o = common::ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            "config/rig.toml",
            "--duration",
            &format!("{DURATION_S}s"),
            "--out",
            cl.to_str().unwrap(),
        ],
        &common::root(),
    );
    common::ok(&o);
    let (names, rows) = read_csv(&cl.join("trace.csv")).unwrap();
    let iu = names.iter().position(|n| n == "default_u_v").unwrap();
    let u: Vec<f64> = rows.iter().map(|r| r[iu]).collect();
    assert_eq!(u.len() as u64, ROWS);
    let cfg = common::closed_loop("rig.toml");
    let PlantConfig::P1(p) = cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    let ts = cfg.run.sample_period_s;
    let mut rig = P1Rig::new(p, ts, cfg.run.seed);
    let mut text = String::from("t_s,y_m,p_l_pa,v_e_v,u_v\n");
    for (k, &u_k) in u.iter().enumerate() {
        let z = rig.measure();
        text += &format!(
            "{},{},{},{},{}\n",
            k as f64 * ts,
            z.y_m,
            z.p_l_pa,
            z.v_e_v,
            u_k
        );
        rig.step(u_k);
    }
    std::fs::write(dir.join("si.csv"), text).unwrap();
    u
}

/// `tests/forge/foreign_log.py --from dir/si.csv --out dir/NAME.csv ARGS…`.
fn forge(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(format!("{name}.csv"));
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_owned());
    let o = std::process::Command::new(python)
        .arg(common::root().join("tests/forge/foreign_log.py"))
        .arg("--from")
        .arg(dir.join("si.csv"))
        .arg("--out")
        .arg(&out)
        .args(args)
        .output()
        .expect("python3 runs (the forge needs only its standard library)");
    common::ok(&o);
    out
}

/// `ehactl replay --csv LOG --columns COLUMNS --config config/rig.toml --out OUT ARGS…`.
fn replay(log: &Path, out: &Path, args: &[&str]) -> Output {
    let mut all = vec![
        "replay",
        "--csv",
        log.to_str().unwrap(),
        "--columns",
        COLUMNS,
        "--config",
        "config/rig.toml",
        "--out",
        out.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    common::ehactl(&all, &common::root())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The clean foreign log of a `sim closed-loop` run replays: exit 0, `trace.csv`,
/// `summary.json` and `replay.png`; one sample per row, nothing held; the position estimate
/// tracks the logged position; and our command is the run's own to 1e-9 of its peak (not bit
/// for bit: the log's mm, bar and mV are decimal conversions of the run's SI doubles, each
/// rounded, and converted back with another rounding; fed the SI doubles themselves the
/// runner is bit-exact, `replay::offline`'s unit test).
#[test]
fn a_foreign_log_of_a_sim_closed_loop_run_gives_back_its_commands() {
    let dir = common::scratch("replay_csv_clean");
    let u = sim_log(&dir);
    let log = forge(&dir, "foreign", &[]);
    let out = dir.join("replay");
    let o = replay(&log, &out, &[]);
    common::ok(&o);
    for f in ["trace.csv", "summary.json", "replay.png"] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    assert!(!out.join(".trace.csv.partial").exists());
    let s = summary(&out);
    println!("{s:#}");
    assert_eq!(s["rows"], ROWS);
    assert_eq!(s["samples"], ROWS);
    assert_eq!(s["held_samples"], 0);
    assert_eq!(s["held_rows"].as_array().unwrap().len(), 0);
    let peak_u = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(peak_u > 0.5, "the run moves the valve: {peak_u} V");
    assert_eq!(s["peak_abs_recorded_command_v"].as_f64().unwrap(), peak_u);
    let du = s["peak_command_difference_v"].as_f64().unwrap();
    assert!(du <= 1e-9 * peak_u, "peak |u_new − u_recorded| = {du} V");
    let ey = s["rms_position_estimate_error_m"].as_f64().unwrap();
    assert!(ey < 1e-5, "RMS ŷ − y = {ey} m");
    let e = s["rms_tracking_error_m"].as_f64().unwrap();
    assert!(e > 0.0 && e < 1e-3, "RMS tracking error {e} m");
    let (names, rows) = read_csv(&out.join("trace.csv")).unwrap();
    assert_eq!(rows.len() as u64, ROWS);
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (iu, il) = (col("u_new_v"), col("line"));
    for (k, r) in rows.iter().enumerate() {
        assert!((r[iu] - u[k]).abs() <= 1e-9 * peak_u, "row {k}");
        assert_eq!(r[il], (k + 2) as f64);
    }
}

/// Each bad-row class under the default `--on-bad-row refuse`: exit 65, the file, row and
/// column named on stderr, nothing written (the output folder is not left behind).
#[test]
fn each_bad_row_class_refuses_the_file_with_the_row_named() {
    let dir = common::scratch("replay_csv_refuse");
    sim_log(&dir);
    let cases: [(&str, &[&str], &str); 6] = [
        (
            "nan",
            &["--nan", "700"],
            "row 702, column `pos_mm`: `NaN` is not a finite",
        ),
        (
            "empty",
            &["--empty", "900:p_load_bar"],
            "row 902, column `p_load_bar`: empty",
        ),
        ("blank", &["--blank", "1200"], "row 1202: blank line"),
        (
            "garbage",
            &["--garbage", "40:spool_mV"],
            "row 42, column `spool_mV`: `n.a.v` is not a number",
        ),
        (
            "back",
            &["--time-back", "1500"],
            "row 1502, column `time_ms`: time goes back",
        ),
        (
            "gap",
            &["--gap", "2000:3"],
            "row 2002, column `time_ms`: gap: 3 sample period(s) missing",
        ),
    ];
    for (name, args, want) in cases {
        let log = forge(&dir, name, args);
        let out = dir.join(format!("out-{name}"));
        let o = replay(&log, &out, &[]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(65), "{name}: {err}");
        assert!(err.contains(want), "{name}: {err}");
        assert!(err.contains(&log.display().to_string()), "{name}: {err}");
        assert!(!out.exists(), "{name}: nothing written");
    }
    // A missing column: refused before any row, the header found listed.
    let log = forge(&dir, "no-pressure", &["--drop-column", "p_load_bar"]);
    let o = replay(&log, &dir.join("out-no-pressure"), &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(65), "{err}");
    assert!(
        err.contains(
            "row 1: no column `pressure=p_load_bar` in the header (found: `valve_cmd_mV`, \
             `time_ms`, `temp_C`, `pos_mm`, `spool_mV`)"
        ),
        "{err}"
    );
}

/// `--on-bad-row hold`: a NaN row, a blank line and a gap are held (the last good sample
/// repeated, one period per bad row and per missing period) and listed in `held_rows`; the
/// replay keeps one sample per period of the original run. A time going back still refuses.
#[test]
fn hold_repeats_the_last_good_sample_and_lists_every_held_row() {
    let dir = common::scratch("replay_csv_hold");
    sim_log(&dir);
    let log = forge(
        &dir,
        "holes",
        &["--nan", "700", "--blank", "1200", "--gap", "2000:3"],
    );
    let out = dir.join("out");
    let o = replay(&log, &out, &["--on-bad-row", "hold"]);
    common::ok(&o);
    let s = summary(&out);
    assert_eq!(s["on_bad_row"], "hold");
    assert_eq!(s["rows"], ROWS - 3);
    assert_eq!(s["samples"], ROWS);
    assert_eq!(s["held_samples"], 5);
    let held: Vec<(u64, u64)> = s["held_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| (h["line"].as_u64().unwrap(), h["periods"].as_u64().unwrap()))
        .collect();
    assert_eq!(held, [(702, 1), (1202, 1), (2002, 3)]);
    assert!(
        s["held_rows"][2]["reason"]
            .as_str()
            .unwrap()
            .contains("gap: 3 sample period(s) missing")
    );
    let (names, rows) = read_csv(&out.join("trace.csv")).unwrap();
    assert_eq!(rows.len() as u64, ROWS);
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (ih, iy, iu) = (col("held"), col("y_m"), col("u_recorded_v"));
    let held_k: Vec<usize> = (0..rows.len()).filter(|&k| rows[k][ih] == 1.0).collect();
    assert_eq!(held_k, [700, 1200, 2000, 2001, 2002]);
    for &k in &held_k {
        assert_eq!(
            rows[k][iy],
            rows[k - 1][iy],
            "sample {k} repeats the last good one"
        );
        assert_eq!(rows[k][iu], rows[k - 1][iu]);
    }
    let o = replay(
        &forge(&dir, "back", &["--time-back", "1500"]),
        &dir.join("out-back"),
        &["--on-bad-row", "hold"],
    );
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("row 1502, column `time_ms`: time goes back"));
}

/// A `--columns` that does not parse is a usage error (64), its reason on stderr.
#[test]
fn a_bad_columns_argument_is_a_usage_error() {
    let dir = common::scratch("replay_csv_usage");
    let log = dir.join("never-read.csv");
    for (spec, want) in [
        (
            COLUMNS.replace("pos_mm:mm", "pos_mm:cm"),
            "`position` takes the units m|mm|um, not `cm`",
        ),
        (
            COLUMNS.replace(",command=valve_cmd_mV:mV", ""),
            "`command` is missing",
        ),
        ("time=time_ms".to_string(), "is not `quantity=header:unit`"),
    ] {
        let o = common::ehactl(
            &[
                "replay",
                "--csv",
                log.to_str().unwrap(),
                "--columns",
                &spec,
                "--out",
                dir.join("out").to_str().unwrap(),
            ],
            &common::root(),
        );
        assert_eq!(o.status.code(), Some(64), "{spec}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{spec}: {}", stderr(&o));
    }
}

/// A log of more than 10⁶ rows streams through (one sample per row, none held) with its
/// progress on stderr at 10⁶ rows. The folder is removed afterwards (the trace is large).
#[test]
fn a_long_log_streams_and_reports_progress_on_stderr() {
    let dir = common::scratch("replay_csv_long");
    let rows: u64 = 1_000_100;
    let log = dir.join("long.csv");
    {
        use std::io::Write;
        let mut w = std::io::BufWriter::new(std::fs::File::create(&log).unwrap());
        writeln!(w, "t_us,y,p,v,u").unwrap();
        for k in 0..rows {
            writeln!(w, "{},0.001,1.5e5,0.01,0.02", k * 1000).unwrap();
        }
    }
    let out = dir.join("out");
    let o = common::ehactl(
        &[
            "replay",
            "--csv",
            log.to_str().unwrap(),
            "--columns",
            "time=t_us:us,position=y:m,pressure=p:Pa,spool=v:V,command=u:V",
            "--config",
            "config/rig.toml",
            "--out",
            out.to_str().unwrap(),
        ],
        &common::root(),
    );
    common::ok(&o);
    let err = stderr(&o);
    assert!(err.contains("replay: 1000000 rows\n"), "{err}");
    assert!(!err.contains("replay: 2000000 rows"), "{err}");
    let s = summary(&out);
    assert_eq!(s["rows"], rows);
    assert_eq!(s["samples"], rows);
    assert_eq!(s["held_samples"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A log of another simulator (the forge's own valve, piston and spring under a proportional
/// controller, with its reference in a column): it replays, the observer rejects nothing and
/// its estimates sit on the logged measurements — position to 1 µm RMS, load pressure to 1 %
/// of its peak — and our command stays finite within its limit. (It does not follow the
/// recorded command: another controller made it, and our NDO integrates our own command.)
#[test]
fn a_log_of_another_simulator_replays_with_the_estimates_on_its_measurements() {
    let dir = common::scratch("replay_csv_foreign_sim");
    let out_csv = dir.join("sim.csv");
    let o =
        std::process::Command::new(std::env::var("PYTHON").unwrap_or_else(|_| "python3".into()))
            .arg(common::root().join("tests/forge/foreign_log.py"))
            .args(["--simulate", "3", "--out"])
            .arg(&out_csv)
            .output()
            .expect("python3 runs");
    common::ok(&o);
    let out = dir.join("out");
    let columns = format!("{COLUMNS},reference=ref_mm:mm");
    let o = common::ehactl(
        &[
            "replay",
            "--csv",
            out_csv.to_str().unwrap(),
            "--columns",
            &columns,
            "--config",
            "config/rig.toml",
            "--out",
            out.to_str().unwrap(),
        ],
        &common::root(),
    );
    common::ok(&o);
    let s = summary(&out);
    assert_eq!(s["samples"], ROWS);
    assert_eq!(s["reference_from_log"], true);
    assert_eq!(s["observer_rejected_samples"], 0);
    let ey = s["rms_position_estimate_error_m"].as_f64().unwrap();
    assert!(ey < 1e-6, "RMS ŷ − y = {ey} m");
    let (names, rows) = read_csv(&out.join("trace.csv")).unwrap();
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (ip, iph, iu, ir) = (
        col("p_l_pa"),
        col("p_l_hat_pa"),
        col("u_new_v"),
        col("ref_y_m"),
    );
    let peak_p = rows.iter().fold(0.0f64, |m, r| m.max(r[ip].abs()));
    let late = &rows[500..];
    let ep =
        (late.iter().map(|r| (r[iph] - r[ip]).powi(2)).sum::<f64>() / late.len() as f64).sqrt();
    assert!(
        peak_p > 1e5 && ep < 0.01 * peak_p,
        "RMS P̂ − P = {ep} Pa of {peak_p} Pa"
    );
    assert!(
        rows.iter()
            .all(|r| r[iu].is_finite() && r[iu].abs() <= 10.0)
    );
    assert_eq!(
        rows.last().unwrap()[ir],
        0.02,
        "the log's reference is used"
    );
}
