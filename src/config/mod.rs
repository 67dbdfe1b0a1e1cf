//! Configuration: TOML presets with `deny_unknown_fields`, validated together, every error
//! naming the file, line and key ([`error`]).
//!
//! Each parameter is declared once, in its section's `PARAMS` table ([`params`]): key (unit in
//! the name), unit, default, range, whether it may change while running, and one line of
//! description. The range checks of every section come from those tables; the rules between
//! keys are code beside them, in the same style ([`Scoped`]). `docs/config.md`'s tables are
//! generated from the declarations and a test keeps them, `Default` and the structs' keys in
//! step with them.
//!
//! Every command that reads a config goes through [`load`] (or [`check_file`], which also
//! tells the kind of file), so `ehactl check-config` refuses exactly what the commands refuse.

pub mod bridge;
pub mod closed_loop;
pub mod controller;
pub mod error;
pub mod io_nodes;
pub mod kind;
pub mod live;
pub mod mac_key;
pub mod manipulator;
pub mod models;
pub mod observers;
pub mod params;
pub mod realtime;
pub mod record;
pub mod reference;
pub mod runtime;
pub mod schedule;
pub mod sections;

pub use error::{ConfigError, ConfigErrors, LoadError, Scoped, Validator};
pub use kind::{ConfigKind, kind_of};
pub use models::{validate_p2, validate_rig};

use std::path::Path;

use closed_loop::ClosedLoopConfig;
use manipulator::ManipulatorConfig;
use observers::ObserverStudyConfig;

/// The exit code of a process refused for a bad configuration (`EX_CONFIG` of sysexits.h).
pub const EXIT_BAD_CONFIG: i32 = 78;

/// A configuration that can check its own values and cross-field rules.
pub trait Validate {
    /// Record every violated rule in `v`, with keys relative to this struct.
    fn validate(&self, v: &mut Scoped<'_>);

    /// Record every rule that needs the files the config names (read relative to `base_dir`,
    /// the config file's folder), e.g. a reference table. Only [`load`] runs it.
    fn validate_files(&self, _base_dir: &Path, _v: &mut Scoped<'_>) {}
}

/// The `[[schedule]]` of `cfg`, checked as `ehactl param set` checks a change (the reference it
/// may rebuild can name a file relative to `base_dir`); from
/// [`ClosedLoopConfig`]'s `validate_files`.
pub fn check_schedule(cfg: &ClosedLoopConfig, base_dir: &Path, v: &mut Scoped<'_>) {
    if cfg.schedule.is_empty() {
        return;
    }
    if let Ok(live) = live::LiveConfig::new(cfg, Path::new(""), base_dir)
        && let Err((key, msg)) = live.schedule(&cfg.schedule)
    {
        v.check(&key, false, msg);
    }
}

/// Parse and validate a config of type `T` from its source text.
pub fn from_str<T>(file: &Path, src: &str) -> Result<T, ConfigErrors>
where
    T: serde::de::DeserializeOwned + serde::Serialize + Validate,
{
    let cfg: T = error::parse_str(file, src)?;
    if let Ok(kept) = toml::Value::try_from(&cfg) {
        error::check_array_lengths(file, src, &kept)?;
    }
    let mut v = Validator::new();
    cfg.validate(&mut v.scope(""));
    v.finish(file, src)?;
    Ok(cfg)
}

/// The rules `cfg` breaks, as (key path, message): [`Validate::validate`] on a config that was
/// changed after it was loaded (the command line's overrides), whose keys no longer point
/// into a file.
pub fn violations<T: Validate>(cfg: &T) -> Vec<(String, String)> {
    let mut v = Validator::new();
    cfg.validate(&mut v.scope(""));
    v.into_entries()
}

/// [`violations`] of a config loaded from `path` and then changed by the program itself, not
/// by a flag (e.g. `ehactl demo`'s unique service prefix): positioned in the file as
/// [`load`]'s errors are, `note` appended to each message.
pub fn check_derived<T: Validate>(path: &Path, cfg: &T, note: &str) -> Result<(), LoadError> {
    let mut v = Validator::new();
    cfg.validate(&mut v.scope(""));
    if v.is_empty() {
        return Ok(());
    }
    let src = error::read_source(path)?;
    v.finish(path, &src).map_err(|mut errors| {
        for e in &mut errors.0 {
            e.message.push_str(note);
        }
        LoadError::Invalid(errors)
    })
}

/// Read, parse and validate a config file.
pub fn load<T>(path: &Path) -> Result<(T, String), LoadError>
where
    T: serde::de::DeserializeOwned + serde::Serialize + Validate,
{
    let src = error::read_source(path)?;
    let cfg: T = from_str(path, &src).map_err(LoadError::Invalid)?;
    let mut v = Validator::new();
    let base = path.parent().unwrap_or(Path::new(""));
    cfg.validate_files(base, &mut v.scope(""));
    v.finish(path, &src).map_err(LoadError::Invalid)?;
    Ok((cfg, src))
}

/// A config file of any kind, loaded and validated by [`load`].
#[derive(Clone, Debug, PartialEq)]
pub enum Kind {
    /// `ehactl sim observers` (`config/p1-*.toml`).
    ObserverStudy(Box<ObserverStudyConfig>),
    /// `ehactl sim closed-loop` and the real-time processes (`config/rig.toml`, …).
    ClosedLoop(Box<ClosedLoopConfig>),
    /// `ehactl sim manipulator` (`config/p3-*.toml`).
    Manipulator(Box<ManipulatorConfig>),
}

impl Kind {
    /// The effective config (defaults filled in) as TOML.
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        match self {
            Kind::ObserverStudy(c) => toml::to_string_pretty(c),
            Kind::ClosedLoop(c) => toml::to_string_pretty(c),
            Kind::Manipulator(c) => toml::to_string_pretty(c),
        }
    }
}

/// `ehactl check-config`: reads `path`, tells its kind ([`kind_of`]) and validates it exactly
/// as the commands that run it do ([`load`]).
pub fn check_file(path: &Path) -> Result<Kind, LoadError> {
    let src = error::read_source(path)?;
    Ok(match kind_of(&src) {
        ConfigKind::Manipulator => Kind::Manipulator(Box::new(load(path)?.0)),
        ConfigKind::ClosedLoop => Kind::ClosedLoop(Box::new(load(path)?.0)),
        ConfigKind::ObserverStudy => Kind::ObserverStudy(Box::new(load(path)?.0)),
    })
}
