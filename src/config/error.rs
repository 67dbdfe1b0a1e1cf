//! Config-file loading and error reporting.
//!
//! Every problem with a config file — TOML syntax, unknown keys, wrong types,
//! missing fields, and semantic (range / cross-field) rules — is reported as a
//! [`ConfigError`] carrying the file, the 1-based line and column, and the full
//! dotted key path, e.g.
//!
//! ```text
//! rig.toml:12:1: key `observers.aplus.y.delta`: must be > 0 (got -1)
//! ```
//!
//! # Key paths
//!
//! Key paths are written as TOML would address them: table keys joined by
//! `.`, array elements as `[i]` with a **0-based** index (`segments[2].t_s` is
//! the third `[[segments]]` table). A key that is not a plain word (it
//! contains `.`, brackets, quotes or whitespace, or is empty) is written as a
//! TOML basic string: the key of `"a.b" = 1` is `"a.b"`.
//!
//! # Positions
//!
//! Positions come from the spans of toml's own span-preserving parser
//! ([`toml::de::DeTable::parse_recoverable`], whose keys and values are
//! [`toml::Spanned`]) and from [`toml::de::Error::span`]. Columns count
//! Unicode scalar values (chars), not bytes; a tab counts as one column.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};

/// Most syntax errors reported for one file (toml's recovery can cascade).
const MAX_SYNTAX_ERRORS: usize = 20;

/// One problem in a config file, pinned to a file, position and key.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The config file the error is in.
    pub file: PathBuf,
    /// 1-based line of the offending key or value.
    pub line: usize,
    /// 1-based column (in chars) of the offending key or value.
    pub column: usize,
    /// Full dotted key path, e.g. `observers.aplus.y.delta` or
    /// `segments[2].t_s` (0-based indices). Empty only for a syntax error that
    /// is outside any table or key.
    pub key: String,
    /// Short, single-line, human-readable description.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: key `{}`: {}",
            self.file.display(),
            self.line,
            self.column,
            self.key,
            self.message
        )
    }
}

impl std::error::Error for ConfigError {}

/// A non-empty list of [`ConfigError`]s for one file, in source order where
/// known. Displays one error per line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl ConfigErrors {
    /// Iterates over the errors.
    pub fn iter(&self) -> std::slice::Iter<'_, ConfigError> {
        self.0.iter()
    }

    /// Number of errors.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are no errors (never the case for a returned `Err`).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}

impl<'a> IntoIterator for &'a ConfigErrors {
    type Item = &'a ConfigError;
    type IntoIter = std::slice::Iter<'a, ConfigError>;

    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

impl IntoIterator for ConfigErrors {
    type Item = ConfigError;
    type IntoIter = std::vec::IntoIter<ConfigError>;

    fn into_iter(self) -> Self::IntoIter {
        self.0.into_iter()
    }
}

/// Failure to load a config file: it could not be read, or it is invalid.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read (missing, permissions, not UTF-8, ...).
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file that was being read.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The file was read but its contents are invalid.
    #[error("{0}")]
    Invalid(ConfigErrors),
}

impl From<ConfigErrors> for LoadError {
    fn from(errors: ConfigErrors) -> Self {
        LoadError::Invalid(errors)
    }
}

/// Deserializes the TOML text `src` (read from `file`, used for messages only)
/// into `T`.
///
/// Syntax errors (all of them, the first per line, up to 20), unknown fields, wrong types and
/// missing required fields are returned as [`ConfigError`]s with the position
/// of the offending key or value and the full key path (for an unknown field
/// the path ends with the unknown key itself; for a missing field it ends with
/// the missing field's name and points at the enclosing table).
pub fn parse_str<T: DeserializeOwned>(file: &Path, src: &str) -> Result<T, ConfigErrors> {
    let (tree, errors) = DeTable::parse_recoverable(src);
    if !errors.is_empty() {
        return Err(syntax_errors(file, src, tree.get_ref(), &errors));
    }
    let de = toml::de::Deserializer::from(tree);
    serde_path_to_error::deserialize::<_, T>(de)
        .map_err(|err| ConfigErrors(vec![schema_error(file, src, &err)]))
}

/// Reads `path` and deserializes it with [`parse_str`]; returns the value and
/// the source text (keep it for [`Validator::finish`]).
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<(T, String), LoadError> {
    let src = read_source(path)?;
    let value = parse_str(path, &src)?;
    Ok((value, src))
}

