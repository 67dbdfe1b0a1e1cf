//! The parameter declarations (`ehactl::config::params`) against everything else that names a
//! parameter: `Default` (through serde), the structs' keys, every preset's keys, and the tables
//! of `docs/config.md`, which are generated from the declarations.
//!
//! After changing a declaration, regenerate the tables with
//! `EHACTL_REGENERATE_DOCS=1 cargo test --release --test config_doc`.

mod common;

use ehactl::config::closed_loop::AXIS_PARAMS;
use ehactl::config::params::{Dflt, path_matches};
use ehactl::config::sections::{render_docs, sections};

/// Every preset, as the effective config (defaults filled in) and as written.
fn presets() -> Vec<(&'static str, toml::Value, toml::Value)> {
    let mut out = Vec::new();
    for name in ["p1-paper.toml", "p1-tuned.toml", "p1-paper-m0.toml"] {
        out.push((name, toml::Value::try_from(common::preset(name)).unwrap()));
    }
    for name in [
        "rig.toml",
        "rig-study.toml",
        "p2-paper.toml",
        "bridge.toml",
        "rig-6axis.toml",
        "rig-4khz.toml",
    ] {
        out.push((
            name,
            toml::Value::try_from(common::closed_loop(name)).unwrap(),
        ));
    }
    for name in ["p3-two-link.toml", "p3-single-link.toml"] {
        let path = common::root().join("config").join(name);
        let (c, _): (ehactl::config::manipulator::ManipulatorConfig, _) =
            ehactl::config::load(&path).unwrap();
        out.push((name, toml::Value::try_from(c).unwrap()));
    }
    out.into_iter()
        .map(|(name, effective)| {
            let text = std::fs::read_to_string(common::root().join("config").join(name)).unwrap();
            (name, effective, toml::from_str(&text).unwrap())
        })
        .collect()
}

/// Two TOML values are the same default (an integer literal equals the same float).
fn same(a: &toml::Value, b: &toml::Value) -> bool {
    use toml::Value::{Array, Float, Integer};
    match (a, b) {
        (Integer(i), Float(f)) | (Float(f), Integer(i)) => *i as f64 == *f,
        (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same(a, b)),
        _ => a == b,
    }
}

#[test]
fn declared_defaults_are_default_and_declared_keys_are_the_structs() {
    for s in sections() {
        let default = (s.default)();
        let table = default
            .as_table()
            .unwrap_or_else(|| panic!("{}: not a table", s.id));
        for p in s.params {
            if let Dflt::Val(text) = p.default {
                let declared: toml::Value = toml::from_str::<toml::Table>(&format!("x = {text}"))
                    .unwrap_or_else(|e| panic!("{}.{}: `{text}`: {e}", s.id, p.key))["x"]
                    .clone();
                let actual = table.get(p.key).unwrap_or_else(|| {
                    panic!("{}: `{}` is declared but not in the struct", s.id, p.key)
                });
                assert!(
                    same(&declared, actual),
                    "{}: `{}` is declared with default {declared} but Default has {actual}",
                    s.id,
                    p.key
                );
            }
        }
        for (k, v) in table {
            if v.is_table() {
                continue; // a section of its own
            }
            assert!(
                s.params.iter().any(|p| p.key == k),
                "{}: the struct has `{k}`, which is not declared",
                s.id
            );
        }
        let mut keys: Vec<_> = s.params.iter().map(|p| p.key).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), s.params.len(), "{}: a key declared twice", s.id);
    }
}

#[test]
fn every_key_of_every_preset_is_declared() {
    let all = sections();
    for (name, effective, written) in presets() {
        for value in [&effective, &written] {
            let mut keys = Vec::new();
            common::leaf_keys("", value, &mut keys);
            assert!(keys.len() > 10, "{name}: {keys:?}");
            for key in keys {
                // A top-level key is a section (an empty one shows as a leaf).
                let Some((table, leaf)) = key.rsplit_once('.') else {
                    continue;
                };
                let declared_in = |table: &str| {
                    all.iter().any(|s| {
                        s.paths.iter().any(|p| path_matches(p, table))
                            && s.params.iter().any(|p| p.key == leaf)
                    })
                };
                // An `[[axis]]` table's keys are those of the shared section it names
                // (`axis.plant.actuator.mass_kg` is `plant.actuator.mass_kg`).
                let in_axis = table.strip_prefix("axis.").is_some_and(|t| {
                    let section = t.split('.').next().unwrap_or(t);
                    AXIS_PARAMS.iter().any(|p| p.key == section) && declared_in(t)
                });
                assert!(
                    declared_in(table) || in_axis,
                    "{name}: `{key}` is not declared"
                );
            }
        }
    }
}

#[test]
fn docs_tables_are_generated_from_the_declarations() {
    let path = common::root().join("docs/config.md");
    let doc = std::fs::read_to_string(&path).unwrap();
    let fresh = render_docs(&doc).unwrap_or_else(|e| panic!("docs/config.md: {e}"));
    if std::env::var_os("EHACTL_REGENERATE_DOCS").is_some() {
        std::fs::write(&path, &fresh).unwrap();
        return;
    }
    if fresh != doc {
        let line = doc
            .lines()
            .zip(fresh.lines())
            .position(|(a, b)| a != b)
            .map_or(doc.lines().count().min(fresh.lines().count()), |i| i)
            + 1;
        panic!(
            "docs/config.md's parameter tables are out of date from line {line}; regenerate them \
             with `EHACTL_REGENERATE_DOCS=1 cargo test --release --test config_doc`"
        );
    }
}

#[test]
fn every_effective_key_is_documented() {
    let doc = std::fs::read_to_string(common::root().join("docs/config.md")).unwrap();
    for (preset, value, _) in presets() {
        let mut keys = Vec::new();
        common::leaf_keys("", &value, &mut keys);
        assert!(keys.len() > 10, "{preset}: {keys:?}");
        for key in keys {
            let leaf = key.rsplit('.').next().unwrap();
            assert!(
                doc.contains(&format!("`{leaf}`")),
                "{preset}: `{key}` is not in docs/config.md"
            );
        }
    }
}
