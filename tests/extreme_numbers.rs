//! Extreme numbers on every numeric input: each command-line option that takes a number or a
//! duration, and each numeric key of the closed-loop preset, given NaN, infinities, negative,
//! zero, huge and just-out-of-range values, is refused with the usage (64) or config (78)
//! status naming the option or the key and its range; never a panic, never a signal, nothing
//! started. And an offline simulation too big for memory is refused up front with the bytes.

mod common;

use std::path::Path;
use std::process::Output;

use common::{ehactl, root, scratch};
use ehactl::config::params::{Param, Range, path_matches};
use ehactl::config::sections::sections;

/// The run's stderr, after checking it neither panicked nor died of a signal.
fn refused(args: &[&str], cwd: &Path, status: i32) -> String {
    let o: Output = ehactl(args, cwd);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!err.contains("panicked"), "{args:?} panicked:\n{err}");
    assert_eq!(
        o.status.code(),
        Some(status),
        "{args:?} (a signal if None):\n{err}"
    );
    err
}

/// Out-of-range values of a duration option whose range is `(0, 30 days]`.
const BAD_DURATIONS: [&str; 10] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "-1e-9s",
    "1e300s",
    "1e12",
    "2592000.001",
    "720.001h",
];

#[test]
fn every_numeric_option_refuses_values_outside_its_range_with_status_64() {
    let dir = scratch("extreme-cli");
    let bridge = root().join("config/bridge.toml");
    let bridge = bridge.to_str().unwrap();
    let mut table: Vec<(Vec<String>, &str)> = Vec::new();
    let cmd = |s: &str| s.split(' ').map(String::from).collect::<Vec<_>>();
    let with = |base: &str, flag: &str, v: &str| {
        let mut c = cmd(base);
        c.push(format!("{flag}={v}"));
        if !base.starts_with("check-rt") {
            c.extend(["--out".into(), "out".into()]);
        }
        c
    };
    // --duration of every command that takes one: the range of `run.duration_s`.
    for base in [
        "demo".to_string(),
        "soak".into(),
        "udp-demo".into(),
        "bench latency".into(),
        "controller".into(),
        "plant".into(),
        format!("fake-driver --config {bridge}"),
        "sim closed-loop".into(),
    ] {
        for v in BAD_DURATIONS {
            table.push((with(&base, "--duration", v), "(0, 2.592e6] s"));
        }
    }
    // --trace-rows: at most what a 512 MiB trace holds.
    for base in ["controller", "plant"] {
        for v in [
            "nan",
            "inf",
            "-1",
            "1e300",
            "1e12",
            "5000001",
            "1000000000000",
            "0.5",
        ] {
            table.push((with(base, "--trace-rows", v), "0..=5000000"));
        }
    }
    // --timeout-s of the operator commands: [0.1 s, 1 h], never raised or cut.
    for base in ["status", "stop", "rearm"] {
        for v in [
            "nan", "inf", "-1", "0", "0.099", "1e300", "1e12", "3600.001",
        ] {
            table.push((with(base, "--timeout-s", v), "[0.1, 3600] s"));
        }
    }
    // bench latency --rate-hz and --rounds.
    for v in [
        "nan",
        "inf",
        "-1",
        "0",
        "0.999",
        "1e300",
        "1e12",
        "20000.001",
    ] {
        table.push((with("bench latency", "--rate-hz", v), "[1, 20000] Hz"));
    }
    for v in ["nan", "-1", "0", "1e300", "1e12", "10001", "2.5"] {
        table.push((with("bench latency", "--rounds", v), "--rounds"));
    }
    // check-rt --cpu and --priority: the ranges of `rt.cpu` and `rt.fifo_priority`.
    for v in ["nan", "-1", "1024", "1e300", "1000000000000"] {
        table.push((with("check-rt", "--cpu", v), "0..=1023"));
    }
    for v in ["nan", "-1", "0", "100", "255", "1e300"] {
        table.push((with("check-rt", "--priority", v), "1..=99"));
    }
    // --fault's time, frames and magnitude: the ranges of `[[faults]]`.
    for base in ["demo", "soak", "controller", "plant"] {
        for (v, says) in [
            ("nan@nans", "`faults.at_s`"),
            ("nan@1e300s", "`faults.at_s`"),
            ("nan@-1s", "`faults.at_s`"),
            ("nan@infs", "`faults.at_s`"),
            ("nan@1s:1e12", "1..=1000000000"),
            ("nan@1s:0", "--fault"),
            ("spike@1s:1:nan", "`faults.magnitude`"),
            ("spike@1s:1:1e300", "`faults.magnitude`"),
            ("spike@1s:1:-1", "`faults.magnitude`"),
        ] {
            table.push((with(base, "--fault", v), says));
        }
    }
    for (args, says) in &table {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let flag = args
            .iter()
            .find(|a| a.starts_with("--") && a.contains('='))
            .and_then(|a| a.split('=').next())
            .unwrap();
        let err = refused(&args, &dir, 64);
        assert!(err.contains(flag), "{args:?}: no {flag} in:\n{err}");
        assert!(err.contains(says), "{args:?}: no `{says}` in:\n{err}");
    }
    assert!(!dir.join("out").exists(), "a refused command wrote outputs");
}

