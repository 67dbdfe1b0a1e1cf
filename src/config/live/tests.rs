//! `[axis.]key=value` parsing, the checks of a live change on the rig's config (each refusal
//! class, atomicity, one axis alone, the shared reference) and the `[[schedule]]`'s order.

use std::path::{Path, PathBuf};

use super::*;
use crate::control::smc::BoundaryLayer;

/// `config/rig.toml`, the config the controller embeds.
const RIG: &str = include_str!("../../../config/rig.toml");

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

fn rig() -> ClosedLoopConfig {
    super::super::from_str(Path::new("rig.toml"), RIG).expect("config/rig.toml loads")
}

/// The rig's set with four axes (the axis-qualified tests change axes 2 and 3).
fn live() -> LiveConfig {
    let mut cfg = rig();
    cfg.run.axes = 4;
    LiveConfig::new(&cfg, Path::new("rig.toml"), &config_dir()).unwrap()
}

fn asg(text: &str) -> Vec<Assignment> {
    parse_assignments(text).unwrap_or_else(|e| panic!("{text:?}: {e}"))
}

/// The class `text` is refused with (parsed, then prepared on the rig's set).
fn refusal(l: &LiveConfig, text: &str) -> ParamRefusal {
    let set = match parse_assignments(text) {
        Ok(s) => s,
        Err(e) => return e.class,
    };
    match l.prepare(&set) {
        Ok(p) => panic!("{text:?} was accepted: {:?}", p.entries),
        Err(e) => {
            assert!(!e.reason.is_empty(), "{text:?}: a reason");
            e.class
        }
    }
}

fn value(l: &LiveConfig, name: &str) -> String {
    let es = l.get(&[name.to_string()]).unwrap();
    assert_eq!(es.len(), 1, "{name}");
    es[0].value.clone()
}

/// `parse_value`'s text of a float, as `get` prints it.
fn text(v: f64) -> String {
    value_text(&toml::Value::Float(v))
}

// ---- parse_assignments ----

#[test]
fn a_line_without_an_equals_sign_is_malformed() {
    let e = parse_assignments("controller.k_per_s 15").unwrap_err();
    assert_eq!(e.class, ParamRefusal::Malformed);
    assert!(e.reason.contains("controller.k_per_s 15"), "{}", e.reason);
}

#[test]
fn a_value_that_is_not_toml_is_malformed() {
    for bad in [
        "controller.k_per_s=fifteen",
        "controller.k_per_s=",
        "controller.k_per_s=[1.0,",
        "controller.k_per_s=1.0 2.0",
    ] {
        let e = parse_assignments(bad).unwrap_err();
        assert_eq!(e.class, ParamRefusal::Malformed, "{bad}");
    }
}

#[test]
fn a_key_given_twice_is_malformed_but_the_same_key_on_another_axis_is_not() {
    let e = parse_assignments("controller.k_per_s=15\n controller.k_per_s = 16").unwrap_err();
    assert_eq!(e.class, ParamRefusal::Malformed);
    assert!(e.reason.contains("twice"), "{}", e.reason);
    let e = parse_assignments("1.controller.k_per_s=15\n1.controller.k_per_s=16").unwrap_err();
    assert_eq!(e.class, ParamRefusal::Malformed);
    let two = asg("controller.k_per_s=15\n1.controller.k_per_s=16");
    assert_eq!(two.len(), 2);
    assert_eq!((two[0].axis, two[1].axis), (None, Some(1)));
}

#[test]
fn nothing_to_set_is_malformed() {
    for empty in ["", "   ", "\n\n", "# only a comment\n   \n"] {
        let e = parse_assignments(empty).unwrap_err();
        assert_eq!(e.class, ParamRefusal::Malformed, "{empty:?}");
    }
    let e = split_axis("  ").unwrap_err();
    assert_eq!(e.class, ParamRefusal::Malformed);
}

#[test]
fn blank_lines_and_comments_are_skipped_and_values_are_toml() {
    let a = asg(
        "# gains\n controller.k_per_s = 15 \n\ncontroller.boundary_layer.phi_m_s2=[200.0, 300.0, 450.0]\n",
    );
    assert_eq!(a.len(), 2);
    assert_eq!(a[0].axis, None);
    assert_eq!(a[0].key, "controller.k_per_s");
    assert_eq!(a[0].value, toml::Value::Integer(15));
    assert_eq!(a[1].key, "controller.boundary_layer.phi_m_s2");
    assert_eq!(
        a[1].value,
        toml::Value::Array(vec![200.0.into(), 300.0.into(), 450.0.into()])
    );
}

