//! Repair of a damaged recording file (the writer was killed, the disk filled, the file was
//! cut): the readable part — every message of every whole chunk before the damage, the
//! metadata and attachments — is rewritten into a new, complete MCAP file with a summary and
//! a footer, and a metadata record `ehactl.repair` saying what was kept and where the damage
//! was.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{McapError, WriteOptions};

use super::file::{ReadError, read_file};

/// Name of the metadata record a repair adds.
pub const REPAIR_METADATA: &str = "ehactl.repair";

/// What a repair kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RepairReport {
    /// The file written.
    pub out: PathBuf,
    /// Messages recovered.
    pub messages: u64,
    /// Whole chunks recovered.
    pub chunks: u64,
    /// Size of the damaged file \[B\].
    pub bytes_in: u64,
    /// Byte offset of the first unreadable record, `None` if the file was whole \[B\].
    pub damage_offset: Option<u64>,
    /// What was wrong, `None` if the file was whole.
    pub damage: Option<String>,
    /// Size of the file written \[B\].
    pub bytes_out: u64,
}

/// Why a repair failed.
#[derive(Debug, thiserror::Error)]
pub enum RepairError {
    /// The damaged file could not be read at all.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output is the input.
    #[error("the repaired file must not replace {}", path.display())]
    SamePath {
        /// The path given twice.
        path: PathBuf,
    },
    /// The output could not be created (it exists, no permission, …).
    #[error("cannot create {}: {source}", path.display())]
    Create {
        /// The output.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Writing the output failed.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// The MCAP writer's error.
        source: McapError,
    },
}

/// Rewrite the readable part of `path` into the new file `out` (which must not exist).
pub fn repair(path: &Path, out: &Path) -> Result<RepairReport, RepairError> {
    let same = match (path.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => path == out,
    };
    if same {
        return Err(RepairError::SamePath {
            path: path.to_owned(),
        });
    }
    let rec = read_file(path)?;
    let bytes_in = std::fs::metadata(path)
        .map_err(|source| ReadError::Io {
            path: path.to_owned(),
            source,
        })?
        .len();
    let create = |source| RepairError::Create {
        path: out.to_owned(),
        source,
    };
    let file = File::options()
        .write(true)
        .create_new(true)
        .open(out)
        .map_err(create)?;
    let sync = file.try_clone().map_err(create)?;
    let werr = |source| RepairError::Write {
        path: out.to_owned(),
        source,
    };
    let mut w = WriteOptions::new()
        .library(concat!("ehactl ", env!("CARGO_PKG_VERSION"), " repair"))
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(werr)?;
    for m in &rec.metadata {
        w.write_metadata(&Metadata {
            name: m.name.clone(),
            metadata: m.entries.clone(),
        })
        .map_err(werr)?;
    }
    let mut note = BTreeMap::new();
    note.insert("source".to_owned(), path.display().to_string());
    note.insert("messages".to_owned(), rec.messages.len().to_string());
    note.insert("chunks".to_owned(), rec.chunks.to_string());
    note.insert(
        "damage".to_owned(),
        rec.truncated.clone().unwrap_or_else(|| "none".into()),
    );
    if let Some(o) = rec.damage_offset {
        note.insert("damage_offset".to_owned(), o.to_string());
    }
    w.write_metadata(&Metadata {
        name: REPAIR_METADATA.into(),
        metadata: note,
    })
    .map_err(werr)?;
    for a in &rec.attachments {
        w.attach(&mcap::Attachment {
            log_time: a.log_time_ns,
            create_time: a.create_time_ns,
            name: a.name.clone(),
            media_type: a.media_type.clone(),
            data: a.data.as_slice().into(),
        })
        .map_err(werr)?;
    }
    let mut ids = Vec::with_capacity(rec.channels.len());
    for c in &rec.channels {
        let schema = if c.schema_name.is_empty() && c.schema.is_empty() {
            0
        } else {
            w.add_schema(&c.schema_name, &c.schema_encoding, &c.schema)
                .map_err(werr)?
        };
        ids.push(
            w.add_channel(schema, &c.topic, &c.message_encoding, &BTreeMap::new())
                .map_err(werr)?,
        );
    }
    for m in &rec.messages {
        // Every message's channel is in the list: read_file builds both.
        let i = rec
            .channels
            .iter()
            .position(|c| c.topic == m.topic && c.schema_name == m.schema_name)
            .expect("a message's channel is listed");
        let header = MessageHeader {
            channel_id: ids[i],
            sequence: m.sequence,
            log_time: m.log_time_ns,
            publish_time: m.publish_time_ns,
        };
        w.write_to_known_channel(&header, &m.data).map_err(werr)?;
    }
    w.finish().map_err(werr)?;
    drop(w);
    let io_err = |e: io::Error| werr(McapError::Io(e));
    sync.sync_all().map_err(io_err)?;
    let bytes_out = sync.metadata().map_err(io_err)?.len();
    Ok(RepairReport {
        out: out.to_owned(),
        messages: rec.messages.len() as u64,
        chunks: rec.chunks,
        bytes_in,
        damage_offset: rec.damage_offset,
        damage: rec.truncated,
        bytes_out,
    })
}
