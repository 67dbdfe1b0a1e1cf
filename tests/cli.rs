//! The `ehactl` executable: outputs of `sim observers`, bad configs refused with the file,
//! line and key and exit code 78, and the other exit statuses `--help` documents.

mod common;

use common::ehactl;

#[test]
fn sim_observers_writes_summary_trace_and_plots() {
    let dir = common::scratch("cli-observers");
    let cfg = common::root().join("config/p1-paper.toml");
    let out = dir.join("out");
    let o = ehactl(
        &[
            "sim",
            "observers",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for name in ["hsmo", "ahsmo", "aplus"] {
        let o = &summary["observers"][name];
        for key in ["rms_after_transient", "rms_from_start"] {
            for state in ["y_m", "y_dot_m_s", "p_l_pa", "v_e_v", "v_e_dot_v_s"] {
                assert!(
                    o[key][state].as_f64().is_some_and(f64::is_finite),
                    "{name}.{key}.{state}"
                );
            }
        }
        for state in ["y_m", "p_l_pa", "v_e_v"] {
            assert!(o["rms_output_tracking"][state].is_number());
        }
        for ch in ["y", "p_l", "v_e"] {
            for k in ["start", "middle", "end", "last_half_slope_per_s"] {
                assert!(o["gains"][ch][k].is_number(), "{name}.gains.{ch}.{k}");
            }
        }
        assert!(o["convergence_time_s"].is_object());
        assert!(o["disturbance"]["phi3_pa_s"].is_number());
    }
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 20_002, "header + one row per sample");
    assert!(
        trace
            .lines()
            .next()
            .unwrap()
            .starts_with("t_s,u_v,true_y_m")
    );
    for png in ["states.png", "gains.png", "disturbances.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
        assert!(bytes.len() > 20_000, "{png} is only {} bytes", bytes.len());
    }
}

/// The main job with no arguments runs the embedded default (the 10 s demo on the simulated
/// rig, two processes over iceoryx2) and writes `out/demo`.
#[test]
fn no_arguments_runs_the_embedded_default() {
    let dir = common::scratch("cli-default");
    let o = ehactl(&[], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("out/demo/summary.json").exists());
    assert!(dir.join("out/demo/trace.csv").exists());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("tracking: RMS error"), "{out}");
}

/// `sim observers` with no config runs the embedded `config/p1-tuned.toml`.
#[test]
fn sim_observers_without_a_config_runs_the_embedded_preset() {
    let dir = common::scratch("cli-observers-default");
    let o = ehactl(&["sim", "observers"], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("out/observers/summary.json").exists());
    assert!(String::from_utf8_lossy(&o.stdout).contains("aplus"));
}

/// `sim observer-sweep --ulp-spread` writes the sweep and `spread.json`, whose figures are
/// named by their `sweep.csv` row; the sweep is open loop, so one ulp of the initial state
/// moves none of its figures by more than 1e-12 (docs/reproduction-p1.md "Tuning" quotes every
/// digit). A 1 s horizon keeps the 21 sweeps short.
#[test]
fn the_observer_sweep_reports_its_round_off_spread() {
    let dir = common::scratch("cli-sweep-spread");
    let text = std::fs::read_to_string(common::root().join("config/p1-tuned.toml"))
        .unwrap()
        .replace("duration_s = 20.0", "duration_s = 1.0")
        .replace("transient_s = 2.0", "transient_s = 0.5");
    let file = dir.join("short.toml");
    std::fs::write(&file, text).unwrap();
    let o = ehactl(
        &[
            "sim",
            "observer-sweep",
            "--config",
            file.to_str().unwrap(),
            "--out",
            "out",
            "--ulp-spread",
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::fs::read_to_string(dir.join("out/sweep.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    let spread: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/spread.json")).unwrap())
            .unwrap();
    assert_eq!(spread["perturbations"].as_array().unwrap().len(), 20);
    let figures = spread["figures"].as_object().unwrap();
    for row in [0, rows - 1] {
        assert!(
            figures.contains_key(&format!("{row}.rms.p_l_pa")),
            "row {row}"
        );
    }
    assert!(!figures.contains_key(&format!("{rows}.rms.p_l_pa")));
    for (k, f) in figures {
        assert!(f["rel_half_range"].as_f64().unwrap() <= 1e-12, "{k}: {f}");
    }
}

/// Writes `text` as a config, runs `sim observers` and `check-config` on it, and checks both
/// refuse it with exit code 78 and an error naming `file:line:` and the key.
fn assert_refused(name: &str, text: &str, line: usize, key: &str, says: &str) {
    let dir = common::scratch(&format!("cli-bad-{name}"));
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let f = file.to_str().unwrap();
    for args in [
        vec!["sim", "observers", "--config", f, "--out", "out"],
        vec!["check-config", f],
    ] {
        let o = ehactl(&args, &dir);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(78), "{args:?}: {err}");
        let want = format!("{f}:{line}:");
        assert!(err.contains(&want), "{args:?}: no `{want}` in:\n{err}");
        assert!(
            err.contains(&format!("`{key}`")),
            "{args:?}: no key `{key}` in:\n{err}"
        );
        assert!(err.contains(says), "{args:?}: no `{says}` in:\n{err}");
        assert!(
            !dir.join("out").exists(),
            "{args:?}: wrote outputs for a bad config"
        );
    }
}