#[test]
fn a_leading_axis_number_names_one_axis() {
    let a = asg("2.controller.k_per_s=15.5");
    assert_eq!(a.len(), 1);
    assert_eq!(a[0].axis, Some(2));
    assert_eq!(a[0].key, "controller.k_per_s");
    assert_eq!(a[0].value, toml::Value::Float(15.5));
    assert_eq!(a[0].name(), "2.controller.k_per_s");
    let a = asg("0.observer.y.k_a_per_s=6e5");
    assert_eq!(
        (a[0].axis, a[0].key.as_str()),
        (Some(0), "observer.y.k_a_per_s")
    );
    // A component that is not all digits is part of the key.
    let a = asg("2a.controller.k_per_s=1");
    assert_eq!(
        (a[0].axis, a[0].key.as_str()),
        (None, "2a.controller.k_per_s")
    );
}

#[test]
fn an_axis_at_or_above_max_axes_is_an_unknown_key() {
    for bad in [
        format!("{MAX_AXES}.controller.k_per_s=15"),
        "17.controller.k_per_s=15".to_string(),
        "99999999999999999999999.controller.k_per_s=15".to_string(),
    ] {
        let e = parse_assignments(&bad).unwrap_err();
        assert_eq!(e.class, ParamRefusal::UnknownKey, "{bad}");
    }
    let last = format!("{}.controller.k_per_s=15", MAX_AXES - 1);
    assert_eq!(asg(&last)[0].axis, Some(MAX_AXES - 1));
}

// ---- LiveConfig::prepare: the refusal classes ----

#[test]
fn an_unknown_key_is_refused_as_unknown_key() {
    let l = live();
    for bad in [
        "controller.k_per_ss=15",
        "controller.no_such.k_per_s=15",
        "no_such_section.x=1",
        "observer.q.k_a_per_s=1.0",
        "reference.parts[7].amplitude_m=0.01",
    ] {
        assert_eq!(refusal(&l, bad), ParamRefusal::UnknownKey, "{bad}");
    }
}

#[test]
fn a_value_outside_its_declared_range_is_refused_as_out_of_range() {
    let l = live();
    for bad in [
        "controller.k_per_s=-1.0",
        "controller.k_per_s=2e7",
        "controller.eta_m_s3=0.0",
        "controller.boundary_layer.phi_m_s2=[200.0, -300.0, 400.0]",
        "observer.y.k_a_per_s=-5.0",
        "reference.parts[1].amplitude_m=2000.0",
    ] {
        assert_eq!(refusal(&l, bad), ParamRefusal::OutOfRange, "{bad}");
    }
}

#[test]
fn a_key_that_may_not_change_while_running_is_refused_as_not_live() {
    let l = live();
    for bad in [
        "run.sample_period_s=0.002",
        "realtime.mode=\"timer\"",
        "controller.u_max_v=5.0",
        "plant.actuator.mass_kg=500.0",
    ] {
        assert_eq!(refusal(&l, bad), ParamRefusal::NotLive, "{bad}");
    }
}

#[test]
fn a_broken_rule_between_fields_is_refused_as_cross_field() {
    let l = live();
    for bad in [
        // ε₁ < ε₂ is required.
        "controller.boundary_layer.eps_m_s3=[600.0, 500.0]",
        // M_max ≥ M(0) = 70.
        "observer.y.m_max=50.0",
        // φ₁ < φ₂ < φ₃.
        "controller.boundary_layer.phi_m_s2=[400.0, 300.0, 200.0]",
    ] {
        assert_eq!(refusal(&l, bad), ParamRefusal::CrossField, "{bad}");
    }
    // The same rule on one axis only.
    assert_eq!(
        refusal(&l, "3.observer.y.m_max=50.0"),
        ParamRefusal::CrossField
    );
}

#[test]
fn a_reference_key_with_an_axis_is_refused() {
    let l = live();
    for bad in [
        "1.reference.parts[1].amplitude_m=0.03",
        "0.reference.parts[1].frequency_hz=1.0",
    ] {
        assert_eq!(refusal(&l, bad), ParamRefusal::UnknownKey, "{bad}");
    }
}

// ---- atomicity ----

