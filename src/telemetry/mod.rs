//! Recording and presentation: plots, the processes' pre-sized per-cycle records
//! ([`records`]), and the JSON summaries' writer.

pub mod plot;
pub mod records;

/// Write `value` as pretty JSON with a trailing newline (every `summary.json` of the project).
pub fn write_json<T: serde::Serialize>(path: &std::path::Path, value: &T) -> std::io::Result<()> {
    let json = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    std::fs::write(path, json + "\n")
}
