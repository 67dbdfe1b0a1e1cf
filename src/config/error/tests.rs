use super::*;
use serde::Deserialize;

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Plant {
    mass_kg: f64,
    #[serde(default)]
    damping: f64,
}

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Segment {
    t_s: f64,
    #[serde(default = "one")]
    gain: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Axis {
    delta: f64,
    #[serde(default = "one")]
    gain: f64,
}

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Observer {
    x: Axis,
    y: Axis,
}

#[derive(Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
struct Cfg {
    name: String,
    plant: Plant,
    #[serde(default)]
    segments: Vec<Segment>,
    #[serde(default)]
    nu: Vec<f64>,
    #[serde(default)]
    observers: std::collections::BTreeMap<String, Observer>,
}

fn file() -> &'static Path {
    Path::new("rig.toml")
}

fn one_err(src: &str) -> ConfigError {
    let errs = parse_str::<Cfg>(file(), src).expect_err("expected an error");
    assert_eq!(errs.len(), 1, "{errs}");
    errs.0.into_iter().next().unwrap()
}

const GOOD: &str = r#"name = "rig"

[plant]
mass_kg = 3.0

[[segments]]
t_s = 1.0

[[segments]]
t_s = 2.0
gain = 0.5

[observers.aplus.x]
delta = 0.1
[observers.aplus.y]
delta = -1
"#;

#[test]
fn parses_good_config() {
    let cfg: Cfg = parse_str(file(), GOOD).unwrap();
    assert_eq!(cfg.plant.mass_kg, 3.0);
    assert_eq!(cfg.segments.len(), 2);
    assert_eq!(cfg.observers["aplus"].y.delta, -1.0);
}

#[test]
fn unknown_key_nested() {
    let e = one_err("name = \"x\"\n[plant]\nmass_kgg = 3\n");
    assert_eq!(e.key, "plant.mass_kgg");
    assert_eq!((e.line, e.column), (3, 1));
    assert_eq!(
        e.message,
        "unknown field `mass_kgg`, expected `mass_kg` or `damping`"
    );
    assert_eq!(
        e.to_string(),
        "rig.toml:3:1: key `plant.mass_kgg`: unknown field `mass_kgg`, \
             expected `mass_kg` or `damping`"
    );
}

#[test]
fn unknown_key_spec_example() {
    // The brief's example: `[plant]` then `mass_kgg = 3` is on line 2.
    let e = one_err("[plant]\nmass_kgg = 3\n");
    assert_eq!(e.key, "plant.mass_kgg");
    assert_eq!(e.line, 2);
}

#[test]
fn unknown_key_top_level() {
    let e = one_err("name = \"x\"\nnmae = 1\n[plant]\nmass_kg = 1\n");
    assert_eq!(e.key, "nmae");
    assert_eq!((e.line, e.column), (2, 1));
    assert!(
        e.message
            .starts_with("unknown field `nmae`, expected one of")
    );
    assert!(e.message.contains("`plant`"));
}

#[test]
fn unknown_key_deep_and_in_array_of_tables() {
    let src = "name='x'\nplant.mass_kg=1\n[observers.aplus.y]\ndelta=1\ndelat=2\n";
    let e = one_err(src);
    assert_eq!(e.key, "observers.aplus.y.delat");
    assert_eq!(e.line, 5);

    let src = "name='x'\nplant.mass_kg=1\n[[segments]]\nt_s=1\n[[segments]]\nts=1\n";
    let e = one_err(src);
    assert_eq!(e.key, "segments[1].ts");
    assert_eq!(e.line, 6);
}

#[test]
fn unknown_quoted_and_unicode_keys() {
    let e = one_err("name='é'\n[plant]\nmass_kg=1\n\"mass.kg\" = 2\n");
    assert_eq!(e.key, "plant.\"mass.kg\"");
    assert_eq!(e.line, 4);
    let e = one_err("name='x'\n[plant]\nmass_kg=1\nмасса = 2\n");
    assert_eq!(e.key, "plant.масса");
    assert_eq!((e.line, e.column), (4, 1));
    let e = one_err("name='x'\n[plant]\nmass_kg=1\n\"\" = 2\n");
    assert_eq!(e.key, "plant.\"\"");
}

