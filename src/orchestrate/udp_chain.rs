//! `ehactl udp-demo`: the whole chain controller ⇄ iceoryx2 ⇄ bridge ⇄ UDP ⇄ fake driver as
//! three real processes, and its run folder.
//!
//! Like `ehactl demo`, the children are this same executable on an iceoryx2 prefix of their
//! own; the fake driver takes the plant's place behind the bridge. Optionally the fake driver,
//! and the controller with the bridge, run inside network namespaces (`ip netns exec`), so
//! the UDP hop crosses a veth pair. After all three have ended, the controller's and the fake
//! driver's records are merged by `seq` into `trace.csv` with exactly the columns of
//! `ehactl sim closed-loop`, so a lockstep run can be compared with the in-process simulation
//! and with `ehactl demo --mode lockstep` byte for byte.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::realtime::Mode;
use crate::orchestrate::children::{
    Kid, RunFacts, STOP_GRACE, Verdict, Watch, as_child, expected_samples, judge, stop_all, watch,
};
use crate::orchestrate::demo::{DemoError, DemoTracking, read_json};
use crate::rt::{self, StopSignals};

/// The line the bridge prints once its socket is bound and its ports are open.
pub const BRIDGE_READY: &str = "bridge: listening on";
/// The line the fake driver prints once its socket is bound.
pub const DRIVER_READY: &str = "fake-driver: sending from";

/// Why the chain failed.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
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
    /// A child did not end (or get ready) in time.
    #[error("the {0} process did not end or get ready in time and was killed")]
    Timeout(&'static str),
    /// Reading or writing the run folder failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A child failed or did not end (as `ehactl demo` reports it).
    #[error(transparent)]
    Process(#[from] crate::orchestrate::demo::DemoError),
    /// A stop signal arrived before the chain was up (the children started were stopped).
    #[error("interrupted by {} while starting", rt::signal_name(*.0))]
    Interrupted(i32),
}

/// The chain's settings.
#[derive(Clone, Debug)]
pub struct ChainOptions {
    /// The config file all three children load (with a `[bridge]` section).
    pub config: PathBuf,
    /// `timer`, `triggered` or `lockstep`.
    pub mode: Mode,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// The sample period \[s\] (the run's samples, for the verdict).
    pub sample_period_s: f64,
    /// The run folder.
    pub out: PathBuf,
    /// The iceoryx2 service prefix (unique per run).
    pub prefix: String,
    /// Run the fake driver in this network namespace.
    pub driver_netns: Option<String>,
    /// Run the controller and the bridge in this network namespace.
    pub bridge_netns: Option<String>,
    /// Record the run (`ehactl record` into `{out}/record`, beside the controller).
    pub record: bool,
}

/// `summary.json` of the run folder.
#[derive(Clone, Debug, Serialize)]
pub struct ChainSummary {
    /// Whether the run is good, and why not.
    pub verdict: Verdict,
    /// The signal that interrupted the run, `null` if none.
    pub interrupted: Option<String>,
    /// The mode.
    pub mode: Mode,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Wall-clock time of the run \[s\].
    pub wall_s: f64,
    /// Tracking figures of the merged trace.
    pub tracking: DemoTracking,
    /// The controller's summary.
    pub controller: serde_json::Value,
    /// The bridge's summary.
    pub bridge: serde_json::Value,
    /// The fake driver's summary (its `round_trip` is the figure to set beside the plant's
    /// `end_to_end` of `ehactl demo`).
    pub driver: serde_json::Value,
    /// The recorder's summary (`record/record_summary.json`), if the run was recorded.
    pub recording: Option<serde_json::Value>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ChainError + use<> {
    let path = path.to_path_buf();
    move |source| ChainError::Io { path, source }
}

fn spawn(
    exe: &Path,
    what: &'static str,
    args: &[String],
    dir: &Path,
    netns: Option<&str>,
    summary: &str,
) -> Result<Kid, ChainError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    // A summary left by an earlier run in this folder must not speak for this one.
    let _ = std::fs::remove_file(dir.join(summary));
    let log = dir.join(format!("{what}.log"));
    let f = std::fs::File::create(&log).map_err(io_err(&log))?;
    let f2 = f.try_clone().map_err(io_err(&log))?;
    let mut cmd = match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns]).arg(exe);
            c
        }
        None => Command::new(exe),
    };
    as_child(&mut cmd)
        .arg(what)
        .args(args)
        .arg("--out")
        .arg(dir)
        .stdin(Stdio::null())
        .stdout(f)
        .stderr(f2)
        .spawn()
        .map(|c| Kid::new(c, what, dir, summary))
        .map_err(|source| ChainError::Spawn { what, source })
}