/// The paper preset with `edit(text)` applied, and the 1-based line of `needle` in the result.
fn edited(edit: impl Fn(&str) -> String, needle: &str) -> (String, usize) {
    let src = std::fs::read_to_string(common::root().join("config/p1-paper.toml")).unwrap();
    let text = edit(&src);
    let line = text
        .lines()
        .position(|l| l.contains(needle))
        .expect("needle")
        + 1;
    (text, line)
}

#[test]
fn an_unknown_key_is_refused_with_file_line_and_key() {
    let (text, line) = edited(
        |s| s.replace("mass_kg = 440.0", "mass_kgg = 440.0"),
        "mass_kgg",
    );
    assert_refused(
        "unknown",
        &text,
        line,
        "plant.actuator.mass_kgg",
        "unknown field",
    );
}

#[test]
fn a_negative_delta_is_refused_with_file_line_and_key() {
    let (text, line) = edited(
        |s| s.replacen("delta = 4000.0", "delta = -4000.0", 1),
        "delta = -4000.0",
    );
    assert_refused(
        "delta",
        &text,
        line,
        "variants.ahsmo.p_l.delta",
        "must be in [0, 1e18]",
    );
}

#[test]
fn m_max_below_m0_is_refused_with_file_line_and_key() {
    let (text, line) = edited(
        |s| s.replacen("m_max = 1e9", "m_max = 100.0", 1),
        "m_max = 100.0",
    );
    assert_refused(
        "mmax",
        &text,
        line,
        "variants.ahsmo.y.m_max",
        "must be >= m0",
    );
}

#[test]
fn a_substep_that_does_not_divide_the_sample_period_is_refused() {
    let (text, line) = edited(
        |s| s.replace("substep_s = 0.0001", "substep_s = 0.0003"),
        "substep_s",
    );
    assert_refused(
        "substep",
        &text,
        line,
        "plant.substep_s",
        "must divide the sample period",
    );
}

#[test]
fn check_config_prints_the_effective_config() {
    let dir = common::scratch("cli-check");
    let cfg = common::root().join("config/p1-tuned.toml");
    let o = ehactl(&["check-config", cfg.to_str().unwrap()], &dir);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    // Defaults are shown too (the effective config), and it parses back.
    assert!(text.contains("divergence_p_l_pa"), "{text}");
    let back: ehactl::config::observers::ObserverStudyConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, common::preset("p1-tuned.toml"));
}