#[test]
fn wrong_type() {
    let e = one_err("name = \"x\"\n[plant]\nmass_kg = \"3\"\n");
    assert_eq!(e.key, "plant.mass_kg");
    assert_eq!((e.line, e.column), (3, 11));
    assert_eq!(e.message, "invalid type: string \"3\", expected f64");

    let e = one_err("name = 'x'\nplant = { mass_kg = 1 }\nnu = [3, 1.5, true]\n");
    assert_eq!(e.key, "nu[2]");
    assert_eq!((e.line, e.column), (3, 15));

    let e = one_err("name='x'\nplant.mass_kg=1\n[[segments]]\nt_s=1\n[[segments]]\nt_s='a'\n");
    assert_eq!(e.key, "segments[1].t_s");
    assert_eq!(e.line, 6);
}

#[test]
fn missing_required_field() {
    let e = one_err("name = \"x\"\n\n[plant]\ndamping = 3.0\n");
    assert_eq!(e.key, "plant.mass_kg");
    assert_eq!((e.line, e.column), (3, 1));
    assert_eq!(e.message, "missing field `mass_kg`");

    let e = one_err("[plant]\nmass_kg = 1\n");
    assert_eq!(e.key, "name");
    assert_eq!((e.line, e.column), (1, 1));

    let e = one_err("name='x'\nplant = { damping = 1 }\n");
    assert_eq!(e.key, "plant.mass_kg");
    assert_eq!(e.line, 2);

    let e = one_err("name='x'\nplant.mass_kg=1\n[[segments]]\nt_s=1\n[[segments]]\ngain=2\n");
    assert_eq!(e.key, "segments[1].t_s");
    assert_eq!(e.line, 5);
}

#[test]
fn syntax_errors_have_position_and_key() {
    let e = one_err("name = \"x\"\n[plant]\nmass_kg = 3 4\n");
    assert_eq!(e.key, "plant.mass_kg");
    assert_eq!((e.line, e.column), (3, 11));
    assert!(e.message.starts_with("syntax error: "), "{}", e.message);
    assert!(!e.message.contains('\n'));

    let e = one_err("name = \"x\"\n[plant\nmass_kg = 3\n");
    assert_eq!(e.line, 2);
    assert_eq!(e.key, "plant");

    let e = one_err("name = \"x\"\nnu = [1, 2]\nnu = 3\n");
    assert_eq!(e.key, "nu");
    assert_eq!((e.line, e.column), (3, 1));
    assert_eq!(e.message, "syntax error: duplicate key");

    let e = one_err("name = \"x\"\nnu = [\n  1,\n  2 3,\n]\n");
    assert_eq!(e.key, "nu[1]");
    assert_eq!(e.line, 4);

    let e = one_err("[observers.a.y]\ndelta = = 1\n");
    assert_eq!(e.key, "observers.a.y.delta");
    assert_eq!(e.line, 2);
}

#[test]
fn several_syntax_errors_are_all_reported() {
    let src = "name = \"x\"\n[plant]\nmass_kg = 3 4\n[q]\ny = @\n";
    let errs = parse_str::<Cfg>(file(), src).unwrap_err();
    assert_eq!(errs.len(), 2, "{errs}");
    let keys: Vec<_> = errs.iter().map(|e| (e.key.as_str(), e.line)).collect();
    assert_eq!(keys, [("plant.mass_kg", 3), ("q.y", 5)]);
    assert_eq!(errs.to_string().lines().count(), 2);
}

#[test]
fn locate_headers_and_keys() {
    let src = "name = 1\n[a.b]\nc = 1\n\n[a]\nz = 2\n";
    assert_eq!(locate(src, "name"), Some((1, 1)));
    assert_eq!(locate(src, "a.b"), Some((2, 4)));
    assert_eq!(locate(src, "a.b.c"), Some((3, 1)));
    assert_eq!(locate(src, "a"), Some((5, 2)));
    assert_eq!(locate(src, "a.z"), Some((6, 1)));
}

#[test]
fn locate_dotted_keys() {
    let src = "x = 0\nb.c = 1\n  b.d.e = 2\n";
    assert_eq!(locate(src, "b"), Some((2, 1)));
    assert_eq!(locate(src, "b.c"), Some((2, 3)));
    assert_eq!(locate(src, "b.d.e"), Some((3, 7)));
}

