//! Parameters that change while the controller runs (docs/parameters.md): reading
//! `[axis.]key=value` assignments, checking them against the declarations and the config's
//! rules, and preparing the fixed-size [`ParamChange`] the real-time thread swaps in.
//!
//! Everything here runs off the real-time path (it allocates, and may read a reference table).
//! A change is checked the way a config file is: the assignments are written into the run's
//! effective config (as TOML), which is then read back and validated whole, so a live value
//! obeys exactly the ranges and cross-field rules a file does. What may change is what the
//! declarations mark `live` ([`super::params::Param::live`]); the rest is refused.
//!
//! Keys are dotted TOML paths of the closed-loop file (`controller.k_per_s`,
//! `observer.y.k_a_per_s`, `controller.boundary_layer.phi_m_s2`, `reference.parts[1].amplitude_m`);
//! a leading axis number (`2.controller.k_per_s`) changes one axis only. The reference is shared
//! by every axis.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::closed_loop::ClosedLoopConfig;
use super::params::{Param, Range};
pub use super::schedule::{LiveSettings, ScheduledChange};
use crate::control::SmcParams;
use crate::control::reference::Reference;
use crate::observer::ObserverParams;
use crate::pipeline::RampRule;
use crate::wire::{MAX_AXES, ParamRefusal};

/// A refused request: its class and the reason, naming the key.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{}: {reason}", class.name())]
pub struct Refused {
    /// The class.
    pub class: ParamRefusal,
    /// What is wrong, naming the key.
    pub reason: String,
}

impl Refused {
    fn new(class: ParamRefusal, reason: impl Into<String>) -> Self {
        Self {
            class,
            reason: reason.into(),
        }
    }
}

/// One assignment of a request.
#[derive(Clone, Debug, PartialEq)]
pub struct Assignment {
    /// The axis, or every axis.
    pub axis: Option<usize>,
    /// The dotted key.
    pub key: String,
    /// The value.
    pub value: toml::Value,
}

impl Assignment {
    /// `[axis.]key` as written.
    pub fn name(&self) -> String {
        qualified(self.axis, &self.key)
    }
}

fn qualified(axis: Option<usize>, key: &str) -> String {
    match axis {
        Some(a) => format!("{a}.{key}"),
        None => key.to_string(),
    }
}

/// `[axis.]key` → the axis and the key (an axis is a leading all-digit component).
pub fn split_axis(name: &str) -> Result<(Option<usize>, String), Refused> {
    let name = name.trim();
    if let Some((first, rest)) = name.split_once('.')
        && !first.is_empty()
        && first.bytes().all(|b| b.is_ascii_digit())
    {
        let axis: usize = first.parse().map_err(|_| {
            Refused::new(ParamRefusal::UnknownKey, format!("`{name}`: no such axis"))
        })?;
        if axis >= MAX_AXES {
            return Err(Refused::new(
                ParamRefusal::UnknownKey,
                format!("`{name}`: no axis {axis} (axes are 0..{MAX_AXES})"),
            ));
        }
        return Ok((Some(axis), rest.to_string()));
    }
    if name.is_empty() {
        return Err(Refused::new(ParamRefusal::Malformed, "an empty key"));
    }
    Ok((None, name.to_string()))
}

/// A value as TOML text (`15`, `15.0`, `[200.0, 300.0, 400.0]`, `"septic"`).
pub fn parse_value(name: &str, text: &str) -> Result<toml::Value, Refused> {
    #[derive(Deserialize)]
    struct One {
        v: toml::Value,
    }
    toml::from_str::<One>(&format!("v = {}", text.trim()))
        .map(|o| o.v)
        .map_err(|_| {
            // Name the value, but not all of a long one.
            let t = text.trim();
            let shown: String = t.chars().take(60).collect();
            let more = if shown.len() < t.len() { "…" } else { "" };
            Refused::new(
                ParamRefusal::Malformed,
                format!("`{name}`: `{shown}{more}` is not a TOML value"),
            )
        })
}