#[test]
fn sim_closed_loop_writes_summary_trace_and_plot() {
    let dir = common::scratch("cli-closed-loop");
    let cfg = common::root().join("config/rig-study.toml");
    let out = dir.join("out");
    let o = ehactl(
        &[
            "sim",
            "closed-loop",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &dir,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for k in [
        "rms_error_m",
        "peak_error_m",
        "peak_abs_u_v",
        "chattering_v_per_s",
    ] {
        assert!(s["tracking"][k].is_number(), "tracking.{k}");
    }
    for v in ["composite", "paper_mode", "fixed_bl"] {
        assert!(
            s["variants"][v]["sste"].is_number() && s["variants"][v]["ssci"].is_number(),
            "{v}"
        );
    }
    let png = std::fs::read(out.join("closed_loop.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let header = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(header.starts_with("t_s,composite_ref_y_m,composite_y_m"));
}

/// P2's printed ε₁ = 0.5 > ε₂ = 0.15 is refused (docs/maths.md §2.9), naming the line and key.
#[test]
fn p2s_printed_epsilon_order_is_refused() {
    let src = std::fs::read_to_string(common::root().join("config/p2-paper.toml")).unwrap();
    let text = src.replace("eps_m_s3 = [0.15, 0.5]", "eps_m_s3 = [0.5, 0.15]");
    let line = text
        .lines()
        .position(|l| l.contains("eps_m_s3 = [0.5, 0.15]"))
        .unwrap()
        + 1;
    let dir = common::scratch("cli-bad-eps");
    let file = dir.join("eps.toml");
    std::fs::write(&file, text).unwrap();
    let f = file.to_str().unwrap();
    let o = ehactl(&["sim", "closed-loop", "--config", f, "--out", "out"], &dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(78), "{err}");
    assert!(err.contains(&format!("{f}:{line}:")), "{err}");
    assert!(
        err.contains("`variants[4].boundary_layer.eps_m_s3`"),
        "{err}"
    );
    assert!(!dir.join("out").exists());
    let o = ehactl(&["check-config", f], &dir);
    assert_eq!(o.status.code(), Some(78));
}

/// `ehactl check-rt --json`: the report's structure and its exit status, whatever this
/// machine's values are (they are never asserted).
#[test]
fn check_rt_json_has_one_judged_line_per_check_and_a_consistent_exit_status() {
    let dir = common::scratch("cli-check-rt");
    let o = ehactl(&["check-rt", "--json"], &dir);
    let code = o.status.code().expect("exited");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)));
    assert_eq!(
        (r["cpu"].as_u64(), r["priority"].as_u64()),
        (Some(1), Some(80))
    );
    let checks = r["checks"].as_array().unwrap();
    let names: Vec<&str> = checks.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "kernel_preemption",
            "cpu",
            "isolation",
            "irq_affinity",
            "cpu_governor",
            "smt",
            "sched_fifo",
            "memory_lock",
            "dma_latency",
            "rt_throttling",
            "clocksource",
            "rt_threads"
        ]
    );
    let mut counts = std::collections::BTreeMap::new();
    for c in checks {
        let v = c["verdict"].as_str().unwrap();
        assert!(["ok", "warn", "bad"].contains(&v), "{c}");
        assert!(!c["value"].as_str().unwrap().is_empty(), "{c}");
        assert!(!c["reason"].as_str().unwrap().is_empty(), "{c}");
        *counts.entry(v).or_insert(0u64) += 1;
    }
    for v in ["ok", "warn", "bad"] {
        assert_eq!(
            r["counts"][v].as_u64(),
            Some(*counts.get(v).unwrap_or(&0)),
            "{v}"
        );
    }
    let fit = r["fit_for_strict"].as_bool().unwrap();
    assert_eq!(fit, !counts.contains_key("bad"));
    assert_eq!(
        code,
        if fit { 0 } else { 3 },
        "exit status follows the verdict"
    );
}

/// A CPU that is not there is bad (exit 3) on any machine; an impossible priority is refused
/// by the check itself (exit 1) before anything is tried.
#[test]
fn check_rt_judges_the_cpu_asked_for() {
    let dir = common::scratch("cli-check-rt-cpu");
    let o = ehactl(&["check-rt", "--cpu", "1000"], &dir);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let text = String::from_utf8_lossy(&o.stdout);
    let cpu_line = text.lines().find(|l| l.contains(" cpu ")).unwrap();
    assert!(cpu_line.trim_start().starts_with("bad"), "{text}");
    assert!(
        text.lines().last().unwrap().starts_with("verdict: UNFIT"),
        "{text}"
    );

    // A priority outside `rt.fifo_priority`'s range is a usage error, like every number.
    let o = ehactl(&["check-rt", "--priority", "0"], &dir);
    assert_eq!(o.status.code(), Some(64));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--priority") && err.contains("must be in 1..=99"),
        "{err}"
    );
}

