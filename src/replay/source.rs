//! Reading a recording for replay and export: the `.mcap` files of a run (one file, or a
//! folder of split files in name order), their messages per [`CHANNELS`] topic in log order,
//! the metadata records and the attachments.
//!
//! Two ways in: [`stream_recording`] hands every record to a closure as it is read (memory:
//! one decompressed chunk, about 1 MiB, whatever the length of the recording), and
//! [`read_recording`] collects everything into a [`Recording`] (memory: every message's JSON,
//! about 1.7 kB per cycle, so ~6 GB for an hour at 1 kHz — replay holds it, export streams).
//! A file that ends early (a killed recorder) is read up to the damage, which is reported in
//! [`Recording::truncated`] / [`StreamEnd::truncated`], not as an error.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use crate::record::channels::CHANNELS;

/// Name of the metadata record that carries the run's facts.
pub const RUN_METADATA: &str = "ehactl.run";
/// Keys of the run's effective config TOML in [`RUN_METADATA`], in the order tried.
pub const CONFIG_KEYS: [&str; 2] = ["config_toml", "config.toml"];
/// Name of the attachment with the run's config TOML (used when the metadata lacks it).
pub const CONFIG_ATTACHMENT: &str = "config.toml";
/// Key of the wire layout the recording's frames were made with, in [`RUN_METADATA`].
pub const LAYOUT_KEY: &str = "layout_version";

/// Why a recording could not be read (damage at the end of a file is not an error).
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A file or folder could not be opened or read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A folder holds no `.mcap` file.
    #[error("no .mcap file in {}", path.display())]
    Empty {
        /// The folder.
        path: PathBuf,
    },
    /// The file is not MCAP (its first record is unreadable).
    #[error("{} is not a readable MCAP file: {message}", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What the reader said.
        message: String,
    },
    /// The recording was made by a build of another wire layout: its frames have another
    /// number of axis slots and other fields, which this build's core cannot be given.
    #[error(
        "the recording was made with wire layout {recorded} (metadata {RUN_METADATA}.{LAYOUT_KEY}); this ehactl reads layout {this} only ({max_axes} axis slots): replay or export it with an ehactl of layout {recorded}",
        this = crate::wire::LAYOUT_VERSION,
        max_axes = crate::wire::MAX_AXES
    )]
    Layout {
        /// The layout the recording names.
        recorded: String,
    },
}

/// Refuse a recording whose [`RUN_METADATA`] names a wire layout other than this build's
/// ([`SourceError::Layout`]); a record without the key (a recording written by hand or by a
/// test) is taken as this build's.
pub fn check_layout(run_metadata: &BTreeMap<String, String>) -> Result<(), SourceError> {
    match run_metadata.get(LAYOUT_KEY) {
        Some(v) if v.trim() != crate::wire::LAYOUT_VERSION.to_string() => {
            Err(SourceError::Layout {
                recorded: v.trim().to_owned(),
            })
        }
        _ => Ok(()),
    }
}

/// One recorded message of a known topic.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordedMessage {
    /// MCAP log time (Unix epoch) \[ns\].
    pub log_time_ns: u64,
    /// The JSON payload.
    pub data: Vec<u8>,
}

/// A recording read into memory.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The files read, in order.
    pub files: Vec<PathBuf>,
    /// Messages per channel, indexed as [`CHANNELS`], each in log order (file order among
    /// equal log times).
    pub topics: Vec<Vec<RecordedMessage>>,
    /// Messages of topics not in [`CHANNELS`] (skipped).
    pub other_messages: u64,
    /// Metadata records by name (the last one of a name wins).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Attachments by name (the last one of a name wins).
    pub attachments: BTreeMap<String, Vec<u8>>,
    /// What ended a file early, if one did (file and reader's message).
    pub truncated: Option<String>,
}

impl Recording {
    /// The messages of channel `index` ([`CHANNELS`] order).
    pub fn messages(&self, index: usize) -> &[RecordedMessage] {
        self.topics.get(index).map_or(&[], Vec::as_slice)
    }

    /// The run's effective config TOML: from the [`RUN_METADATA`] record, else the
    /// [`CONFIG_ATTACHMENT`].
    pub fn config_toml(&self) -> Option<String> {
        config_from(&self.metadata, &self.attachments)
    }
}

/// The config TOML from metadata records or attachments.
fn config_from(
    metadata: &BTreeMap<String, BTreeMap<String, String>>,
    attachments: &BTreeMap<String, Vec<u8>>,
) -> Option<String> {
    metadata
        .get(RUN_METADATA)
        .and_then(|m| CONFIG_KEYS.iter().find_map(|k| m.get(*k)))
        .cloned()
        .or_else(|| {
            attachments
                .get(CONFIG_ATTACHMENT)
                .and_then(|d| String::from_utf8(d.clone()).ok())
        })
}

/// One record handed to [`stream_recording`]'s closure.
#[derive(Debug)]
pub enum Item<'a> {
    /// A message of channel `channel` ([`CHANNELS`] order).
    Message {
        /// The channel's index in [`CHANNELS`].
        channel: usize,
        /// MCAP log time \[ns\].
        log_time_ns: u64,
        /// The JSON payload.
        data: &'a [u8],
    },
    /// A metadata record.
    Metadata {
        /// Its name.
        name: &'a str,
        /// Its entries.
        entries: &'a BTreeMap<String, String>,
    },
    /// An attachment.
    Attachment {
        /// Its name.
        name: &'a str,
        /// Its content.
        data: &'a [u8],
    },
}