/// The assignments of a `set` request: one `[axis.]key=value` per line (blank lines and
/// lines starting with `#` skipped). A key given twice is malformed.
pub fn parse_assignments(text: &str) -> Result<Vec<Assignment>, Refused> {
    let mut out: Vec<Assignment> = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (name, value) = line.split_once('=').ok_or_else(|| {
            Refused::new(
                ParamRefusal::Malformed,
                format!("`{line}`: expected `[axis.]key=value`"),
            )
        })?;
        let (axis, key) = split_axis(name)?;
        let value = parse_value(name.trim(), value)?;
        let a = Assignment { axis, key, value };
        if out.iter().any(|b| b.axis == a.axis && b.key == a.key) {
            return Err(Refused::new(
                ParamRefusal::Malformed,
                format!("`{}` is given twice", a.name()),
            ));
        }
        out.push(a);
    }
    if out.is_empty() {
        return Err(Refused::new(ParamRefusal::Malformed, "nothing to set"));
    }
    Ok(out)
}

/// One path component: a key and the array indices after it (`parts[1]`).
fn components(key: &str) -> Result<Vec<(String, Vec<usize>)>, String> {
    key.split('.')
        .map(|c| {
            let (name, mut rest) = match c.find('[') {
                Some(i) => (&c[..i], &c[i..]),
                None => (c, ""),
            };
            if name.is_empty() {
                return Err(format!("`{key}`: an empty component"));
            }
            let mut idx = Vec::new();
            while let Some(r) = rest.strip_prefix('[') {
                let end = r
                    .find(']')
                    .ok_or_else(|| format!("`{key}`: unclosed `[`"))?;
                idx.push(
                    r[..end]
                        .parse()
                        .map_err(|_| format!("`{key}`: `{}` is not an index", &r[..end]))?,
                );
                rest = &r[end + 1..];
            }
            if !rest.is_empty() {
                return Err(format!("`{key}`: unexpected `{rest}`"));
            }
            Ok((name.to_string(), idx))
        })
        .collect()
}

/// The declarations of `key` (its table path without indices, and its last component),
/// among every section of a closed-loop file.
pub fn declarations(key: &str) -> Vec<Param> {
    let Ok(comps) = components(key) else {
        return Vec::new();
    };
    let Some(((last, _), table)) = comps.split_last() else {
        return Vec::new();
    };
    let path: Vec<&str> = table.iter().map(|(n, _)| n.as_str()).collect();
    let path = path.join(".");
    let matches = |pattern: &str| {
        let a: Vec<&str> = pattern.split('.').collect();
        let b: Vec<&str> = if path.is_empty() {
            Vec::new()
        } else {
            path.split('.').collect()
        };
        a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| *x == "*" || x == y)
    };
    let mut out = Vec::new();
    for s in super::sections::sections() {
        if s.paths.iter().any(|p| matches(p))
            && let Some(p) = s.params.iter().find(|p| p.key == last)
            && !out.contains(p)
        {
            out.push(*p);
        }
    }
    out
}

/// `value` at `key` in `root`, if present.
fn lookup<'a>(root: &'a toml::Value, key: &str) -> Option<&'a toml::Value> {
    let comps = components(key).ok()?;
    let mut v = root;
    for (name, idx) in &comps {
        v = v.as_table()?.get(name)?;
        for i in idx {
            v = v.as_array()?.get(*i)?;
        }
    }
    Some(v)
}

/// Write `value` at `key` in `root` (the last table must exist; the key may be new).
fn assign(root: &mut toml::Value, key: &str, value: toml::Value) -> Result<(), String> {
    let comps = components(key)?;
    let (last, table) = comps
        .split_last()
        .ok_or_else(|| format!("`{key}`: empty"))?;
    let mut v = root;
    for (name, idx) in table {
        v = v
            .as_table_mut()
            .and_then(|t| t.get_mut(name))
            .ok_or_else(|| format!("`{key}`: there is no table `{name}` in this config"))?;
        for i in idx {
            v = v
                .as_array_mut()
                .and_then(|a| a.get_mut(*i))
                .ok_or_else(|| format!("`{key}`: `{name}` has no element {i}"))?;
        }
    }
    let t = v
        .as_table_mut()
        .ok_or_else(|| format!("`{key}`: not inside a table"))?;
    if !last.1.is_empty() {
        let mut e = t
            .get_mut(&last.0)
            .ok_or_else(|| format!("`{key}`: no array `{}`", last.0))?;
        for i in &last.1 {
            e = e
                .as_array_mut()
                .and_then(|a| a.get_mut(*i))
                .ok_or_else(|| format!("`{key}`: `{}` has no element {i}", last.0))?;
        }
        *e = value;
    } else {
        t.insert(last.0.clone(), value);
    }
    Ok(())
}

/// A value as TOML text.
pub fn value_text(v: &toml::Value) -> String {
    v.to_string()
}

