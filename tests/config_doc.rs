//! `docs/config.md` lists every key of the effective config (parameters are declared once in
//! code and documented in one place; this keeps the two from drifting apart).

mod common;

fn leaf_keys(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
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

#[test]
fn every_effective_key_is_documented() {
    let doc = std::fs::read_to_string(common::root().join("docs/config.md")).unwrap();
    for preset in [
        "p1-paper.toml",
        "p1-tuned.toml",
        "rig.toml",
        "rig-study.toml",
        "p2-paper.toml",
    ] {
        let value = if preset.starts_with("p1-") {
            toml::Value::try_from(common::preset(preset)).unwrap()
        } else {
            toml::Value::try_from(common::closed_loop(preset)).unwrap()
        };
        let mut keys = Vec::new();
        leaf_keys("", &value, &mut keys);
        assert!(keys.len() > 30, "{preset}: {keys:?}");
        for key in keys {
            let leaf = key.rsplit('.').next().unwrap();
            assert!(
                doc.contains(&format!("`{leaf}`")),
                "{preset}: `{key}` is not in docs/config.md"
            );
        }
    }
}
