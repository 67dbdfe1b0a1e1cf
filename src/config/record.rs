//! `[record]`: how a run is recorded — the queues between the controller and the recorder,
//! how long a lockstep controller waits for a recorder that fell behind, when a timer-mode
//! controller calls it lost, and how the recorder closes chunks and splits files.

use serde::{Deserialize, Serialize};

use super::Scoped;
use super::params::bounds::*;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use super::runtime::MAX_TELEMETRY_BUFFER;

/// The `[record]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordConfig {
    /// The longest recorder stall the queues absorb without losing a frame \[s\]; the
    /// journal, telemetry and plant queues hold `stall_s / run.sample_period_s` frames
    /// (at least `ipc.telemetry_buffer`, at most [`MAX_TELEMETRY_BUFFER`]). Default 2.
    pub stall_s: f64,
    /// Lockstep: the longest wait for a recorder a whole queue behind before the controller
    /// calls it lost and goes on without waiting \[s\]. Default 5.
    pub wait_s: f64,
    /// Timer and triggered modes: no acknowledgement for this long while journal frames are
    /// outstanding and the recorder is called lost \[s\]. Default 2.
    pub lost_after_s: f64,
    /// The recorder closes a chunk (its bytes reach the file) at least this often \[s\].
    /// Default 0.5.
    pub chunk_s: f64,
    /// The recorder flushes each closed chunk to the disk (`fdatasync`), so a power cut loses
    /// at most the open chunk. Default true.
    pub fsync: bool,
    /// Start a new file after this much recorded time \[s\]; none: one file per run.
    pub split_s: Option<f64>,
    /// Start a new file after this many MiB; none: no size limit.
    pub split_mib: Option<u64>,
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self {
            stall_s: 2.0,
            wait_s: 5.0,
            lost_after_s: 2.0,
            chunk_s: 0.5,
            fsync: true,
            split_s: None,
            split_mib: None,
        }
    }
}

/// The most MiB a file may be split at (1 TiB).
pub const MAX_SPLIT_MIB: u64 = 1 << 20;

/// `[record]`'s keys.
pub const RECORD_PARAMS: &[Param] = &[
    p(
        "stall_s",
        "s",
        Val("2.0"),
        PositiveAtMost(60.0),
        "",
        false,
        "longest recorder stall the queues absorb: the journal, telemetry and plant queues hold `stall_s / run.sample_period_s` frames (at least `ipc.telemetry_buffer`, at most 65536)",
    ),
    p(
        "wait_s",
        "s",
        Val("5.0"),
        PositiveAtMost(MAX_TIMEOUT_S),
        "",
        false,
        "lockstep: longest wait for a recorder a whole queue behind; then it is called lost and the run goes on without waiting",
    ),
    p(
        "lost_after_s",
        "s",
        Val("2.0"),
        PositiveAtMost(MAX_TIMEOUT_S),
        "",
        false,
        "timer and triggered modes: no acknowledgement for this long while journal frames are outstanding and the recorder is called lost (the status frame's `recorder`)",
    ),
    p(
        "chunk_s",
        "s",
        Val("0.5"),
        Within(0.01, 1.0),
        "",
        false,
        "the recorder closes a chunk at least this often: after a crash the file is readable up to the last closed chunk",
    ),
    p(
        "fsync",
        "",
        Val("true"),
        Any,
        "",
        false,
        "flush each closed chunk to the disk (`fdatasync`), so a power cut loses at most the open chunk",
    ),
    p(
        "split_s",
        "s",
        Opt("none (one file)"),
        Within(1.0, MAX_RUN_S),
        "",
        false,
        "start a new file after this much recorded time (`ehactl record --split 10min`)",
    ),
    p(
        "split_mib",
        "MiB",
        Opt("none (no size limit)"),
        Ints(1, MAX_SPLIT_MIB),
        "",
        false,
        "start a new file after this many MiB (`ehactl record --split 1GiB`)",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[Section {
    id: "record",
    paths: &["record"],
    params: RECORD_PARAMS,
    default: || to_value(&RecordConfig::default()),
}];

/// `[record]` (keys relative to it).
pub fn validate_record(c: &RecordConfig, v: &mut Scoped<'_>) {
    check_section(v, RECORD_PARAMS, c);
}

impl RecordConfig {
    /// Frames each recording queue holds at sample period `sample_period_s` with
    /// `min_frames` (`ipc.telemetry_buffer`) as the floor: `stall_s` in whole samples
    /// (`math::samples`, rounded to nearest like every duration: `⌈·⌉` of a quotient such as
    /// `4.089 / 5e-4 = 8178.000000000001` took a frame more), within
    /// `min_frames..=MAX_TELEMETRY_BUFFER`.
    pub fn queue_frames(&self, sample_period_s: f64, min_frames: usize) -> usize {
        let q = self.stall_s / sample_period_s;
        let want = if q.is_finite() && q > 0.0 {
            crate::math::samples(self.stall_s, sample_period_s).min(MAX_TELEMETRY_BUFFER) as usize
        } else {
            MAX_TELEMETRY_BUFFER as usize
        };
        want.max(min_frames).min(MAX_TELEMETRY_BUFFER as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queues_follow_the_rate_and_the_stall() {
        let c = RecordConfig::default();
        assert_eq!(c.queue_frames(1e-3, 256), 2000);
        assert_eq!(c.queue_frames(2.5e-4, 256), 8000);
        assert_eq!(c.queue_frames(0.1, 256), 256, "the ipc floor");
        assert_eq!(c.queue_frames(1e-6, 256), 65_536, "the ceiling");
        let odd = RecordConfig {
            stall_s: 4.089,
            ..RecordConfig::default()
        };
        assert_eq!(
            odd.queue_frames(5e-4, 256),
            8178,
            "a whole number of periods, exactly"
        );
    }
}
