//! The parameter declarations: one [`Param`] per key, one [`Section`] per TOML table.
//!
//! Each config section declares its keys once, in a `const PARAMS: &[Param]` beside its struct
//! (or, for a struct of a lower module, in the config module that reads it): the key (with its
//! unit in the name), the unit, the default as TOML text, the valid range, whether it may
//! change while running (`live`) and a one-line description. From the declarations come:
//!
//! - the range checks, by [`check`] over the section serialized to a [`toml::Value`] (one
//!   message style for every section; cross-field rules stay code, in the same [`Scoped`]);
//! - the tables of `docs/config.md`, by [`render_docs`](super::sections::render_docs) (`tests/config_doc.rs` regenerates
//!   them and fails when the page is out of date);
//! - the test that the declared defaults are `Default`'s and that the declared keys are the
//!   struct's ([`sections`](super::sections::sections) lists every section with its default instance).

use serde::Serialize;

use super::Scoped;

/// The default of a key.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dflt {
    /// Required: no default.
    Req,
    /// Absent by default (an `Option` left `None`); the text says what absence means.
    Opt(&'static str),
    /// The default, as a TOML value (`200.0`, `"timer"`, `[3.0, 1.5]`).
    Val(&'static str),
}

/// The valid values of a numeric key (checked by [`check`], and by the command line's parsers
/// for the same quantity through [`Range::check`]); non-numeric keys are [`Range::Any`] and
/// their rule is in [`Param::rule`]. Every numeric range is finite at both ends (see
/// [`bounds`] for why each bound is what it is).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Range {
    /// No numeric check here (a string, bool or enum, or a rule checked by code).
    Any,
    /// Finite, in `[lo, hi]`.
    Within(f64, f64),
    /// Finite, in `(0, hi]`.
    PositiveAtMost(f64),
    /// An integer in `lo..=hi`.
    Ints(u64, u64),
}

/// The shared bounds of the declarations and the command line.
///
/// Every numeric key and option has a finite range, chosen so that a rig engineer finds it
/// generous and so that the arithmetic on values inside it stays exact and the memory a run
/// allocates stays bounded:
///
/// - times are at most [`MAX_RUN_S`](bounds::MAX_RUN_S) (30 days) and sample periods at least
///   [`MIN_SAMPLE_PERIOD_S`](bounds::MIN_SAMPLE_PERIOD_S) (1 µs), so a run has at most 2.6e12 samples: a sample index, a
///   nanosecond time stamp (≤ 2.6e15 ns) and `k·T_s` all stay below 2^53, exact in an `f64`,
///   and far from `u64::MAX`; `Duration::from_secs_f64` of any of them cannot panic;
/// - timeouts are at most [`MAX_TIMEOUT_S`](bounds::MAX_TIMEOUT_S) (an hour);
/// - physical magnitudes are bounded per unit, orders of magnitude beyond any hydraulic rig
///   (voltages ±1e3 V, pressures 1e12 Pa, masses 1e6 kg, lengths 1e3 m, rates 1e7 1/s, …), so
///   that the products of two or three of them in the models stay far from `f64::MAX`;
/// - counts of frames, cycles and samples are at most [`MAX_COUNT`](bounds::MAX_COUNT) (1e9).
///
/// The memory a run needs is checked separately, before it starts, against what the ranges
/// allow (`sim::budget`).
pub mod bounds {
    use super::Range;

    /// The longest run and the largest time a key may name \[s\]: 30 days.
    pub const MAX_RUN_S: f64 = 2_592_000.0;
    /// The shortest sample period \[s\]: 1 µs (1 MHz).
    pub const MIN_SAMPLE_PERIOD_S: f64 = 1e-6;
    /// The longest sample period \[s\].
    pub const MAX_SAMPLE_PERIOD_S: f64 = 1.0;
    /// The shortest plant integration sub-step \[s\].
    pub const MIN_SUBSTEP_S: f64 = 1e-8;
    /// The longest timeout or wait \[s\]: an hour.
    pub const MAX_TIMEOUT_S: f64 = 3600.0;
    /// The largest count of frames, cycles or samples a key may name.
    pub const MAX_COUNT: u64 = 1_000_000_000;

