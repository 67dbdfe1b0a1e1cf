//! Reading recordings back, tolerant of a file that ends early: the records are walked from
//! the start, a chunk counts only when it is whole and its CRC holds, and the first record
//! that is cut or unreadable ends the reading with a note of what and where.

use std::collections::BTreeMap;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::read::ChunkReader;
use mcap::records::Record;

/// The 8 bytes that open (and close) every MCAP file.
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A channel of a recording as read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: Arc<str>,
    /// Schema name (empty without a schema).
    pub schema_name: Arc<str>,
    /// Schema encoding.
    pub schema_encoding: String,
    /// Schema text (bytes).
    pub schema: Vec<u8>,
    /// Message encoding.
    pub message_encoding: String,
}

/// One message, as written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Topic of its channel.
    pub topic: Arc<str>,
    /// Schema name of its channel.
    pub schema_name: Arc<str>,
    /// Sequence number on its channel.
    pub sequence: u32,
    /// MCAP log time (Unix epoch) \[ns\].
    pub log_time_ns: u64,
    /// MCAP publish time \[ns\].
    pub publish_time_ns: u64,
    /// The payload.
    pub data: Vec<u8>,
}

/// A metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataRecord {
    /// Its name (`ehactl.run`, `ehactl.summary`, …).
    pub name: String,
    /// Its entries.
    pub entries: BTreeMap<String, String>,
}

/// An attachment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentRecord {
    /// Its name.
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// Its log time \[ns\].
    pub log_time_ns: u64,
    /// Its creation time \[ns\].
    pub create_time_ns: u64,
    /// Its content.
    pub data: Vec<u8>,
}

/// What a recording (one file or several) holds, in file order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recording {
    /// The files read, in order.
    pub files: Vec<PathBuf>,
    /// The channels, in the order first seen (a channel of several files is listed once).
    pub channels: Vec<ChannelInfo>,
    /// Every message of every whole chunk (and every message outside chunks) before the
    /// damage, if any.
    pub messages: Vec<Message>,
    /// The metadata records before the damage.
    pub metadata: Vec<MetadataRecord>,
    /// The attachments before the damage.
    pub attachments: Vec<AttachmentRecord>,
    /// Whole chunks read.
    pub chunks: u64,
    /// What was wrong at the end of a file (writer killed, file cut, bytes damaged), naming
    /// the file when several were read; `None` when every file ended with its footer.
    pub truncated: Option<String>,
    /// Byte offset of the first unreadable record of the first damaged file \[B\].
    pub damage_offset: Option<u64>,
}

impl Recording {
    /// The messages of `topic`.
    pub fn topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| &*m.topic == topic)
    }

    /// The metadata record named `name` (the last one, if several).
    pub fn metadata_named(&self, name: &str) -> Option<&MetadataRecord> {
        self.metadata.iter().rev().find(|m| m.name == name)
    }
}

/// Why a recording could not be read at all (damage at the end is not an error, see
/// [`Recording::truncated`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The file does not start with the MCAP magic.
    #[error("{} is not an MCAP file", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The directory could not be listed.
    #[error("cannot list {}: {source}", path.display())]
    Dir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// No `.mcap` file to read.
    #[error("no .mcap file in {}", path.display())]
    Empty {
        /// The directory.
        path: PathBuf,
    },
}

/// Read one file. An early end or damage stops the reading there and is reported in
/// [`Recording::truncated`] with everything read before it.
pub fn read_file(path: &Path) -> Result<Recording, ReadError> {
    let mut rec = Recording::default();
    read_into(path, &mut rec, false)?;
    Ok(rec)
}

/// Read the files of a split recording in the order given, into one [`Recording`]. Every
/// file is read even after a damaged one.
pub fn read_files(paths: &[PathBuf]) -> Result<Recording, ReadError> {
    let mut rec = Recording::default();
    for p in paths {
        read_into(p, &mut rec, paths.len() > 1)?;
    }
    Ok(rec)
}

/// Read every `*.mcap` file of `dir`, sorted by name (which is by start time for files of
/// one recording).
pub fn read_dir(dir: &Path) -> Result<Recording, ReadError> {
    let err = |source| ReadError::Dir {
        path: dir.to_owned(),
        source,
    };
    let mut paths = Vec::new();
    for e in std::fs::read_dir(dir).map_err(err)? {
        let p = e.map_err(err)?.path();
        if p.extension().is_some_and(|x| x == "mcap") && p.is_file() {
            paths.push(p);
        }
    }
    if paths.is_empty() {
        return Err(ReadError::Empty {
            path: dir.to_owned(),
        });
    }
    paths.sort();
    read_files(&paths)
}

/// The state of reading one file: its channels by MCAP id, its schemas by id.
#[derive(Default)]
struct FileState {
    schemas: BTreeMap<u16, (Arc<str>, String, Vec<u8>)>,
    /// MCAP channel id → index into [`Recording::channels`].
    channels: BTreeMap<u16, usize>,
}

/// Read `path` and append what it holds to `rec`.
fn read_into(path: &Path, rec: &mut Recording, name_file: bool) -> Result<(), ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    rec.files.push(path.to_owned());
    let damage = if bytes.len() < MAGIC.len() {
        if !MAGIC.starts_with(&bytes) {
            return Err(ReadError::NotMcap {
                path: path.to_owned(),
            });
        }
        Some((0, format!("the file ends after {} bytes, inside the magic", bytes.len())))
    } else if &bytes[..MAGIC.len()] != MAGIC {
        return Err(ReadError::NotMcap {
            path: path.to_owned(),
        });
    } else {
        walk(&bytes, rec)
    };
    if let Some((offset, what)) = damage {
        let what = if name_file {
            format!("{}: {what}", path.display())
        } else {
            what
        };
        match &mut rec.truncated {
            Some(t) => {
                t.push_str("; ");
                t.push_str(&what);
            }
            None => {
                rec.truncated = Some(what);
                rec.damage_offset = Some(offset);
            }
        }
    }
    Ok(())
}