/// Reads the text of the config file `path`: a file that cannot be read is
/// [`LoadError::Read`]; one that is not UTF-8 is a [`ConfigError`] at the line and column of
/// its first bad byte, under the key written on that line (best effort).
pub fn read_source(path: &Path) -> Result<String, LoadError> {
    let bytes = std::fs::read(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let e = match String::from_utf8(bytes) {
        Ok(src) => return Ok(src),
        Err(e) => e,
    };
    let good = e.utf8_error().valid_up_to();
    let bytes = e.into_bytes();
    // The text before the bad byte is unchanged by the lossy conversion, so offsets agree.
    let text = String::from_utf8_lossy(&bytes);
    let (line, column) = line_col(&text, good);
    let (tree, _) = DeTable::parse_recoverable(&text);
    let nodes = collect_nodes(&text, tree.get_ref());
    Err(LoadError::Invalid(ConfigErrors(vec![ConfigError {
        file: path.to_path_buf(),
        line,
        column,
        key: fmt_path(&syntax_key(&text, &nodes, good)),
        message: format!(
            "the file is not UTF-8: byte {:#04x} at offset {good} starts no UTF-8 character",
            bytes[good]
        ),
    }])))
}

/// Refuses every array of the source `src` (of `file`) that has more elements than the
/// parsed config keeps: `parsed` is the config serialized back, in which a fixed-length
/// array (`[f64; 3]`) has its length whatever the file gave (serde reads the first N and
/// ignores the rest). Each error is at the array's key and says the expected length.
pub fn check_array_lengths(
    file: &Path,
    src: &str,
    parsed: &toml::Value,
) -> Result<(), ConfigErrors> {
    fn walk(
        path: &mut Vec<Seg>,
        given: &toml::Value,
        kept: &toml::Value,
        out: &mut Vec<(String, String)>,
    ) {
        match (given, kept) {
            (toml::Value::Table(g), toml::Value::Table(k)) => {
                for (key, gv) in g {
                    if let Some(kv) = k.get(key) {
                        path.push(Seg::Key(key.clone()));
                        walk(path, gv, kv, out);
                        path.pop();
                    }
                }
            }
            (toml::Value::Array(g), toml::Value::Array(k)) => {
                if g.len() > k.len() && !g.iter().any(toml::Value::is_table) {
                    out.push((
                        fmt_path(path),
                        format!(
                            "expected {} element{} (got {})",
                            k.len(),
                            if k.len() == 1 { "" } else { "s" },
                            g.len()
                        ),
                    ));
                }
                for (i, (gv, kv)) in g.iter().zip(k).enumerate() {
                    path.push(Seg::Index(i));
                    walk(path, gv, kv, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    let Ok(given) = src.parse::<toml::Table>() else {
        return Ok(());
    };
    let mut v = Validator::new();
    walk(
        &mut Vec::new(),
        &toml::Value::Table(given),
        parsed,
        &mut v.entries,
    );
    v.finish(file, src)
}

/// Returns the 1-based `(line, column)` where the dotted key path `key` is
/// defined in the TOML source `src`.
///
/// Handles `[a.b]` headers followed by `c = 1`, dotted keys `b.c = 1`, inline
/// tables `b = { c = 1 }`, arrays of tables (`[[segments]]` addressed as
/// `segments[2].t_s`, 0-based) and plain arrays (`nu` for the key, `nu[1]`
/// for an element). A table key points at its name in the header or at the
/// key; an array element points at its value (for an array of tables, at its
/// `[[...]]` header).
///
/// If the exact key is absent (its value came from a default), returns the
/// position of the deepest existing ancestor; `None` if nothing matches or
/// `key` is not a valid key path. Works on sources with syntax errors too
/// (best effort over what toml could recover).
pub fn locate(src: &str, key: &str) -> Option<(usize, usize)> {
    let segs = parse_path(key)?;
    let (tree, _) = DeTable::parse_recoverable(src);
    let (pos, _exact) = find_in(tree.get_ref(), &segs);
    pos.map(|off| line_col(src, off))
}

/// Collector for semantic rules serde cannot express (ranges, cross-field
/// constraints). Record failures with key paths, then turn them into
/// positioned [`ConfigErrors`] with [`Validator::finish`].
///
/// ```text
/// let mut v = Validator::new();
/// v.positive("plant.mass_kg", cfg.plant.mass_kg);
/// cfg.observers.validate(&mut v.scope("observers"));
/// v.finish(path, &src)?;
/// ```
#[derive(Debug, Clone, Default)]
pub struct Validator {
    entries: Vec<(String, String)>,
}

/// A view of a [`Validator`] that prefixes every key with `prefix.`, so a
/// nested struct can validate itself with keys relative to its own table.
/// Obtained from [`Validator::scope`] or [`Scoped::scope`].
#[derive(Debug)]
pub struct Scoped<'a> {
    entries: &'a mut Vec<(String, String)>,
    prefix: String,
}

impl Validator {
    /// An empty validator.
    pub fn new() -> Self {
        Self::default()
    }

    fn root(&mut self) -> Scoped<'_> {
        Scoped {
            entries: &mut self.entries,
            prefix: String::new(),
        }
    }

    /// Records `message` for `key` when `ok` is false.
    pub fn check(&mut self, key: &str, ok: bool, message: impl Into<String>) {
        self.root().check(key, ok, message);
    }

    /// Requires `v` to be finite (not NaN or infinite).
    pub fn finite(&mut self, key: &str, v: f64) {
        self.root().finite(key, v);
    }

    /// Requires `v` to be finite and `> 0`.
    pub fn positive(&mut self, key: &str, v: f64) {
        self.root().positive(key, v);
    }

    /// Requires `v` to be finite and `>= 0`.
    pub fn non_negative(&mut self, key: &str, v: f64) {
        self.root().non_negative(key, v);
    }

    /// Requires `v` to be finite and within `[lo, hi]` (inclusive).
    pub fn in_range(&mut self, key: &str, v: f64, lo: f64, hi: f64) {
        self.root().in_range(key, v, lo, hi);
    }

    /// A view that prefixes keys with `prefix.` (`prefix` may itself be a
    /// path such as `segments[2]`).
    pub fn scope(&mut self, prefix: &str) -> Scoped<'_> {
        Scoped {
            entries: &mut self.entries,
            prefix: join_key("", prefix),
        }
    }

    /// Number of recorded failures.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no failure was recorded.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The recorded failures as (key path, message), unpositioned (for a config that no
    /// longer matches a file, e.g. after the command line changed it).
    pub fn into_entries(self) -> Vec<(String, String)> {
        self.entries
    }

    /// Turns the recorded failures into [`ConfigErrors`] positioned in `src`
    /// (the text of `file`) with [`locate`]. A key absent from the file (its
    /// value came from a default) points at its deepest existing ancestor, or
    /// at 1:1, and its message gets ` (value from the default)` appended.
    /// `Ok(())` when nothing was recorded.
    pub fn finish(self, file: &Path, src: &str) -> Result<(), ConfigErrors> {
        if self.entries.is_empty() {
            return Ok(());
        }
        let (tree, _) = DeTable::parse_recoverable(src);
        let errors = self
            .entries
            .into_iter()
            .map(|(key, message)| {
                let (pos, exact) = match parse_path(&key) {
                    Some(segs) => find_in(tree.get_ref(), &segs),
                    None => (None, false),
                };
                let (line, column) = pos.map_or((1, 1), |off| line_col(src, off));
                let message = if exact {
                    message
                } else {
                    format!("{message} (value from the default)")
                };
                ConfigError {
                    file: file.to_path_buf(),
                    line,
                    column,
                    key,
                    message,
                }
            })
            .collect();
        Err(ConfigErrors(errors))
    }
}

impl Scoped<'_> {
    fn push(&mut self, key: &str, message: String) {
        self.entries.push((join_key(&self.prefix, key), message));
    }

    /// Records `message` for `prefix.key` when `ok` is false.
    pub fn check(&mut self, key: &str, ok: bool, message: impl Into<String>) {
        if !ok {
            self.push(key, message.into());
        }
    }

    /// Requires `v` to be finite (not NaN or infinite).
    pub fn finite(&mut self, key: &str, v: f64) {
        if !v.is_finite() {
            self.push(key, format!("must be finite (got {})", fmt_num(v)));
        }
    }

    /// Requires `v` to be finite and `> 0`.
    pub fn positive(&mut self, key: &str, v: f64) {
        if !v.is_finite() {
            self.push(key, format!("must be finite and > 0 (got {})", fmt_num(v)));
        } else if v <= 0.0 {
            self.push(key, format!("must be > 0 (got {})", fmt_num(v)));
        }
    }

    /// Requires `v` to be finite and `>= 0`.
    pub fn non_negative(&mut self, key: &str, v: f64) {
        if !v.is_finite() {
            self.push(key, format!("must be finite and >= 0 (got {})", fmt_num(v)));
        } else if v < 0.0 {
            self.push(key, format!("must be >= 0 (got {})", fmt_num(v)));
        }
    }

    /// Requires `v` to be finite and within `[lo, hi]` (inclusive).
    pub fn in_range(&mut self, key: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && lo <= v && v <= hi) {
            self.push(
                key,
                format!(
                    "must be in [{}, {}] (got {})",
                    fmt_num(lo),
                    fmt_num(hi),
                    fmt_num(v)
                ),
            );
        }
    }

    /// A nested view that prefixes keys with `<this prefix>.prefix.`.
    pub fn scope(&mut self, prefix: &str) -> Scoped<'_> {
        Scoped {
            prefix: join_key(&self.prefix, prefix),
            entries: &mut *self.entries,
        }
    }
}

