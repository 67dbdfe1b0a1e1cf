//! `docs/config.md` lists every key of the effective config (parameters are declared once in
//! code and documented in one place; this keeps the two from drifting apart).

mod common;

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
        common::leaf_keys("", &value, &mut keys);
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