#[test]
fn a_good_key_with_a_bad_one_is_refused_whole_and_nothing_changes() {
    let mut l = live();
    let before = l.entries(&[]);
    for bad in [
        "controller.k_per_s=15\ncontroller.eta_m_s3=-1.0",
        "controller.k_per_s=15\ncontroller.no_such=1.0",
        "controller.k_per_s=15\nrun.sample_period_s=0.002",
        "controller.k_per_s=15\ncontroller.boundary_layer.eps_m_s3=[600.0, 500.0]",
        "controller.k_per_s=15\n2.observer.y.m_max=50.0",
        "controller.k_per_s=15\n1.reference.parts[1].amplitude_m=0.03",
    ] {
        refusal(&l, bad);
        assert_eq!(
            l.entries(&[]),
            before,
            "{bad}: the set in force is unchanged"
        );
        assert_eq!(value(&l, "controller.k_per_s"), text(10.0), "{bad}");
        assert_eq!(l.version(), 0);
    }
    // A refused set leaves nothing behind for the next one either: the good key alone is
    // prepared against the original values.
    let p = l.prepare(&asg("controller.k_per_s=15")).unwrap();
    assert_eq!(p.entries.len(), 1);
    assert_eq!(p.entries[0].old, text(10.0));
    l.commit(p, 1);
    assert_eq!(value(&l, "controller.eta_m_s3"), text(300.0));
}

#[test]
fn a_good_multi_key_set_changes_every_key_on_every_axis() {
    let mut l = live();
    let cfg = rig();
    let p = l
        .prepare(&asg("controller.k_per_s=15.0\ncontroller.eta_m_s3=350.0"))
        .unwrap();
    let c = &p.change;
    assert_eq!(c.base_version, 0);
    assert_eq!(c.axes_changed, (1 << MAX_AXES) - 1, "every axis");
    for i in 0..MAX_AXES {
        assert_eq!(c.smc[i].k_per_s, 15.0, "axis {i}");
        assert_eq!(c.smc[i].eta_m_s3, 350.0, "axis {i}");
        assert_eq!(c.smc[i].ndo_gain_per_s, cfg.controller.ndo_gain_per_s);
        assert_eq!(c.observer[i], cfg.observer_params().unwrap());
    }
    assert!(c.reference.is_none(), "the reference does not change");
    assert_eq!(c.at_seq, 0);
    assert_eq!(
        p.entries,
        vec![
            ChangeEntry {
                key: "controller.k_per_s".into(),
                axis: None,
                old: text(10.0),
                new: text(15.0),
            },
            ChangeEntry {
                key: "controller.eta_m_s3".into(),
                axis: None,
                old: text(300.0),
                new: text(350.0),
            },
        ]
    );
    // The ramp rule: [live]'s max_step_v, the keys' ramp (0.2 s), [live]'s max_ramp_s.
    let dt = cfg.run.sample_period_s;
    assert_eq!(c.rule.max_step_v, cfg.live.max_step_v);
    assert_eq!(c.rule.min_samples, (0.2 / dt).round() as u64);
    assert_eq!(
        c.rule.max_samples,
        (cfg.live.max_ramp_s / dt).round() as u64
    );
    // Prepared only: nothing in force yet.
    assert_eq!(value(&l, "controller.k_per_s"), text(10.0));
    l.commit(p, 1);
    assert_eq!(l.version(), 1);
    assert_eq!(value(&l, "controller.k_per_s"), text(15.0));
    assert_eq!(value(&l, "controller.eta_m_s3"), text(350.0));
    for i in 0..MAX_AXES {
        assert_eq!(value(&l, &format!("{i}.controller.k_per_s")), text(15.0));
    }
    // No axis differs from the shared set: list has no per-axis entries.
    assert!(
        l.entries(&[])
            .iter()
            .all(|e| !e.key.starts_with(char::is_numeric)),
        "no axis has its own value"
    );
    // The next change is checked against the set now in force.
    let p = l.prepare(&asg("controller.k_per_s=20.0")).unwrap();
    assert_eq!(p.change.base_version, 1);
    assert_eq!(p.entries[0].old, text(15.0));
    assert_eq!(p.change.smc[0].eta_m_s3, 350.0);
}

#[test]
fn an_observer_key_has_no_minimum_ramp() {
    let l = live();
    let p = l.prepare(&asg("observer.y.k_a_per_s=6e5")).unwrap();
    assert_eq!(p.change.rule.min_samples, 0);
    assert_eq!(p.change.axes_changed, (1 << MAX_AXES) - 1);
    assert!(
        p.change
            .observer
            .iter()
            .all(|o| o != &rig().observer_params().unwrap())
    );
    assert!(p.change.smc.iter().all(|s| s == &rig().controller));
}