#[test]
fn locate_inline_tables() {
    let src = "x = 0\nb = { c = 1, d = { e = 2 } }\n";
    assert_eq!(locate(src, "b"), Some((2, 1)));
    assert_eq!(locate(src, "b.c"), Some((2, 7)));
    assert_eq!(locate(src, "b.d.e"), Some((2, 20)));
}

#[test]
fn locate_arrays_of_tables() {
    let src = "[[segments]]\nt_s = 1\n[[segments]]\nt_s = 2\n[[segments]]\n  t_s = 3\n";
    assert_eq!(locate(src, "segments"), Some((1, 3)));
    assert_eq!(locate(src, "segments[0].t_s"), Some((2, 1)));
    assert_eq!(locate(src, "segments[2]"), Some((5, 1)));
    assert_eq!(locate(src, "segments[2].t_s"), Some((6, 3)));
    // Absent element: falls back to the array's key.
    assert_eq!(locate(src, "segments[7].t_s"), Some((1, 3)));
}

#[test]
fn locate_array_elements() {
    let src = "a = 1\nnu = [3, 1.5]\nm = [[1, 2], [3, 4]]\n";
    assert_eq!(locate(src, "nu"), Some((2, 1)));
    assert_eq!(locate(src, "nu[0]"), Some((2, 7)));
    assert_eq!(locate(src, "nu[1]"), Some((2, 10)));
    assert_eq!(locate(src, "m[1][0]"), Some((3, 15)));
    assert_eq!(locate(src, "nu[5]"), Some((2, 1)));
}

#[test]
fn locate_quoted_and_unicode_keys() {
    let src = "\"a.b\" = 1\n[t]\n'lit key' = 2\nключ = 3\n\"x\\\"y\" = 4\n";
    assert_eq!(locate(src, "\"a.b\""), Some((1, 1)));
    assert_eq!(locate(src, "a.b"), None);
    assert_eq!(locate(src, "t.\"lit key\""), Some((3, 1)));
    assert_eq!(locate(src, "t.'lit key'"), Some((3, 1)));
    assert_eq!(locate(src, "t.ключ"), Some((4, 1)));
    assert_eq!(locate(src, "t.\"x\\\"y\""), Some((5, 1)));
    // Columns count chars, not bytes.
    assert_eq!(locate("é = { ü = 1 }", "é.ü"), Some((1, 7)));
}

#[test]
fn locate_missing_keys_fall_back_to_ancestor() {
    let src = "[plant]\nmass_kg = 1\n\n[observers.aplus.y]\ndelta = 1\n";
    assert_eq!(locate(src, "plant.damping"), Some((1, 2)));
    assert_eq!(locate(src, "observers.aplus.y.gain"), Some((4, 18)));
    assert_eq!(locate(src, "observers.bminus.y"), Some((4, 2)));
    assert_eq!(locate(src, "nothing.here"), None);
    assert_eq!(locate(src, "plant.mass_kg.deeper"), Some((2, 1)));
    assert_eq!(locate(src, ""), None);
}

#[test]
fn validator_scopes_and_positions() {
    let cfg: Cfg = parse_str(file(), GOOD).unwrap();
    let mut v = Validator::new();
    v.positive("plant.mass_kg", cfg.plant.mass_kg);
    {
        let mut obs = v.scope("observers");
        for (name, o) in &cfg.observers {
            let mut o_scope = obs.scope(name);
            o_scope.scope("x").positive("delta", o.x.delta);
            o_scope.scope("y").positive("delta", o.y.delta);
        }
    }
    let errs = v.finish(file(), GOOD).unwrap_err();
    assert_eq!(errs.len(), 1, "{errs}");
    let e = &errs.0[0];
    assert_eq!(e.key, "observers.aplus.y.delta");
    assert_eq!((e.line, e.column), (16, 1));
    assert_eq!(e.message, "must be > 0 (got -1)");
    assert_eq!(
        e.to_string(),
        "rig.toml:16:1: key `observers.aplus.y.delta`: must be > 0 (got -1)"
    );
}

