//! The MCAP files of a recording: writing them (split by duration or size, chunks closed on
//! a clock so a killed writer loses at most the open chunk) and reading them back, also when
//! a file ends early.
//!
//! A recording is one or more files in a directory, named
//! `{stem}-{YYYYMMDD}T{HHMMSS}.{mmm}Z-{index:04}.mcap` (UTC start time of the file, `index` from
//! 0 within the recording), so the names sort by start. Every file is self-contained: its own
//! schemas, channels and the run's metadata record `ehactl.run`; the first file also carries
//! the attachments `config.toml` and `machine.json`; the last one the caller's `ehactl.summary`.
//!
//! Chunks are built in memory and written whole: the file on disk is at every moment a run of
//! complete records followed, at worst, by part of one chunk that was being written. A chunk
//! is closed when it is older than [`WriterOptions::chunk_close_ns`] (by message log time or
//! by the wall clock, whichever says so first) or when it holds about
//! [`CHUNK_TARGET_BYTES`] of messages; closing it hands its bytes to the OS (and `fsync`s them
//! if asked). The age is checked at every [`RecordingWriter::write`] and, when no message
//! comes, at [`RecordingWriter::tick`]. Message sequence numbers count per channel over the
//! whole recording. A writer dropped without [`RecordingWriter::finish`] still ends its file
//! with the MCAP summary and footer, only without `ehactl.summary`; after a write error the
//! file gets no further byte.
//!
//! The reader walks a file from its start and stops at the first record that is cut, fails
//! its CRC or does not parse; everything before it comes back, with a note of what and where
//! ([`Recording::truncated`], [`Recording::damage_offset`]). A chunk counts only whole.
//!
//! This is the recorder's side, not a real-time path: writing allocates (chunk buffers,
//! indexes) and does file I/O.

mod read;

pub use read::{
    AttachmentRecord, ChannelInfo, Message, MetadataRecord, ReadError, Recording, read_dir,
    read_file, read_files,
};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};
use mcap::{McapError, WriteOptions, Writer};

/// Schema encoding of every channel.
const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of every channel.
const MESSAGE_ENCODING: &str = "json";
/// Name of the metadata record holding the run's facts, in every file.
pub const RUN_METADATA: &str = "ehactl.run";
/// Name of the last metadata record of the last file, written by [`RecordingWriter::finish`].
pub const SUMMARY_METADATA: &str = "ehactl.summary";
/// Key of the run's configuration in [`RUN_METADATA`], and name of its attachment.
pub const CONFIG_KEY: &str = "config.toml";
/// Key of the machine facts in [`RUN_METADATA`], and name of their attachment.
pub const MACHINE_KEY: &str = "machine.json";
/// A chunk is closed once its messages' bytes (uncompressed) pass this \[B\].
pub const CHUNK_TARGET_BYTES: u64 = 1 << 20;
/// Smallest chunk target when a size split asks for smaller chunks \[B\].
const CHUNK_MIN_BYTES: u64 = 4 << 10;
/// Largest accepted [`WriterOptions::chunk_close_ns`] \[ns\].
pub const CHUNK_CLOSE_MAX_NS: u64 = 1_000_000_000;
/// Buffer between the MCAP writer and the file \[B\].
const BUFFER_BYTES: usize = 64 << 10;

/// A channel of the recording: its topic, the name of its schema and the schema (JSON Schema
/// text). Messages are JSON.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelDef {
    /// Topic, e.g. `/ehactl/cycle`.
    pub topic: String,
    /// Schema name.
    pub schema_name: String,
    /// JSON Schema text.
    pub schema: String,
}

/// Facts of the run written into every file (metadata record [`RUN_METADATA`]) and, for the
/// configuration and the machine facts, as attachments of the first file.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunMeta {
    /// The run's configuration, TOML text (key and attachment [`CONFIG_KEY`]).
    pub config_toml: String,
    /// Machine facts, JSON text (key and attachment [`MACHINE_KEY`]).
    pub machine_json: String,
    /// Further key/value facts (versions, …), in this order.
    pub extra: Vec<(String, String)>,
}

impl RunMeta {
    /// The entries of the [`RUN_METADATA`] record.
    fn entries(&self) -> BTreeMap<String, String> {
        let mut m: BTreeMap<String, String> = self.extra.iter().cloned().collect();
        m.insert(CONFIG_KEY.into(), self.config_toml.clone());
        m.insert(MACHINE_KEY.into(), self.machine_json.clone());
        m
    }
}

