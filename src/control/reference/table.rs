//! `kind = "table"`: reading the CSV file (format in the [module docs](super)), computing
//! missing derivative columns, and interpolating.

use std::path::Path;

use super::{RefSample, ReferenceError};

/// Columns of a CSV table: `t_s` strictly increasing, `cols` = `[y, ẏ, ÿ, y⃛]`, all the same
/// length (≥ 2).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Table {
    pub(super) t_s: Vec<f64>,
    pub(super) cols: [Vec<f64>; 4],
}

impl Table {
    /// Linear interpolation of each column; the first/last `y` at rest outside the range.
    #[inline]
    pub(super) fn at(&self, t_s: f64) -> RefSample {
        let t = &self.t_s;
        let [y, yd, ydd, yddd] = &self.cols;
        let last = t.len() - 1;
        if t_s < t[0] {
            return RefSample::at_rest(y[0]);
        }
        if t_s > t[last] {
            return RefSample::at_rest(y[last]);
        }
        if t_s == t[last] {
            return RefSample {
                y_m: y[last],
                y_dot_m_s: yd[last],
                y_ddot_m_s2: ydd[last],
                y_dddot_m_s3: yddd[last],
            };
        }
        // t[0] ≤ t_s < t[last], so 1 ≤ k ≤ last.
        let k = t.partition_point(|&x| x <= t_s);
        let (i, j) = (k - 1, k);
        let alpha = (t_s - t[i]) / (t[j] - t[i]);
        let lerp = |c: &[f64]| c[i] + alpha * (c[j] - c[i]);
        RefSample {
            y_m: lerp(y),
            y_dot_m_s: lerp(yd),
            y_ddot_m_s2: lerp(ydd),
            y_dddot_m_s3: lerp(yddd),
        }
    }
}

/// Header names, in [`Table::cols`] order after `t_s`.
const COLUMNS: [&str; 5] = ["t_s", "y_m", "y_dot_m_s", "y_ddot_m_s2", "y_dddot_m_s3"];

/// Parses the CSV text of a table (format in the module docs); `path` is for errors only.
pub(super) fn parse_table(text: &str, path: &Path) -> Result<Table, ReferenceError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let parse_err = |line: usize, message: String| ReferenceError::Parse {
        path: path.to_owned(),
        line,
        message,
    };
    // Field index → column index in COLUMNS.
    let mut header: Option<Vec<usize>> = None;
    // COLUMNS order: t, y, ẏ, ÿ, y⃛.
    let mut data: [Vec<f64>; 5] = Default::default();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let Some(map) = &header else {
            let mut map = Vec::new();
            for name in trimmed.split(',').map(str::trim) {
                let Some(c) = COLUMNS.iter().position(|&n| n == name) else {
                    return Err(ReferenceError::UnknownColumn {
                        path: path.to_owned(),
                        line,
                        name: name.to_owned(),
                    });
                };
                if map.contains(&c) {
                    return Err(parse_err(line, format!("column `{name}` appears twice")));
                }
                map.push(c);
            }
            for required in [0, 1] {
                if !map.contains(&required) {
                    let name = COLUMNS[required];
                    return Err(parse_err(line, format!("header lacks column `{name}`")));
                }
            }
            header = Some(map);
            continue;
        };
        let n_fields = trimmed.split(',').count();
        if n_fields != map.len() {
            return Err(parse_err(
                line,
                format!("expected {} fields, got {n_fields}", map.len()),
            ));
        }
        for (field, &c) in trimmed.split(',').map(str::trim).zip(map) {
            let v: f64 = field
                .parse()
                .map_err(|_| parse_err(line, format!("`{field}` is not a number")))?;
            if !v.is_finite() {
                return Err(parse_err(line, format!("`{field}` is not finite")));
            }
            data[c].push(v);
        }
        let t = &data[0];
        if let [.., prev, cur] = t[..]
            && cur <= prev
        {
            return Err(ReferenceError::NonMonotonicTime {
                path: path.to_owned(),
                line,
                t_s: cur,
                previous_s: prev,
            });
        }
    }
    let map = header.unwrap_or_default();
    let rows = data[0].len();
    let computes = (2..5).any(|c| !map.contains(&c));
    let min = if computes { 3 } else { 2 };
    if rows < min {
        return Err(ReferenceError::TooFewRows {
            path: path.to_owned(),
            rows,
            min,
        });
    }
    let [t_s, y, mut yd, mut ydd, mut yddd] = data;
    if !map.contains(&2) {
        yd = differentiate(&t_s, &y);
    }
    if !map.contains(&3) {
        ydd = differentiate(&t_s, &yd);
    }
    if !map.contains(&4) {
        yddd = differentiate(&t_s, &ydd);
    }
    Ok(Table {
        t_s,
        cols: [y, yd, ydd, yddd],
    })
}

/// Rows in the finite-difference stencil of [`differentiate`].
const STENCIL: usize = 5;

/// `df/dt` at every row: the derivative at `t[i]` of the polynomial through the `STENCIL` (5)
/// rows nearest `i` (a centred window, moved inward at the first and last two rows; fewer rows
/// if the table is shorter). On a uniform grid that is the five-point central difference
/// `(f_{i−2} − 8f_{i−1} + 8f_{i+1} − f_{i+2})/(12h)`, error `O(h⁴)`; at the ends it is one-sided,
/// `O(h³)`. Being of higher order than three-point differences matters when the columns are
/// cascaded (`y → ẏ → ÿ → y⃛`): each stage turns the previous stage's end-row error into
/// `1/h` times as much, which three-point ends make `O(1)` in `y⃛`.
/// Needs `t.len() ≥ 2`, `t` strictly increasing.
fn differentiate(t: &[f64], f: &[f64]) -> Vec<f64> {
    let n = t.len();
    let m = STENCIL.min(n);
    (0..n)
        .map(|i| {
            let j = i.saturating_sub(m / 2).min(n - m);
            let (xs, fs) = (&t[j..j + m], &f[j..j + m]);
            let x = t[i];
            // Σ_a f_a·L_a′(x), L_a′(x) = Σ_{b≠a} 1/(x_a − x_b)·Π_{c≠a,b} (x − x_c)/(x_a − x_c).
            let mut d = 0.0;
            for a in 0..m {
                let mut la = 0.0;
                for b in (0..m).filter(|&b| b != a) {
                    let mut term = 1.0 / (xs[a] - xs[b]);
                    for c in (0..m).filter(|&c| c != a && c != b) {
                        term *= (x - xs[c]) / (xs[a] - xs[c]);
                    }
                    la += term;
                }
                d += fs[a] * la;
            }
            d
        })
        .collect()
}

/// Writes `rows` of `[t, y, ẏ, ÿ, y⃛]` as CSV with the given columns (test helper).
#[cfg(test)]
pub(super) fn to_csv(columns: &[usize], rows: impl Iterator<Item = [f64; 5]>) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let names: Vec<&str> = columns.iter().map(|&c| COLUMNS[c]).collect();
    let _ = writeln!(s, "{}", names.join(","));
    for r in rows {
        let fields: Vec<String> = columns.iter().map(|&c| format!("{}", r[c])).collect();
        let _ = writeln!(s, "{}", fields.join(", "));
    }
    s
}
