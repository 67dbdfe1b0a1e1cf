//! `ehactl record`: the recorder, an ordinary (not real-time) process beside a run. It
//! subscribes to the run's journal, telemetry, plant truth, status, parameter change log and
//! control log services, writes every frame as a JSON message into MCAP files
//! ([`crate::record::file`]), and acknowledges how far it has taken the journal on
//! `{prefix}/record_ack` — which a lockstep controller waits for
//! (so nothing is lost and the run stays deterministic) and a timer-mode controller only
//! watches (it never waits: a recorder that falls behind loses the oldest frames, and counts
//! them as gaps).
//!
//! * [`core`]: [`RecorderCore`] — gap counting, events, acknowledgements; pure.
//! * This module: the shell — drain the queues → the core → the file → acknowledge → close a
//!   chunk when due.
//!
//! It ends when the controller's last journal frame (`finished`) has come and every queue is
//! empty, or on SIGINT/SIGTERM (after one more drain). A file that cannot be written (an
//! unwritable folder, a full disk) does not stop it: it keeps taking frames so the controller
//! never waits for it, acknowledges with state `failed` (the controller's status shows it),
//! keeps everything up to the failure readable, and ends with an error.

pub mod core;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;

pub use self::core::{ChannelCounts, Out, RecorderCore};
use crate::ipc::services::{self, IpcConfig};
use crate::record::channels::{CHANNELS, ChannelSpec};
use crate::record::file::{ChannelDef, RecordingWriter, RunMeta, WriterOptions};
use crate::rt;
use crate::wire::{ControlNote, JournalFrame, ParamLog, PlantFrame, StatusFrame, TelemetryFrame};

/// An acknowledgement goes out at least this often, also while nothing comes.
const ACK_EVERY: Duration = Duration::from_millis(100);
/// The pause between polls when the queues are empty.
const IDLE_PAUSE: Duration = Duration::from_millis(1);
/// After the controller's last journal frame, how long the queues must stay empty before the
/// recorder ends: the plant publishes its truth for the last sample only after it got the
/// last answer, which can be after the controller's last journal frame.
const FINISH_QUIET: Duration = Duration::from_millis(200);
/// The name of the file that says the recorder is ready (its ports exist).
pub const READY_FILE: &str = "record.ready";

/// What the recorder writes, and where.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// The folder of the recording.
    pub out: PathBuf,
    /// File names begin with this.
    pub stem: String,
    /// Chunks, splits, fsync.
    pub writer: WriterOptions,
    /// The run's facts (effective config, versions, machine).
    pub meta: RunMeta,
    /// The run's sample period \[s\] (for the size per recorded hour).
    pub sample_period_s: f64,
}

/// Why the recorder ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordEnd {
    /// Not run.
    #[default]
    NotRun,
    /// The controller's last journal frame came and everything was written.
    Finished,
    /// SIGINT or SIGTERM.
    Stopped,
}

/// One file of the recording.
#[derive(Clone, Debug, Serialize)]
pub struct FileSummary {
    /// The file.
    pub path: PathBuf,
    /// Its size \[bytes\].
    pub bytes: u64,
    /// Messages in it.
    pub messages: u64,
    /// Chunks in it.
    pub chunks: u64,
}

impl From<&crate::record::file::FileReport> for FileSummary {
    fn from(f: &crate::record::file::FileReport) -> Self {
        Self {
            path: f.path.clone(),
            bytes: f.bytes,
            messages: f.messages,
            chunks: f.chunks,
        }
    }
}

