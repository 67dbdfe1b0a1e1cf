//! Shared setup for the integration tests.
#![allow(dead_code)]

pub mod netns;

use std::path::{Path, PathBuf};

use ehactl::config::observers::ObserverStudyConfig;
use ehactl::model::friction::Friction;
use ehactl::model::p1::{FlowLaw, IsolatorLoad, P1RigParams, SensorNoise};

/// Run `ehactl args…` in `cwd` and collect its output.
pub fn ehactl(args: &[&str], cwd: &Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("ehactl runs")
}

/// Assert a run succeeded, showing its output if not.
pub fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A preset from `config/`, parsed and validated.
pub fn preset(name: &str) -> ObserverStudyConfig {
    let path = root().join("config").join(name);
    ehactl::config::load::<ObserverStudyConfig>(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .0
}

/// P1's nominal plant exactly (eq. 4–5): no friction, dead zone, bias, leakage, load or noise,
/// the paper's flow law. On it the true disturbance φ is zero.
pub fn nominal_plant(base: &P1RigParams) -> P1RigParams {
    P1RigParams {
        friction: Friction::None,
        dead_zone_v: 0.0,
        spool_bias_v: 0.0,
        flow_law: FlowLaw::Paper,
        leakage_m3_per_s_pa: 0.0,
        load: IsolatorLoad::default(),
        noise: SensorNoise {
            y_m: 0.0,
            p_l_pa: 0.0,
            v_e_v: 0.0,
        },
        ..*base
    }
}

/// A fresh, empty scratch directory under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A closed-loop preset from `config/`, parsed and validated.
pub fn closed_loop(name: &str) -> ehactl::config::closed_loop::ClosedLoopConfig {
    let path = root().join("config").join(name);
    ehactl::config::load(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .0
}

/// Every leaf key of a TOML value, dotted (`controller.ndo.eta_per_s`); the tables of an array of
/// tables are walked under the array's name.
pub fn leaf_keys(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaf_keys(&p, v, out);
            }
        }
        toml::Value::Array(a) if a.iter().all(toml::Value::is_table) && !a.is_empty() => {
            for v in a {
                leaf_keys(prefix, v, out);
            }
        }
        _ => out.push(prefix.to_string()),
    }
}

/// `config/bridge.toml` with `bind` and `driver` replaced and `extra` added to `[bridge]`,
/// written into `dir` as `bridge.toml`.
pub fn bridge_config(
    dir: &Path,
    bind: std::net::SocketAddr,
    driver: std::net::SocketAddr,
    extra: &str,
) -> PathBuf {
    let src = std::fs::read_to_string(root().join("config/bridge.toml")).unwrap();
    let mut out = String::new();
    for line in src.lines() {
        if line.starts_with("bind = ") {
            out += &format!("bind = \"{bind}\"\n");
        } else if line.starts_with("driver = ") {
            out += &format!("driver = \"{driver}\"\n");
        } else {
            out += line;
            out.push('\n');
            if line == "[bridge]" {
                out += extra;
            }
        }
    }
    let p = dir.join("bridge.toml");
    std::fs::write(&p, out).unwrap();
    p
}
