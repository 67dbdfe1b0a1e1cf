//! `ehactl export REC.mcap|DIR --csv OUT.csv [--plots DIR]`: a run's merged trace from its
//! recording alone ([`crate::record::export`]), streamed: the files are read record by record
//! and the rows written as their samples close, so memory does not grow with the recording
//! (unless `--plots`, which keeps the rows for the plots).

use std::path::PathBuf;

use super::CliError;
use crate::record::export::ExportError;
use crate::replay::export::ExportRunError;
use crate::replay::source::SourceError;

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
    let done = crate::replay::export::export_recording(
        &a.recording,
        &a.csv,
        a.plots.as_deref(),
        |messages, rows| eprintln!("export: {messages} messages read, {rows} rows written"),
    )
    .map_err(|e| match e {
        ExportRunError::Export(ExportError::Config(e)) => CliError::BadConfig(e),
        e @ ExportRunError::Source(SourceError::Layout { .. }) => CliError::BadData(e.to_string()),
        e => CliError::Runtime(Box::new(e)),
    })?;
    if let Some(t) = &done.truncated {
        eprintln!("export: the recording ends early ({t}); exported what was before it");
    }
    eprintln!(
        "export: {} rows from {} frames ({} messages) -> {}",
        done.summary.rows,
        done.summary.frames,
        done.messages,
        a.csv.display()
    );
    println!("{}", serde_json::to_string_pretty(&done.summary)?);
    Ok(())
}
