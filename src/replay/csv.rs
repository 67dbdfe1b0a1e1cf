//! Reading a CSV log another system wrote: its header mapped by `--columns`
//! ([`ColumnSpec`]), its rows streamed line by line (one line buffer, never the whole file),
//! converted to SI and checked against the sample period.
//!
//! [`CsvLog::next_item`] yields, in file order, one [`Item`] per data row (plus a
//! [`Item::Gap`] before a row that follows missing periods). Nothing here decides what to do
//! with a bad row: [`super::replay_csv`] applies the `--on-bad-row` policy.
//!
//! The time checks (`docs/replay.md`): each step between two rows with a finite time must be
//! a whole number `n ≥ 1` of sample periods within ±[`STEP_TOLERANCE`] of a period. `n = 1`
//! is the normal case; `n ≥ 2` is a gap of `n − 1` missing periods (less the rows in between
//! whose time was unusable, each of which stands for one period). A step ≤ 0 is a time going
//! back; a step off the grid, or more rows than periods, is refused.

mod columns;

pub use columns::{Column, ColumnSpec, ColumnSpecError, QUANTITIES, Quantity, Scale};

use std::fmt;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// A step between rows may be off a whole number of periods by this fraction of a period.
pub const STEP_TOLERANCE: f64 = 0.25;

/// A good row, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The row's time \[s\].
    pub t_s: f64,
    /// Position `y` \[m\].
    pub y_m: f64,
    /// Load pressure `P_L` \[Pa\].
    pub p_l_pa: f64,
    /// Spool signal `v_e` \[V\].
    pub v_e_v: f64,
    /// The command the rig applied after this sample \[V\].
    pub u_v: f64,
    /// The file's reference `y_d` \[m\], when `--columns` maps one.
    pub reference_m: Option<f64>,
}

/// What is wrong with a row.
#[derive(Clone, Debug, PartialEq)]
pub enum ProblemKind {
    /// The row has another number of fields than the header (structural).
    FieldCount {
        /// Fields in the row.
        found: usize,
        /// Fields in the header.
        expected: usize,
    },
    /// The line is not UTF-8 text (structural).
    NotText,
    /// A field is not a number (structural).
    Unparsable {
        /// The field's text.
        text: String,
    },
    /// The time is not after the previous row's (structural).
    NotIncreasing {
        /// The previous row with a usable time.
        previous_line: u64,
        /// Its time \[s\].
        previous_t_s: f64,
        /// This row's time \[s\].
        t_s: f64,
    },
    /// The step from the previous row is not a whole number of periods (structural).
    OffGrid {
        /// The step \[s\].
        step_s: f64,
        /// The step in periods.
        periods: f64,
    },
    /// More rows than periods since the previous row with a usable time (structural).
    Crowded {
        /// Rows since that row, this one included.
        rows: u64,
        /// Periods since that row.
        periods: u64,
    },
    /// Periods are missing before this row (policy).
    Gap {
        /// How many.
        missing: u64,
        /// The step from the previous row with a usable time \[s\].
        step_s: f64,
    },
    /// A field is empty, NaN, infinite or a missing-value marker (policy).
    NotFinite {
        /// The field's text.
        text: String,
    },
    /// The line is blank (policy; blank lines at the end of the file are ignored).
    Blank,
}

impl ProblemKind {
    /// Whether the row refuses the file whatever the policy.
    pub fn is_structural(&self) -> bool {
        !matches!(
            self,
            ProblemKind::Gap { .. } | ProblemKind::NotFinite { .. } | ProblemKind::Blank
        )
    }
}

