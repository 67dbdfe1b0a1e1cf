//! `ehactl record`: the recorder beside a run ([`crate::record::recorder`]), and
//! `ehactl record --repair FILE`.

use std::path::{Path, PathBuf};

use super::error::Context;
use super::nodes::ProcessArgs;
use super::{CliError, stop_flag};
use crate::config::closed_loop::ClosedLoopConfig;
use crate::record::file::{Compression, RunMeta, Split, WriterOptions};
use crate::record::recorder::{self, READY_FILE, RecordEnd, RecordOptions, RecordSummary};

/// When to start a new file: a duration (`10min`, `30s`, `1h`) or a size (`1GiB`, `500MiB`,
/// `2GB`, `100MB`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SplitSpec {
    /// After this much recorded time \[s\].
    Time(f64),
    /// After this many bytes.
    Bytes(u64),
}

/// Parse a `--split`.
pub fn parse_split(s: &str) -> Result<SplitSpec, String> {
    let t = s.trim();
    let sizes: [(&str, u64); 6] = [
        ("GiB", 1 << 30),
        ("MiB", 1 << 20),
        ("KiB", 1 << 10),
        ("GB", 1_000_000_000),
        ("MB", 1_000_000),
        ("kB", 1_000),
    ];
    for (suffix, scale) in sizes {
        if let Some(n) = t.strip_suffix(suffix) {
            let v: f64 = n
                .trim()
                .parse()
                .map_err(|_| format!("expected a size like `1GiB` or `500MiB`, got `{s}`"))?;
            let bytes = v * scale as f64;
            if !(bytes.is_finite() && bytes >= (1 << 20) as f64 && bytes <= (1u64 << 40) as f64) {
                return Err(format!("a split size must be 1 MiB ..= 1 TiB, got `{s}`"));
            }
            return Ok(SplitSpec::Bytes(bytes as u64));
        }
    }
    let secs = super::seconds(t)?;
    if !(secs.is_finite() && (1.0..=crate::config::params::bounds::MAX_RUN_S).contains(&secs)) {
        return Err(format!("a split time must be 1 s ..= 30 days, got `{s}`"));
    }
    Ok(SplitSpec::Time(secs))
}

/// `ehactl record`.
#[derive(clap::Args, Debug)]
pub struct RecordArgs {
    /// The run to record: its config (the effective config is embedded in the recording),
    /// mode, prefix, duration and faults, as given to the controller.
    #[command(flatten)]
    pub process: ProcessArgs,
    /// The recording's folder.
    #[arg(long, default_value = "out/record")]
    pub out: PathBuf,
    /// Start a new file after this much time (`10min`) or size (`1GiB`); default
    /// `record.split_s` / `record.split_mib`, else one file.
    #[arg(long, value_parser = parse_split)]
    pub split: Option<SplitSpec>,
    /// File names begin with this.
    #[arg(long, default_value = "rec")]
    pub stem: String,
    /// Repair a damaged recording (a recorder that was killed): write the readable part as a
    /// complete file beside it (`…-repaired.mcap`, or `--out` if it names a `.mcap` file).
    #[arg(long, value_name = "FILE")]
    pub repair: Option<PathBuf>,
}

/// The run facts embedded in every file: the effective config, the versions, the machine.
pub fn run_meta(cfg: &ClosedLoopConfig) -> RunMeta {
    let config_toml = toml::to_string(cfg).unwrap_or_else(|e| format!("# not serialisable: {e}"));
    let cpu = cfg.realtime.controller.cpu.unwrap_or(1);
    let prio = cfg.realtime.controller.fifo_priority.unwrap_or(80);
    let machine = match crate::rt::check::run(cpu, prio) {
        Ok(r) => serde_json::to_value(&r).unwrap_or_default(),
        Err(e) => serde_json::json!({ "error": e.to_string() }),
    };
    RunMeta {
        config_toml,
        machine_json: serde_json::to_string_pretty(&machine).unwrap_or_default(),
        extra: vec![
            ("ehactl_version".into(), env!("CARGO_PKG_VERSION").into()),
            ("iceoryx2_version".into(), "0.10.0".into()),
            (
                "layout_version".into(),
                crate::wire::LAYOUT_VERSION.to_string(),
            ),
            (
                "mode".into(),
                format!("{:?}", cfg.realtime.mode).to_lowercase(),
            ),
            (
                "sample_period_s".into(),
                cfg.run.sample_period_s.to_string(),
            ),
            ("prefix".into(), cfg.ipc.prefix.clone()),
        ],
    }
}