/// The prepared change the real-time thread swaps in at a cycle boundary
/// (`ControllerCore::take_change`): fixed-size per-axis settings, built and checked off the
/// real-time path. Its reference, if any, is swapped with the one in force (so the old one
/// comes back in it, to be dropped off the real-time thread).
#[derive(Clone, Debug)]
pub struct ParamChange {
    /// The version of the set this change was checked against: the core refuses it if
    /// another change was taken since.
    pub base_version: u32,
    /// Bit `i`: axis `i`'s observer or controller changes.
    pub axes_changed: u32,
    /// Every axis's observer after the change.
    pub observer: [ObserverParams; MAX_AXES],
    /// Every axis's controller after the change.
    pub smc: [SmcParams; MAX_AXES],
    /// How a gain change is ramped.
    pub rule: RampRule,
    /// The new reference programme, if it changes.
    pub reference: Option<Reference>,
    /// The reference's crossfade \[samples\].
    pub blend_samples: u64,
    /// A scheduled change: the first sample it applies to (0 for a live change: at once).
    pub at_seq: u64,
}

/// One changed value.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChangeEntry {
    /// The dotted key.
    pub key: String,
    /// The axis, or none for every axis.
    pub axis: Option<usize>,
    /// The value before, as TOML text (`absent` if the key was not set).
    pub old: String,
    /// The value after, as TOML text.
    pub new: String,
}

/// A checked change, ready to hand over, with what [`LiveConfig::commit`] needs once the core
/// has taken it.
#[derive(Debug)]
pub struct Prepared {
    /// For the real-time thread.
    pub change: Box<ParamChange>,
    /// What changes, old and new values.
    pub entries: Vec<ChangeEntry>,
    views: Vec<toml::Value>,
}

/// One parameter as `ehactl param list|get` prints it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Entry {
    /// `[axis.]key`.
    pub key: String,
    /// The unit.
    pub unit: String,
    /// The valid range (and rule).
    pub range: String,
    /// The current value, as TOML text.
    pub value: String,
    /// May change while running.
    pub live: bool,
    /// Its ramp when a change steps the command \[s\].
    pub ramp_s: f64,
    /// One line.
    pub doc: String,
}

/// The parameter set of a running controller, as the parameter service sees it: the effective
/// config per axis (`views[0]` is every axis's unless an axis was changed alone, `views[1 + i]`
/// axis `i`'s) and the version in force.
#[derive(Clone, Debug)]
pub struct LiveConfig {
    file: PathBuf,
    base_dir: PathBuf,
    views: Vec<toml::Value>,
    observer: [ObserverParams; MAX_AXES],
    smc: [SmcParams; MAX_AXES],
    settings: LiveSettings,
    sample_period_s: f64,
    version: u32,
    /// Axes in the loop (`run.axes`): an axis at or above is unknown.
    axes: usize,
}

/// Why [`LiveConfig::new`] failed.
#[derive(Debug, thiserror::Error)]
pub enum LiveConfigError {
    /// The config has no observer (not the P1 rig).
    #[error("live parameters need the P1 rig's observer ([observer])")]
    NoObserver,
    /// The config does not serialize (a bug).
    #[error("the effective config cannot be written as TOML: {0}")]
    Serialize(String),
}

impl LiveConfig {
    /// The set of `cfg` as loaded from `file` (relative paths in it from `base_dir`),
    /// version 0.
    pub fn new(
        cfg: &ClosedLoopConfig,
        file: &Path,
        base_dir: &Path,
    ) -> Result<Self, LiveConfigError> {
        let observer = cfg.observer_params().ok_or(LiveConfigError::NoObserver)?;
        let ser = |c: &ClosedLoopConfig| {
            toml::Value::try_from(c).map_err(|e| LiveConfigError::Serialize(e.to_string()))
        };
        // The shared view has no `[[axis]]` tables; axis i's is its merged config (with the
        // shared `[run]`, so only what the table changes differs from the shared view).
        let mut shared = cfg.clone();
        shared.axis.clear();
        let view = ser(&shared)?;
        let mut views = vec![view; MAX_AXES + 1];
        let mut observers = [observer; MAX_AXES];
        let mut smc = [cfg.controller; MAX_AXES];
        for i in 0..cfg.axis.len().min(cfg.axes()) {
            let mut c = cfg
                .axis_config(i)
                .map_err(|e| LiveConfigError::Serialize(e.to_string()))?;
            c.run = cfg.run;
            observers[i] = c.observer_params().ok_or(LiveConfigError::NoObserver)?;
            smc[i] = c.controller;
            views[1 + i] = ser(&c)?;
        }
        Ok(Self {
            file: file.to_path_buf(),
            base_dir: base_dir.to_path_buf(),
            views,
            observer: observers,
            smc,
            settings: cfg.live,
            sample_period_s: cfg.run.sample_period_s,
            version: 0,
            axes: cfg.axes(),
        })
    }

