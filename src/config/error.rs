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
    let src = std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let value = parse_str(path, &src)?;
    Ok((value, src))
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
    let (line, column) = match inner.span() {
        Some(span) => line_col(src, span.start),
        None => {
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
mod tests {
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
}