/// `record_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct RecordSummary {
    /// Why it ended.
    pub ended: RecordEnd,
    /// The files, in order (they sort by name in the same order).
    pub files: Vec<FileSummary>,
    /// All files \[bytes\].
    pub bytes: u64,
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
    /// Journal frames: received, missing (`gaps`), restarts.
    pub journal: ChannelCounts,
    /// Telemetry frames.
    pub telemetry: ChannelCounts,
    /// Plant truth frames.
    pub plant: ChannelCounts,
    /// Status frames (latest value: a skipped `seq` is not a loss, so no gaps are counted).
    pub status: ChannelCounts,
    /// Gaps over the journal, telemetry and plant channels: 0 means nothing was lost.
    pub gaps: u64,
    /// Journal frames that were loop cycles (a frame taken, or a stale cycle): the
    /// controller's `cycles`.
    pub cycles: u64,
    /// Events written.
    pub events: u64,
    /// Parameter change records written (`/ehactl/params`).
    pub params: u64,
    /// The first write error, if writing failed (everything before it is readable).
    pub write_failed: Option<String>,
    /// The queue of each recorded service \[frames\].
    pub queue_frames: u64,
    /// The most frames taken from the journal queue in one drain (how close it came to
    /// overflowing).
    pub max_backlog_frames: u64,
    /// The longest time between two drains \[ms\] (the worst stall the queues absorbed).
    pub max_stall_ms: f64,
    /// Wall-clock time \[s\].
    pub wall_s: f64,
    /// CPU time of the recorder process \[s\].
    pub cpu_s: f64,
    /// CPU time per wall-clock time (1.0 = one core).
    pub cpu_share: f64,
    /// Recording size per hour of wall-clock time \[MiB/h\].
    pub mib_per_hour: f64,
    /// Recording size per hour of recorded run (`cycles` × the sample period) \[MiB/h\]:
    /// what an hour at this rate costs on disk, lockstep or not.
    pub mib_per_recorded_hour: f64,
    /// Bytes per loop cycle.
    pub bytes_per_cycle: f64,
}

/// Why the recorder could not run.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// iceoryx2 could not be set up or failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

fn ipc_err(e: impl std::fmt::Display) -> RecordError {
    RecordError::Ipc(e.to_string())
}

/// The channel definitions the file layer takes.
pub fn channel_defs(channels: &[ChannelSpec]) -> Vec<ChannelDef> {
    channels
        .iter()
        .map(|c| ChannelDef {
            topic: c.topic.to_owned(),
            schema_name: c.schema_name.to_owned(),
            schema: (c.schema)().to_string(),
        })
        .collect()
}

/// `CLOCK_REALTIME − CLOCK_MONOTONIC` now \[ns\]: MCAP log times are Unix-epoch nanoseconds.
fn clock_offset_ns() -> i128 {
    let unix = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    unix - i128::from(rt::now_ns())
}