    /// A run's length (`run.duration_s`, `--duration`): `(0, 30 days]`.
    pub const RUN_TIME: Range = Range::PositiveAtMost(MAX_RUN_S);
    /// A span of time that may be zero (a hold, a transient): `[0, 30 days]`.
    pub const TIME_SPAN: Range = Range::Within(0.0, MAX_RUN_S);
    /// A point in time that may lie before the start: `[-30 days, 30 days]`.
    pub const TIME_POINT: Range = Range::Within(-MAX_RUN_S, MAX_RUN_S);
    /// A sample period: `[1 µs, 1 s]`.
    pub const SAMPLE_PERIOD: Range = Range::Within(MIN_SAMPLE_PERIOD_S, MAX_SAMPLE_PERIOD_S);
    /// A plant sub-step: `[10 ns, 1 s]`.
    pub const SUBSTEP: Range = Range::Within(MIN_SUBSTEP_S, MAX_SAMPLE_PERIOD_S);
    /// A timeout: `(0, 1 h]`.
    pub const TIMEOUT: Range = Range::PositiveAtMost(MAX_TIMEOUT_S);
}

/// One key of a config section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Param {
    /// The TOML key, its unit in the name.
    pub key: &'static str,
    /// The unit, e.g. `µs`, `V`, `m/s³`; empty for a count or a choice.
    pub unit: &'static str,
    /// The default.
    pub default: Dflt,
    /// The numeric range, checked generically.
    pub range: Range,
    /// Further rules (cross-field, choices, formats), checked by code; shown after the range.
    pub rule: &'static str,
    /// May change while running.
    pub live: bool,
    /// One line.
    pub doc: &'static str,
    /// A live change that steps the command by more than `live.max_step_v` is ramped in over
    /// at least this long \[s\] (0: over as few samples as keep each step within the bound).
    pub ramp_s: f64,
}

/// A [`Param`] (short, so the tables stay one row per key).
pub const fn p(
    key: &'static str,
    unit: &'static str,
    default: Dflt,
    range: Range,
    rule: &'static str,
    live: bool,
    doc: &'static str,
) -> Param {
    Param {
        key,
        unit,
        default,
        range,
        rule,
        live,
        doc,
        ramp_s: 0.0,
    }
}

impl Param {
    /// The same declaration with its live ramp `ramp_s` \[s\] ([`Param::ramp_s`]).
    pub const fn ramped(mut self, ramp_s: f64) -> Self {
        self.ramp_s = ramp_s;
        self
    }
}

/// One TOML table of a config file and its keys.
#[derive(Clone, Copy, Debug)]
pub struct Section {
    /// Its name in `docs/config.md` (`<!-- params: id -->`).
    pub id: &'static str,
    /// The dotted paths where the table appears (`*` is any one key; arrays of tables by their
    /// name).
    pub paths: &'static [&'static str],
    /// Its keys.
    pub params: &'static [Param],
    /// Its default instance (for a section without `Default`, a minimal valid one), serialized.
    pub default: fn() -> toml::Value,
}

/// `x` serialized (every config section serializes; a failure is a bug of the section).
pub fn to_value<T: Serialize>(x: &T) -> toml::Value {
    toml::Value::try_from(x).unwrap_or_else(|e| panic!("a config section serializes: {e}"))
}

/// Applies the declared ranges of `params` to the section `value` (the section serialized),
/// recording failures in `v` under each key (`key[i]` for an array element). Keys absent from
/// `value` (an `Option` left `None`) and non-numeric values (`"none"`) are skipped.
pub fn check(v: &mut Scoped<'_>, params: &[Param], value: &toml::Value) {
    let Some(t) = value.as_table() else { return };
    for p in params {
        let Some(x) = t.get(p.key) else { continue };
        match x {
            toml::Value::Array(a) => {
                for (i, e) in a.iter().enumerate() {
                    check_one(v, &format!("{}[{i}]", p.key), p.range, e);
                }
            }
            e => check_one(v, p.key, p.range, e),
        }
    }
}

/// [`check`] of a serializable section.
pub fn check_section<T: Serialize>(v: &mut Scoped<'_>, params: &[Param], section: &T) {
    match toml::Value::try_from(section) {
        Ok(value) => check(v, params, &value),
        Err(e) => v.check("", false, format!("cannot be checked: {e}")),
    }
}