/// `sim manipulator` refuses a per-joint array of the wrong length, naming the line and key,
/// and writes nothing.
#[test]
fn sim_manipulator_refuses_a_wrong_number_of_joints() {
    let src = std::fs::read_to_string(common::root().join("config/p3-two-link.toml")).unwrap();
    let text = src.replace("lambda_per_s = [10.0, 10.0]", "lambda_per_s = [10.0]");
    let line = text
        .lines()
        .position(|l| l.contains("lambda_per_s = [10.0]"))
        .unwrap()
        + 1;
    let dir = common::scratch("cli-bad-manipulator");
    let file = dir.join("arm.toml");
    std::fs::write(&file, text).unwrap();
    let f = file.to_str().unwrap();
    let o = ehactl(&["sim", "manipulator", "--config", f, "--out", "out"], &dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(78), "{err}");
    assert!(err.contains(&format!("{f}:{line}:")), "{err}");
    assert!(err.contains("`controller.lambda_per_s`"), "{err}");
    assert!(err.contains("needs one value per joint (2)"), "{err}");
    assert!(!dir.join("out").exists());
}

/// The safety and fault keys of the real-time processes are refused before any service is
/// opened, naming the line and the key: a zero stale threshold, a limit table with max < min, a
/// fault starting before 0, an unknown fault kind; the controller and the plant exit 78.
#[test]
fn bad_safety_and_fault_keys_are_refused_before_any_service() {
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    let cases = [
        (
            "stale",
            "[safety]\nstale_after_cycles = 0\n",
            "stale_after_cycles = 0",
            "`safety.stale_after_cycles`",
        ),
        (
            "limits",
            "[[safety.limits]]\ny_min_m = 0.1\ny_max_m = 0.05\n",
            "y_max_m = 0.05",
            "`safety.limits[0].y_max_m`",
        ),
        (
            "fault-at",
            "[[faults]]\nkind = \"nan\"\nat_s = -1.0\n",
            "at_s = -1.0",
            "`faults[0].at_s`",
        ),
        (
            "fault-kind",
            "[[faults]]\nkind = \"gremlin\"\nat_s = 1.0\n",
            "kind = \"gremlin\"",
            "faults",
        ),
    ];
    for (name, extra, needle, key) in cases {
        let text = format!("{rig}\n{extra}");
        let line = text.lines().position(|l| l.contains(needle)).unwrap() + 1;
        let dir = common::scratch(&format!("cli-bad-safety-{name}"));
        let file = dir.join("rig.toml");
        std::fs::write(&file, &text).unwrap();
        let f = file.to_str().unwrap();
        let prefix = format!("ehactl-bad-{name}-{}", std::process::id());
        for what in ["controller", "plant", "check-config"] {
            let args: Vec<&str> = if what == "check-config" {
                vec!["check-config", f]
            } else {
                vec![what, "--config", f, "--prefix", &prefix, "--out", "out"]
            };
            let o = ehactl(&args, &dir);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(78), "{name} {what}: {err}");
            assert!(
                err.contains(&format!("{f}:{line}:")),
                "{name} {what}: {err}"
            );
            assert!(err.contains(key), "{name} {what}: no {key} in {err}");
            assert!(!dir.join("out").exists(), "{name} {what}: wrote outputs");
        }
    }
    // A malformed --fault is refused by the command line parser (a usage error), naming the
    // form.
    let dir = common::scratch("cli-bad-fault-arg");
    let o = ehactl(&["demo", "--fault", "nan", "--duration", "1s"], &dir);
    assert_eq!(o.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&o.stderr).contains("kind@at"));
}

/// `--help` lists the exit statuses, and it and `--version` exit 0 on stdout.
#[test]
fn help_documents_the_exit_statuses() {
    let dir = common::scratch("cli-help");
    let o = ehactl(&["--help"], &dir);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("Exit status:"), "{text}");
    for (code, what) in ehactl::cli::EXIT_STATUSES {
        let line = format!("{code:>3}  {what}");
        assert!(text.contains(&line), "no `{line}` in:\n{text}");
    }
    let o = ehactl(&["--version"], &dir);
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("ehactl "));
}