/// A value of `p` outside its range, by `how`, or `None` if `how` does not apply to it.
fn outside(p: &Param, how: &str) -> Option<toml::Value> {
    use toml::Value::{Float, Integer};
    let above = |hi: f64| hi + (hi.abs() * 1e-9).max(1e-300);
    match (p.range, how) {
        (Range::Ints(_, hi), "int-above") => Some(Integer(i64::try_from(hi + 1).ok()?)),
        (Range::Ints(lo, _), "int-below") if lo > 0 => Some(Integer(i64::try_from(lo - 1).ok()?)),
        (Range::Ints(..), _) => None,
        (Range::Any, _) => None,
        (_, "nan") => Some(Float(f64::NAN)),
        (_, "inf") => Some(Float(f64::INFINITY)),
        (_, "huge") => Some(Float(1e300)),
        (_, "-huge") => Some(Float(-1e300)),
        (Range::Within(_, hi) | Range::PositiveAtMost(hi), "above") => Some(Float(above(hi))),
        (Range::Within(lo, _), "below") => Some(Float(-above(-lo))),
        (Range::PositiveAtMost(_), "below") => Some(Float(0.0)),
        _ => None,
    }
}

/// The declaration of `key` in the table at `table` (dotted, array indices dropped).
fn declaration(table: &str, key: &str) -> Option<Param> {
    sections()
        .iter()
        .filter(|s| s.paths.iter().any(|p| path_matches(p, table)))
        .find_map(|s| s.params.iter().find(|p| p.key == key).copied())
}

/// Replace every numeric value under `v` by its `how` out-of-range value, collecting the
/// validator's key of each (`reference.parts[1].amplitude_m`, `nu_y[0]`); a numeric key without
/// a declaration is collected in `undeclared`.
fn spoil(
    v: &mut toml::Value,
    (key, table): (&str, &str),
    how: &str,
    spoiled: &mut Vec<String>,
    undeclared: &mut Vec<String>,
) {
    let join = |a: &str, b: &str| {
        if a.is_empty() {
            b.to_string()
        } else {
            format!("{a}.{b}")
        }
    };
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t.iter_mut() {
                spoil(
                    v,
                    (&join(key, k), &join(table, k)),
                    how,
                    spoiled,
                    undeclared,
                );
            }
        }
        toml::Value::Array(a) if a.iter().all(toml::Value::is_table) => {
            for i in 0..a.len() {
                let mut mine = Vec::new();
                spoil(
                    &mut a[i],
                    (&format!("{key}[{i}]"), table),
                    how,
                    &mut mine,
                    undeclared,
                );
                // A table equal to the one before it repeats it (`[[safety.limits]]` for the
                // axes beyond the file's last): the validator names the first only.
                if i == 0 || a[i] != a[i - 1] {
                    spoiled.extend(mine);
                }
            }
        }
        toml::Value::Array(a) => {
            let (parent, name) = table.rsplit_once('.').unwrap_or(("", table));
            let Some(p) = declaration(parent, name) else {
                if a.iter().any(|x| x.is_float() || x.is_integer()) {
                    undeclared.push(key.to_string());
                }
                return;
            };
            for (i, x) in a.iter_mut().enumerate() {
                if let Some(bad) = outside(&p, how) {
                    *x = bad;
                    spoiled.push(format!("{key}[{i}]"));
                }
            }
        }
        toml::Value::Float(_) | toml::Value::Integer(_) => {
            let (parent, name) = table.rsplit_once('.').unwrap_or(("", table));
            match declaration(parent, name) {
                Some(p) => {
                    if let Some(bad) = outside(&p, how) {
                        *v = bad;
                        spoiled.push(key.to_string());
                    }
                }
                None => undeclared.push(key.to_string()),
            }
        }
        _ => {}
    }
}

