//! `ehactl demo`: the plant and the controller as two real processes over iceoryx2, and the
//! run folder.
//!
//! The children are this same executable (`ehactl record …`, `ehactl controller …`,
//! `ehactl plant …`) on an iceoryx2 service prefix of their own, so parallel runs never meet.
//! The recorder starts first and writes the run into `record/` (MCAP); after the run,
//! `trace.csv` and its plot are made from that recording alone (`from_recording`), with
//! exactly the columns of `ehactl sim closed-loop` (variant name `default`), so a lockstep run
//! can be compared with the in-process simulation byte for byte. Without a recording
//! (`--no-record`, or a recorder that failed) the children's own traces are merged by `seq`
//! instead (`write_merged`; they hold at most 10⁶ rows each).
//!
//! SIGINT, SIGTERM and SIGHUP stop the children in the safe order (the controller first), and
//! the run folder is written with what there is; every run is judged
//! ([`super::children::judge`]) and `summary.json` carries the verdict
//! ([`children`](super::children) has the rules).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::realtime::Mode;
use crate::orchestrate::children::{
    Kid, RECORDER_PATIENCE, RunFacts, Verdict, Watch, as_child, await_ready, expected_samples,
    judge, stop_all, watch,
};
use crate::record::export::{Scorer, merged_row};
use crate::rt::{self, StopSignals};
use crate::sim::closed_loop::{column_names, plot};
use crate::sim::trace::Trace;
use crate::telemetry::records::read_csv;