/// Record the run on `ipc` until it finishes or `stop` is set; `ready` is called once the
/// ports exist and the first file is open (or has failed to open). Not real-time.
pub fn run(
    ipc: &IpcConfig,
    opts: &RecordOptions,
    stop: &AtomicBool,
    ready: impl FnOnce(Option<&Path>),
) -> Result<RecordSummary, RecordError> {
    let node = services::create_node(ipc, "recorder").map_err(ipc_err)?;
    let journal = services::journal_subscriber(&node, ipc).map_err(ipc_err)?;
    let telemetry = services::telemetry_subscriber(&node, ipc).map_err(ipc_err)?;
    let plant = services::plant_subscriber(&node, ipc).map_err(ipc_err)?;
    let status = services::status_subscriber(&node, ipc).map_err(ipc_err)?;
    let param_log = services::param_log_subscriber(&node, ipc).map_err(ipc_err)?;
    let control_log = services::control_log_subscriber(&node, ipc).map_err(ipc_err)?;
    let ack = services::record_ack_publisher(&node, ipc).map_err(ipc_err)?;
    let queue = ipc.telemetry_buffer as u64;
    let mut core = RecorderCore::new(queue);
    let offset = clock_offset_ns();
    let mut meta = opts.meta.clone();
    meta.extra
        .push(("clock_offset_ns".into(), offset.to_string()));
    let mut write_failed = None;
    let mut writer = match RecordingWriter::create(
        &opts.out,
        &opts.stem,
        &channel_defs(&CHANNELS),
        &meta,
        opts.writer,
    ) {
        Ok(w) => Some(w),
        Err(e) => {
            eprintln!("record: {e}; taking frames without writing them");
            write_failed = Some(e.to_string());
            core.set_failed();
            None
        }
    };
    let unix = |t_ns: u64| -> u64 {
        let v = i128::from(t_ns) + offset;
        v.clamp(0, i128::from(u64::MAX)) as u64
    };
    let started = Instant::now();
    let cpu0 = rt::process_cpu_ns();
    let _ = services::send_copy(&ack, &core.ack(rt::now_ns()));
    let mut outs: Vec<Out> = Vec::with_capacity(4 * queue as usize);
    let note = core.note(rt::now_ns(), "recording started".into());
    outs.push(note);
    ready(writer.as_ref().and_then(|w| w.current_path()));
    let (mut last_ack, mut last_drain) = (Instant::now(), Instant::now());
    let (mut max_backlog, mut max_stall) = (0u64, Duration::ZERO);
    let mut cycles = 0u64;
    let mut last_receipt = Instant::now();
    let ended = loop {
        let stopping = stop.load(Ordering::Relaxed);
        let now = Instant::now();
        max_stall = max_stall.max(now - last_drain);
        last_drain = now;
        let mut taken = 0u64;
        loop {
            let n = services::receive_each(&journal, |j: &JournalFrame| {
                if j.has(crate::wire::JOURNAL_FRAME) || j.has(crate::wire::JOURNAL_STALE) {
                    cycles += 1;
                }
                core.on_journal(j, &mut outs);
            })
            .map_err(ipc_err)? as u64;
            taken += n;
            if n < journal.buffer_size() as u64 {
                break;
            }
        }
        max_backlog = max_backlog.max(taken);
        let mut others = 0;
        loop {
            let n = services::receive_each(&telemetry, |t: &TelemetryFrame| {
                outs.push(core.on_telemetry(t));
            })
            .map_err(ipc_err)?;
            others += n;
            if n < telemetry.buffer_size() {
                break;
            }
        }
        loop {
            let n = services::receive_each(&plant, |p: &PlantFrame| {
                outs.push(core.on_plant(p));
            })
            .map_err(ipc_err)?;
            others += n;
            if n < plant.buffer_size() {
                break;
            }
        }
        others += services::receive_each(&param_log, |p: &ParamLog| {
            outs.push(core.on_params(p, rt::now_ns()));
        })
        .map_err(ipc_err)?;
        others += services::receive_each(&control_log, |n: &ControlNote| {
            outs.push(core.on_control_note(n, rt::now_ns()));
        })
        .map_err(ipc_err)?;
        if let Some(s) = services::receive_latest::<_, StatusFrame>(&status).map_err(ipc_err)?
            && let Some(o) = core.on_status(&s)
        {
            outs.push(o);
        }
        // Acknowledge what was taken before writing it: the frames are in this process now.
        if taken > 0 || last_ack.elapsed() >= ACK_EVERY {
            let _ = services::send_copy(&ack, &core.ack(rt::now_ns()));
            last_ack = Instant::now();
        }
        write_all(&mut writer, &mut core, &mut outs, &mut write_failed, unix);
        if let Some(w) = writer.as_mut()
            && let Err(e) = w.tick(Instant::now())
        {
            fail(&mut core, &mut write_failed, e.to_string());
        }
        let idle = taken == 0 && others == 0;
        if !idle {
            last_receipt = Instant::now();
        }
        if idle && core.finished() && last_receipt.elapsed() >= FINISH_QUIET {
            break RecordEnd::Finished;
        }
        if idle && stopping {
            break RecordEnd::Stopped;
        }
        if idle {
            std::thread::sleep(IDLE_PAUSE);
        }
    };
    let end_note = core.note(rt::now_ns(), format!("recording ended: {ended:?}"));
    outs.push(end_note);
    write_all(&mut writer, &mut core, &mut outs, &mut write_failed, unix);
    let [j, t, p, s] = core.counts();
    let gaps = j.gaps + t.gaps + p.gaps;
    let mut summary = RecordSummary {
        ended,
        files: Vec::new(),
        bytes: 0,
        messages: BTreeMap::new(),
        journal: j,
        telemetry: t,
        plant: p,
        status: s,
        gaps,
        cycles,
        events: core.events(),
        params: core.params(),
        write_failed: None,
        queue_frames: queue,
        max_backlog_frames: max_backlog,
        max_stall_ms: max_stall.as_secs_f64() * 1e3,
        wall_s: 0.0,
        cpu_s: 0.0,
        cpu_share: 0.0,
        mib_per_hour: 0.0,
        mib_per_recorded_hour: 0.0,
        bytes_per_cycle: 0.0,
    };
    if let Some(w) = writer.take() {
        let kv = [
            ("gaps".to_owned(), gaps.to_string()),
            ("journal_gaps".to_owned(), j.gaps.to_string()),
            ("telemetry_gaps".to_owned(), t.gaps.to_string()),
            ("plant_gaps".to_owned(), p.gaps.to_string()),
            ("cycles".to_owned(), cycles.to_string()),
            ("ended".to_owned(), format!("{ended:?}").to_lowercase()),
        ];
        let mut done = w.finished_files().to_vec();
        if let Some(p) = w.current_path() {
            // The file being written when a write failed: its closed chunks are readable.
            done.push(crate::record::file::FileReport {
                path: p.to_path_buf(),
                bytes: std::fs::metadata(p).map_or(0, |m| m.len()),
                messages: 0,
                chunks: 0,
            });
        }
        let counts: Vec<(String, u64)> = CHANNELS
            .iter()
            .zip(w.counts())
            .map(|(c, n)| (c.topic.to_owned(), *n))
            .collect();
        match w.finish(&kv) {
            Ok(r) => {
                summary.files = r.files.iter().map(FileSummary::from).collect();
                summary.bytes = r.bytes;
                summary.messages = r.messages.into_iter().collect();
            }
            Err(e) => {
                fail(&mut core, &mut write_failed, e.to_string());
                summary.files = done.iter().map(FileSummary::from).collect();
                summary.bytes = done.iter().map(|f| f.bytes).sum();
                // Messages handed to the writer, per topic (those after the failure were not).
                summary.messages = counts.into_iter().collect();
            }
        }
    }
    let _ = services::send_copy(&ack, &core.ack(rt::now_ns()));
    summary.write_failed = write_failed;
    summary.wall_s = started.elapsed().as_secs_f64();
    summary.cpu_s = rt::process_cpu_ns().saturating_sub(cpu0) as f64 / 1e9;
    summary.cpu_share = summary.cpu_s / summary.wall_s.max(1e-9);
    let mib = summary.bytes as f64 / (1 << 20) as f64;
    summary.mib_per_hour = mib / summary.wall_s.max(1e-9) * 3600.0;
    let recorded_s = summary.cycles as f64 * opts.sample_period_s;
    if recorded_s > 0.0 {
        summary.mib_per_recorded_hour = mib / recorded_s * 3600.0;
        summary.bytes_per_cycle = summary.bytes as f64 / summary.cycles as f64;
    }
    Ok(summary)
}

fn fail(core: &mut RecorderCore, write_failed: &mut Option<String>, e: String) {
    if write_failed.is_none() {
        eprintln!(
            "record: {e}; taking frames without writing them (the file is readable up to here)"
        );
        *write_failed = Some(e);
    }
    core.set_failed();
}

fn write_all(
    writer: &mut Option<RecordingWriter>,
    core: &mut RecorderCore,
    outs: &mut Vec<Out>,
    write_failed: &mut Option<String>,
    unix: impl Fn(u64) -> u64,
) {
    for o in outs.drain(..) {
        if core.failed() {
            continue;
        }
        let Some(w) = writer.as_mut() else { continue };
        let t = unix(o.t_ns);
        if let Err(e) = w.write(o.channel, t, t, &o.data) {
            fail(core, write_failed, e.to_string());
        }
    }
}