/// Wait until `log` contains `line` (the child is ready), or the child ends, or `timeout`
/// (then the child is stopped: SIGTERM, SIGKILL after [`STOP_GRACE`]).
pub fn wait_ready(
    child: &mut Child,
    what: &'static str,
    log: &Path,
    line: &str,
    timeout: Duration,
) -> Result<(), ChainError> {
    let start = Instant::now();
    loop {
        let mut text = String::new();
        if let Ok(mut f) = std::fs::File::open(log) {
            let _ = f.read_to_string(&mut text);
        }
        if text.contains(line) {
            return Ok(());
        }
        if let Ok(Some(st)) = child.try_wait() {
            return Err(ChainError::Child {
                what,
                status: st.to_string(),
                log: log.to_path_buf(),
            });
        }
        if start.elapsed() > timeout {
            rt::terminate(child.id());
            let t = Instant::now();
            while matches!(child.try_wait(), Ok(None)) && t.elapsed() < STOP_GRACE {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = child.kill();
            let _ = child.wait();
            return Err(ChainError::Timeout(what));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// As [`wait_ready`] for a child of the run, which also gives up on a stop signal. The caller
/// stops the child if this fails.
fn wait_kid_ready(
    kid: &mut Kid,
    line: &str,
    signals: StopSignals,
    timeout: Duration,
) -> Result<(), ChainError> {
    let start = Instant::now();
    loop {
        let mut text = String::new();
        if let Ok(mut f) = std::fs::File::open(&kid.log) {
            let _ = f.read_to_string(&mut text);
        }
        if text.contains(line) {
            return Ok(());
        }
        if let Some(st) = kid.poll() {
            return Err(ChainError::Child {
                what: kid.what,
                status: st.to_string(),
                log: kid.log.clone(),
            });
        }
        if let Some(sig) = signals.caught() {
            return Err(ChainError::Interrupted(sig));
        }
        if start.elapsed() > timeout {
            return Err(ChainError::Timeout(kid.what));
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// How long the bridge has to end by itself after the fake driver ended.
const BRIDGE_PATIENCE: Duration = Duration::from_secs(30);

/// Run the three processes, merge their records and write the run folder. SIGINT, SIGTERM
/// and SIGHUP stop the children in the safe order (controller, bridge, fake driver) and the
/// run folder is written with what there is, `interrupted` naming the signal.
pub fn run(exe: &Path, opts: &ChainOptions, transient_s: f64) -> Result<ChainSummary, ChainError> {
    let signals = StopSignals::install().map_err(|e| ChainError::Process(DemoError::Signals(e)))?;
    std::fs::create_dir_all(&opts.out).map_err(io_err(&opts.out))?;
    let (cdir, bdir, ddir) = (
        opts.out.join("controller"),
        opts.out.join("bridge"),
        opts.out.join("driver"),
    );
    let mode = match opts.mode {
        Mode::Timer => "timer",
        Mode::Triggered => "triggered",
        Mode::Lockstep => "lockstep",
    };
    let common = |with_duration: bool, with_prefix: bool| {
        let mut a = vec![
            "--config".to_string(),
            opts.config.to_string_lossy().into_owned(),
            "--mode".into(),
            mode.into(),
        ];
        if with_prefix {
            a.extend(["--prefix".into(), opts.prefix.clone()]);
        }
        if with_duration {
            a.extend(["--duration".into(), format!("{}", opts.duration_s)]);
        }
        a
    };
    let started = Instant::now();
    let bns = opts.bridge_netns.as_deref();
    // The recorder first, so the controller's first journal frame reaches it. (The trace
    // below still merges the fake driver's own record: a rig has no truth on iceoryx2, and
    // the fake driver stands for one.)
    let mut recorder = match opts.record {
        true => {
            let args: Vec<std::ffi::OsString> =
                common(true, true).into_iter().map(Into::into).collect();
            let dir = opts.out.join("record");
            Some(
                crate::orchestrate::children::start_recorder(exe, &args, &dir)
                    .map_err(io_err(&dir))?,
            )
        }
        false => None,
    };
    // In stop order: the controller, the bridge, the fake driver (a dropped Kid is stopped,
    // so every early return below stops the ones started so far, the controller first).
    let mut kids = vec![spawn(
        exe,
        "controller",
        &common(true, true),
        &cdir,
        bns,
        "controller_summary.json",
    )?];
    kids.push(spawn(
        exe,
        "bridge",
        &common(false, true),
        &bdir,
        bns,
        "bridge_summary.json",
    )?);
    let ready = wait_kid_ready(&mut kids[1], BRIDGE_READY, signals, Duration::from_secs(30));
    if let Err(e) = ready {
        stop_all(&mut kids);
        return Err(e);
    }
    kids.push(spawn(
        exe,
        "fake-driver",
        &common(true, false),
        &ddir,
        opts.driver_netns.as_deref(),
        "driver_summary.json",
    )?);
    let budget = Duration::from_secs_f64(opts.duration_s * 3.0 + 60.0);
    let how = watch(&mut kids, 2, signals, budget, |_| {});
    if how == Watch::Ended {
        // The bridge ends after the driver's last frame; the controller on the end-of-run
        // frame (one that never saw it holds safe until told to stop).
        kids[1].wait_or_stop(BRIDGE_PATIENCE);
    }
    // The controller first (after its patience on a normal end), then the I/O side.
    if how == Watch::Ended {
        kids[0].wait_or_stop(crate::orchestrate::demo::CONTROLLER_PATIENCE);
    }
    stop_all(&mut kids);
    let recording = crate::orchestrate::demo::finish_recorder(recorder.as_mut());
    let (interrupted, failures) = crate::orchestrate::demo::outcome(how, &kids, 2)?;
    let interrupted = interrupted.or(signals.caught());
    let wall_s = started.elapsed().as_secs_f64();

    let (dtrace, ctrace) = (
        ddir.join("plant_trace.csv"),
        cdir.join("controller_trace.csv"),
    );
    let (trace_rows, tracking) = crate::orchestrate::demo::write_merged(
        &dtrace,
        &ctrace,
        transient_s,
        opts.duration_s,
        &opts.out,
    )?;
    let controller = read_json(&cdir.join("controller_summary.json"));
    let driver = read_json(&ddir.join("driver_summary.json"));
    let verdict = judge(&RunFacts {
        controller: Some(&controller),
        expected_samples: expected_samples(opts.duration_s, opts.sample_period_s),
        samples_done: driver["samples"].as_u64(),
        trace_rows,
        failures,
        interrupted,
        recording: recording.as_ref(),
    });
    let summary = ChainSummary {
        verdict,
        interrupted: interrupted.map(rt::signal_name),
        mode: opts.mode,
        duration_s: opts.duration_s,
        wall_s,
        tracking,
        controller,
        bridge: read_json(&bdir.join("bridge_summary.json")),
        driver,
        recording,
    };
    let p = opts.out.join("summary.json");
    crate::telemetry::write_json(&p, &summary).map_err(io_err(&p))?;
    for (dir, f) in [
        (&cdir, "wake_lateness.hgrm"),
        (&cdir, "compute.hgrm"),
        (&cdir, "sample_age.hgrm"),
        (&ddir, "round_trip.hgrm"),
        (&bdir, "turnaround.hgrm"),
    ] {
        let _ = std::fs::copy(dir.join(f), opts.out.join(f));
    }
    Ok(summary)
}