/// Formats a number the way a person would write it: `-1`, `0.0003`, `1e8`.
fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && v != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Joins a key onto a prefix: `a` + `b` = `a.b`, `a` + `[2]` = `a[2]`.
fn join_key(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else if key.is_empty() {
        prefix.to_string()
    } else if key.starts_with('[') {
        format!("{prefix}{key}")
    } else {
        format!("{prefix}.{key}")
    }
}

// ---------------------------------------------------------------------------
// Key paths

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Seg {
    Key(String),
    Index(usize),
}

fn is_bare_path_key(k: &str) -> bool {
    !k.is_empty()
        && k.chars().all(|c| {
            !matches!(c, '.' | '[' | ']' | '"' | '\'' | '\\')
                && !c.is_whitespace()
                && !c.is_control()
        })
}

fn push_quoted(out: &mut String, k: &str) {
    out.push('"');
    for c in k.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => {
                let n = u32::from(c);
                if n <= 0xFFFF {
                    out.push_str(&format!("\\u{n:04X}"));
                } else {
                    out.push_str(&format!("\\U{n:08X}"));
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Renders a key path: `a.b[2]."c.d"`.
fn fmt_path(segs: &[Seg]) -> String {
    let mut out = String::new();
    for seg in segs {
        match seg {
            Seg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                if is_bare_path_key(k) {
                    out.push_str(k);
                } else {
                    push_quoted(&mut out, k);
                }
            }
            Seg::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// Parses the body of a basic string (after the opening `"`), returning the
/// unescaped text and the rest after the closing `"`.
fn take_basic(s: &str) -> Option<(String, &str)> {
    let mut out = String::new();
    let mut chars = s.char_indices();
    while let Some((i, c)) = chars.next() {
        match c {
            '"' => return Some((out, &s[i + 1..])),
            '\\' => {
                let (_, e) = chars.next()?;
                let hex_len = match e {
                    'n' => {
                        out.push('\n');
                        continue;
                    }
                    't' => {
                        out.push('\t');
                        continue;
                    }
                    'r' => {
                        out.push('\r');
                        continue;
                    }
                    'b' => {
                        out.push('\u{8}');
                        continue;
                    }
                    'f' => {
                        out.push('\u{c}');
                        continue;
                    }
                    'e' => {
                        out.push('\u{1b}');
                        continue;
                    }
                    '"' | '\\' => {
                        out.push(e);
                        continue;
                    }
                    'x' => 2,
                    'u' => 4,
                    'U' => 8,
                    _ => return None,
                };
                let mut n: u32 = 0;
                for _ in 0..hex_len {
                    let (_, h) = chars.next()?;
                    n = n.checked_mul(16)?.checked_add(h.to_digit(16)?)?;
                }
                out.push(char::from_u32(n)?);
            }
            c => out.push(c),
        }
    }
    None
}

/// Parses the body of a literal string (after the opening `'`).
fn take_literal(s: &str) -> Option<(String, &str)> {
    let end = s.find('\'')?;
    Some((s[..end].to_string(), &s[end + 1..]))
}

/// Parses a key path as produced by [`fmt_path`] (and written by hand in
/// validation code): `a.b`, `segments[2].t_s`, `nu[1]`, `plant."mass kg"`.
fn parse_path(s: &str) -> Option<Vec<Seg>> {
    let mut segs = Vec::new();
    if s.is_empty() {
        return Some(segs);
    }
    let mut rest = s;
    loop {
        let (key, after) = if let Some(r) = rest.strip_prefix('"') {
            take_basic(r)?
        } else if let Some(r) = rest.strip_prefix('\'') {
            take_literal(r)?
        } else {
            let end = rest.find(['.', '[']).unwrap_or(rest.len());
            if end == 0 || rest[..end].contains([']', '"', '\'', '\\']) {
                return None;
            }
            (rest[..end].to_string(), &rest[end..])
        };
        segs.push(Seg::Key(key));
        rest = after;
        while let Some(r) = rest.strip_prefix('[') {
            let end = r.find(']')?;
            let idx = r[..end].trim().parse::<usize>().ok()?;
            segs.push(Seg::Index(idx));
            rest = &r[end + 1..];
        }
        if rest.is_empty() {
            return Some(segs);
        }
        rest = rest.strip_prefix('.')?;
        if rest.is_empty() {
            return None;
        }
    }
}

fn is_toml_bare_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '-' || (!c.is_ascii() && c.is_alphanumeric())
}

/// Parses a TOML dotted key at the start of `s` (as it appears in a source
/// line: `a . "b.c" . d`), returning its segments and the rest of `s`.
fn parse_toml_key(s: &str) -> Option<(Vec<Seg>, &str)> {
    let mut segs = Vec::new();
    let mut rest = s;
    loop {
        rest = rest.trim_start_matches([' ', '\t']);
        let (key, after) = if let Some(r) = rest.strip_prefix('"') {
            take_basic(r)?
        } else if let Some(r) = rest.strip_prefix('\'') {
            take_literal(r)?
        } else {
            let end = rest
                .find(|c: char| !is_toml_bare_char(c))
                .unwrap_or(rest.len());
            if end == 0 {
                return None;
            }
            (rest[..end].to_string(), &rest[end..])
        };
        segs.push(Seg::Key(key));
        rest = after.trim_start_matches([' ', '\t']);
        match rest.strip_prefix('.') {
            Some(r) => rest = r,
            None => return Some((segs, rest)),
        }
    }
}

// ---------------------------------------------------------------------------
// Positions

/// Converts a byte offset into a 1-based (line, column-in-chars).
fn line_col(src: &str, off: usize) -> (usize, usize) {
    let mut off = off.min(src.len());
    while !src.is_char_boundary(off) {
        off -= 1;
    }
    let before = &src[..off];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = before.bytes().filter(|&b| b == b'\n').count() + 1;
    let mut text = &src[line_start..off];
    if line_start == 0 {
        text = text.strip_prefix('\u{feff}').unwrap_or(text);
    }
    (line, text.chars().count() + 1)
}

/// Walks `segs` down the parsed document. Returns the byte offset of the
/// deepest node reached (key for table entries, value for array elements) and
/// whether the whole path was found.
fn find_in(root: &DeTable<'_>, segs: &[Seg]) -> (Option<usize>, bool) {
    fn lookup<'t, 'i>(t: &'t DeTable<'i>, k: &str) -> Option<(usize, &'t DeValue<'i>)> {
        t.iter()
            .find(|(key, _)| key.get_ref().as_ref() == k)
            .map(|(key, v)| (key.span().start, v.get_ref()))
    }
    let mut pos = None;
    let mut cur: Option<&DeValue<'_>> = None; // None = the root table
    for seg in segs {
        let next = match (cur, seg) {
            (None, Seg::Key(k)) => lookup(root, k),
            (Some(DeValue::Table(t)), Seg::Key(k)) => lookup(t, k),
            (Some(DeValue::Array(a)), Seg::Index(i)) => {
                a.get(*i).map(|e| (e.span().start, e.get_ref()))
            }
            _ => None,
        };
        match next {
            Some((p, v)) => {
                pos = Some(p);
                cur = Some(v);
            }
            None => return (pos, false),
        }
    }
    (pos, true)
}

// ---------------------------------------------------------------------------
// serde errors

fn path_segs(path: &serde_path_to_error::Path) -> Vec<Seg> {
    use serde_path_to_error::Segment;
    path.iter()
        .map(|s| match s {
            Segment::Seq { index } => Seg::Index(*index),
            Segment::Map { key } => Seg::Key(key.clone()),
            Segment::Enum { variant } => Seg::Key(variant.clone()),
            Segment::Unknown => Seg::Key("?".to_string()),
        })
        .collect()
}

/// Makes toml's message a single line.
fn one_line(msg: &str) -> String {
    msg.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// The backticked name in serde's "missing field `x`" / "unknown field `x`,
/// expected ..." messages.
fn backticked_name<'m>(msg: &'m str, prefix: &str) -> Option<&'m str> {
    let rest = msg.strip_prefix(prefix)?;
    match rest.find("`, ") {
        Some(end) => Some(&rest[..end]),
        None => rest.strip_suffix('`'),
    }
}

fn schema_error(
    file: &Path,
    src: &str,
    err: &serde_path_to_error::Error<toml::de::Error>,
) -> ConfigError {
    let inner = err.inner();
    let message = one_line(inner.message());
    let mut segs = path_segs(err.path());
    for prefix in ["missing field `", "unknown field `"] {
        if let Some(name) = backticked_name(&message, prefix) {
            let named = Seg::Key(name.to_string());
            if segs.last() != Some(&named) {
                segs.push(named);
            }
        }
    }
    let mut message = message;
    let refined = match inner.span().zip(described_value(&message)) {
        Some((span, what)) => match value_inside(src, &span, &what) {
            Ok(found) => Some(found),
            Err(several) => {
                if let Some(keys) = several {
                    message.push_str(&format!(" (one of {keys})"));
                }
                None
            }
        },
        None => None,
    };
    if let Some((path, _)) = &refined {
        segs = path.clone();
    }
    let (line, column) = match (refined, inner.span()) {
        (Some((_, off)), _) => line_col(src, off),
        (None, Some(span)) => line_col(src, span.start),
        (None, None) => {
            let (tree, _) = DeTable::parse_recoverable(src);
            find_in(tree.get_ref(), &segs)
                .0
                .map_or((1, 1), |off| line_col(src, off))
        }
    };
    ConfigError {
        file: file.to_path_buf(),
        line,
        column,
        key: fmt_path(&segs),
        message,
    }
}

/// A type error inside an internally tagged enum (e.g. `[plant]` with its `kind`) is reported
/// by toml at the enclosing table, since serde buffers the table before it reads the tag. When
/// `span` is such a table, the value inside it that the message describes (the first one in
/// source order): its key path and the offset of its key (of its value for an array element).
/// `Err(Some(keys))` when several values fit the description (e.g. two arrays of the same
/// length), `Err(None)` when none does or `span` is no table.
fn value_inside(
    src: &str,
    span: &Range<usize>,
    what: &Leaf,
) -> Result<(Vec<Seg>, usize), Option<String>> {
    let (tree, _) = DeTable::parse_recoverable(src);
    let nodes = collect_nodes(src, tree.get_ref());
    let container = nodes
        .iter()
        .position(|n| n.val_span == *span && n.leaf == Leaf::Table)
        .ok_or(None)?;
    let inside = |mut i: usize| {
        while let Some(p) = nodes[i].parent {
            if p == container {
                return true;
            }
            i = p;
        }
        false
    };
    let mut found: Vec<(usize, &Node)> = nodes
        .iter()
        .enumerate()
        .filter(|(i, n)| n.leaf.is(what) && inside(*i))
        .collect();
    found.sort_by_key(|(_, n)| n.val_span.start);
    match found.as_slice() {
        [(i, n)] => {
            let off = n.key_span.as_ref().map_or(n.val_span.start, |k| k.start);
            Ok((node_path(&nodes, *i), off))
        }
        [] => Err(None),
        several => Err(Some(
            several
                .iter()
                .map(|(i, _)| format!("`{}`", fmt_path(&node_path(&nodes, *i))))
                .collect::<Vec<_>>()
                .join(", "),
        )),
    }
}

// ---------------------------------------------------------------------------
// Syntax errors

/// A key or value of the (recovered) document, flattened for searching.
struct Node {
    parent: Option<usize>,
    seg: Seg,
    depth: usize,
    key_span: Option<Range<usize>>,
    val_span: Range<usize>,
    /// A `[table]` or `[[array]]` element defined by a header.
    header: bool,
    /// What the value is (to find the value a type error describes).
    leaf: Leaf,
}

/// A value of the document as serde's error messages describe it (`string "x"`, `integer
/// `5``, `sequence`, …).
#[derive(Debug, Clone, PartialEq)]
enum Leaf {
    Str(String),
    Int(i128),
    Float(f64),
    Bool(bool),
    Array(usize),
    Table,
    Other,
}

impl Leaf {
    fn of(v: &DeValue<'_>) -> Leaf {
        match v {
            DeValue::String(s) => Leaf::Str(s.to_string()),
            DeValue::Integer(i) => {
                let text = i.as_str().replace('_', "");
                i128::from_str_radix(text.trim_start_matches('+'), i.radix())
                    .map_or(Leaf::Other, Leaf::Int)
            }
            DeValue::Float(f) => parse_float(f.as_str()).map_or(Leaf::Other, Leaf::Float),
            DeValue::Boolean(b) => Leaf::Bool(*b),
            DeValue::Array(a) => Leaf::Array(a.len()),
            DeValue::Table(_) => Leaf::Table,
            DeValue::Datetime(_) => Leaf::Other,
        }
    }

    /// Whether this is the value serde's `unexpected` (the text after `invalid type: ` or
    /// `invalid value: `, up to the `, expected`) describes.
    fn is(&self, what: &Leaf) -> bool {
        match (self, what) {
            (Leaf::Float(a), Leaf::Float(b)) => a == b || (a.is_nan() && b.is_nan()),
            (Leaf::Array(_), Leaf::Array(usize::MAX)) => true,
            (a, b) => a == b,
        }
    }
}

/// A TOML float's text (`1e3`, `-inf`, `nan`, `1_000.5`) as a number.
fn parse_float(text: &str) -> Option<f64> {
    let t = text.replace('_', "");
    match t.trim_start_matches(['+', '-']) {
        "nan" => Some(f64::NAN),
        "inf" if t.starts_with('-') => Some(f64::NEG_INFINITY),
        "inf" => Some(f64::INFINITY),
        _ => t.parse().ok(),
    }
}

/// The value a serde message describes: `invalid type: string "x", expected f64`, `invalid
/// value: integer `-1`, expected u32`, `unknown variant `bogus`, expected one of …`, `invalid
/// length 4, expected …`.
fn described_value(msg: &str) -> Option<Leaf> {
    if let Some(name) = backticked_name(msg, "unknown variant `") {
        return Some(Leaf::Str(name.to_string()));
    }
    if let Some(rest) = msg.strip_prefix("invalid length ") {
        let n = rest.split(|c: char| !c.is_ascii_digit()).next()?;
        return n.parse().ok().map(Leaf::Array);
    }
    let rest = msg
        .strip_prefix("invalid type: ")
        .or_else(|| msg.strip_prefix("invalid value: "))?;
    let what = &rest[..rest.rfind(", expected").unwrap_or(rest.len())];
    let tick = |s: &str| {
        s.strip_prefix('`')
            .and_then(|s| s.strip_suffix('`'))
            .map(str::to_string)
    };
    if let Some(s) = what.strip_prefix("string ") {
        // serde writes the string with Rust's escapes (`{:?}`); the plain ones are enough.
        let body = s.strip_prefix('"')?.strip_suffix('"')?;
        return Some(Leaf::Str(body.replace("\\\"", "\"").replace("\\\\", "\\")));
    }
    if let Some(s) = what.strip_prefix("integer ") {
        return tick(s)?.parse().ok().map(Leaf::Int);
    }
    if let Some(s) = what.strip_prefix("floating point ") {
        let t = tick(s)?;
        return match t.as_str() {
            "NaN" => Some(Leaf::Float(f64::NAN)),
            "inf" => Some(Leaf::Float(f64::INFINITY)),
            "-inf" => Some(Leaf::Float(f64::NEG_INFINITY)),
            t => t.parse().ok().map(Leaf::Float),
        };
    }
    if let Some(s) = what.strip_prefix("boolean ") {
        return tick(s)?.parse().ok().map(Leaf::Bool);
    }
    match what {
        "map" => Some(Leaf::Table),
        "sequence" => Some(Leaf::Array(usize::MAX)),
        _ => None,
    }
}

fn collect_nodes(src: &str, root: &DeTable<'_>) -> Vec<Node> {
    let mut nodes: Vec<Node> = Vec::new();
    let mut values: Vec<&DeValue<'_>> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    let add = |nodes: &mut Vec<Node>,
               parent: Option<usize>,
               seg: Seg,
               key_span: Option<Range<usize>>,
               v: &toml::Spanned<DeValue<'_>>| {
        let val_span = v.span();
        let header = matches!(v.get_ref(), DeValue::Table(_))
            && src
                .get(val_span.start..)
                .is_some_and(|s| s.starts_with('['));
        let depth = parent.map_or(0, |p| nodes[p].depth + 1);
        nodes.push(Node {
            parent,
            seg,
            depth,
            key_span,
            val_span,
            header,
            leaf: Leaf::of(v.get_ref()),
        });
        nodes.len() - 1
    };
    for (k, v) in root.iter() {
        let seg = Seg::Key(k.get_ref().to_string());
        let i = add(&mut nodes, None, seg, Some(k.span()), v);
        values.push(v.get_ref());
        stack.push(i);
    }
    while let Some(i) = stack.pop() {
        match values[i] {
            DeValue::Table(t) => {
                for (k, v) in t.iter() {
                    let seg = Seg::Key(k.get_ref().to_string());
                    let j = add(&mut nodes, Some(i), seg, Some(k.span()), v);
                    values.push(v.get_ref());
                    stack.push(j);
                }
            }
            DeValue::Array(a) => {
                for (n, e) in a.iter().enumerate() {
                    let j = add(&mut nodes, Some(i), Seg::Index(n), None, e);
                    values.push(e.get_ref());
                    stack.push(j);
                }
            }
            _ => {}
        }
    }
    nodes
}

fn node_path(nodes: &[Node], mut i: usize) -> Vec<Seg> {
    let mut segs = vec![nodes[i].seg.clone()];
    while let Some(p) = nodes[i].parent {
        segs.push(nodes[p].seg.clone());
        i = p;
    }
    segs.reverse();
    segs
}

fn span_contains(r: &Range<usize>, off: usize) -> bool {
    (r.start <= off && off < r.end) || (r.start == off && r.end == off)
}

/// Best-effort key path for a syntax error at byte `off`.
fn syntax_key(src: &str, nodes: &[Node], off: usize) -> Vec<Seg> {
    // 1. The deepest recovered key or value that contains the error.
    let containing = nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| {
            span_contains(&n.val_span, off)
                || n.key_span.as_ref().is_some_and(|k| span_contains(k, off))
        })
        .max_by_key(|(_, n)| (n.depth, usize::MAX - n.val_span.len()));
    if let Some((i, _)) = containing {
        return node_path(nodes, i);
    }

    // 2. The table in effect (last header before the error) ...
    let header = nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| n.header && n.val_span.start <= off)
        .max_by_key(|(_, n)| (n.val_span.start, n.depth));
    let mut segs = header.map_or_else(Vec::new, |(i, _)| node_path(nodes, i));

    // ... plus the key written on the error's line.
    let off = off.min(src.len());
    let line_start = src
        .get(..off)
        .and_then(|b| b.rfind('\n'))
        .map_or(0, |i| i + 1);
    let line_end = src
        .get(off..)
        .and_then(|a| a.find('\n'))
        .map_or(src.len(), |i| off + i);
    let line = src.get(line_start..line_end).unwrap_or("");
    let text = line.trim_start_matches(['\u{feff}', ' ', '\t']);
    if let Some(h) = text.strip_prefix('[') {
        // A header line: trust its text, but keep the recovered path (which
        // has the `[[array]]` index) when it names the same table.
        let h = h.strip_prefix('[').unwrap_or(h);
        if let Some((keys, _)) = parse_toml_key(h) {
            let same = header.is_some_and(|(_, n)| n.val_span.start >= line_start)
                && segs
                    .iter()
                    .filter(|s| matches!(s, Seg::Key(_)))
                    .eq(keys.iter());
            if !same {
                return keys;
            }
        }
    } else if let Some((keys, rest)) = parse_toml_key(text)
        && rest.starts_with('=')
    {
        segs.extend(keys);
    }
    segs
}

fn syntax_errors(
    file: &Path,
    src: &str,
    tree: &DeTable<'_>,
    errors: &[toml::de::Error],
) -> ConfigErrors {
    let nodes = collect_nodes(src, tree);
    let mut out: Vec<ConfigError> = Vec::new();
    for e in errors {
        let message = format!("syntax error: {}", one_line(e.message()));
        let (line, column, key) = match e.span() {
            Some(span) => {
                let (line, column) = line_col(src, span.start);
                (line, column, fmt_path(&syntax_key(src, &nodes, span.start)))
            }
            None => (1, 1, String::new()),
        };
        let err = ConfigError {
            file: file.to_path_buf(),
            line,
            column,
            key,
            message,
        };
        // One error per line: toml's recovery often reports a cascade.
        if !out.iter().any(|o| o.line == err.line) {
            out.push(err);
        }
        if out.len() >= MAX_SYNTAX_ERRORS {
            break;
        }
    }
    if out.is_empty() {
        // Not expected: toml reported an error list that we could not use.
        out.push(ConfigError {
            file: file.to_path_buf(),
            line: 1,
            column: 1,
            key: String::new(),
            message: "syntax error".to_string(),
        });
    }
    ConfigErrors(out)
}

#[cfg(test)]
mod tests;