/// Walk the records after the magic; `Some((offset, what))` at the first damage.
fn walk(bytes: &[u8], rec: &mut Recording) -> Option<(u64, String)> {
    let mut st = FileState::default();
    let mut at = MAGIC.len();
    loop {
        let rest = &bytes[at..];
        if rest.is_empty() {
            return Some((at as u64, format!("the file ends at byte {at} without a footer")));
        }
        if rest.len() < 9 {
            return Some((
                at as u64,
                format!("the file ends inside the record header at byte {at}"),
            ));
        }
        let op = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        let avail = (rest.len() - 9) as u64;
        if len > avail {
            return Some((
                at as u64,
                format!(
                    "the record at byte {at} (opcode 0x{op:02x}) needs {len} bytes, the file has {avail} more"
                ),
            ));
        }
        let body = &rest[9..9 + len as usize];
        // An attachment ends in a CRC; the parser expects one to be there.
        if op == mcap::records::op::ATTACHMENT && len < 4 {
            return Some((at as u64, format!("the attachment at byte {at} is too short")));
        }
        let record = match mcap::parse_record(op, body) {
            Ok(r) => r,
            Err(e) => {
                return Some((
                    at as u64,
                    format!("the record at byte {at} (opcode 0x{op:02x}) is unreadable: {e}"),
                ));
            }
        };
        match record {
            Record::Footer(_) => {
                let end = at + 9 + len as usize;
                return match &bytes[end..] {
                    tail if tail == MAGIC => None,
                    tail if MAGIC.starts_with(tail) => Some((
                        end as u64,
                        format!("the file ends inside the closing magic at byte {end}"),
                    )),
                    _ => Some((end as u64, format!("no closing magic at byte {end}"))),
                };
            }
            Record::Chunk { header, data } => {
                // Read the whole chunk first: a chunk counts only whole.
                let mut inner = Vec::new();
                let reader = match ChunkReader::new(header, &data) {
                    Ok(r) => r,
                    Err(e) => return Some((at as u64, chunk_damage(at, &e))),
                };
                for r in reader {
                    match r {
                        Ok(r) => inner.push(r),
                        Err(e) => return Some((at as u64, chunk_damage(at, &e))),
                    }
                }
                let mark = (rec.channels.len(), rec.messages.len());
                let mut st2 = FileState {
                    schemas: st.schemas.clone(),
                    channels: st.channels.clone(),
                };
                for r in inner {
                    if let Err(what) = take(r, &mut st2, rec) {
                        rec.channels.truncate(mark.0);
                        rec.messages.truncate(mark.1);
                        return Some((at as u64, format!("the chunk at byte {at}: {what}")));
                    }
                }
                st = st2;
                rec.chunks += 1;
            }
            r => {
                if let Err(what) = take(r, &mut st, rec) {
                    return Some((at as u64, format!("the record at byte {at}: {what}")));
                }
            }
        }
        at += 9 + len as usize;
    }
}

fn chunk_damage(at: usize, e: &mcap::McapError) -> String {
    format!("the chunk at byte {at} is damaged: {e}")
}

/// Take one record (outside a chunk or from one) into the recording.
fn take(r: Record<'_>, st: &mut FileState, rec: &mut Recording) -> Result<(), String> {
    match r {
        Record::Schema { header, data } => {
            st.schemas
                .insert(header.id, (header.name.into(), header.encoding, data.into_owned()));
        }
        Record::Channel(c) => {
            let (schema_name, schema_encoding, schema) = if c.schema_id == 0 {
                (Arc::from(""), String::new(), Vec::new())
            } else {
                st.schemas
                    .get(&c.schema_id)
                    .cloned()
                    .ok_or_else(|| format!("channel {} names unknown schema {}", c.id, c.schema_id))?
            };
            let info = ChannelInfo {
                topic: c.topic.into(),
                schema_name,
                schema_encoding,
                schema,
                message_encoding: c.message_encoding,
            };
            let index = match rec.channels.iter().position(|o| *o == info) {
                Some(i) => i,
                None => {
                    rec.channels.push(info);
                    rec.channels.len() - 1
                }
            };
            st.channels.insert(c.id, index);
        }
        Record::Message { header, data } => {
            let &i = st
                .channels
                .get(&header.channel_id)
                .ok_or_else(|| format!("a message of unknown channel {}", header.channel_id))?;
            let c = &rec.channels[i];
            rec.messages.push(Message {
                topic: c.topic.clone(),
                schema_name: c.schema_name.clone(),
                sequence: header.sequence,
                log_time_ns: header.log_time,
                publish_time_ns: header.publish_time,
                data: data.into_owned(),
            });
        }
        Record::Metadata(m) => rec.metadata.push(MetadataRecord {
            name: m.name,
            entries: m.metadata,
        }),
        Record::Attachment { header, data, .. } => rec.attachments.push(AttachmentRecord {
            name: header.name,
            media_type: header.media_type,
            log_time_ns: header.log_time,
            create_time_ns: header.create_time,
            data: data.into_owned(),
        }),
        // Header, indexes, statistics, data end, summary offsets, unknown records: nothing to
        // keep (the summary repeats schemas and channels already seen).
        _ => {}
    }
    Ok(())
}