#[test]
fn validator_defaulted_key_reports_ancestor() {
    let cfg: Cfg = parse_str(file(), GOOD).unwrap();
    let mut v = Validator::new();
    // `gain` of segment 0 and of observers.aplus.y were defaulted.
    for (i, s) in cfg.segments.iter().enumerate() {
        v.scope(&format!("segments[{i}]"))
            .in_range("gain", s.gain, 0.0, 0.75);
    }
    v.scope("observers.aplus.y")
        .check("gain", false, "gain must differ from x.gain");
    v.non_negative("plant.damping", -0.0003);
    let errs = v.finish(file(), GOOD).unwrap_err();
    let got: Vec<_> = errs
        .iter()
        .map(|e| (e.key.as_str(), e.line, e.column, e.message.as_str()))
        .collect();
    assert_eq!(
        got,
        [
            (
                "segments[0].gain",
                6,
                1,
                "must be in [0, 0.75] (got 1) (value from the default)"
            ),
            (
                "observers.aplus.y.gain",
                15,
                18,
                "gain must differ from x.gain (value from the default)"
            ),
            (
                "plant.damping",
                3,
                2,
                "must be >= 0 (got -0.0003) (value from the default)"
            ),
        ]
    );
}

#[test]
fn validator_unknown_key_goes_to_line_one() {
    let mut v = Validator::new();
    v.finite("nowhere.x", f64::NAN);
    v.check("bad[path", false, "oops");
    let errs = v.finish(file(), "a = 1\n").unwrap_err();
    assert_eq!((errs.0[0].line, errs.0[0].column), (1, 1));
    assert_eq!(
        errs.0[0].message,
        "must be finite (got NaN) (value from the default)"
    );
    assert_eq!((errs.0[1].line, errs.0[1].column), (1, 1));
}

#[test]
fn validator_ok_and_messages() {
    let mut v = Validator::new();
    v.positive("a", 1.0);
    v.non_negative("a", 0.0);
    v.in_range("a", 1.0, 1.0, 2.0);
    v.finite("a", -3.5);
    v.check("a", true, "never");
    assert!(v.is_empty());
    assert_eq!(v.finish(file(), ""), Ok(()));

    let mut v = Validator::new();
    v.positive("a", 0.0);
    v.positive("b", f64::INFINITY);
    v.positive("c", -1e-8);
    v.in_range("d", 1e8, -1.0, 2.5e6);
    v.in_range("e", f64::NAN, 0.0, 1.0);
    let errs = v.finish(file(), "a = 0\nb = inf\nc = -1e-8\nd = 1e8\ne = nan\n");
    let msgs: Vec<_> = errs.unwrap_err().into_iter().map(|e| e.message).collect();
    assert_eq!(
        msgs,
        [
            "must be > 0 (got 0)",
            "must be finite and > 0 (got inf)",
            "must be > 0 (got -1e-8)",
            "must be in [-1, 2.5e6] (got 1e8)",
            "must be in [0, 1] (got NaN)",
        ]
    );
}

#[test]
fn scope_joins_indices() {
    let mut v = Validator::new();
    v.scope("segments").scope("[2]").check("t_s", false, "x");
    v.scope("").check("top", false, "x");
    v.scope("a").check("", false, "x");
    let keys: Vec<_> = v.entries.iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(keys, ["segments[2].t_s", "top", "a"]);
}

#[test]
fn path_round_trip() {
    let paths = [
        vec![Seg::Key("a".into()), Seg::Key("b".into())],
        vec![
            Seg::Key("seg".into()),
            Seg::Index(2),
            Seg::Key("t_s".into()),
        ],
        vec![Seg::Key("a.b".into()), Seg::Key("".into())],
        vec![Seg::Key("q\"\\\n".into()), Seg::Key("ключ".into())],
        vec![Seg::Key("m".into()), Seg::Index(0), Seg::Index(1)],
    ];
    for p in paths {
        assert_eq!(
            parse_path(&fmt_path(&p)),
            Some(p.clone()),
            "{}",
            fmt_path(&p)
        );
    }
    for bad in [
        "a..b", ".a", "a.", "a[", "a[x]", "a]", "\"open", "a[1]b", "[0]",
    ] {
        assert_eq!(parse_path(bad), None, "{bad}");
    }
}