/// How a [`stream_recording`] ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StreamEnd {
    /// Messages of known topics handed over.
    pub messages: u64,
    /// Messages of other topics skipped.
    pub other_messages: u64,
    /// Bytes of the files read \[B\].
    pub bytes: u64,
    /// What ended a file early, if one did.
    pub truncated: Option<String>,
}

/// The files of the recording at `path`: the file itself, or a folder's `*.mcap` files sorted
/// by name (the recorder's names sort by start time).
pub fn recording_files(path: &Path) -> Result<Vec<PathBuf>, SourceError> {
    let io = |source| SourceError::Io {
        path: path.to_path_buf(),
        source,
    };
    if !path.is_dir() {
        std::fs::metadata(path).map_err(io)?;
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(SourceError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(files)
}

/// Read the files `paths` in order and hand every message of a [`CHANNELS`] topic, every
/// metadata record and every attachment to `visit`, in file order. Memory is bounded by the
/// reader's buffer and one chunk. A file that ends early stops there (noted in
/// [`StreamEnd::truncated`]) and the next file is read.
pub fn stream_recording(
    paths: &[PathBuf],
    mut visit: impl FnMut(Item<'_>),
) -> Result<StreamEnd, SourceError> {
    let mut end = StreamEnd::default();
    for path in paths {
        stream_file(path, &mut end, &mut visit)?;
    }
    Ok(end)
}

/// One file of [`stream_recording`].
fn stream_file(
    path: &Path,
    end: &mut StreamEnd,
    visit: &mut impl FnMut(Item<'_>),
) -> Result<(), SourceError> {
    let io = |source| SourceError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut reader = LinearReader::new();
    // Channel id → index in CHANNELS (None: a topic replay does not read).
    let mut channels: BTreeMap<u16, Option<usize>> = BTreeMap::new();
    let mut records = 0u64;
    let mut hit_eof = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => return stop(end, path, e.to_string(), records),
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(io)?;
                reader.notify_read(n);
                end.bytes += n as u64;
                if n == 0 {
                    if hit_eof {
                        return stop(end, path, "the file ends early".into(), records);
                    }
                    hit_eof = true;
                }
            }
            LinearReadEvent::Record { opcode, data } => {
                hit_eof = false;
                records += 1;
                let rec = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => return stop(end, path, e.to_string(), records),
                };
                match rec {
                    Record::Channel(c) => {
                        channels.insert(c.id, crate::record::channels::index(&c.topic));
                    }
                    Record::Message { header, data } => {
                        match channels.get(&header.channel_id).copied().flatten() {
                            Some(channel) => {
                                end.messages += 1;
                                visit(Item::Message {
                                    channel,
                                    log_time_ns: header.log_time,
                                    data: &data,
                                });
                            }
                            None => end.other_messages += 1,
                        }
                    }
                    Record::Metadata(m) => visit(Item::Metadata {
                        name: &m.name,
                        entries: &m.metadata,
                    }),
                    Record::Attachment { header, data, .. } => visit(Item::Attachment {
                        name: &header.name,
                        data: &data,
                    }),
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

/// The reading of `path` stopped at `what` after `records` records: not MCAP if nothing was
/// readable, else an early end, noted in `end`.
fn stop(end: &mut StreamEnd, path: &Path, what: String, records: u64) -> Result<(), SourceError> {
    if records == 0 {
        return Err(SourceError::NotMcap {
            path: path.to_path_buf(),
            message: what,
        });
    }
    end.truncated
        .get_or_insert_with(|| format!("{}: {what}", path.display()));
    Ok(())
}

/// Read the files `paths` (in order) into a [`Recording`]: messages by topic in log order,
/// metadata and attachments by name.
pub fn read_recording(paths: &[PathBuf]) -> Result<Recording, SourceError> {
    let mut rec = Recording {
        files: paths.to_vec(),
        topics: vec![Vec::new(); CHANNELS.len()],
        ..Recording::default()
    };
    let end = stream_recording(paths, |item| match item {
        Item::Message {
            channel,
            log_time_ns,
            data,
        } => rec.topics[channel].push(RecordedMessage {
            log_time_ns,
            data: data.to_vec(),
        }),
        Item::Metadata { name, entries } => {
            rec.metadata.insert(name.to_owned(), entries.clone());
        }
        Item::Attachment { name, data } => {
            rec.attachments.insert(name.to_owned(), data.to_vec());
        }
    })?;
    if let Some(m) = rec.metadata.get(RUN_METADATA) {
        check_layout(m)?;
    }
    for t in &mut rec.topics {
        // Stable: equal log times keep file order.
        t.sort_by_key(|m| m.log_time_ns);
    }
    rec.other_messages = end.other_messages;
    rec.truncated = end.truncated;
    Ok(rec)
}

/// The config TOML a stream saw (metadata first, then the attachment); for callers of
/// [`stream_recording`] that collect the two maps themselves.
pub fn config_toml_of(
    metadata: &BTreeMap<String, BTreeMap<String, String>>,
    attachments: &BTreeMap<String, Vec<u8>>,
) -> Option<String> {
    config_from(metadata, attachments)
}