/// A problem with one row: its line (1-based, the header is a line), the column (header
/// name) when one field is to blame, and what.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// The line number, 1-based.
    pub line: u64,
    /// The header name of the field at fault.
    pub column: Option<String>,
    /// What is wrong.
    pub kind: ProblemKind,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "row {}", self.line)?;
        if let Some(c) = &self.column {
            write!(f, ", column `{c}`")?;
        }
        f.write_str(": ")?;
        match &self.kind {
            ProblemKind::FieldCount { found, expected } => {
                write!(f, "{found} fields, the header has {expected}")
            }
            ProblemKind::NotText => f.write_str("not UTF-8 text"),
            ProblemKind::Unparsable { text } => write!(f, "`{text}` is not a number"),
            ProblemKind::NotIncreasing {
                previous_line,
                previous_t_s,
                t_s,
            } => write!(
                f,
                "time goes back: {t_s} s after {previous_t_s} s at row {previous_line}"
            ),
            ProblemKind::OffGrid { step_s, periods } => write!(
                f,
                "time step {step_s:.9} s is {periods:.3} sample periods, not a whole number \
                 (±{STEP_TOLERANCE})"
            ),
            ProblemKind::Crowded { rows, periods } => write!(
                f,
                "{rows} rows in {periods} sample period(s) since the previous row with a time"
            ),
            ProblemKind::Gap { missing, step_s } => write!(
                f,
                "gap: {missing} sample period(s) missing before this row (time step {step_s:.9} s)"
            ),
            ProblemKind::NotFinite { text } if text.is_empty() => f.write_str("empty"),
            ProblemKind::NotFinite { text } => write!(f, "`{text}` is not a finite number"),
            ProblemKind::Blank => f.write_str("blank line"),
        }
    }
}

/// One step of the file.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// A good row, one period after the previous item.
    Sample {
        /// Its line.
        line: u64,
        /// Its values.
        sample: Sample,
    },
    /// A row with an empty or non-finite field, or a blank line: one period without a sample.
    Bad(Problem),
    /// Missing periods before the row of `problem.line` (the row itself follows as its own
    /// item).
    Gap(Problem),
    /// A row that refuses the file.
    Structural(Problem),
}

/// Why a CSV log cannot be read at all.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file does not open.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Reading failed.
    #[error("cannot read {} at line {line}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The line being read.
        line: u64,
        /// The cause.
        source: std::io::Error,
    },
    /// No header line.
    #[error("{}: the file is empty (no header line)", path.display())]
    NoHeader {
        /// The file.
        path: PathBuf,
    },
    /// Columns `--columns` names are not in the header.
    #[error(
        "{}: row 1: no column {} in the header (found: {})",
        path.display(),
        missing.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", "),
        found.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", ")
    )]
    MissingColumns {
        /// The file.
        path: PathBuf,
        /// `quantity=header` of each missing one.
        missing: Vec<String>,
        /// The header's names.
        found: Vec<String>,
    },
    /// A column `--columns` names is in the header twice.
    #[error("{}: row 1, column `{header}`: the header names it twice", path.display())]
    Ambiguous {
        /// The file.
        path: PathBuf,
        /// The name.
        header: String,
    },
}

impl CsvError {
    /// Whether the file's content is to blame (exit 65), not reading it (exit 1).
    pub fn is_data(&self) -> bool {
        !matches!(self, CsvError::Open { .. } | CsvError::Read { .. })
    }
}

/// A field's text without spaces and one pair of surrounding double quotes.
fn unquote(s: &str) -> &str {
    let s = s.trim();
    s.strip_prefix('"')
        .and_then(|s| s.strip_suffix('"'))
        .unwrap_or(s)
        .trim()
}

/// Missing-value markers other loggers write, read as NaN (besides an empty field).
const MISSING_MARKERS: [&str; 5] = ["na", "n/a", "null", "none", "-nan"];

/// A field's value, `Err` with the problem when it is not a finite number.
fn number(text: &str) -> Result<f64, ProblemKind> {
    let t = unquote(text);
    if t.is_empty() || MISSING_MARKERS.iter().any(|m| t.eq_ignore_ascii_case(m)) {
        return Err(ProblemKind::NotFinite {
            text: t.to_string(),
        });
    }
    match t.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        Ok(_) => Err(ProblemKind::NotFinite {
            text: t.to_string(),
        }),
        Err(_) => Err(ProblemKind::Unparsable {
            text: t.to_string(),
        }),
    }
}

/// The time bookkeeping of [`CsvLog`].
#[derive(Debug, Default)]
struct Timeline {
    /// The last row with a usable time: line, time \[s\].
    last: Option<(u64, f64)>,
    /// Rows since it (each stands for one period).
    rows_since: u64,
}

/// A CSV log being read.
pub struct CsvLog<R> {
    path: PathBuf,
    reader: R,
    buf: Vec<u8>,
    line: u64,
    fields: usize,
    /// The field index of each quantity of [`QUANTITIES`].
    index: [Option<usize>; 6],
    /// Its conversion.
    scale: [Scale; 6],
    header: Vec<String>,
    period_s: f64,
    time: Timeline,
    /// Blank lines not yet reported (ignored if only blank lines follow).
    blank: Vec<u64>,
    pending: std::collections::VecDeque<Item>,
    rows: u64,
}