/// When a recording goes on in a new file. `None` is never.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Split {
    /// A file's messages span at most this much log time \[ns\].
    pub max_duration_ns: Option<u64>,
    /// A file grows past this by at most one chunk and its summary \[B\].
    pub max_bytes: Option<u64>,
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Compression {
    /// zstd (the default).
    #[default]
    Zstd,
    /// None.
    None,
}

/// How a [`RecordingWriter`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterOptions {
    /// When to start a new file.
    pub split: Split,
    /// Close the open chunk once it is this old, 1 ns ..= [`CHUNK_CLOSE_MAX_NS`] \[ns\].
    pub chunk_close_ns: u64,
    /// `fsync` the file at every chunk close.
    pub fsync: bool,
    /// Chunk compression.
    pub compression: Compression,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            split: Split::default(),
            chunk_close_ns: 500_000_000,
            fsync: false,
            compression: Compression::Zstd,
        }
    }
}

/// Why a recording could not be started.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The directory could not be created.
    #[error("cannot create the recording directory {}: {source}", path.display())]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The first file could not be created or its start written.
    #[error("cannot start the recording file {}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The error.
        source: FileError,
    },
    /// `chunk_close_ns` is 0 or above 1 s.
    #[error("chunk_close_ns = {0} ns, must be 1 ..= {CHUNK_CLOSE_MAX_NS}")]
    ChunkClose(u64),
    /// No channel, or two with one topic.
    #[error("channels: {0}")]
    Channels(String),
    /// The stem is empty or holds a path separator.
    #[error("stem {0:?} must be a non-empty file name part")]
    Stem(String),
}

/// What went wrong on a file: the OS or the MCAP layer.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The OS refused (no space, no permission, …).
    #[error("{0}")]
    Io(#[from] io::Error),
    /// The MCAP writer refused.
    #[error("{0}")]
    Mcap(McapError),
}

impl From<McapError> for FileError {
    fn from(e: McapError) -> Self {
        match e {
            McapError::Io(e) => Self::Io(e),
            e => Self::Mcap(e),
        }
    }
}

/// Why a write, a tick or the finish failed. After one, the writer is
/// [`failed`](RecordingWriter::failed) and writes nothing more.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Writing to a file failed (full disk, I/O error).
    #[error("cannot write the recording file {}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The error.
        source: FileError,
    },
    /// The next file of a split could not be started.
    #[error("cannot start the next recording file {}: {source}", path.display())]
    Split {
        /// The file.
        path: PathBuf,
        /// The error.
        source: FileError,
    },
    /// The channel index is not one of the recording's channels.
    #[error("channel {index} is not one of the {count} channels")]
    Channel {
        /// The index given.
        index: usize,
        /// How many channels there are.
        count: usize,
    },
    /// An earlier error stopped the writer; nothing is written.
    #[error("the recording stopped after an error on {}", path.display())]
    Failed {
        /// The file of the first error.
        path: PathBuf,
    },
}

/// Why the next file of a recording is not there: finishing the current one failed (the
/// error is final), or starting the next one failed (its path and the error).
enum NextError {
    Finish(WriteError),
    Start(PathBuf, FileError),
}

/// One file of a finished recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileReport {
    /// The file.
    pub path: PathBuf,
    /// Its size \[B\].
    pub bytes: u64,
    /// Messages in it.
    pub messages: u64,
    /// Chunks in it.
    pub chunks: u64,
}

/// What [`RecordingWriter::finish`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FinishReport {
    /// The files, in order.
    pub files: Vec<FileReport>,
    /// Total size \[B\].
    pub bytes: u64,
    /// Messages per channel: topic and count, in channel order.
    pub messages: Vec<(String, u64)>,
}

/// The file name of file `index` of a recording `stem` started at `unix_ns` (UTC):
/// `{stem}-{YYYYMMDD}T{HHMMSS}.{mmm}Z-{index:04}.mcap`.
pub fn file_name(stem: &str, unix_ns: u64, index: u32) -> String {
    let ms = unix_ns / 1_000_000;
    let secs = ms / 1000;
    let (y, mo, d) = civil_date(secs / 86_400);
    let sod = secs % 86_400;
    format!(
        "{stem}-{y:04}{mo:02}{d:02}T{:02}{:02}{:02}.{:03}Z-{index:04}.mcap",
        sod / 3600,
        sod / 60 % 60,
        sod % 60,
        ms % 1000
    )
}