    /// The version in force.
    pub fn version(&self) -> u32 {
        self.version
    }

    /// The config file this set came from.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// Check `set` against the set in force and prepare it; nothing changes until
    /// [`LiveConfig::commit`]. Refused: a malformed or unknown key, a value out of its declared
    /// range, a key that may not change while running, a broken cross-field rule.
    pub fn prepare(&self, set: &[Assignment]) -> Result<Prepared, Refused> {
        let mut views = self.views.clone();
        let mut entries = Vec::new();
        let mut axes_changed = 0u32;
        let mut reference = false;
        let mut ramp_s = 0.0_f64;
        for a in set {
            let name = a.name();
            if let Some(i) = a.axis.filter(|&i| i >= self.axes) {
                return Err(Refused::new(
                    ParamRefusal::UnknownKey,
                    format!("`{name}`: no axis {i} (run.axes = {})", self.axes),
                ));
            }
            let decls = declarations(&a.key);
            if decls.is_empty() {
                return Err(Refused::new(
                    ParamRefusal::UnknownKey,
                    format!("`{name}`: no such parameter"),
                ));
            }
            if !decls.iter().any(|d| d.live) {
                return Err(Refused::new(
                    ParamRefusal::NotLive,
                    format!("`{name}` may not change while running"),
                ));
            }
            let decl = decls.iter().find(|d| d.live).copied().unwrap_or(decls[0]);
            check_range(&name, decl.range, &a.value)?;
            ramp_s = ramp_s.max(decl.ramp_s);
            let is_reference = a.key.starts_with("reference.") || a.key == "reference";
            if is_reference && a.axis.is_some() {
                return Err(Refused::new(
                    ParamRefusal::UnknownKey,
                    format!("`{name}`: the reference is shared by every axis; give it without one"),
                ));
            }
            reference |= is_reference;
            let targets: Vec<usize> = match a.axis {
                Some(i) => vec![1 + i],
                None => (0..=MAX_AXES).collect(),
            };
            let old = lookup(&views[targets[0]], &a.key)
                .map(value_text)
                .unwrap_or_else(|| "absent".into());
            for t in &targets {
                assign(&mut views[*t], &a.key, a.value.clone())
                    .map_err(|m| Refused::new(ParamRefusal::UnknownKey, m))?;
                if *t > 0 {
                    axes_changed |= 1 << (t - 1);
                }
            }
            entries.push(ChangeEntry {
                key: a.key.clone(),
                axis: a.axis,
                old,
                new: value_text(&a.value),
            });
        }
        let mut observer = self.observer;
        let mut smc = self.smc;
        let mut new_reference = None;
        // A view equal to one already read back (every axis's, until one is changed alone)
        // is read back once.
        let mut read: Vec<(usize, ClosedLoopConfig)> = Vec::new();
        for (i, view) in views.iter().enumerate() {
            let is_axis = i > 0;
            if is_axis && axes_changed & (1 << (i - 1)) == 0 && !reference {
                continue;
            }
            if !is_axis && !reference {
                // The shared view is checked through the axes it feeds.
                continue;
            }
            let cfg = match read.iter().find(|(j, _)| views[*j] == *view) {
                Some((_, c)) => c.clone(),
                None => {
                    let c = read_back(view)?;
                    read.push((i, c.clone()));
                    c
                }
            };
            if is_axis {
                observer[i - 1] = cfg.observer_params().ok_or_else(|| {
                    Refused::new(ParamRefusal::CrossField, "the [observer] section is gone")
                })?;
                smc[i - 1] = cfg.controller;
            } else {
                new_reference = Some(cfg.reference.build(&self.base_dir).map_err(|e| {
                    Refused::new(ParamRefusal::CrossField, format!("reference: {e}"))
                })?);
            }
        }
        if reference {
            // A reference change reads every view back: the axes whose settings differ.
            axes_changed = (0..MAX_AXES)
                .filter(|&i| observer[i] != self.observer[i] || smc[i] != self.smc[i])
                .fold(0, |m, i| m | 1 << i);
        }
        let samples = |s: f64| (s / self.sample_period_s).round().max(0.0) as u64;
        Ok(Prepared {
            change: Box::new(ParamChange {
                base_version: self.version,
                axes_changed,
                observer,
                smc,
                rule: RampRule {
                    max_step_v: self.settings.max_step_v,
                    min_samples: samples(ramp_s),
                    max_samples: samples(self.settings.max_ramp_s).max(1),
                },
                reference: new_reference,
                blend_samples: samples(self.settings.reference_blend_s),
                at_seq: 0,
            }),
            entries,
            views,
        })
    }

