//! A run's merged trace from its recording alone, streamed from the files (the loop that
//! `ehactl export` and the orchestrators share; the rows are built by
//! [`crate::record::export::Exporter`]).

use std::path::{Path, PathBuf};

use crate::record::export::{ExportError, ExportSummary, Exporter};
use crate::replay::source::{self, Item, SourceError};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportRunError {
    /// The recording could not be read.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The rows could not be built or written.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// The output could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// What an export did: the rows' summary, and where the recording ended early (a recorder
/// that was killed), if it did.
#[derive(Debug)]
pub struct Exported {
    /// Rows, frames, tracking figures.
    pub summary: ExportSummary,
    /// What was wrong at the end of the recording.
    pub truncated: Option<String>,
    /// Messages read.
    pub messages: u64,
}

/// Write the merged trace of the recording at `recording` (a file or a folder of split files)
/// to `csv`, and its plots into `plots`; `progress(messages, rows)` is called every 10⁶
/// messages.
pub fn export_recording(
    recording: &Path,
    csv: &Path,
    plots: Option<&Path>,
    mut progress: impl FnMut(u64, u64),
) -> Result<Exported, ExportRunError> {
    let files = source::recording_files(recording)?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ExportRunError::Io { path, source }
    };
    if let Some(parent) = csv.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    if let Some(dir) = plots {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let out = std::fs::File::create(csv).map_err(io(csv))?;
    let mut ex = Exporter::new(out, plots.is_some());
    let mut failed: Option<ExportError> = None;
    let mut refused: Option<SourceError> = None;
    let mut seen = 0u64;
    let end = source::stream_recording(&files, |item| {
        if failed.is_some() || refused.is_some() {
            return;
        }
        let r = match item {
            Item::Message {
                channel,
                log_time_ns,
                data,
            } => {
                seen += 1;
                if seen.is_multiple_of(1_000_000) {
                    progress(seen, ex.rows());
                }
                ex.push(channel, log_time_ns, data)
            }
            Item::Metadata { name, entries } if name == source::RUN_METADATA => {
                // Every file starts with it, before any message: a recording of another
                // layout is refused before a row is written.
                if let Err(e) = source::check_layout(entries) {
                    refused = Some(e);
                    return;
                }
                match source::CONFIG_KEYS.iter().find_map(|k| entries.get(*k)) {
                    Some(toml) => ex.set_config(toml),
                    None => Ok(()),
                }
            }
            Item::Attachment { name, data } if name == source::CONFIG_ATTACHMENT => {
                match std::str::from_utf8(data) {
                    Ok(toml) => ex.set_config(toml),
                    Err(_) => Ok(()),
                }
            }
            _ => Ok(()),
        };
        if let Err(e) = r {
            failed = Some(e);
        }
    })?;
    if let Some(e) = refused {
        return Err(e.into());
    }
    if let Some(e) = failed {
        return Err(e.into());
    }
    Ok(Exported {
        summary: ex.finish(plots)?,
        truncated: end.truncated.clone(),
        messages: end.messages,
    })
}