/// Year, month (1–12) and day (1–31) of day `days` after 1970-01-01 (proleptic Gregorian).
fn civil_date(mut days: u64) -> (u64, u64, u64) {
    let leap = |y: u64| (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400);
    let mut year = 1970;
    // Whole 400-year cycles (146 097 days each) first, then single years.
    year += days / 146_097 * 400;
    days %= 146_097;
    loop {
        let len = if leap(year) { 366 } else { 365 };
        if days < len {
            break;
        }
        days -= len;
        year += 1;
    }
    let feb = if leap(year) { 29 } else { 28 };
    let months = [31, feb, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31];
    let mut month = 1;
    for len in months {
        if days < len {
            break;
        }
        days -= len;
        month += 1;
    }
    (year, month, days + 1)
}

/// Unix-epoch time now \[ns\] (0 before 1970).
fn unix_now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The byte stream under the MCAP writer: a buffered file that counts its position (the
/// writer runs with seeking off, so only the position is ever asked for) and can `fsync`.
struct Sink {
    out: BufWriter<Guarded>,
    /// Bytes given to `out`, shared with the [`OpenFile`] (the MCAP writer owns the sink).
    pos: Arc<AtomicU64>,
}

/// The file under the buffer. After its first failed write it refuses every later one, so
/// nothing (a retried buffer, the summary the MCAP writer attempts when dropped) lands after
/// the point of failure.
struct Guarded {
    file: File,
    dead: bool,
}

impl Write for Guarded {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.dead {
            return Err(io::Error::other("an earlier write to this file failed"));
        }
        let r = self.file.write(buf);
        self.dead = r.is_err();
        r
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.out.write(buf)?;
        self.pos.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

impl Seek for Sink {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.pos.load(Ordering::Relaxed)),
            _ => Err(io::Error::new(
                io::ErrorKind::Unsupported,
                "the recording sink does not seek",
            )),
        }
    }

    fn stream_position(&mut self) -> io::Result<u64> {
        Ok(self.pos.load(Ordering::Relaxed))
    }
}

/// The open chunk: when it began and how much it holds.
#[derive(Debug, Clone, Copy)]
struct OpenChunk {
    first_log_ns: u64,
    opened: Instant,
    bytes: u64,
}

/// One open file of the recording.
struct OpenFile {
    path: PathBuf,
    mcap: Writer<Sink>,
    /// The file again (its descriptor duplicated), for `fsync` and its size.
    file: File,
    /// Bytes handed to the file so far: closed chunks and records \[B\].
    pos: Arc<AtomicU64>,
    /// MCAP channel id per channel index.
    ids: Vec<u16>,
    messages: Vec<u64>,
    chunks: u64,
    first_log_ns: Option<u64>,
    chunk: Option<OpenChunk>,
}

/// Writes a recording: one or more MCAP files in a directory (see the module doc).
pub struct RecordingWriter {
    dir: PathBuf,
    stem: String,
    channels: Vec<ChannelDef>,
    meta: RunMeta,
    opts: WriterOptions,
    chunk_target: u64,
    file: Option<OpenFile>,
    /// Start time of the last file opened \[ns\] (names never go back in time).
    last_start_ns: u64,
    next_index: u32,
    done: Vec<FileReport>,
    /// Messages per channel over all files.
    totals: Vec<u64>,
    sequence: Vec<u32>,
    failed: Option<PathBuf>,
}

