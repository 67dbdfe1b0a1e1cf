//! Pre-sized per-cycle records for the processes: allocated before the loop, filled without
//! allocating (rows beyond the capacity are counted, not stored), written as CSV afterwards.

use std::io::{self, BufRead, Write};
use std::path::Path;

/// The most memory a process's trace buffer may take \[bytes\]: 512 MiB. `--trace-rows` is
/// bounded so that its widest trace (the controller's) stays under it, and the buffer is the
/// only allocation that grows with the run.
pub const MAX_TRACE_BYTES: u64 = 512 << 20;

/// Bytes of a trace buffer of `rows` rows of `columns` values.
pub const fn trace_bytes(rows: u64, columns: usize) -> u64 {
    rows.saturating_mul(columns as u64 * 8)
}

/// Rows of `N` values.
#[derive(Clone, Debug)]
pub struct Recorder<const N: usize> {
    names: [&'static str; N],
    rows: Vec<[f64; N]>,
    dropped: u64,
}

impl<const N: usize> Recorder<N> {
    /// Room for `capacity` rows (the only allocation).
    pub fn new(names: [&'static str; N], capacity: usize) -> Self {
        Self {
            names,
            rows: Vec::with_capacity(capacity),
            dropped: 0,
        }
    }

    /// Store a row if there is room; never allocates.
    #[inline]
    pub fn push(&mut self, row: [f64; N]) {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row);
        } else {
            self.dropped += 1;
        }
    }

    /// The rows.
    pub fn rows(&self) -> &[[f64; N]] {
        &self.rows
    }

    /// Rows that did not fit.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Write as CSV with a header line (Rust's shortest round-trip float format).
    pub fn write_csv(&self, path: &Path) -> io::Result<()> {
        let mut w = io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(w, "{}", self.names.join(","))?;
        for r in &self.rows {
            for (i, v) in r.iter().enumerate() {
                if i > 0 {
                    w.write_all(b",")?;
                }
                write!(w, "{v}")?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }
}

/// Read a CSV written by [`Recorder::write_csv`]: the header and the rows as numbers.
pub fn read_csv(path: &Path) -> io::Result<(Vec<String>, Vec<Vec<f64>>)> {
    let f = io::BufReader::new(std::fs::File::open(path)?);
    let mut lines = f.lines();
    let header = match lines.next() {
        Some(h) => h?.split(',').map(str::to_string).collect(),
        None => Vec::new(),
    };
    let mut rows = Vec::new();
    for (i, l) in lines.enumerate() {
        let l = l?;
        let row: Result<Vec<f64>, _> = l.split(',').map(str::parse::<f64>).collect();
        rows.push(row.map_err(|e| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{}:{}: {e}", path.display(), i + 2),
            )
        })?);
    }
    Ok((header, rows))
}