#[test]
fn load_reads_files_and_reports_read_errors() {
    let dir = std::env::temp_dir().join(format!("cfgerr-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.toml");
    std::fs::write(&good, GOOD).unwrap();
    let (cfg, src): (Cfg, String) = load(&good).unwrap();
    assert_eq!(cfg.name, "rig");
    assert_eq!(src, GOOD);

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[plant]\nmass_kgg = 1\n").unwrap();
    match load::<Cfg>(&bad) {
        Err(LoadError::Invalid(errs)) => {
            assert_eq!(errs.0[0].file, bad);
            assert!(
                errs.to_string()
                    .contains("bad.toml:2:1: key `plant.mass_kgg`")
            );
        }
        other => panic!("unexpected {other:?}"),
    }

    let missing = dir.join("missing.toml");
    let err = load::<Cfg>(&missing).unwrap_err();
    assert!(matches!(err, LoadError::Read { .. }));
    assert!(err.to_string().starts_with("cannot read "), "{err}");
    assert!(std::error::Error::source(&err).is_some());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn fuzz_by_hand_never_panics() {
    let mut inputs: Vec<String> = [
        "",
        "\n\n\n",
        "\u{feff}",
        "\u{feff}name = 'x'\nplant.mass_kg = 1 1",
        "@@@",
        "[",
        "[[",
        "]]",
        "=",
        "= 1",
        "a =",
        "a = \"unterminated",
        "a = '''\nmulti\n",
        "\"a.b\" = 1",
        "'' = 1\n\"\" = 2",
        "[\"a.b\".c]\nd = 1",
        "ключ = 'значение'\n[таблица]\nx = 1",
        "a = { b = 1, b = 2 }",
        "a = [1, 2,, 3]",
        "a = [[1], {x=1}]\n[[a]]",
        "[a]\n[a]",
        "a.b = 1\n[a]\n",
        "x = 1\0",
        "x = \"\\uD800\"",
        "🦀 = 1",
        "\"🦀\" = 1\n[[\"🦀🦀\"]]\n",
        "a = 1\r\nb = 2\r\nc = @\r\n",
        "\t\t[ t ]\n\t k . \"l\" = 1 2",
        "name = 1979-05-27T07:32:00Z\nplant = 3",
        "nu = [1, 2]\nnu[0] = 3",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    inputs.push("[a]\n".repeat(500));
    inputs.push(format!("x = {}1{}", "[".repeat(200), "]".repeat(200)));
    inputs.push(format!("{} = 1", vec!["k"; 2000].join(".")));
    let keys = [
        "",
        ".",
        "a",
        "a.b",
        "\"a.b\"",
        "a[0]",
        "a[999999999999999999999999]",
        "[",
        "]",
        "ключ",
        "🦀",
        "a..b",
        "\"",
        "'",
        "a.'b",
        "x[0][0][0]",
        "name.x",
    ];
    for src in &inputs {
        let _ = parse_str::<Cfg>(file(), src);
        let _ = parse_str::<toml::Table>(file(), src);
        for key in keys {
            if let Some((line, col)) = locate(src, key) {
                assert!(line >= 1 && col >= 1);
            }
            let mut v = Validator::new();
            v.check(key, false, "m");
            v.scope(key).positive(key, -1.0);
            let _ = v.finish(file(), src);
        }
        // Every char boundary of the source, as an error offset.
        let (tree, _) = DeTable::parse_recoverable(src);
        let nodes = collect_nodes(src, tree.get_ref());
        for off in 0..=src.len() + 1 {
            let _ = line_col(src, off);
            let _ = syntax_key(src, &nodes, off);
        }
    }
}

#[test]
fn numbers_print_naturally() {
    assert_eq!(fmt_num(-1.0), "-1");
    assert_eq!(fmt_num(0.0003), "0.0003");
    assert_eq!(fmt_num(1e8), "1e8");
    assert_eq!(fmt_num(2.5), "2.5");
    assert_eq!(fmt_num(0.0), "0");
    assert_eq!(fmt_num(123456.0), "123456");
    assert_eq!(fmt_num(-3e-7), "-3e-7");
    assert_eq!(fmt_num(f64::NEG_INFINITY), "-inf");
}

#[test]
fn config_errors_display_one_per_line() {
    let e = |line| ConfigError {
        file: PathBuf::from("a.toml"),
        line,
        column: 2,
        key: "k".into(),
        message: "m".into(),
    };
    let errs = ConfigErrors(vec![e(1), e(2)]);
    assert_eq!(
        errs.to_string(),
        "a.toml:1:2: key `k`: m\na.toml:2:2: key `k`: m"
    );
    let load: LoadError = errs.clone().into();
    assert_eq!(load.to_string(), errs.to_string());
    assert_eq!(errs.iter().count(), 2);
    assert!(!errs.is_empty());
}