impl RecordingWriter {
    /// Start a recording in `dir` (created if missing) with file names beginning `stem`.
    pub fn create(
        dir: &Path,
        stem: &str,
        channels: &[ChannelDef],
        meta: &RunMeta,
        opts: WriterOptions,
    ) -> Result<Self, OpenError> {
        if stem.is_empty() || stem.contains(['/', '\\']) {
            return Err(OpenError::Stem(stem.into()));
        }
        if opts.chunk_close_ns == 0 || opts.chunk_close_ns > CHUNK_CLOSE_MAX_NS {
            return Err(OpenError::ChunkClose(opts.chunk_close_ns));
        }
        if channels.is_empty() {
            return Err(OpenError::Channels("none given".into()));
        }
        for (i, c) in channels.iter().enumerate() {
            if channels[..i].iter().any(|o| o.topic == c.topic) {
                return Err(OpenError::Channels(format!("topic {} twice", c.topic)));
            }
        }
        std::fs::create_dir_all(dir).map_err(|source| OpenError::Dir {
            path: dir.to_owned(),
            source,
        })?;
        let chunk_target = opts.split.max_bytes.map_or(CHUNK_TARGET_BYTES, |b| {
            (b / 8).clamp(CHUNK_MIN_BYTES, CHUNK_TARGET_BYTES)
        });
        let mut w = Self {
            dir: dir.to_owned(),
            stem: stem.into(),
            channels: channels.to_vec(),
            meta: meta.clone(),
            opts,
            chunk_target,
            file: None,
            last_start_ns: 0,
            next_index: 0,
            done: Vec::new(),
            totals: vec![0; channels.len()],
            sequence: vec![0; channels.len()],
            failed: None,
        };
        match w.open_next() {
            Ok(()) => Ok(w),
            Err(NextError::Start(path, source)) => Err(OpenError::File { path, source }),
            Err(NextError::Finish(_)) => unreachable!("no file to finish before the first"),
        }
    }

    /// Start a one-file recording on an already open `file` (standing for `path`); a split
    /// goes on beside `path`. For tests of failing streams (`/dev/full`).
    #[doc(hidden)]
    pub fn create_on(
        file: File,
        path: &Path,
        channels: &[ChannelDef],
        meta: &RunMeta,
        opts: WriterOptions,
    ) -> Result<Self, OpenError> {
        let dir = path.parent().unwrap_or(Path::new(".")).to_owned();
        let mut w = Self {
            dir,
            stem: "recording".into(),
            channels: channels.to_vec(),
            meta: meta.clone(),
            opts,
            chunk_target: CHUNK_TARGET_BYTES,
            file: None,
            last_start_ns: 0,
            next_index: 0,
            done: Vec::new(),
            totals: vec![0; channels.len()],
            sequence: vec![0; channels.len()],
            failed: None,
        };
        match w.start_file(file, path.to_owned(), true) {
            Ok(f) => {
                w.file = Some(f);
                w.next_index = 1;
                Ok(w)
            }
            Err(source) => Err(OpenError::File {
                path: path.to_owned(),
                source,
            }),
        }
    }

    /// The path of the first error, once the writer has stopped.
    pub fn failed(&self) -> Option<&Path> {
        self.failed.as_deref()
    }

    /// The file being written.
    pub fn current_path(&self) -> Option<&Path> {
        self.file.as_ref().map(|f| f.path.as_path())
    }

    /// The files finished so far (by splits).
    pub fn finished_files(&self) -> &[FileReport] {
        &self.done
    }