impl CsvLog<std::io::BufReader<std::fs::File>> {
    /// Open `path` and read its header.
    pub fn open(path: &Path, spec: &ColumnSpec, period_s: f64) -> Result<Self, CsvError> {
        let f = std::fs::File::open(path).map_err(|source| CsvError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        Self::new(
            path,
            std::io::BufReader::with_capacity(1 << 16, f),
            spec,
            period_s,
        )
    }
}

impl<R: BufRead> CsvLog<R> {
    /// A log read from `reader` (named `path` in messages); reads the header line.
    pub fn new(path: &Path, reader: R, spec: &ColumnSpec, period_s: f64) -> Result<Self, CsvError> {
        let mut log = Self {
            path: path.to_path_buf(),
            reader,
            buf: Vec::with_capacity(256),
            line: 0,
            fields: 0,
            index: [None; 6],
            scale: [Scale::Mul(1.0); 6],
            header: Vec::new(),
            period_s,
            time: Timeline::default(),
            blank: Vec::new(),
            pending: std::collections::VecDeque::new(),
            rows: 0,
        };
        if !log.read_line()? {
            return Err(CsvError::NoHeader { path: log.path });
        }
        let text = String::from_utf8_lossy(&log.buf);
        let text = text.trim_start_matches('\u{feff}');
        log.header = text.split(',').map(|h| unquote(h).to_string()).collect();
        log.fields = log.header.len();
        let mut missing = Vec::new();
        for q in QUANTITIES {
            let Some(c) = spec.get(q) else { continue };
            let mut at = log
                .header
                .iter()
                .enumerate()
                .filter(|(_, h)| **h == c.header);
            match (at.next(), at.next()) {
                (Some((i, _)), None) => {
                    log.index[q as usize] = Some(i);
                    log.scale[q as usize] = c.scale;
                }
                (Some(_), Some(_)) => {
                    return Err(CsvError::Ambiguous {
                        path: log.path,
                        header: c.header.clone(),
                    });
                }
                (None, _) => missing.push(format!("{}={}", q.key(), c.header)),
            }
        }
        if !missing.is_empty() {
            return Err(CsvError::MissingColumns {
                path: log.path,
                missing,
                found: log.header,
            });
        }
        Ok(log)
    }

    /// The file's name as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Data lines read so far (blank ones included).
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Read the next line into `buf` without its line ending; false at the end.
    fn read_line(&mut self) -> Result<bool, CsvError> {
        self.buf.clear();
        let n = self
            .reader
            .read_until(b'\n', &mut self.buf)
            .map_err(|source| CsvError::Read {
                path: self.path.clone(),
                line: self.line + 1,
                source,
            })?;
        if n == 0 {
            return Ok(false);
        }
        self.line += 1;
        while matches!(self.buf.last(), Some(b'\n' | b'\r')) {
            self.buf.pop();
        }
        Ok(true)
    }

    /// The next item, `None` at the end of the file.
    pub fn next_item(&mut self) -> Result<Option<Item>, CsvError> {
        loop {
            if let Some(item) = self.pending.pop_front() {
                return Ok(Some(item));
            }
            if !self.read_line()? {
                return Ok(None);
            }
            self.rows += 1;
            self.parse_row();
        }
    }

    /// A problem of the current line.
    fn problem(&self, column: Option<usize>, kind: ProblemKind) -> Problem {
        Problem {
            line: self.line,
            column: column.map(|i| self.header[i].clone()),
            kind,
        }
    }

    /// Parse the line in `buf` into `pending`.
    fn parse_row(&mut self) {
        let line = self.line;
        let buf = std::mem::take(&mut self.buf);
        self.parse_text(line, &buf);
        self.buf = buf;
    }