    /// The core took `p` (its version is now `version`): it becomes the set in force.
    pub fn commit(&mut self, p: Prepared, version: u32) {
        self.views = p.views;
        self.observer = p.change.observer;
        self.smc = p.change.smc;
        self.version = version;
    }

    /// Every parameter of the set (those whose key starts with one of `prefixes`, if any):
    /// the shared value, and an axis's own where it differs.
    pub fn entries(&self, prefixes: &[String]) -> Vec<Entry> {
        let mut out = Vec::new();
        let mut shared = Vec::new();
        leaves(&self.views[0], "", &mut shared);
        for (key, v) in &shared {
            push_entry(&mut out, None, key, v);
        }
        for axis in 0..MAX_AXES {
            let mut own = Vec::new();
            leaves(&self.views[1 + axis], "", &mut own);
            for (key, v) in &own {
                if lookup(&self.views[0], key) != Some(v) {
                    push_entry(&mut out, Some(axis), key, v);
                }
            }
        }
        out.retain(|e| prefixes.is_empty() || prefixes.iter().any(|p| e.key.starts_with(p)));
        out
    }

    /// The named keys' entries; an unknown key is refused.
    pub fn get(&self, names: &[String]) -> Result<Vec<Entry>, Refused> {
        let mut out = Vec::new();
        for n in names {
            let (axis, key) = split_axis(n)?;
            let view = &self.views[axis.map_or(0, |a| 1 + a)];
            match lookup(view, &key) {
                Some(v) if !v.is_table() => push_entry(&mut out, axis, &key, v),
                _ if !declarations(&key).is_empty() => out.push(Entry {
                    key: qualified(axis, &key),
                    value: "absent".into(),
                    ..entry_of(&key, "")
                }),
                _ => {
                    return Err(Refused::new(
                        ParamRefusal::UnknownKey,
                        format!("`{n}`: no such parameter"),
                    ));
                }
            }
        }
        Ok(out)
    }

    /// The config's `[[schedule]]`, prepared in order (each on the set the ones before it
    /// leave), each with the sample it applies from. Errors name the entry and key.
    pub fn schedule(
        &self,
        schedule: &[ScheduledChange],
    ) -> Result<Vec<ParamChange>, (String, String)> {
        self.after_schedule(schedule).map(|(c, _)| c)
    }

    /// [`LiveConfig::schedule`] and the set in force once every entry is taken.
    pub fn after_schedule(
        &self,
        schedule: &[ScheduledChange],
    ) -> Result<(Vec<ParamChange>, LiveConfig), (String, String)> {
        self.walk_schedule(schedule).map(|(c, _, l)| (c, l))
    }

    /// What each `[[schedule]]` entry changes (old and new values), in order, for the change
    /// log.
    pub fn schedule_entries(
        &self,
        schedule: &[ScheduledChange],
    ) -> Result<Vec<Vec<ChangeEntry>>, (String, String)> {
        self.walk_schedule(schedule).map(|(_, e, _)| e)
    }

    #[allow(clippy::type_complexity)] // three results of one walk, each used alone
    fn walk_schedule(
        &self,
        schedule: &[ScheduledChange],
    ) -> Result<(Vec<ParamChange>, Vec<Vec<ChangeEntry>>, LiveConfig), (String, String)> {
        let mut set = self.clone();
        let mut out = Vec::new();
        let mut entries = Vec::new();
        for (i, s) in schedule.iter().enumerate() {
            let at = format!("schedule[{i}]");
            let mut asg = Vec::new();
            for (name, value) in &s.set {
                let (axis, key) =
                    split_axis(name).map_err(|e| (format!("{at}.set"), e.to_string()))?;
                asg.push(Assignment {
                    axis,
                    key,
                    value: value.clone(),
                });
            }
            if asg.is_empty() {
                return Err((format!("{at}.set"), "nothing to set".into()));
            }
            let p = set
                .prepare(&asg)
                .map_err(|e| (format!("{at}.set"), e.to_string()))?;
            let mut change = (*p.change).clone();
            change.at_seq = (s.at_s / self.sample_period_s).round().max(0.0) as u64;
            if let Some(prev) = out.last().map(|c: &ParamChange| c.at_seq)
                && change.at_seq < prev
            {
                return Err((
                    format!("{at}.at_s"),
                    "must not be earlier than the entry before it".into(),
                ));
            }
            let v = set.version + 1;
            entries.push(p.entries.clone());
            set.commit(p, v);
            change.base_version = v - 1;
            out.push(change);
        }
        Ok((out, entries, set))
    }
}