fn check_one(v: &mut Scoped<'_>, key: &str, range: Range, x: &toml::Value) {
    let r = match x {
        toml::Value::Float(f) => range.check(*f),
        toml::Value::Integer(i) => range.check_int(*i),
        _ => return,
    };
    if let Err(msg) = r {
        v.check(key, false, msg);
    }
}

/// A number as the docs write it: `-1`, `0.0003`, `1e8`.
fn num(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl Range {
    /// The range as the docs write it (empty for [`Range::Any`]).
    pub fn text(self) -> String {
        match self {
            Range::Any => String::new(),
            Range::Within(lo, hi) => format!("[{}, {}]", num(lo), num(hi)),
            Range::PositiveAtMost(hi) => format!("(0, {}]", num(hi)),
            Range::Ints(lo, hi) => format!("{lo}..={hi}"),
        }
    }

    /// Whether the number `x` is in the range; else the message (`must be in [0, 1] (got
    /// NaN)`), the same for a config key and a command-line option.
    pub fn check(self, x: f64) -> Result<(), String> {
        self.check_in(x, "")
    }

    /// As [`Range::check`], the message with the `unit` (`must be in (0, 3600] s (got 0 s)`).
    pub fn check_in(self, x: f64, unit: &str) -> Result<(), String> {
        let u = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        let ok = match self {
            Range::Any => true,
            Range::Within(lo, hi) => x.is_finite() && lo <= x && x <= hi,
            Range::PositiveAtMost(hi) => x.is_finite() && x > 0.0 && x <= hi,
            Range::Ints(..) => false,
        };
        if ok {
            Ok(())
        } else if let Range::Ints(..) = self {
            Err(format!(
                "must be an integer in {}{u} (got {}{u})",
                self.text(),
                num(x)
            ))
        } else {
            Err(format!("must be in {}{u} (got {}{u})", self.text(), num(x)))
        }
    }

    /// Whether the integer `i` is in the range (a float range takes it as a number).
    pub fn check_int(self, i: i64) -> Result<(), String> {
        match self {
            Range::Ints(lo, hi) => match u64::try_from(i) {
                Ok(u) if lo <= u && u <= hi => Ok(()),
                _ => Err(format!("must be in {} (got {i})", self.text())),
            },
            // Exact for every integer of a float range (all bounds are below 2^53).
            _ => self.check(i as f64),
        }
    }
}

impl Param {
    /// The range column: the range, then the rule.
    pub fn range_text(&self) -> String {
        match (self.range.text(), self.rule) {
            (r, "") => r,
            (r, rule) if r.is_empty() => rule.to_string(),
            (r, rule) => format!("{r}, {rule}"),
        }
    }

    /// The default column.
    pub fn default_text(&self) -> String {
        match self.default {
            Dflt::Req => "—".into(),
            Dflt::Opt(s) => s.into(),
            Dflt::Val(s) if s.starts_with('"') || s.starts_with('[') => format!("`{s}`"),
            Dflt::Val(s) => s.into(),
        }
    }
}

/// The Markdown table of a section's keys.
pub fn table(s: &Section) -> String {
    let cell = |t: &str| t.replace('|', "\\|");
    let mut out = String::from(
        "| key | unit | default | range | live | description |\n|---|---|---|---|---|---|\n",
    );
    for p in s.params {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            p.key,
            cell(p.unit),
            cell(&p.default_text()),
            cell(&p.range_text()),
            &if !p.live {
                String::new()
            } else if p.ramp_s > 0.0 {
                format!("yes, ramp {} s", p.ramp_s)
            } else {
                "yes".to_string()
            },
            cell(p.doc)
        ));
    }
    out
}

/// The opening marker of a generated table in `docs/config.md`.
pub fn marker(id: &str) -> String {
    format!("<!-- params: {id} -->")
}

/// The closing marker of a generated table.
pub const END_MARKER: &str = "<!-- /params -->";

/// Whether the dotted `path` matches the pattern (`*` = any one key).
pub fn path_matches(pattern: &str, path: &str) -> bool {
    let (a, b): (Vec<_>, Vec<_>) = (pattern.split('.').collect(), path.split('.').collect());
    a.len() == b.len() && a.iter().zip(&b).all(|(p, k)| *p == "*" || p == k)
}