/// Arguments the parser refuses exit 64 (`EX_USAGE`), not clap's own 2, and write nothing.
#[test]
fn a_usage_error_exits_64() {
    let dir = common::scratch("cli-usage");
    for args in [
        vec!["no-such-command"],
        vec!["demo", "--duration", "soon"],
        vec!["demo", "--mode", "sometimes"],
        vec!["sim", "observers", "--form", "guess"],
        vec!["bench", "latency", "--rounds", "0"],
        vec!["bench", "latency", "--rate-hz", "50000"],
        vec!["check-config"],
    ] {
        let o = ehactl(&args, &dir);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(64), "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
    }
    // Arguments that parse but do not fit together are usage errors too.
    let o = ehactl(
        &[
            "bench",
            "latency",
            "--duration",
            "3s",
            "--rounds",
            "2",
            "--out",
            "out",
        ],
        &dir,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(64), "{err}");
    assert!(err.contains("per side and round"), "{err}");
    assert!(!dir.join("out").exists());
}

/// A config file that cannot be read is a bad configuration (78), named in the message.
#[test]
fn a_missing_config_file_exits_78() {
    let dir = common::scratch("cli-missing-config");
    for args in [
        vec!["controller", "--config", "missing.toml", "--out", "out"],
        vec![
            "sim",
            "closed-loop",
            "--config",
            "missing.toml",
            "--out",
            "out",
        ],
        vec!["check-config", "missing.toml"],
    ] {
        let o = ehactl(&args, &dir);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(78), "{args:?}: {err}");
        assert!(err.contains("error: bad configuration"), "{args:?}: {err}");
        assert!(err.contains("cannot read missing.toml"), "{args:?}: {err}");
    }
    assert!(!dir.join("out").exists());
}

/// A runtime failure exits 1 with what was being done and why: here the demo's run folder
/// cannot be created, since a file stands where its parent should be.
#[test]
fn a_runtime_failure_exits_1_with_its_cause() {
    let dir = common::scratch("cli-runtime");
    std::fs::write(dir.join("blocker"), "").unwrap();
    let o = ehactl(&["demo", "--duration", "1s", "--out", "blocker/demo"], &dir);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.starts_with("error: creating blocker/demo: "), "{err}");
}