    fn parse_text(&mut self, line: u64, bytes: &[u8]) {
        let Ok(text) = std::str::from_utf8(bytes) else {
            self.flush_blank();
            let p = self.problem(None, ProblemKind::NotText);
            self.time.rows_since += 1;
            self.pending.push_back(Item::Structural(p));
            return;
        };
        if text.trim().is_empty() {
            self.blank.push(line);
            return;
        }
        self.flush_blank();
        let mut values = [f64::NAN; 6];
        let mut first_bad: Option<(usize, ProblemKind)> = None;
        let mut found = 0;
        for (i, field) in text.split(',').enumerate() {
            found += 1;
            let Some(q) = self.index.iter().position(|x| *x == Some(i)) else {
                continue;
            };
            match number(field) {
                Ok(x) => values[q] = self.scale[q].to_si(x),
                Err(kind) => {
                    // A structural problem outranks a missing value in the same row.
                    let worse = first_bad
                        .as_ref()
                        .is_none_or(|(_, k)| !k.is_structural() && kind.is_structural());
                    if worse {
                        first_bad = Some((i, kind));
                    }
                }
            }
        }
        if found != self.fields {
            let p = self.problem(
                None,
                ProblemKind::FieldCount {
                    found,
                    expected: self.fields,
                },
            );
            self.time.rows_since += 1;
            self.pending.push_back(Item::Structural(p));
            return;
        }
        let t = values[Quantity::Time as usize];
        let time_problem = if t.is_finite() {
            self.check_time(line, t)
        } else {
            self.time.rows_since += 1;
            None
        };
        if let Some(p) = time_problem {
            self.pending.push_back(p);
        }
        let item = match first_bad {
            Some((i, kind)) => {
                let p = self.problem(Some(i), kind);
                if p.kind.is_structural() {
                    Item::Structural(p)
                } else {
                    Item::Bad(p)
                }
            }
            None => Item::Sample {
                line,
                sample: Sample {
                    t_s: t,
                    y_m: values[Quantity::Position as usize],
                    p_l_pa: values[Quantity::Pressure as usize],
                    v_e_v: values[Quantity::Spool as usize],
                    u_v: values[Quantity::Command as usize],
                    reference_m: self.index[Quantity::Reference as usize]
                        .map(|_| values[Quantity::Reference as usize]),
                },
            },
        };
        // A row whose time is refused is reported once, by its time problem.
        let time_refused =
            matches!(self.pending.back(), Some(Item::Structural(p)) if p.line == line);
        if !(time_refused && matches!(item, Item::Sample { .. })) {
            self.pending.push_back(item);
        }
    }

    /// Blank lines followed by a row are bad rows, one period each.
    fn flush_blank(&mut self) {
        for line in std::mem::take(&mut self.blank) {
            self.time.rows_since += 1;
            self.pending.push_back(Item::Bad(Problem {
                line,
                column: None,
                kind: ProblemKind::Blank,
            }));
        }
    }