#[test]
fn every_numeric_key_of_the_closed_loop_preset_refuses_values_outside_its_range_with_status_78() {
    let dir = scratch("extreme-config");
    let rig = root().join("config/rig.toml");
    let o = ehactl(&["check-config", rig.to_str().unwrap()], &dir);
    assert!(o.status.success());
    let effective: toml::Value = toml::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    let mut checked = 0;
    for how in [
        "nan",
        "inf",
        "huge",
        "-huge",
        "above",
        "below",
        "int-above",
        "int-below",
    ] {
        let mut v = effective.clone();
        let (mut spoiled, mut undeclared) = (Vec::new(), Vec::new());
        spoil(&mut v, ("", ""), how, &mut spoiled, &mut undeclared);
        assert_eq!(
            undeclared,
            Vec::<String>::new(),
            "numeric keys without a range"
        );
        assert!(!spoiled.is_empty(), "{how}: nothing to spoil");
        let file = dir.join(format!("{how}.toml"));
        std::fs::write(&file, toml::to_string(&v).unwrap()).unwrap();
        let f = file.to_str().unwrap();
        let prefix = format!("ehactl-extreme-{how}-{}", std::process::id());
        for args in [
            vec!["check-config", f],
            vec!["sim", "closed-loop", "--config", f, "--out", "out"],
            vec![
                "controller",
                "--config",
                f,
                "--prefix",
                &prefix,
                "--out",
                "out",
            ],
            vec!["plant", "--config", f, "--prefix", &prefix, "--out", "out"],
        ] {
            let err = refused(&args, &dir, 78);
            for key in &spoiled {
                assert!(
                    err.contains(&format!("`{key}`")),
                    "{how} {args:?}: key `{key}` not named in:\n{err}"
                );
            }
            assert!(
                err.contains(&format!("{f}:")),
                "{how}: no file:line in {err}"
            );
        }
        checked += spoiled.len();
    }
    assert!(checked > 300, "only {checked} values checked");
    assert!(!dir.join("out").exists(), "a refused command wrote outputs");
}

#[test]
fn a_simulation_too_big_for_memory_is_refused_up_front_with_the_bytes() {
    let dir = scratch("extreme-memory");
    // From the command line: a usage error naming --duration.
    let err = refused(
        &["sim", "closed-loop", "--duration", "1e6s", "--out", "out"],
        &dir,
        64,
    );
    for says in [
        "--duration",
        "bytes",
        "limit of 2.0 GiB",
        "1000000001 trace rows",
    ] {
        assert!(err.contains(says), "no `{says}` in:\n{err}");
    }
    // The longest run the range allows is refused the same way, not by the range.
    let err = refused(
        &["sim", "closed-loop", "--duration", "720h", "--out", "out"],
        &dir,
        64,
    );
    assert!(err.contains("would need"), "{err}");
    // From a config: a config error at run.duration_s with its file and line.
    let rig = std::fs::read_to_string(root().join("config/rig.toml")).unwrap();
    let text = rig.replacen("duration_s = 12.0", "duration_s = 1000000.0", 1);
    let line = text
        .lines()
        .position(|l| l.contains("duration_s = 1000000.0"))
        .unwrap()
        + 1;
    let file = dir.join("long.toml");
    std::fs::write(&file, &text).unwrap();
    let f = file.to_str().unwrap();
    let err = refused(
        &["sim", "closed-loop", "--config", f, "--out", "out"],
        &dir,
        78,
    );
    assert!(err.contains(&format!("{f}:{line}:")), "{err}");
    assert!(
        err.contains("`run.duration_s`") && err.contains("bytes"),
        "{err}"
    );
    // The observer study and the manipulator likewise.
    for (preset, cmd) in [
        ("p1-tuned.toml", "observers"),
        ("p3-two-link.toml", "manipulator"),
    ] {
        let src = std::fs::read_to_string(root().join("config").join(preset)).unwrap();
        let (from, _) = src
            .lines()
            .find_map(|l| l.strip_prefix("duration_s = ").map(|v| (l, v)))
            .unwrap();
        let file = dir.join(preset);
        std::fs::write(&file, src.replacen(from, "duration_s = 2000000.0", 1)).unwrap();
        let f = file.to_str().unwrap();
        let err = refused(&["sim", cmd, "--config", f, "--out", "out"], &dir, 78);
        assert!(
            err.contains("`run.duration_s`") && err.contains("bytes"),
            "{cmd}: {err}"
        );
        // check-config refuses the study as its one run does: the same key, the same file.
        let err = refused(&["check-config", f], &dir, 78);
        assert!(
            err.contains("`run.duration_s`") && err.contains("bytes"),
            "check-config of {preset}: {err}"
        );
    }
    // A closed-loop config also serves the real-time processes (their trace is bounded):
    // check-config accepts it and says that `sim closed-loop` alone refuses it.
    let o = ehactl(&["check-config", file.to_str().unwrap()], &dir);
    assert_eq!(o.status.code(), Some(0));
    let note = String::from_utf8_lossy(&o.stderr);
    assert!(
        note.contains("sim closed-loop") && note.contains("bytes"),
        "{note}"
    );
    assert!(
        !dir.join("out").exists(),
        "a refused simulation wrote outputs"
    );
}