/// A bad value anywhere in a closed-loop file — the reference, `[ipc]`, `[realtime]` and its
/// threads, `[safety]`, `[bridge]`, the faults — is refused by `check-config`, `sim closed-loop`
/// and `controller` alike: exit 78, `file:line:` and the key, before anything starts (no
/// outputs written).
#[test]
fn bad_values_anywhere_are_refused_by_check_config_and_every_command() {
    let rig = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    // (name, text replaced ("" = append), its replacement, the line to find, the key)
    let cases = [
        (
            "ref-nan",
            "amplitude_m = 0.02",
            "amplitude_m = nan",
            "amplitude_m = nan",
            "`reference.parts[1].amplitude_m`",
        ),
        (
            "ref-inf",
            "frequency_hz = 0.5",
            "frequency_hz = inf",
            "frequency_hz = inf",
            "`reference.parts[1].frequency_hz`",
        ),
        (
            "ref-negative",
            "fade_in_s = 1.0",
            "fade_in_s = -1.0",
            "fade_in_s = -1.0",
            "`reference.parts[1].fade_in_s`",
        ),
        (
            "ref-duration",
            "duration_s = 1.0\nprofile",
            "duration_s = 0.0\nprofile",
            "duration_s = 0.0",
            "`reference.parts[0].duration_s`",
        ),
        (
            "telemetry-buffer",
            "",
            "[ipc]\ntelemetry_buffer = 0\n",
            "telemetry_buffer = 0",
            "`ipc.telemetry_buffer`",
        ),
        (
            "telemetry-buffer-huge",
            "",
            "[ipc]\ntelemetry_buffer = 100000000\n",
            "telemetry_buffer = 100000000",
            "`ipc.telemetry_buffer`",
        ),
        (
            "root-path",
            "",
            "[ipc]\nroot_path = \"relative/dir\"\n",
            "root_path = ",
            "`ipc.root_path`",
        ),
        (
            "prefix",
            "",
            "[ipc]\nprefix = \"bad!prefix\"\n",
            "prefix = ",
            "`ipc.prefix`",
        ),
        (
            "cpu",
            "",
            "[realtime.controller]\ncpu = 5000\n",
            "cpu = 5000",
            "`realtime.controller.cpu`",
        ),
        (
            "priority",
            "",
            "[realtime.plant]\nfifo_priority = 0\n",
            "fifo_priority = 0",
            "`realtime.plant.fifo_priority`",
        ),
        (
            "lockstep-timeout",
            "",
            "[realtime]\nlockstep_timeout_s = inf\n",
            "lockstep_timeout_s = inf",
            "`realtime.lockstep_timeout_s`",
        ),
        (
            "prefault",
            "",
            "[realtime.controller]\nprefault_heap_bytes = 1000000000000\n",
            "prefault_heap_bytes",
            "`realtime.controller.prefault_heap_bytes`",
        ),
        (
            "safety",
            "",
            "[safety]\nrearm_blend_s = nan\n",
            "rearm_blend_s = nan",
            "`safety.rearm_blend_s`",
        ),
        (
            "bridge",
            "",
            "[bridge]\ndriver_timeout_ms = inf\n",
            "driver_timeout_ms = inf",
            "`bridge.driver_timeout_ms`",
        ),
        (
            "bridge-cpu",
            "",
            "[bridge.rt]\ncpu = 4096\n",
            "cpu = 4096",
            "`bridge.rt.cpu`",
        ),
        (
            "fault-lockstep",
            "",
            "[realtime]\nmode = \"lockstep\"\n[[faults]]\nkind = \"stop\"\nat_s = 1.0\n",
            "kind = \"stop\"",
            "`faults[0].kind`",
        ),
        (
            "fault-axis",
            "",
            "[[faults]]\nkind = \"nan\"\nat_s = 1.0\naxis = 7\n",
            "axis = 7",
            "`faults[0].axis`",
        ),
    ];
    for (name, from, to, needle, key) in cases {
        let text = if from.is_empty() {
            format!("{rig}\n{to}")
        } else {
            assert!(rig.contains(from), "{name}: `{from}` not in rig.toml");
            rig.replacen(from, to, 1)
        };
        let line = text.lines().position(|l| l.contains(needle)).unwrap() + 1;
        let dir = common::scratch(&format!("cli-bad-any-{name}"));
        let file = dir.join("rig.toml");
        std::fs::write(&file, &text).unwrap();
        let f = file.to_str().unwrap();
        let prefix = format!("ehactl-bad-any-{name}-{}", std::process::id());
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
        ] {
            let o = ehactl(&args, &dir);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(78), "{name} {args:?}: {err}");
            assert!(
                err.contains(&format!("{f}:{line}:")),
                "{name} {args:?}: {err}"
            );
            assert!(err.contains(key), "{name} {args:?}: no {key} in {err}");
            assert!(!dir.join("out").exists(), "{name} {args:?}: wrote outputs");
        }
    }
}

