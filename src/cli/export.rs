//! `ehactl export REC.mcap|DIR --csv OUT.csv [--plots DIR]`: a run's merged trace from its
//! recording alone ([`crate::record::export`]), streamed: the files are read record by record
//! and the rows written as their samples close, so memory does not grow with the recording
//! (unless `--plots`, which keeps the rows for the plots).

use std::path::PathBuf;

use super::CliError;
use crate::record::export::{ExportError, Exporter};
use crate::replay::source::{self, Item};

/// `ehactl export`.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The recording: one `.mcap` file, or a folder of the split files of one run.
    pub recording: PathBuf,
    /// Write the merged trace here: the rows and columns of `ehactl demo`'s `trace.csv`.
    #[arg(long)]
    pub csv: PathBuf,
    /// Draw the trace's plots into this folder (keeps every row in memory, ~112 B each).
    #[arg(long)]
    pub plots: Option<PathBuf>,
}

/// Messages between two progress lines on stderr.
const PROGRESS_EVERY: u64 = 1_000_000;

impl From<ExportError> for CliError {
    fn from(e: ExportError) -> Self {
        match e {
            ExportError::Config(e) => CliError::BadConfig(e),
            e => CliError::Runtime(Box::new(e)),
        }
    }
}

/// Run `ehactl export`.
pub fn export(a: &ExportArgs) -> Result<(), CliError> {
    let files =
        source::recording_files(&a.recording).map_err(|e| CliError::Runtime(Box::new(e)))?;
    if let Some(parent) = a.csv.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    if let Some(dir) = &a.plots {
        std::fs::create_dir_all(dir)?;
    }
    let out = std::fs::File::create(&a.csv)?;
    let mut ex = Exporter::new(out, a.plots.is_some());
    let mut failed: Option<ExportError> = None;
    let mut seen = 0u64;
    let end = source::stream_recording(&files, |item| {
        if failed.is_some() {
            return;
        }
        let r = match item {
            Item::Message {
                channel,
                log_time_ns,
                data,
            } => {
                seen += 1;
                if seen.is_multiple_of(PROGRESS_EVERY) {
                    eprintln!("export: {seen} messages read, {} rows written", ex.rows());
                }
                ex.push(channel, log_time_ns, data)
            }
            Item::Metadata { name, entries } if name == source::RUN_METADATA => {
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
    })
    .map_err(|e| CliError::Runtime(Box::new(e)))?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    let summary = ex.finish(a.plots.as_deref())?;
    if let Some(t) = &end.truncated {
        eprintln!("export: the recording ends early ({t}); exported what was before it");
    }
    eprintln!(
        "export: {} rows from {} frames ({} messages, {} B read) -> {}",
        summary.rows,
        summary.frames,
        end.messages,
        end.bytes,
        a.csv.display()
    );
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