/// The `[[schedule]]` of `cfg` prepared for the controller's core or `sim closed-loop` (empty
/// without one); the error as "key: message" (`load` refuses such a file first).
pub fn prepared_schedule(
    cfg: &ClosedLoopConfig,
    base_dir: &Path,
) -> Result<Vec<ParamChange>, String> {
    if cfg.schedule.is_empty() {
        return Ok(Vec::new());
    }
    LiveConfig::new(cfg, Path::new(""), base_dir)
        .map_err(|e| e.to_string())?
        .schedule(&cfg.schedule)
        .map_err(|(k, m)| format!("{k}: {m}"))
}

/// Read a changed view back as a config and validate it whole.
fn read_back(view: &toml::Value) -> Result<ClosedLoopConfig, Refused> {
    let cfg: ClosedLoopConfig = view.clone().try_into().map_err(|e: toml::de::Error| {
        let m = e.message().to_string();
        let class = if m.contains("unknown field") || m.contains("unknown variant") {
            ParamRefusal::UnknownKey
        } else {
            ParamRefusal::Malformed
        };
        Refused::new(class, m.trim().to_string())
    })?;
    let bad = super::violations(&cfg);
    if let Some((key, msg)) = bad.first() {
        let more = if bad.len() > 1 {
            format!(" (and {} more)", bad.len() - 1)
        } else {
            String::new()
        };
        return Err(Refused::new(
            ParamRefusal::CrossField,
            format!("`{key}` {msg}{more}"),
        ));
    }
    Ok(cfg)
}

/// Refuse a numeric value (or array element) outside `range`.
fn check_range(name: &str, range: Range, v: &toml::Value) -> Result<(), Refused> {
    let one = |x: &toml::Value, at: String| -> Result<(), Refused> {
        let r = match x {
            toml::Value::Float(f) => range.check(*f),
            toml::Value::Integer(i) => range.check_int(*i),
            _ => Ok(()),
        };
        r.map_err(|m| Refused::new(ParamRefusal::OutOfRange, format!("`{at}` {m}")))
    };
    match v {
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                one(x, format!("{name}[{i}]"))?;
            }
            Ok(())
        }
        x => one(x, name.to_string()),
    }
}

/// Every leaf of `v` as (dotted key, value): numbers, strings, booleans and arrays of them;
/// arrays of tables by index.
fn leaves(v: &toml::Value, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                match x {
                    toml::Value::Table(_) => leaves(x, &join(k), out),
                    toml::Value::Array(a) if a.iter().any(|e| e.is_table()) => {
                        for (i, e) in a.iter().enumerate() {
                            leaves(e, &format!("{}[{i}]", join(k)), out);
                        }
                    }
                    _ => out.push((join(k), x.clone())),
                }
            }
        }
        x => out.push((prefix.to_string(), x.clone())),
    }
}

fn entry_of(key: &str, value: &str) -> Entry {
    let decls = declarations(key);
    let d = decls.iter().find(|d| d.live).or(decls.first());
    Entry {
        key: key.to_string(),
        unit: d.map_or("", |d| d.unit).to_string(),
        range: d.map_or(String::new(), |d| d.range_text()),
        value: value.to_string(),
        live: d.is_some_and(|d| d.live),
        ramp_s: d.map_or(0.0, |d| d.ramp_s),
        doc: d.map_or("", |d| d.doc).to_string(),
    }
}

fn push_entry(out: &mut Vec<Entry>, axis: Option<usize>, key: &str, v: &toml::Value) {
    let mut e = entry_of(key, &value_text(v));
    e.key = qualified(axis, key);
    out.push(e);
}

#[cfg(test)]
mod tests;
