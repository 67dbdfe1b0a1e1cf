//! `ehactl replay`: the controller's pipeline over a logged run (`docs/replay.md`).

use std::path::PathBuf;

use super::{CliError, RIG, config_refusal, load_closed_loop};
use crate::config::controller::{ControllerSettings, ControllerSettingsError};
use crate::config::realtime::Mode;
use crate::replay::csv::ColumnSpec;
use crate::replay::{self, BadRowPolicy, CsvReplay};

/// `--on-bad-row`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BadRowArg {
    /// A row with an empty or non-finite field, or missing periods, refuses the file.
    Refuse,
    /// The last good sample is repeated for each such row and missing period; summary.json
    /// lists them (`held_rows`).
    Hold,
}

/// `ehactl replay`.
#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["recording", "csv"])))]
pub struct ReplayArgs {
    /// A recording (`.mcap` file, or the folder of a split recording): the controller's core
    /// is driven by its journal; with the recording's own config every command comes back bit
    /// for bit.
    pub recording: Option<PathBuf>,
    /// A CSV log written by another system (a header line, then one row per sample).
    #[arg(long, conflicts_with = "recording", requires = "columns")]
    pub csv: Option<PathBuf>,
    /// Which header holds which quantity, in which unit:
    /// `time=t_ms:ms,position=x:mm,pressure=pl:bar,spool=ve:V,command=u:V` (time s|ms|us|ns,
    /// position m|mm|um, pressure Pa|kPa|bar|MPa|psi, spool and command V|mV; optional
    /// `reference=r:mm`).
    #[arg(long, value_parser = parse_columns, requires = "csv")]
    pub columns: Option<Box<ColumnSpec>>,
    /// The controller's config (model, observer, controller, reference, sample period);
    /// without it the recording's own, or for `--csv` the embedded config/rig.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A recording's embedded config names files (a reference table) relative to this folder
    /// (default: the recording's folder).
    #[arg(long, requires = "recording")]
    pub base_dir: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "out/replay")]
    pub out: PathBuf,
    /// Rows with an empty or non-finite field, and missing periods.
    #[arg(long, value_enum, default_value_t = BadRowArg::Refuse)]
    pub on_bad_row: BadRowArg,
}

/// A `--columns` argument (boxed: the spec is larger than the other commands' arguments).
fn parse_columns(s: &str) -> Result<Box<ColumnSpec>, String> {
    ColumnSpec::parse(s)
        .map(Box::new)
        .map_err(|e| e.to_string())
}

/// Run `ehactl replay`.
pub fn run(a: &ReplayArgs) -> Result<(), CliError> {
    let (Some(csv), Some(columns)) = (&a.csv, &a.columns) else {
        return run_recording(a);
    };
    let (cfg, base) = load_closed_loop(a.config.as_deref())?;
    let settings = ControllerSettings::from_config(&cfg, &base, Mode::Timer).map_err(|e| {
        let key = match e {
            ControllerSettingsError::Reference(_) => "reference",
            _ => "plant.kind",
        };
        config_refusal(a.config.as_deref(), RIG, key, e.to_string())
    })?;
    let policy = match a.on_bad_row {
        BadRowArg::Refuse => BadRowPolicy::Refuse,
        BadRowArg::Hold => BadRowPolicy::Hold,
    };
    let job = CsvReplay {
        csv,
        columns,
        settings: &settings.core,
        transient_s: cfg.run.transient_s,
        policy,
        out: &a.out,
    };
    let s =
        replay::replay_csv(&job, &mut |rows| eprintln!("replay: {rows} rows")).map_err(|e| {
            if e.is_data() {
                CliError::BadData(e.to_string())
            } else {
                CliError::Runtime(Box::new(e))
            }
        })?;
    let sc = &s.score;
    println!(
        "replayed {} rows ({} sample periods, {} held) of {}",
        s.rows, sc.samples, sc.held_samples, s.source
    );
    println!(
        "u_new - u_recorded: RMS {:.3e} V, peak {:.3e} V (|u_recorded| up to {:.3} V)",
        sc.rms_command_difference_v, sc.peak_command_difference_v, sc.peak_abs_recorded_command_v
    );
    println!(
        "tracking error (log): RMS {:.4} mm, after the transient {}; RMS y_hat - y {:.3e} m",
        sc.rms_tracking_error_m * 1e3,
        sc.rms_tracking_error_after_transient_m.map_or(
            "- (the log is shorter)".to_string(),
            |e| format!("{:.4} mm", e * 1e3)
        ),
        sc.rms_position_estimate_error_m
    );
    println!(
        "wrote {}/{{summary.json, trace.csv, replay.png}}",
        a.out.display()
    );
    Ok(())
}

/// `ehactl replay REC`: the recording's journal through a fresh controller core.
fn run_recording(a: &ReplayArgs) -> Result<(), CliError> {
    use crate::replay::recording::{self, RecordingReplayArgs, RecordingReplayError};
    let Some(input) = &a.recording else {
        return Err(CliError::Usage(
            "give a recording (REC.mcap or its folder) or --csv LOG --columns SPEC".into(),
        ));
    };
    let s = recording::run_recording(&RecordingReplayArgs {
        input: input.clone(),
        config: a.config.clone(),
        base_dir: a.base_dir.clone(),
        out: a.out.clone(),
    })
    .map_err(|e| match e {
        RecordingReplayError::Config(l) => CliError::BadConfig(l),
        RecordingReplayError::NoConfig => CliError::Usage(e.to_string()),
        RecordingReplayError::Source(_) | RecordingReplayError::Params(_) => {
            CliError::BadData(e.to_string())
        }
        other => CliError::Runtime(Box::new(other)),
    })?;
    println!(
        "replayed {} frames of {} ({} journal frames{}) with {}",
        s.frames,
        input.display(),
        s.journal_frames,
        if s.gaps.is_empty() {
            String::new()
        } else {
            format!(", {} gap(s)", s.gaps.len())
        },
        s.config
    );
    println!(
        "commands: {} identical, {} different; max |du| {:.3e} V, RMS {:.3e} V{}",
        s.commands_identical,
        s.commands_different,
        s.max_abs_du_v,
        s.rms_du_v,
        match s.bit_identical {
            Some(true) => "; bit for bit",
            Some(false) => "; NOT bit for bit",
            None => "",
        }
    );
    if s.axis_count > 1 {
        for a in &s.axes {
            println!(
                "  axis {} ({}): {} identical, {} different; max |du| {:.3e} V, RMS {:.3e} V; telemetry {} identical, {} different",
                a.axis,
                a.name,
                a.commands_identical,
                a.commands_different,
                a.max_abs_du_v,
                a.rms_du_v,
                a.telemetry_identical,
                a.telemetry_different
            );
        }
    }
    for c in &s.param_changes {
        println!(
            "parameter change {} ({}) at sample {}: {}",
            c.version,
            c.who,
            c.first_seq.map_or("none".to_string(), |q| q.to_string()),
            c.set.join(", ")
        );
    }
    println!(
        "wrote {}/{{summary.json, trace.csv, plots}}",
        a.out.display()
    );
    Ok(())
}