/// The writer's options from `[record]` and `--split`.
pub fn writer_options(cfg: &ClosedLoopConfig, split: Option<SplitSpec>) -> WriterOptions {
    let r = &cfg.record;
    let mut s = Split {
        max_duration_ns: r.split_s.map(|v| (v * 1e9) as u64),
        max_bytes: r.split_mib.map(|m| m << 20),
    };
    match split {
        Some(SplitSpec::Time(t)) => s.max_duration_ns = Some((t * 1e9) as u64),
        Some(SplitSpec::Bytes(b)) => s.max_bytes = Some(b),
        None => {}
    }
    WriterOptions {
        split: s,
        chunk_close_ns: (r.chunk_s * 1e9) as u64,
        fsync: r.fsync,
        compression: Compression::Zstd,
    }
}

/// Record a run until it ends or a signal stops the recorder.
pub fn record(a: &RecordArgs) -> Result<(), CliError> {
    if let Some(f) = &a.repair {
        return repair(f, &a.out);
    }
    let (cfg, _) = a.process.load()?;
    let stop = stop_flag()?;
    let opts = RecordOptions {
        out: a.out.clone(),
        stem: a.stem.clone(),
        writer: writer_options(&cfg, a.split),
        meta: run_meta(&cfg),
        sample_period_s: cfg.run.sample_period_s,
    };
    let _ = std::fs::remove_file(a.out.join(READY_FILE));
    let summary = recorder::run(&cfg.run_ipc(), &opts, &stop, |first| {
        match first {
            Some(p) => println!("recording to {}", p.display()),
            None => println!("not recording: the folder cannot be written"),
        }
        let _ = std::fs::write(
            a.out.join(READY_FILE),
            first.map(|p| p.display().to_string()).unwrap_or_default(),
        );
    })
    .context("recording")?;
    write_summary(&summary, &a.out)?;
    let _ = std::fs::remove_file(a.out.join(READY_FILE));
    eprintln!(
        "record: {} cycles, {} gaps, {} messages in {} file(s), {:.1} MiB; CPU {:.1} % of a core",
        summary.cycles,
        summary.gaps,
        summary.messages.values().sum::<u64>(),
        summary.files.len(),
        summary.bytes as f64 / (1 << 20) as f64,
        summary.cpu_share * 100.0
    );
    if let Some(e) = &summary.write_failed {
        return Err(CliError::Runtime(
            format!("record: writing failed: {e} (what was written before is readable)").into(),
        ));
    }
    if summary.ended == RecordEnd::NotRun {
        return Err(CliError::Runtime("record: did not run".into()));
    }
    Ok(())
}

fn write_summary(s: &RecordSummary, out: &Path) -> Result<(), CliError> {
    let p = out.join("record_summary.json");
    if let Err(e) = crate::telemetry::write_json(&p, s) {
        // An unwritable folder: the summary goes to stderr instead.
        eprintln!("record: cannot write {}: {e}", p.display());
        eprintln!("{}", serde_json::to_string_pretty(s).unwrap_or_default());
    }
    Ok(())
}

/// `--repair FILE`.
fn repair(f: &Path, out: &Path) -> Result<(), CliError> {
    let target = if out.extension().is_some_and(|e| e == "mcap") {
        out.to_path_buf()
    } else {
        let stem = f
            .file_stem()
            .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
        f.with_file_name(format!("{stem}-repaired.mcap"))
    };
    let r =
        crate::record::repair::repair(f, &target).context(format!("repairing {}", f.display()))?;
    println!(
        "repaired {} → {}: {} messages in {} chunks{}",
        f.display(),
        r.out.display(),
        r.messages,
        r.chunks,
        r.damage
            .as_ref()
            .map(|d| format!("; damage at byte {}: {d}", r.damage_offset.unwrap_or(0)))
            .unwrap_or_else(|| "; the file was whole".into())
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_parse_as_times_or_sizes() {
        assert_eq!(parse_split("10min"), Ok(SplitSpec::Time(600.0)));
        assert_eq!(parse_split("1GiB"), Ok(SplitSpec::Bytes(1 << 30)));
        assert_eq!(parse_split("500MiB"), Ok(SplitSpec::Bytes(500 << 20)));
        assert_eq!(parse_split("2GB"), Ok(SplitSpec::Bytes(2_000_000_000)));
        assert!(parse_split("0.5s").is_err());
        assert!(parse_split("1kB").is_err());
        assert!(parse_split("lots").is_err());
        assert!(parse_split("NaNGiB").is_err());
    }
}