    /// Check the time `t` of row `line` against the last usable one; the time problem, if
    /// any (a refused time leaves the last usable time as it was, and the row stands for no
    /// period).
    fn check_time(&mut self, line: u64, t: f64) -> Option<Item> {
        let time_col = self.index[Quantity::Time as usize];
        let rows = self.time.rows_since + 1;
        let Some((previous_line, previous_t_s)) = self.time.last else {
            self.time = Timeline {
                last: Some((line, t)),
                rows_since: 0,
            };
            return None;
        };
        let step_s = t - previous_t_s;
        let periods = step_s / self.period_s;
        let n = periods.round();
        let refused = if step_s <= 0.0 {
            Some(ProblemKind::NotIncreasing {
                previous_line,
                previous_t_s,
                t_s: t,
            })
        } else if n < 1.0 || (periods - n).abs() > STEP_TOLERANCE {
            Some(ProblemKind::OffGrid { step_s, periods })
        } else {
            None
        };
        if let Some(kind) = refused {
            return Some(Item::Structural(self.problem(time_col, kind)));
        }
        // At most 2.6e12 periods for a time in ns; the cast saturates beyond.
        let n = n as u64;
        self.time = Timeline {
            last: Some((line, t)),
            rows_since: 0,
        };
        if n < rows {
            Some(Item::Structural(self.problem(
                time_col,
                ProblemKind::Crowded { rows, periods: n },
            )))
        } else if n > rows {
            Some(Item::Gap(self.problem(
                time_col,
                ProblemKind::Gap {
                    missing: n - rows,
                    step_s,
                },
            )))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = "time=t_ms:ms,position=x:mm,pressure=pl:bar,spool=ve:mV,command=u:V";

    fn items(text: &str) -> Result<Vec<Item>, CsvError> {
        let spec = ColumnSpec::parse(SPEC).unwrap();
        let mut log = CsvLog::new(Path::new("log.csv"), text.as_bytes(), &spec, 1e-3)?;
        let mut out = Vec::new();
        while let Some(i) = log.next_item()? {
            out.push(i);
        }
        Ok(out)
    }

    fn kinds(text: &str) -> Vec<String> {
        items(text)
            .unwrap()
            .iter()
            .map(|i| match i {
                Item::Sample { line, .. } => format!("{line} ok"),
                Item::Bad(p) => format!("bad {p}"),
                Item::Gap(p) => format!("gap {p}"),
                Item::Structural(p) => format!("refused {p}"),
            })
            .collect()
    }

    #[test]
    fn a_clean_log_converts_to_si_in_any_column_order() {
        let it = items("u,ve,\"t_ms\",pl,x,extra\n1.5,-20,0,12,3.5,x\n1.25,20,1,12.5,3.75,y\n\n")
            .unwrap();
        assert_eq!(it.len(), 2, "{it:?}");
        let Item::Sample { line, sample } = &it[1] else {
            panic!("{it:?}")
        };
        assert_eq!(*line, 3);
        assert_eq!(sample.t_s, 0.001);
        assert_eq!(sample.y_m, 3.75 / 1e3);
        assert_eq!(sample.p_l_pa, 12.5e5);
        assert_eq!(sample.v_e_v, 0.02);
        assert_eq!(sample.u_v, 1.25);
        assert_eq!(sample.reference_m, None);
    }

    #[test]
    fn each_bad_row_is_named_with_its_line_and_column() {
        let h = "t_ms,x,pl,ve,u\n";
        let k = kinds(&format!("{h}0,1,1,1,1\n1,NaN,1,1,1\n2,1,,1,1\n3,1,1,1,1\n"));
        assert_eq!(k[1], "bad row 3, column `x`: `NaN` is not a finite number");
        assert_eq!(k[2], "bad row 4, column `pl`: empty");
        assert_eq!(k[3], "5 ok");
        let k = kinds(&format!(
            "{h}0,1,1,1,1\n1,1,1,1,1\n0.5,1,1,1,1\n2,1,1,1,1\n"
        ));
        assert_eq!(
            k[2],
            "refused row 4, column `t_ms`: time goes back: 0.0005 s after 0.001 s at row 3"
        );
        assert_eq!(k[3], "5 ok", "the row after the glitch fits: {k:?}");
        let k = kinds(&format!("{h}0,1,1,1,1\n1,1,1,1,1\n5,1,1,1,1\n"));
        assert_eq!(
            k[2],
            "gap row 4, column `t_ms`: gap: 3 sample period(s) missing before this row \
             (time step 0.004000000 s)"
        );
        assert_eq!(k[3], "4 ok");
        let k = kinds(&format!("{h}0,1,1,1,1\n1.5,1,1,1,1\n"));
        assert!(
            k[1].starts_with("refused row 3, column `t_ms`: time step"),
            "{k:?}"
        );
        let k = kinds(&format!(
            "{h}0,1,1,1,1\n1,1,abc,1,1\n2,1,1,1\n\n4,1,1,1,1\n"
        ));
        assert_eq!(k[1], "refused row 3, column `pl`: `abc` is not a number");
        assert_eq!(k[2], "refused row 4: 4 fields, the header has 5");
        assert_eq!(k[3], "bad row 5: blank line");
        assert_eq!(k[4], "6 ok", "{k:?}");
        let k = kinds(&format!("{h}0,1,1,1,1\n,1,1,1,1\n2,1,1,1,1\n"));
        assert_eq!(k, ["2 ok", "bad row 3, column `t_ms`: empty", "4 ok"]);
        let k = kinds(&format!("{h}0,1,1,1,1\n,1,1,1,1\n1,1,1,1,1\n"));
        assert_eq!(
            k[2],
            "refused row 4, column `t_ms`: 2 rows in 1 sample period(s) since the previous \
             row with a time"
        );
    }

    #[test]
    fn a_missing_column_lists_the_header() {
        let e = items("time,x,pl,ve,u\n0,1,1,1,1\n").unwrap_err();
        assert!(e.is_data());
        assert_eq!(
            e.to_string(),
            "log.csv: row 1: no column `time=t_ms` in the header (found: `time`, `x`, `pl`, \
             `ve`, `u`)"
        );
        assert!(matches!(items(""), Err(CsvError::NoHeader { .. })));
    }
}
