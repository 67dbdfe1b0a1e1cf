//! The guarantee of `check-config`, on a corpus of broken configs: seeded mutants of every
//! preset in `config/` (generator in `tests/corpus/`). For each one, what `check-config`
//! checks ([`config::check_file`]) and what the commands build from it before their loops
//! ([`ehactl::cli::plan`]) agree: accepted ⇒ prepared; refused ⇒ every error has the file,
//! a line, a column and a key; never a panic. A sample of the accepted ones also runs as real
//! short processes, none refused for its config.

mod common;
mod corpus;

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use ehactl::cli::{CliError, plan};
use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::{self, Kind, LoadError};

/// The presets the commands read (`iceoryx2.toml` is iceoryx2's own file).
const PRESETS: &[&str] = &[
    "rig.toml",
    "bridge.toml",
    "rig-study.toml",
    "p2-paper.toml",
    "p1-paper.toml",
    "p1-tuned.toml",
    "p3-two-link.toml",
    "p3-single-link.toml",
    // Last, so the presets above keep their seeds (and mutants).
    "rig-6axis.toml",
    "rig-4khz.toml",
    "p1-paper-m0.toml",
];

/// Mutants per class and preset.
const PER_CLASS: usize = 2;

/// Accepted mutants run as real processes.
const RUN_SAMPLE: usize = 10;

/// What every command that runs a closed-loop config builds before its loop: the controller
/// and the plant for the P1 rig, the bridge and the fake driver with a `[bridge]` section.
/// The offline studies (`sim observers`, `sim manipulator`, `sim closed-loop`) build nothing
/// that can fail before their loops. Returns which were built.
fn prepare(cfg: &ClosedLoopConfig, base: &Path) -> Result<Vec<&'static str>, CliError> {
    let mut built = Vec::new();
    if matches!(cfg.plant, PlantConfig::P1(_)) {
        plan::controller(cfg, base, Some(16))?;
        built.push("controller");
        plan::plant(cfg, Some(16))?;
        built.push("plant");
        if cfg.bridge.is_some() {
            plan::bridge(cfg)?;
            built.push("bridge");
            plan::fake_driver(cfg)?;
            built.push("fake-driver");
        }
    }
    Ok(built)
}

#[derive(Default)]
struct Tally {
    accepted: usize,
    refused: usize,
}

/// Every error names the file, a line, a column and a key (a syntax error outside any table
/// may have no key: it says so).
fn positioned(path: &Path, e: &LoadError, what: &str) -> Result<(), String> {
    let LoadError::Invalid(errors) = e else {
        return Err(format!("{what}: not a config error: {e}"));
    };
    if errors.is_empty() {
        return Err(format!("{what}: no errors"));
    }
    for x in errors {
        let keyless_ok = x.message.starts_with("syntax error") || x.message.contains("not UTF-8");
        if x.file != path || x.line == 0 || x.column == 0 || (x.key.is_empty() && !keyless_ok) {
            return Err(format!("{what}: not positioned: {x}"));
        }
    }
    Ok(())
}

