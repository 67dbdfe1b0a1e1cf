//! The memory an offline simulation will allocate, computed from its config before anything
//! is allocated, and the limit it must stay under.
//!
//! The simulations keep their whole trace (and the manipulator its per-sample estimates) in
//! memory and write it afterwards; streaming is not built. So the number of samples a config
//! asks for decides the memory: a day at 1 kHz with one variant is 86.4e6 rows of 14 columns,
//! about 19 GB. Each study says what it will need ([`super::closed_loop::memory_bytes`],
//! [`super::observers::memory_bytes`], [`super::manipulator::memory_bytes`]); the command
//! refuses a run above [`MAX_SIM_BYTES`] with both numbers, before it starts.

/// The most memory an offline simulation may plan to allocate \[bytes\]: 2 GiB, a fixed cap
/// (the same on every machine, so a config that runs on one runs on another).
pub const MAX_SIM_BYTES: u64 = 2 << 30;

/// What a heap allocation costs beyond its payload \[bytes\] (a `Vec`'s header in its parent
/// and the allocator's bookkeeping), counted once per row.
pub const PER_ALLOCATION_BYTES: u64 = 24 + 16;

/// The largest step count [`steps`] returns: 2^53, below which every integer is exact in an
/// `f64` (the declared ranges allow at most 2.6e12 steps).
pub const MAX_STEPS: u64 = 1 << 53;

/// `round(duration_s / period_s)`, the index of a run's last sample. Exact for every config
/// inside its declared ranges (at most 2.6e12); outside them (never after validation) a
/// non-finite or negative ratio gives 0 and a larger one [`MAX_STEPS`], never a wrapped or
/// saturated `u64`.
pub fn steps(duration_s: f64, period_s: f64) -> u64 {
    let r = (duration_s / period_s).round();
    if r.is_finite() && r >= 0.0 {
        // In [0, 2^53]: the conversion is exact.
        r.min(MAX_STEPS as f64) as u64
    } else {
        0
    }
}

/// Bytes of `rows` rows of `columns` `f64`s, each row its own allocation (saturating: a
/// product above `u64::MAX` is refused like any other over the limit).
pub fn row_bytes(rows: u64, columns: u64) -> u64 {
    rows.saturating_mul(
        columns
            .saturating_mul(8)
            .saturating_add(PER_ALLOCATION_BYTES),
    )
}

/// A planned run over the memory limit.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the run would need {} of memory ({rows} trace rows of {columns} columns{extra}), more than the limit of {}; shorten run.duration_s, raise run.trace_every or lengthen run.sample_period_s",
    fmt_bytes(*.bytes),
    fmt_bytes(*.limit)
)]
pub struct OverBudget {
    /// What it would need \[bytes\].
    pub bytes: u64,
    /// The limit \[bytes\].
    pub limit: u64,
    /// Rows of its trace.
    pub rows: u64,
    /// Columns of its trace.
    pub columns: u64,
    /// What else it keeps (e.g. `, plus 2 per-sample estimates`), or empty.
    pub extra: String,
}

/// A planned allocation of a simulation: its trace shape and its total.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    /// Rows of its trace.
    pub rows: u64,
    /// Columns of its trace.
    pub columns: u64,
    /// What else it keeps, said in the message, or empty.
    pub extra: String,
    /// Every buffer it will allocate, together \[bytes\].
    pub bytes: u64,
}

impl Plan {
    /// `Ok(bytes)` when the plan fits under [`MAX_SIM_BYTES`], else the refusal.
    pub fn check(self) -> Result<u64, OverBudget> {
        self.check_against(MAX_SIM_BYTES)
    }

    /// As [`Plan::check`] against `limit`.
    pub fn check_against(self, limit: u64) -> Result<u64, OverBudget> {
        if self.bytes <= limit {
            Ok(self.bytes)
        } else {
            Err(OverBudget {
                bytes: self.bytes,
                limit,
                rows: self.rows,
                columns: self.columns,
                extra: self.extra,
            })
        }
    }
}

/// `1.5 GiB (1610612736 bytes)`: readable and exact.
pub fn fmt_bytes(b: u64) -> String {
    const UNITS: [&str; 6] = ["bytes", "KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = b as f64;
    let mut i = 0;
    while v >= 1024.0 && i + 1 < UNITS.len() {
        v /= 1024.0;
        i += 1;
    }
    if i == 0 {
        format!("{b} bytes")
    } else {
        format!("{v:.1} {} ({b} bytes)", UNITS[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_exact_in_range_and_never_wrap_outside() {
        assert_eq!(steps(12.0, 1e-3), 12_000);
        assert_eq!(steps(2_592_000.0, 1e-6), 2_592_000_000_000);
        assert_eq!(steps(f64::NAN, 1e-3), 0);
        assert_eq!(steps(-1.0, 1e-3), 0);
        assert_eq!(steps(1e300, 1e-3), MAX_STEPS);
        assert_eq!(steps(f64::INFINITY, 1e-3), 0);
    }

    #[test]
    fn a_plan_over_the_limit_says_both_numbers() {
        assert_eq!(row_bytes(10, 2), 10 * (16 + PER_ALLOCATION_BYTES));
        assert_eq!(row_bytes(u64::MAX, 3), u64::MAX);
        let plan = |bytes| Plan {
            rows: 5,
            columns: 3,
            extra: String::new(),
            bytes,
        };
        assert_eq!(plan(100).check_against(100), Ok(100));
        let e = plan(3 << 30).check().unwrap_err();
        let m = e.to_string();
        assert!(m.contains("3.0 GiB (3221225472 bytes)"), "{m}");
        assert!(m.contains("limit of 2.0 GiB (2147483648 bytes)"), "{m}");
        assert!(m.contains("5 trace rows of 3 columns"), "{m}");
    }
}