/// `config/rig-6axis.toml` broken in its `[[axis]]` tables, `run.axes` or a fault's axis is
/// refused by `check-config`, `sim closed-loop` and `controller` alike: exit 78, `file:line:`
/// of the offending key and its name — `axis[i].<key>` for a key an axis table sets — and
/// nothing written.
#[test]
fn bad_axis_tables_are_refused_naming_axis_i_and_the_key() {
    let six = std::fs::read_to_string(common::root().join("config/rig-6axis.toml")).unwrap();
    // (name, text replaced ("" = append), its replacement, the n-th line (0-based) holding
    // the needle, the needle, the key)
    let cases = [
        (
            "axis-value",
            "mass_kg = 550.0",
            "mass_kg = -550.0",
            0,
            "mass_kg = -550.0",
            "`axis[2].plant.actuator.mass_kg`",
        ),
        (
            "axis-type",
            "c0_per_s2 = 7.576e4",
            "c0_per_s2 = \"stiff\"",
            0,
            "c0_per_s2 = \"stiff\"",
            // Named at its table for now: see `AT_TABLE` below.
            "`axis[3].controller.surface",
        ),
        (
            "axis-unknown-key",
            "mass_kg = 780.0",
            "mass_kg = 780.0\nmas_kg = 1.0",
            0,
            "mas_kg = 1.0",
            "`axis[4].plant",
        ),
        (
            "axis-unknown-section",
            "[axis.plant.actuator]\nmass_kg = 300.0",
            "[axis.reference]\nkind = \"sine\"\n[axis.plant.actuator]\nmass_kg = 300.0",
            0,
            "[axis.reference]",
            "`axis[1].reference`",
        ),
        (
            "axis-kind",
            "[axis.plant.actuator]\nmass_kg = 900.0",
            "[axis.plant]\nkind = \"p2\"\n[axis.plant.actuator]\nmass_kg = 900.0",
            0,
            "kind = \"p2\"",
            "`axis[5].plant.kind`",
        ),
        (
            "axis-observer",
            "[axis.observer.common.model]\nmass_kg = 660.0",
            "[axis.observer.common.model]\nmass_kg = 660.0\n[axis.observer.y]\nm0 = -1.0",
            0,
            "m0 = -1.0",
            "`axis[3].observer.y.m0`",
        ),
        (
            "more-tables-than-axes",
            "axes = 6",
            "axes = 5",
            5,
            "[[axis]]",
            "`axis[5]`",
        ),
        (
            "axes-too-many",
            "axes = 6",
            "axes = 17",
            0,
            "axes = 17",
            "`run.axes`",
        ),
        (
            "axes-zero",
            "axes = 6",
            "axes = 0",
            0,
            "axes = 0",
            "`run.axes`",
        ),
        (
            "fault-axis",
            "",
            "[[faults]]\nkind = \"nan\"\nat_s = 1.0\naxis = 6\n",
            0,
            "axis = 6",
            "`faults[0].axis`",
        ),
    ];
    // A wrong type inside a tagged table (`controller.surface`, `plant`) or an unknown key in
    // one is named by the table of the [[axis]] table that holds it, at that table's header:
    // the merged table the axis's config is read from has no positions, and serde reads a
    // tagged table as a whole (the shared sections are named at the key itself,
    // tests/config_corpus.rs). Accepted here: the table's name and any line from its header to
    // the key.
    const AT_TABLE: &[&str] = &["axis-type", "axis-unknown-key"];
    for (name, from, to, nth, needle, key) in cases {
        let text = if from.is_empty() {
            format!("{six}\n{to}")
        } else {
            assert!(six.contains(from), "{name}: `{from}` not in rig-6axis.toml");
            six.replacen(from, to, 1)
        };
        let line = text
            .lines()
            .enumerate()
            .filter(|(_, l)| l.starts_with(needle))
            .nth(nth)
            .unwrap_or_else(|| panic!("{name}: no {needle}"))
            .0
            + 1;
        let lines: Vec<usize> = if AT_TABLE.contains(&name) {
            let header = text.lines().take(line).collect::<Vec<_>>();
            let h = header.iter().rposition(|l| l.starts_with('[')).unwrap() + 1;
            (h..=line).collect()
        } else {
            vec![line]
        };
        let dir = common::scratch(&format!("cli-bad-axis-{name}"));
        let file = dir.join("six.toml");
        std::fs::write(&file, &text).unwrap();
        let f = file.to_str().unwrap();
        let prefix = format!("ehactl-bad-axis-{name}-{}", std::process::id());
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
        ] {
            let o = ehactl(&args, &dir);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(78), "{name} {args:?}: {err}");
            assert!(
                lines.iter().any(|l| err.contains(&format!("{f}:{l}:"))),
                "{name} {args:?}: not at line {lines:?}: {err}"
            );
            assert!(err.contains(key), "{name} {args:?}: no {key} in {err}");
            assert!(!dir.join("out").exists(), "{name} {args:?}: wrote outputs");
        }
    }
}