    /// Open the next file (finishing the current one first, if any).
    fn open_next(&mut self) -> Result<(), NextError> {
        if let Some(f) = self.file.take() {
            let report = finish_file(f, None).map_err(|(path, source)| {
                self.failed = Some(path.clone());
                NextError::Finish(WriteError::File { path, source })
            })?;
            self.done.push(report);
        }
        let start = unix_now_ns().max(self.last_start_ns);
        self.last_start_ns = start;
        let index = self.next_index;
        self.next_index += 1;
        let path = self.dir.join(file_name(&self.stem, start, index));
        let file = File::options()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|e| NextError::Start(path.clone(), FileError::Io(e)))?;
        if self.opts.fsync {
            // The new name itself survives a power loss.
            File::open(&self.dir)
                .and_then(|d| d.sync_all())
                .map_err(|e| NextError::Start(path.clone(), FileError::Io(e)))?;
        }
        let f = self
            .start_file(file, path.clone(), index == 0)
            .map_err(|e| NextError::Start(path, e))?;
        self.file = Some(f);
        Ok(())
    }

    /// Write a file's start: header, the run's metadata, attachments (first file), schemas
    /// and channels, and hand it to the OS.
    fn start_file(&self, file: File, path: PathBuf, first: bool) -> Result<OpenFile, FileError> {
        let created_ns = unix_now_ns();
        let mut wo = WriteOptions::new()
            .compression(match self.opts.compression {
                Compression::Zstd => Some(mcap::Compression::Zstd),
                Compression::None => None,
            })
            .profile("")
            .library(concat!("ehactl ", env!("CARGO_PKG_VERSION")))
            .chunk_size(None)
            .disable_seeking(true);
        if self.opts.compression == Compression::Zstd {
            wo = wo.compression_threads(0);
        }
        let pos = Arc::new(AtomicU64::new(0));
        let sink = Sink {
            out: BufWriter::with_capacity(
                BUFFER_BYTES,
                Guarded {
                    file: file.try_clone()?,
                    dead: false,
                },
            ),
            pos: pos.clone(),
        };
        let mut mcap = wo.create(sink)?;
        mcap.write_metadata(&Metadata {
            name: RUN_METADATA.into(),
            metadata: self.meta.entries(),
        })?;
        if first {
            for (name, media, text) in [
                (CONFIG_KEY, "application/toml", &self.meta.config_toml),
                (MACHINE_KEY, "application/json", &self.meta.machine_json),
            ] {
                mcap.attach(&mcap::Attachment {
                    log_time: created_ns,
                    create_time: created_ns,
                    name: name.into(),
                    media_type: media.into(),
                    data: text.as_bytes().into(),
                })?;
            }
        }
        let mut ids = Vec::with_capacity(self.channels.len());
        for c in &self.channels {
            let schema = mcap.add_schema(&c.schema_name, SCHEMA_ENCODING, c.schema.as_bytes())?;
            ids.push(mcap.add_channel(schema, &c.topic, MESSAGE_ENCODING, &BTreeMap::new())?);
        }
        // The schemas and channels go out as a chunk of their own, so the file is readable
        // from its start on.
        mcap.flush()?;
        let mut f = OpenFile {
            path,
            mcap,
            file,
            pos,
            ids,
            messages: vec![0; self.channels.len()],
            chunks: 1,
            first_log_ns: None,
            chunk: None,
        };
        self.sync(&mut f)?;
        Ok(f)
    }

    /// `fsync` the file if asked.
    fn sync(&self, f: &mut OpenFile) -> Result<(), FileError> {
        if self.opts.fsync {
            // Called after a flush: the file holds every byte the writer produced.
            f.file.sync_data()?;
        }
        Ok(())
    }

    /// Stop on `source` at `path`: remember it and build the error.
    fn fail(&mut self, path: PathBuf, source: FileError) -> WriteError {
        self.failed = Some(path.clone());
        WriteError::File { path, source }
    }

    /// The error for a call after a failure, `None` if the writer is working.
    fn refused(&self) -> Option<WriteError> {
        self.failed
            .as_ref()
            .map(|p| WriteError::Failed { path: p.clone() })
    }

    /// Write one message of channel `channel` (index into the channels given at
    /// [`create`](Self::create)) with MCAP log and publish times (Unix epoch \[ns\]). Starts a
    /// new file first when a split is due, and closes the open chunk first when it is older
    /// than `chunk_close_ns` by this log time or by the wall clock.
    pub fn write(
        &mut self,
        channel: usize,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        if let Some(e) = self.refused() {
            return Err(e);
        }
        if channel >= self.channels.len() {
            return Err(WriteError::Channel {
                index: channel,
                count: self.channels.len(),
            });
        }
        let close_ns = self.opts.chunk_close_ns;
        let Some(f) = self.file.as_mut() else {
            return Err(WriteError::Failed {
                path: self.dir.clone(),
            });
        };
        // Close the open chunk when it is old enough or full enough.
        if let Some(c) = f.chunk {
            let by_log = log_time_ns.saturating_sub(c.first_log_ns) >= close_ns;
            let by_wall = c.opened.elapsed() >= Duration::from_nanos(close_ns);
            if by_log || by_wall || c.bytes >= self.chunk_target {
                self.close_chunk()?;
            }
        }
        if self.split_due(log_time_ns) {
            match self.open_next() {
                Ok(()) => {}
                Err(NextError::Finish(e)) => return Err(e),
                Err(NextError::Start(path, source)) => {
                    self.failed = Some(path.clone());
                    return Err(WriteError::Split { path, source });
                }
            }
        }
        let seq = self.sequence[channel];
        self.sequence[channel] = seq.wrapping_add(1);
        let Some(f) = self.file.as_mut() else {
            unreachable!("open_next leaves a file open")
        };
        let header = MessageHeader {
            channel_id: f.ids[channel],
            sequence: seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        if let Err(e) = f.mcap.write_to_known_channel(&header, data) {
            let path = f.path.clone();
            return Err(self.fail(path, e.into()));
        }
        f.messages[channel] += 1;
        self.totals[channel] += 1;
        f.first_log_ns.get_or_insert(log_time_ns);
        let c = f.chunk.get_or_insert(OpenChunk {
            first_log_ns: log_time_ns,
            opened: Instant::now(),
            bytes: 0,
        });
        // Record overhead: opcode, length, channel, sequence, two times.
        c.bytes += data.len() as u64 + 31;
        Ok(())
    }

    /// Whether the message at `log_time_ns` goes into a new file.
    fn split_due(&self, log_time_ns: u64) -> bool {
        let Some(f) = self.file.as_ref() else {
            return false;
        };
        let Some(first) = f.first_log_ns else {
            return false; // a file holds at least one message
        };
        let by_time = self
            .opts
            .split
            .max_duration_ns
            .is_some_and(|d| log_time_ns.saturating_sub(first) >= d);
        let by_size = self
            .opts
            .split
            .max_bytes
            .is_some_and(|b| f.pos.load(Ordering::Relaxed) >= b);
        by_time || by_size
    }

    /// The wall-clock case: close the open chunk if it was opened `chunk_close_ns` or more
    /// before `now`. `true` if a chunk was closed.
    pub fn tick(&mut self, now: Instant) -> Result<bool, WriteError> {
        if let Some(e) = self.refused() {
            return Err(e);
        }
        let due = self.file.as_ref().and_then(|f| f.chunk).is_some_and(|c| {
            now.saturating_duration_since(c.opened)
                >= Duration::from_nanos(self.opts.chunk_close_ns)
        });
        if due {
            self.close_chunk()?;
        }
        Ok(due)
    }

    /// Close the open chunk now, if there is one: its bytes go to the OS (and to the disk
    /// with `fsync`).
    pub fn close_chunk(&mut self) -> Result<(), WriteError> {
        if let Some(e) = self.refused() {
            return Err(e);
        }
        let Some(mut f) = self.file.take() else {
            return Ok(());
        };
        if f.chunk.is_none() {
            self.file = Some(f);
            return Ok(());
        }
        let r = f
            .mcap
            .flush()
            .map_err(FileError::from)
            .and_then(|()| self.sync(&mut f));
        f.chunk = None;
        f.chunks += 1;
        let path = f.path.clone();
        self.file = Some(f);
        r.map_err(|e| self.fail(path, e))
    }

    /// Messages written per channel so far (all files), in channel order.
    pub fn counts(&self) -> &[u64] {
        &self.totals
    }

    /// Close the recording: the last file gets the metadata record [`SUMMARY_METADATA`] with
    /// `summary` (gaps, counts, … as the caller has them) and its MCAP summary and footer.
    pub fn finish(mut self, summary: &[(String, String)]) -> Result<FinishReport, WriteError> {
        if let Some(e) = self.refused() {
            return Err(e);
        }
        if let Some(f) = self.file.take() {
            let meta = Metadata {
                name: SUMMARY_METADATA.into(),
                metadata: summary.iter().cloned().collect(),
            };
            match finish_file(f, Some(&meta)) {
                Ok(r) => self.done.push(r),
                Err((path, source)) => return Err(self.fail(path, source)),
            }
        }
        let files = std::mem::take(&mut self.done);
        Ok(FinishReport {
            bytes: files.iter().map(|f| f.bytes).sum(),
            files,
            messages: self
                .channels
                .iter()
                .zip(&self.totals)
                .map(|(c, &n)| (c.topic.clone(), n))
                .collect(),
        })
    }
}

/// Finish one file: optional last metadata, summary, footer; flush and `fsync`.
fn finish_file(
    mut f: OpenFile,
    last: Option<&Metadata>,
) -> Result<FileReport, (PathBuf, FileError)> {
    let r = (|| -> Result<u64, FileError> {
        if let Some(m) = last {
            f.mcap.write_metadata(m)?;
        }
        if f.chunk.take().is_some() {
            f.chunks += 1;
        }
        // Writes the summary and the footer, and flushes the sink.
        f.mcap.finish()?;
        f.file.sync_all()?;
        Ok(f.file.metadata()?.len())
    })();
    match r {
        Ok(bytes) => Ok(FileReport {
            path: f.path,
            bytes,
            messages: f.messages.iter().sum(),
            chunks: f.chunks,
        }),
        Err(e) => Err((f.path, e)),
    }
}