#[test]
fn an_axis_qualified_change_touches_that_axis_only() {
    let mut l = live();
    let cfg = rig();
    let p = l
        .prepare(&asg(
            "2.controller.k_per_s=15.0\n2.controller.boundary_layer.eps_m_s3=[150.0, 600.0]",
        ))
        .unwrap();
    let c = &p.change;
    assert_eq!(c.axes_changed, 1 << 2);
    for i in 0..MAX_AXES {
        if i == 2 {
            assert_eq!(c.smc[i].k_per_s, 15.0);
            match c.smc[i].boundary_layer {
                BoundaryLayer::Varying { eps_m_s3, .. } => assert_eq!(eps_m_s3, [150.0, 600.0]),
                ref b => panic!("{b:?}"),
            }
        } else {
            assert_eq!(c.smc[i], cfg.controller, "axis {i} unchanged");
        }
        assert_eq!(c.observer[i], cfg.observer_params().unwrap());
    }
    assert_eq!(p.entries[0].axis, Some(2));
    assert_eq!(p.entries[0].old, text(10.0));
    l.commit(p, 1);
    assert_eq!(value(&l, "2.controller.k_per_s"), text(15.0));
    assert_eq!(value(&l, "controller.k_per_s"), text(10.0));
    assert_eq!(value(&l, "1.controller.k_per_s"), text(10.0));
    assert_eq!(value(&l, "3.controller.k_per_s"), text(10.0));
    // list: the shared value, and axis 2's own beside it.
    let es = l.entries(&["controller.k_per_s".into(), "2.".into()]);
    let keys: Vec<&str> = es.iter().map(|e| e.key.as_str()).collect();
    assert!(keys.contains(&"controller.k_per_s"), "{keys:?}");
    assert!(keys.contains(&"2.controller.k_per_s"), "{keys:?}");
    assert!(
        keys.contains(&"2.controller.boundary_layer.eps_m_s3"),
        "{keys:?}"
    );
    assert!(
        !keys
            .iter()
            .any(|k| k.starts_with("1.") || k.starts_with("3."))
    );
    // A later change on every axis is checked against each axis's own set: axis 2 keeps its
    // own K, the others take the new η on theirs.
    let p = l.prepare(&asg("controller.eta_m_s3=350.0")).unwrap();
    assert_eq!(p.change.smc[2].k_per_s, 15.0);
    assert_eq!(p.change.smc[0].k_per_s, 10.0);
    assert!(p.change.smc.iter().all(|s| s.eta_m_s3 == 350.0));
}

#[test]
fn an_axis_qualified_change_is_checked_on_that_axis() {
    let mut l = live();
    // Axis 1 gets a wider threshold pair; the shared set is unchanged.
    let p = l
        .prepare(&asg("1.controller.boundary_layer.eps_m_s3=[150.0, 900.0]"))
        .unwrap();
    l.commit(p, 1);
    // ε₁ = 700 is below axis 1's ε₂ = 900 but above the others' 500.
    assert!(
        l.prepare(&asg("1.controller.boundary_layer.eps_m_s3=[700.0, 900.0]"))
            .is_ok()
    );
    assert_eq!(
        refusal(
            &l,
            "controller.boundary_layer.eps_m_s3=[700.0, 800.0]\n1.controller.boundary_layer.eps_m_s3=[800.0, 700.0]"
        ),
        ParamRefusal::CrossField
    );
}

#[test]
fn a_reference_change_builds_the_new_programme_and_changes_no_axis() {
    let l = live();
    let cfg = rig();
    let p = l
        .prepare(&asg("reference.parts[1].amplitude_m=0.03"))
        .unwrap();
    let c = &p.change;
    assert_eq!(c.axes_changed, 0, "the gains do not change");
    let dt = cfg.run.sample_period_s;
    assert_eq!(
        c.blend_samples,
        (cfg.live.reference_blend_s / dt).round() as u64
    );
    let new = c.reference.as_ref().expect("a new programme");
    let old = cfg.reference.build(&config_dir()).unwrap();
    // Before the sine starts (4 s) the two agree; at its crest (t = 6.5 s, faded in) the
    // new one is 0.03 m above the move's end instead of 0.02.
    assert_eq!(new.at(2.0), old.at(2.0));
    assert!(
        (old.at(6.5).y_m - 0.05 - 0.02).abs() < 1e-9,
        "{:?}",
        old.at(6.5)
    );
    assert!(
        (new.at(6.5).y_m - 0.05 - 0.03).abs() < 1e-9,
        "{:?}",
        new.at(6.5)
    );
    assert_eq!(p.entries[0].old, text(0.02));
}

// ---- [[schedule]] ----