#[test]
fn what_check_config_accepts_every_command_prepares() {
    let dir = common::scratch("config_corpus");
    let mut by_class: BTreeMap<&str, Tally> = BTreeMap::new();
    let mut accepted: Vec<(PathBuf, &'static str, bool)> = Vec::new();
    let mut total = 0;
    let mut broken: Vec<String> = Vec::new();
    for (pi, name) in PRESETS.iter().enumerate() {
        let src = std::fs::read_to_string(common::root().join("config").join(name)).unwrap();
        let seed = 0x5EED_0000 + pi as u64;
        for (mi, m) in corpus::mutants(&src, seed, PER_CLASS)
            .into_iter()
            .enumerate()
        {
            total += 1;
            let path = dir.join(format!("{}-{mi:03}.toml", name.trim_end_matches(".toml")));
            std::fs::write(&path, &m.bytes).unwrap();
            let what = format!("{} ({}: {})", path.display(), m.class, m.what);
            let checked = catch_unwind(AssertUnwindSafe(|| config::check_file(&path)))
                .unwrap_or_else(|_| panic!("{what}: check_file panicked"));
            let t = by_class.entry(m.class).or_default();
            match checked {
                Err(e) => {
                    t.refused += 1;
                    if let Err(b) = positioned(&path, &e, &what) {
                        broken.push(b);
                    }
                }
                Ok(kind) => {
                    t.accepted += 1;
                    if let Kind::ClosedLoop(cfg) = &kind {
                        let built = catch_unwind(AssertUnwindSafe(|| prepare(cfg, &dir)))
                            .unwrap_or_else(|_| panic!("{what}: the preparation panicked"));
                        if let Err(e) = built {
                            broken.push(format!(
                                "{what}: check-config accepts it, the run refuses it: {}",
                                e.report()
                            ));
                            continue;
                        }
                        let p1 = matches!(cfg.plant, PlantConfig::P1(_));
                        accepted.push((path.clone(), m.class, p1));
                    } else {
                        accepted.push((path.clone(), m.class, false));
                    }
                }
            }
        }
    }
    println!("{total} mutants of {} presets", PRESETS.len());
    println!("{:<20} {:>8} {:>8}", "class", "accepted", "refused");
    for (class, t) in &by_class {
        println!("{class:<20} {:>8} {:>8}", t.accepted, t.refused);
    }
    assert!(
        broken.is_empty(),
        "{} of {total}:\n{}",
        broken.len(),
        broken.join("\n")
    );
    assert!(total >= 200, "only {total} mutants");
    for class in corpus::CLASSES {
        assert!(by_class.contains_key(class), "no mutant of class {class}");
    }

    // A sample of the accepted closed-loop mutants, spread over the list, as real processes.
    let runnable: Vec<_> = accepted
        .iter()
        .filter(|(p, _, _)| matches!(config::check_file(p), Ok(Kind::ClosedLoop(_))))
        .collect();
    let step = (runnable.len() / RUN_SAMPLE).max(1);
    let mut ran = 0;
    for (i, (path, class, p1)) in runnable.iter().step_by(step).take(RUN_SAMPLE).enumerate() {
        let out = dir.join(format!("run-{i}"));
        let (p, o) = (path.to_str().unwrap(), out.to_str().unwrap());
        let args: Vec<&str> = if *p1 && i % 2 == 0 {
            let Ok(Kind::ClosedLoop(cfg)) = config::check_file(path) else {
                unreachable!()
            };
            let mode = format!("{:?}", cfg.realtime.mode).to_lowercase();
            let mode: &'static str = Box::leak(mode.into_boxed_str());
            vec![
                "demo",
                "--config",
                p,
                "--duration",
                "0.05s",
                "--mode",
                mode,
                "--out",
                o,
            ]
        } else {
            vec![
                "sim",
                "closed-loop",
                "--config",
                p,
                "--duration",
                "0.05s",
                "--out",
                o,
            ]
        };
        let r = common::ehactl(&args, &common::root());
        let code = r.status.code();
        println!(
            "ran `ehactl {}` ({class}): exit {code:?}",
            args[..2].join(" ")
        );
        ran += 1;
        assert!(
            // 4: a lockstep peer's timeout, 5: a bad verdict (a 50 ms timer run may lose its
            // first frames to the start-up): outcomes of the run, not refusals of its config.
            matches!(code, Some(0) | Some(4) | Some(5)),
            "{} ({class}): `ehactl {}` exited {code:?}\n{}",
            path.display(),
            args.join(" "),
            String::from_utf8_lossy(&r.stderr)
        );
    }
    assert_eq!(ran, RUN_SAMPLE.min(runnable.len()));
    assert!(
        ran >= RUN_SAMPLE.min(5),
        "only {ran} accepted closed-loop mutants ran"
    );
}

/// `config/rig.toml` with `edit` applied (`from` → `to`, which must occur), written to `dir`.
fn rig_with(dir: &Path, name: &str, edits: &[(&str, &str)]) -> PathBuf {
    let mut src = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    for (from, to) in edits {
        assert!(src.contains(from), "{from}");
        src = src.replacen(from, to, 1);
    }
    let path = dir.join(name);
    std::fs::write(&path, src).unwrap();
    path
}

/// The one error of a refused file: (line, key, message).
fn the_error(path: &Path) -> (usize, String, String) {
    match config::check_file(path) {
        Err(LoadError::Invalid(e)) => {
            assert_eq!(e.len(), 1, "{e}");
            let x = &e.0[0];
            (x.line, x.key.clone(), x.message.clone())
        }
        Err(e) => panic!("{}: not a config error: {e}", path.display()),
        Ok(_) => panic!("{}: accepted", path.display()),
    }
}

/// The 1-based line of the first line of `path` that starts with `start`.
fn line_of(path: &Path, start: &str) -> usize {
    let src = std::fs::read_to_string(path).unwrap();
    1 + src.lines().position(|l| l.starts_with(start)).expect(start)
}

#[test]
fn wrong_types_inside_tagged_tables_are_reported_at_their_own_key() {
    let dir = common::scratch("corpus_types");
    for (i, (from, to, key)) in [
        (
            "mass_kg = 440.0",
            "mass_kg = \"heavy\"",
            "plant.actuator.mass_kg",
        ),
        (
            "dwell_s = 0.02",
            "dwell_s = true",
            "controller.boundary_layer.dwell_s",
        ),
        (
            "c0_per_s2 = 1.136e5",
            "c0_per_s2 = \"x\"",
            "controller.surface.c0_per_s2",
        ),
        (
            "coulomb_n = 400.0",
            "coulomb_n = [1.0]",
            "plant.friction.coulomb_n",
        ),
        (
            "model = \"lugre\"",
            "model = \"bogus\"",
            "plant.friction.model",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let path = rig_with(&dir, &format!("t{i}.toml"), &[(from, to)]);
        let (line, got, message) = the_error(&path);
        assert_eq!(got, key, "{message}");
        assert_eq!(line, line_of(&path, to), "{key}: {message}");
    }
    // In an array of tables too.
    let path = rig_with(
        &dir,
        "faults.toml",
        &[(
            "[reference]",
            "[[faults]]\nkind = \"nan\"\nat_s = \"soon\"\n\n[reference]",
        )],
    );
    let (line, key, _) = the_error(&path);
    assert_eq!(
        (line, key.as_str()),
        (line_of(&path, "at_s = \"soon\""), "faults[0].at_s")
    );
}

#[test]
fn fixed_length_arrays_refuse_extra_and_missing_elements() {
    let dir = common::scratch("corpus_arrays");
    for (i, (from, to, key, says)) in [
        (
            "nu_y = [3.0, 1.5, 1.1]",
            "nu_y = [3.0, 1.5, 1.1, 1.0]",
            "observer.common.nu_y",
            "expected 3 elements (got 4)",
        ),
        (
            "nu_p_l = [1.5, 1.1]",
            "nu_p_l = [1.5, 1.1, 1.0]",
            "observer.common.nu_p_l",
            "expected 2 elements (got 3)",
        ),
        (
            "nu_y = [3.0, 1.5, 1.1]",
            "nu_y = [3.0, 1.5]",
            "observer.common.nu_y",
            "length 3",
        ),
        (
            "nu_v_e = [3.0, 1.5, 1.1]",
            "nu_v_e = []",
            "observer.common.nu_v_e",
            "length 3",
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let path = rig_with(&dir, &format!("a{i}.toml"), &[(from, to)]);
        let (line, got, message) = the_error(&path);
        assert_eq!(got, key, "{message}");
        assert!(message.contains(says), "{message}");
        assert_eq!(line, line_of(&path, to), "{key}: {message}");
    }
    // Inside a tagged table two arrays of the given length are both named, at the table.
    let path = rig_with(
        &dir,
        "both.toml",
        &[(
            "eps_m_s3 = [150.0, 500.0]",
            "eps_m_s3 = [150.0, 500.0, 600.0]",
        )],
    );
    let (line, key, message) = the_error(&path);
    assert_eq!(key, "controller.boundary_layer", "{message}");
    assert_eq!(line, line_of(&path, "[controller.boundary_layer]"));
    assert!(
        message.contains(
            "one of `controller.boundary_layer.phi_m_s2`, `controller.boundary_layer.eps_m_s3`"
        ),
        "{message}"
    );
}

#[test]
fn a_file_that_is_not_utf8_is_refused_at_its_first_bad_byte() {
    let dir = common::scratch("corpus_utf8");
    let rig = std::fs::read(common::root().join("config/rig.toml")).unwrap();
    for (i, at_line) in [1usize, 10, 60].into_iter().enumerate() {
        let mut bytes = Vec::new();
        for (n, l) in rig.split(|b| *b == b'\n').enumerate() {
            if n + 1 == at_line {
                bytes.extend_from_slice(b"ab");
                bytes.push(0xFF);
            }
            bytes.extend_from_slice(l);
            bytes.push(b'\n');
        }
        let path = dir.join(format!("u{i}.toml"));
        std::fs::write(&path, &bytes).unwrap();
        let Err(LoadError::Invalid(e)) = config::check_file(&path) else {
            panic!("u{i}: not refused as a config error");
        };
        let x = &e.0[0];
        assert_eq!((x.line, x.column), (at_line, 3), "{x}");
        assert!(x.message.contains("not UTF-8"), "{x}");
        let o = common::ehactl(&["check-config", path.to_str().unwrap()], &dir);
        assert_eq!(o.status.code(), Some(78));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&format!("u{i}.toml:{at_line}:3:")), "{err}");
    }
}

#[test]
fn overrides_that_break_a_rule_name_their_flag_and_exit_64() {
    let dir = common::scratch("corpus_flags");
    let rig = common::root().join("config/rig.toml");
    let bridge = common::root().join("config/bridge.toml");
    let delay = rig_with(
        &dir,
        "delay.toml",
        &[(
            "[reference]",
            "[[faults]]\nkind = \"delay\"\nat_s = 1.0\n\n[reference]",
        )],
    );
    let (r, b, d) = (
        rig.to_str().unwrap(),
        bridge.to_str().unwrap(),
        delay.to_str().unwrap(),
    );
    let o = dir.join("out");
    let o = o.to_str().unwrap();
    for (args, flag, key) in [
        (
            vec!["plant", "--config", r, "--prefix", ""],
            "--prefix",
            "ipc.prefix",
        ),
        (
            vec!["controller", "--config", r, "--prefix", "a//b"],
            "--prefix",
            "ipc.prefix",
        ),
        (
            vec!["controller", "--config", d, "--mode", "lockstep"],
            "--mode",
            "faults[0].kind",
        ),
        (
            vec![
                "plant", "--config", r, "--mode", "lockstep", "--fault", "delay@1s",
            ],
            "--fault",
            "faults[0].kind",
        ),
        (
            vec!["bridge", "--config", b, "--bridge-addr", "127.0.0.1:47101"],
            "--bridge-addr",
            "bridge.driver",
        ),
        (
            vec!["fake-driver", "--config", b, "--driver-addr", "[::1]:47101"],
            "--driver-addr",
            "bridge.driver",
        ),
        (
            vec![
                "demo", "--config", r, "--mode", "lockstep", "--fault", "stop@1s", "--out", o,
            ],
            "--fault",
            "faults[0].kind",
        ),
        (
            vec!["soak", "--config", d, "--out", o],
            "--mode",
            "faults[0].kind",
        ),
    ] {
        let out = common::ehactl(&args, &dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(64), "{}: {err}", args.join(" "));
        assert!(
            err.contains(flag) && err.contains(key),
            "{}: {err}",
            args.join(" ")
        );
    }
    // A prefix the run's unique suffix makes too long is the config's: its file and line.
    let long = "p".repeat(60);
    let path = rig_with(
        &dir,
        "long.toml",
        &[(
            "[reference]",
            &format!("[ipc]\nprefix = \"{long}\"\n\n[reference]"),
        )],
    );
    let out = common::ehactl(
        &[
            "demo",
            "--config",
            path.to_str().unwrap(),
            "--duration",
            "0.05s",
            "--out",
            o,
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{err}");
    let line = line_of(&path, "prefix =");
    assert!(
        err.contains(&format!("long.toml:{line}:1: key `ipc.prefix`")),
        "{err}"
    );
}