/// Why the demo failed.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// A child could not be started.
    #[error("cannot start `{what}`: {source}")]
    Spawn {
        /// Which child.
        what: &'static str,
        /// The cause.
        source: std::io::Error,
    },
    /// A child failed.
    #[error("the {what} process failed ({status}); its output is in {log}")]
    Child {
        /// Which child.
        what: &'static str,
        /// Its exit status.
        status: String,
        /// Its log file.
        log: PathBuf,
    },
    /// A child did not end in time.
    #[error("the {0} process did not end in time and was killed")]
    Timeout(&'static str),
    /// Reading or writing the run folder failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::sim::observers::WriteError),
    /// A child's trace could not be read.
    #[error(transparent)]
    Trace(#[from] TraceReadError),
    /// The stop signals could not be caught.
    #[error("installing the signal handlers: {0}")]
    Signals(std::io::Error),
    /// The trace could not be made from the recording.
    #[error("the trace from the recording: {0}")]
    Export(#[from] crate::replay::export::ExportRunError),
}

/// The demo's settings.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// The config file both children load.
    pub config: PathBuf,
    /// `timer` or `lockstep` (or `triggered`).
    pub mode: Mode,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// The sample period \[s\] (the run's samples, for the verdict).
    pub sample_period_s: f64,
    /// The run folder.
    pub out: PathBuf,
    /// The iceoryx2 service prefix (unique per run).
    pub prefix: String,
    /// More arguments for both children (e.g. `--fault …`, `--trace-rows 0`).
    pub child_args: Vec<String>,
    /// Record the run (`ehactl record` into `{out}/record`).
    pub record: bool,
}

/// Tracking and observer figures of the merged trace (the same figures an export of the
/// recording gives).
pub use crate::record::export::Tracking as DemoTracking;

/// `summary.json` of the run folder.
#[derive(Clone, Debug, Serialize)]
pub struct DemoSummary {
    /// Whether the run is good, and why not.
    pub verdict: Verdict,
    /// The signal that interrupted the run (`SIGINT`, `SIGTERM`, `SIGHUP`), `null` if none.
    pub interrupted: Option<String>,
    /// The mode.
    pub mode: Mode,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Wall-clock time of the run \[s\].
    pub wall_s: f64,
    /// Tracking figures.
    pub tracking: DemoTracking,
    /// The controller's summary (timings, counters, real-time setup).
    pub controller: serde_json::Value,
    /// The plant's summary (end-to-end latency).
    pub plant: serde_json::Value,
    /// The recorder's summary (`record/record_summary.json`), if the run was recorded.
    pub recording: Option<serde_json::Value>,
}

/// Start `ehactl {what} --config … --out {dir} --mode … --prefix … --duration …` with its
/// output in `{dir}/{what}.log`, as a child of the run ([`children`](super::children): its own
/// process group, SIGTERM when this thread ends). Its summary is `{dir}/{summary}`.
pub(crate) fn spawn(
    exe: &Path,
    what: &'static str,
    opts: &DemoOptions,
    dir: &Path,
    summary: &str,
) -> Result<Kid, DemoError> {
    std::fs::create_dir_all(dir).map_err(|source| DemoError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    // A summary left by an earlier run in this folder must not speak for this one.
    let _ = std::fs::remove_file(dir.join(summary));
    let log = dir.join(format!("{what}.log"));
    let f = std::fs::File::create(&log).map_err(|source| DemoError::Io {
        path: log.clone(),
        source,
    })?;
    let f2 = f.try_clone().map_err(|source| DemoError::Io {
        path: log.clone(),
        source,
    })?;
    let mode = match opts.mode {
        Mode::Timer => "timer",
        Mode::Triggered => "triggered",
        Mode::Lockstep => "lockstep",
    };
    let mut cmd = Command::new(exe);
    as_child(&mut cmd)
        .arg(what)
        .arg("--config")
        .arg(&opts.config)
        .arg("--out")
        .arg(dir)
        .args(["--mode", mode, "--prefix", &opts.prefix])
        .arg("--duration")
        .arg(format!("{}", opts.duration_s))
        .args(&opts.child_args)
        .stdin(Stdio::null())
        .stdout(f)
        .stderr(f2)
        .spawn()
        .map(|c| Kid::new(c, what, dir, summary))
        .map_err(|source| DemoError::Spawn { what, source })
}

/// Start `ehactl record` for the run into `dir` and wait until it is ready (its ports exist),
/// so the controller's first journal frame reaches it. A recorder that does not get ready is
/// left running (its log says why); the run goes on without waiting for it.
pub(crate) fn spawn_recorder(exe: &Path, opts: &DemoOptions, dir: &Path) -> Result<Kid, DemoError> {
    let ready = dir.join(crate::record::recorder::READY_FILE);
    let _ = std::fs::remove_file(&ready);
    let mut kid = spawn(exe, "record", opts, dir, "record_summary.json")?;
    if !await_ready(&mut kid, &ready) {
        eprintln!(
            "warning: the recorder is not ready; the run goes on (see {})",
            kid.log.display()
        );
    }
    Ok(kid)
}

/// After the run: give the recorder [`RECORDER_PATIENCE`] to write the last frames (it ends
/// by itself on the controller's last journal frame), then stop it; its summary (`null` if
/// none).
pub(crate) fn finish_recorder(kid: Option<&mut Kid>) -> Option<serde_json::Value> {
    let kid = kid?;
    kid.wait_or_stop(RECORDER_PATIENCE);
    Some(read_json(&kid.summary))
}

/// A child's JSON summary, or `null` when it is missing or unreadable (the child failed; its
/// log says why).
pub fn read_json(p: &Path) -> serde_json::Value {
    std::fs::read_to_string(p)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// A trace file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct TraceReadError {
    /// The file.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

/// Merge a plant's `plant_trace.csv` (the simulated plant's, or the fake driver's) and the
/// controller's `controller_trace.csv` by `seq` into the trace of `ehactl sim closed-loop`
/// (variant `default`), and score it: tracking after `transient_s`, the observer, the command.
/// Rows where the controller was not Running (held or safe) are in the trace, not the figures.
pub fn merge(
    plant_trace: &Path,
    controller_trace: &Path,
    transient_s: f64,
    duration_s: f64,
) -> Result<(Trace, DemoTracking), TraceReadError> {
    let read = |p: &Path| {
        read_csv(p).map_err(|source| TraceReadError {
            path: p.to_path_buf(),
            source,
        })
    };
    let (_, prows) = read(plant_trace)?;
    let (_, crows) = read(controller_trace)?;
    let cols = column_names(&["default".to_string()]);
    let mut trace = Trace::new(cols, prows.len());
    let mut by_seq = std::collections::HashMap::with_capacity(crows.len());
    for r in &crows {
        by_seq.insert(r[0] as u64, r);
    }
    let mut scorer = Scorer::new(transient_s);
    for p in &prows {
        let (seq, t, y) = (p[0] as u64, p[1], p[2]);
        let Some(c) = by_seq.get(&seq) else { continue };
        let mut row13 = [f64::NAN; 13];
        for (d, v) in row13.iter_mut().zip(c.iter()) {
            *d = *v;
        }
        let row = merged_row(t, y, &row13);
        trace.push(&row);
        // Rows where the controller was not Running (held or safe) are in the trace, not the
        // figures.
        scorer.push(&row, c.get(11).copied().unwrap_or(f64::NAN));
    }
    let tr = scorer.finish(duration_s);
    Ok((trace, tr))
}

/// How long the controller has to end by itself after the I/O side ended (it ends on the
/// end-of-run frame; one that never saw it holds safe until told to stop).
pub(crate) const CONTROLLER_PATIENCE: Duration = Duration::from_secs(2);

/// How a run's children ended, as the orchestrators judge it: the signal that interrupted
/// it, the failures, or the error that ends the command without a run folder.
pub(crate) fn outcome(
    how: Watch,
    kids: &[Kid],
    main: usize,
) -> Result<(Option<i32>, Vec<String>), DemoError> {
    let failures: Vec<String> = kids.iter().filter_map(Kid::failure).collect();
    match how {
        Watch::Interrupted(sig) => return Ok((Some(sig), failures)),
        Watch::TimedOut => return Err(DemoError::Timeout(kids[main].what)),
        Watch::Ended | Watch::Failed(_) => {}
    }
    // A child that failed without writing its outputs (it refused to start, or died): the
    // run failed; the others were stopped and wrote theirs.
    if let Some(k) = kids.iter().find(|k| !k.succeeded() && !k.wrote_outputs()) {
        return Err(DemoError::Child {
            what: k.what,
            status: k.status.map_or("still running".into(), |s| s.to_string()),
            log: k.log.clone(),
        });
    }
    Ok((None, failures))
}

/// Wind a run down after [`watch`]: on its normal end the controller gets
/// [`CONTROLLER_PATIENCE`] to end by itself; otherwise (a signal, a failure, the budget)
/// every child still running is stopped, the controller first. `kids[0]` is the controller.
pub(crate) fn wind_down(how: Watch, kids: &mut [Kid]) {
    if how == Watch::Ended {
        kids[0].wait_or_stop(CONTROLLER_PATIENCE);
    }
    stop_all(kids);
}

/// When both the I/O side's trace and the controller's were written: merge them ([`merge`])
/// into `out/trace.csv` and its plot; the merged rows (`None` when a trace is missing) and
/// the tracking figures (zero then).
pub(crate) fn write_merged(
    io_trace: &Path,
    controller_trace: &Path,
    transient_s: f64,
    duration_s: f64,
    out: &Path,
) -> Result<(Option<usize>, DemoTracking), DemoError> {
    if !(io_trace.is_file() && controller_trace.is_file()) {
        return Ok((None, DemoTracking::default()));
    }
    let (trace, tr) = merge(io_trace, controller_trace, transient_s, duration_s)?;
    let p = out.join("trace.csv");
    let io = |source| DemoError::Io {
        path: p.clone(),
        source,
    };
    trace
        .write_csv(std::fs::File::create(&p).map_err(io)?)
        .map_err(io)?;
    plot(&trace, &["default".to_string()], out)?;
    Ok((Some(trace.len()), tr))
}

/// `out/trace.csv` and its plot from the recording in `rec` alone ([`crate::replay::export`]):
/// the rows and columns [`write_merged`] gives, with no cap on the run's length.
pub(crate) fn from_recording(
    rec: &Path,
    out: &Path,
) -> Result<(Option<usize>, DemoTracking), DemoError> {
    let done =
        crate::replay::export::export_recording(rec, &out.join("trace.csv"), Some(out), |_, _| {})?;
    Ok((Some(done.summary.rows as usize), done.summary.tracking))
}

/// Run both processes, merge their records and write the run folder. SIGINT, SIGTERM and
/// SIGHUP stop the children (the controller first) and the run folder is written with what
/// there is, `interrupted` naming the signal.
pub fn run(exe: &Path, opts: &DemoOptions, transient_s: f64) -> Result<DemoSummary, DemoError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DemoError::Io { path, source }
    };
    let signals = StopSignals::install().map_err(DemoError::Signals)?;
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let (cdir, pdir) = (opts.out.join("controller"), opts.out.join("plant"));
    let started = Instant::now();
    let mut recorder = match opts.record {
        true => Some(spawn_recorder(exe, opts, &opts.out.join("record"))?),
        false => None,
    };
    let mut kids = vec![spawn(
        exe,
        "controller",
        opts,
        &cdir,
        "controller_summary.json",
    )?];
    kids.push(spawn(exe, "plant", opts, &pdir, "plant_summary.json")?);
    let budget = Duration::from_secs_f64(opts.duration_s * 3.0 + 60.0);
    let how = watch(&mut kids, 1, signals, budget, |_| {});
    wind_down(how, &mut kids);
    let recording = finish_recorder(recorder.as_mut());
    let (mut interrupted, failures) = outcome(how, &kids, 1)?;
    interrupted = interrupted.or(signals.caught());
    let wall_s = started.elapsed().as_secs_f64();
    let (ptrace, ctrace) = (
        pdir.join("plant_trace.csv"),
        cdir.join("controller_trace.csv"),
    );
    let recorded = recording
        .as_ref()
        .is_some_and(|r| r["files"].as_array().is_some_and(|f| !f.is_empty()));
    let (trace_rows, tr) = if recorded {
        from_recording(&opts.out.join("record"), &opts.out)?
    } else {
        write_merged(&ptrace, &ctrace, transient_s, opts.duration_s, &opts.out)?
    };
    let controller = read_json(&cdir.join("controller_summary.json"));
    let plant = read_json(&pdir.join("plant_summary.json"));
    let verdict = judge(&RunFacts {
        controller: Some(&controller),
        expected_samples: expected_samples(opts.duration_s, opts.sample_period_s),
        samples_done: plant["samples"].as_u64(),
        trace_rows,
        failures,
        interrupted,
        recording: recording.as_ref(),
    });
    let summary = DemoSummary {
        verdict,
        interrupted: interrupted.map(rt::signal_name),
        mode: opts.mode,
        duration_s: opts.duration_s,
        wall_s,
        tracking: tr,
        controller,
        plant,
        recording,
    };
    let p = opts.out.join("summary.json");
    crate::telemetry::write_json(&p, &summary).map_err(io(&p))?;
    // The histograms at the top of the run folder.
    for f in [
        "wake_lateness.hgrm",
        "compute.hgrm",
        "sample_age.hgrm",
        "wake_lateness_histogram.txt",
    ] {
        let _ = std::fs::copy(cdir.join(f), opts.out.join(f));
    }
    let _ = std::fs::copy(
        pdir.join("end_to_end.hgrm"),
        opts.out.join("end_to_end.hgrm"),
    );
    Ok(summary)
}