fn entry(at_s: f64, set: &[(&str, f64)]) -> ScheduledChange {
    ScheduledChange {
        at_s,
        set: set
            .iter()
            .map(|(k, v)| (k.to_string(), toml::Value::Float(*v)))
            .collect(),
    }
}

#[test]
fn the_schedule_is_prepared_in_order_each_on_the_set_before_it() {
    let l = live();
    let sched = [
        entry(0.0014, &[("controller.k_per_s", 15.0)]),
        entry(0.0026, &[("2.controller.eta_m_s3", 400.0)]),
        entry(0.0026, &[("controller.k_per_s", 20.0)]),
        entry(7.0, &[("controller.eta_m_s3", 350.0)]),
    ];
    let (changes, after) = l.after_schedule(&sched).unwrap();
    assert_eq!(changes.len(), 4);
    // at_seq = round(at_s / T_s) (T_s = 1 ms).
    let at: Vec<u64> = changes.iter().map(|c| c.at_seq).collect();
    assert_eq!(at, [1, 3, 3, 7000]);
    let base: Vec<u32> = changes.iter().map(|c| c.base_version).collect();
    assert_eq!(base, [0, 1, 2, 3]);
    // Each on the set the ones before leave.
    assert!(changes[0].smc.iter().all(|s| s.k_per_s == 15.0));
    assert_eq!(changes[1].axes_changed, 1 << 2);
    assert_eq!(changes[1].smc[2].eta_m_s3, 400.0);
    assert_eq!(changes[1].smc[2].k_per_s, 15.0);
    assert_eq!(changes[1].smc[0].eta_m_s3, 300.0);
    assert_eq!(changes[2].smc[2].eta_m_s3, 400.0, "axis 2 keeps its η");
    assert!(changes[2].smc.iter().all(|s| s.k_per_s == 20.0));
    assert!(changes[3].smc.iter().all(|s| s.eta_m_s3 == 350.0));
    assert_eq!(after.version(), 4);
    assert_eq!(value(&after, "controller.k_per_s"), text(20.0));
    assert_eq!(value(&after, "controller.eta_m_s3"), text(350.0));
    // `schedule` is the same list.
    let only = l.schedule(&sched).unwrap();
    assert_eq!(only.len(), 4);
    assert_eq!(
        only.iter().map(|c| c.at_seq).collect::<Vec<_>>(),
        [1, 3, 3, 7000]
    );
    // The set it started from is untouched.
    assert_eq!(l.version(), 0);
    assert_eq!(value(&l, "controller.k_per_s"), text(10.0));
}

#[test]
fn a_schedule_entry_earlier_than_the_one_before_it_is_refused() {
    let l = live();
    let sched = [
        entry(0.002, &[("controller.k_per_s", 15.0)]),
        entry(0.001, &[("controller.k_per_s", 20.0)]),
    ];
    let (key, msg) = l.schedule(&sched).unwrap_err();
    assert_eq!(key, "schedule[1].at_s");
    assert!(msg.contains("earlier"), "{msg}");
    // Rounded to the same sample is not earlier.
    let sched = [
        entry(0.0021, &[("controller.k_per_s", 15.0)]),
        entry(0.0019, &[("controller.k_per_s", 20.0)]),
    ];
    let c = l.schedule(&sched).unwrap();
    assert_eq!((c[0].at_seq, c[1].at_seq), (2, 2));
}

#[test]
fn a_bad_schedule_entry_names_its_entry_and_class() {
    let l = live();
    let sched = [
        entry(1.0, &[("controller.k_per_s", 15.0)]),
        entry(2.0, &[("run.sample_period_s", 0.002)]),
    ];
    let (key, msg) = l.schedule(&sched).unwrap_err();
    assert_eq!(key, "schedule[1].set");
    assert!(msg.starts_with("not_live"), "{msg}");
    let sched = [entry(1.0, &[("controller.boundary_layer.dwell_s", -1.0)])];
    let (key, msg) = l.schedule(&sched).unwrap_err();
    assert_eq!(key, "schedule[0].set");
    assert!(msg.starts_with("out_of_range"), "{msg}");
    let (key, _) = l.schedule(&[entry(1.0, &[])]).unwrap_err();
    assert_eq!(key, "schedule[0].set");
    let (key, msg) = l
        .schedule(&[entry(1.0, &[("7.controller.k_per_s", 15.0)])])
        .unwrap_err();
    assert_eq!(key, "schedule[0].set");
    assert!(msg.starts_with("unknown_key"), "{msg}");
}