/// `transient_s` lies in `[0, duration_s)` (a rule of every `[run]`).
pub(super) fn check_transient(duration_s: f64, transient_s: f64, v: &mut Scoped<'_>) {
    if transient_s.is_finite() && transient_s >= 0.0 && duration_s.is_finite() {
        v.check(
            "transient_s",
            transient_s < duration_s,
            format!("must be < duration_s = {duration_s} (got {transient_s})"),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Validator;

    const PS: &[Param] = &[
        p(
            "a_s",
            "s",
            Dflt::Val("1.0"),
            Range::PositiveAtMost(10.0),
            "",
            true,
            "a",
        ),
        p("n", "", Dflt::Val("1"), Range::Ints(1, 5), "", false, "n"),
        p("c", "", Dflt::Val("0"), Range::Ints(0, 3), "", false, "c"),
        p(
            "xs",
            "",
            Dflt::Val("[1.0]"),
            Range::Within(0.0, 100.0),
            "",
            false,
            "xs",
        ),
        p(
            "w",
            "",
            Dflt::Val("1.0"),
            Range::PositiveAtMost(10.0),
            "",
            false,
            "w",
        ),
    ];

    #[test]
    fn ranges_check_every_numeric_value() {
        let value: toml::Value =
            toml::from_str("a_s = nan\nn = 0\nc = 4\nxs = [1.0, -2.0]\nw = 11.0\n").unwrap();
        let mut v = Validator::new();
        check(&mut v.scope("t"), PS, &value);
        let src = "[t]\na_s = nan\nn = 0\nc = 4\nxs = [1.0, -2.0]\nw = 11.0\n";
        let errs = v.finish(std::path::Path::new("f.toml"), src).unwrap_err();
        let got: Vec<_> = errs
            .iter()
            .map(|e| (e.key.as_str(), e.line, e.message.as_str()))
            .collect();
        assert_eq!(
            got,
            [
                ("t.a_s", 2, "must be in (0, 10] (got NaN)"),
                ("t.n", 3, "must be in 1..=5 (got 0)"),
                ("t.c", 4, "must be in 0..=3 (got 4)"),
                ("t.xs[1]", 5, "must be in [0, 100] (got -2)"),
                ("t.w", 6, "must be in (0, 10] (got 11)"),
            ]
        );
        let ok: toml::Value = toml::from_str("a_s = 1.0\nn = 1\nc = \"none\"\nxs = []\n").unwrap();
        let mut v = Validator::new();
        check(&mut v.scope(""), PS, &ok);
        assert!(v.is_empty());
    }

    #[test]
    fn a_range_says_itself_and_the_value_with_its_unit() {
        let t = bounds::RUN_TIME;
        assert_eq!(t.check(2_592_000.0), Ok(()));
        assert_eq!(
            t.check_in(f64::NAN, "s"),
            Err("must be in (0, 2.592e6] s (got NaN s)".into())
        );
        assert_eq!(
            bounds::SAMPLE_PERIOD.check(1e-7),
            Err("must be in [1e-6, 1] (got 1e-7)".into())
        );
        assert_eq!(t.check_int(3), Ok(()));
        let n = Range::Ints(1, 5);
        assert_eq!(n.check_int(-1), Err("must be in 1..=5 (got -1)".into()));
        assert_eq!(
            n.check(2.0),
            Err("must be an integer in 1..=5 (got 2)".into())
        );
        assert_eq!(Range::Any.check(f64::NAN), Ok(()));
    }

    #[test]
    fn docs_render_between_markers() {
        let s = Section {
            id: "t",
            paths: &["t"],
            params: PS,
            default: || toml::Value::Table(toml::Table::new()),
        };
        let t = table(&s);
        assert!(t.contains("| `a_s` | s | 1.0 | (0, 10] | yes | a |"), "{t}");
        assert!(t.contains("| `c` |  | 0 | 0..=3 |  | c |"), "{t}");
        assert!(path_matches("variants.*.y", "variants.hsmo.y"));
        assert!(!path_matches("variants.*", "variants.hsmo.y"));
    }
}
