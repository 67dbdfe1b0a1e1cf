//! A column store for simulation traces, written as CSV with Rust's shortest round-trip
//! float formatting (so the file is bit-identical for bit-identical runs).

use std::io::{self, Write};

/// Named columns of equal length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    names: Vec<String>,
    cols: Vec<Vec<f64>>,
}

impl Trace {
    /// An empty trace with these column names, room reserved for `rows` rows.
    pub fn new<S: Into<String>>(names: impl IntoIterator<Item = S>, rows: usize) -> Self {
        let names: Vec<String> = names.into_iter().map(Into::into).collect();
        let cols = names.iter().map(|_| Vec::with_capacity(rows)).collect();
        Self { names, cols }
    }

    /// Append one row; `row` must have one value per column.
    pub fn push(&mut self, row: &[f64]) {
        debug_assert_eq!(row.len(), self.cols.len());
        for (c, v) in self.cols.iter_mut().zip(row) {
            c.push(*v);
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.cols.first().map_or(0, Vec::len)
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The column names.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// A column by name.
    pub fn col(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.cols[i].as_slice())
    }

    /// Write as CSV with a header line.
    pub fn write_csv<W: Write>(&self, w: W) -> io::Result<()> {
        let mut w = io::BufWriter::new(w);
        writeln!(w, "{}", self.names.join(","))?;
        for r in 0..self.len() {
            for (i, c) in self.cols.iter().enumerate() {
                if i > 0 {
                    w.write_all(b",")?;
                }
                write!(w, "{}", c[r])?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trips_floats() {
        let mut t = Trace::new(["t_s", "x"], 2);
        t.push(&[0.0, 0.1 + 0.2]);
        t.push(&[0.001, -1e-300]);
        let mut out = Vec::new();
        t.write_csv(&mut out).unwrap();
        let s = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(lines[0], "t_s,x");
        let v: f64 = lines[1].split(',').nth(1).unwrap().parse().unwrap();
        assert_eq!(v.to_bits(), (0.1f64 + 0.2).to_bits());
        assert_eq!(t.col("x").unwrap().len(), 2);
    }
}
