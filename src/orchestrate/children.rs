//! The children of an orchestrating command and how they are stopped, and the verdict on a
//! run.
//!
//! Every child is started in its own process group (a terminal's Ctrl-C reaches only the
//! orchestrator, which orders the stop) and with `PR_SET_PDEATHSIG = SIGTERM`
//! ([`crate::rt::die_with_parent`]), so a child whose orchestrator dies without a word still
//! gets the signal it handles, and writes its outputs. The death signal follows the thread
//! that spawned the child: the orchestrators spawn from their calling thread, which lives for
//! the whole run (the command's main thread).
//!
//! Stopping is always SIGTERM first (the controller and the I/O processes handle it: safe
//! command, outputs, exit 0), SIGKILL only after [`STOP_GRACE`]; a SIGKILL in the middle of a
//! child's setup would leave iceoryx2 state behind. The order is the safe one: the controller
//! first (it goes to its safe command), then the I/O side (the plant, or the bridge and then
//! the fake driver). A child handle (`Kid`) that is dropped while its process still runs is stopped the
//! same way, so no error path leaves a child behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::rt::{self, StopSignals};

/// How long a child has after SIGTERM to write its outputs and end before SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(15);

/// How often the orchestrators look at their children and the signals.
const POLL: Duration = Duration::from_millis(20);

/// A run whose merged trace (or whose I/O side's samples) holds less than this share of the
/// run's samples is judged bad.
pub const MIN_SAMPLE_SHARE: f64 = 0.9;

/// The most trace rows a child keeps by default (`ehactl plant` and `ehactl controller`
/// without `--trace-rows`): the merged trace of a longer run is judged against this.
pub const TRACE_ROWS_CAP: u64 = 1_000_000;

/// Make `cmd` start a child of a run: its own process group, and SIGTERM when the calling
/// thread ends. Spawn it from the thread that lives for the whole run.
pub(crate) fn as_child(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt as _;
    cmd.process_group(0);
    rt::die_with_parent(cmd);
    cmd
}

/// One child process of a run.
pub(crate) struct Kid {
    /// The process.
    pub child: Child,
    /// Which child (`controller`, `plant`, `bridge`, `fake-driver`).
    pub what: &'static str,
    /// Its log file.
    pub log: PathBuf,
    /// Its JSON summary (it wrote its outputs if this exists).
    pub summary: PathBuf,
    /// Its exit status, once it ended.
    pub status: Option<ExitStatus>,
}

impl Kid {
    /// A started child.
    pub fn new(child: Child, what: &'static str, dir: &Path, summary: &str) -> Self {
        Self {
            child,
            what,
            log: dir.join(format!("{what}.log")),
            summary: dir.join(summary),
            status: None,
        }
    }

    /// Its exit status if it ended (without blocking).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            match self.child.try_wait() {
                Ok(Some(st)) => self.status = Some(st),
                Ok(None) => {}
                // Not our child any more (cannot happen for a `Child` we hold): count it
                // as ended so nothing waits for it forever.
                Err(_) => self.status = Some(std::os::unix::process::ExitStatusExt::from_raw(0)),
            }
        }
        self.status
    }

    /// Wait up to `patience` for it to end by itself; then [`Kid::stop`].
    pub fn wait_or_stop(&mut self, patience: Duration) {
        let start = Instant::now();
        while self.poll().is_none() {
            if start.elapsed() > patience {
                self.stop();
                return;
            }
            std::thread::sleep(POLL);
        }
    }

    /// SIGTERM (if it still runs), up to [`STOP_GRACE`] for it to end, then SIGKILL.
    pub fn stop(&mut self) {
        if self.poll().is_some() {
            return;
        }
        rt::terminate(self.child.id());
        let start = Instant::now();
        while self.poll().is_none() {
            if start.elapsed() > STOP_GRACE {
                let _ = self.child.kill();
                if let Ok(st) = self.child.wait() {
                    self.status = Some(st);
                }
                return;
            }
            std::thread::sleep(POLL);
        }
    }

    /// Whether it ended with status 0.
    pub fn succeeded(&self) -> bool {
        self.status.is_some_and(|s| s.success())
    }

    /// Whether it wrote its summary.
    pub fn wrote_outputs(&self) -> bool {
        self.summary.is_file()
    }

    /// `the plant process failed (exit status: 1); its output is in …`, if it failed.
    pub fn failure(&self) -> Option<String> {
        let st = self.status.filter(|s| !s.success())?;
        Some(format!(
            "the {} process failed ({st}); its output is in {}",
            self.what,
            self.log.display()
        ))
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        self.stop();
    }
}

/// How [`watch`] returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Watch {
    /// The main child (the I/O side that counts the samples) ended with status 0.
    Ended,
    /// This child ended with a failure (the main one, or another one early, e.g. a config
    /// it refused).
    Failed(usize),
    /// A stop signal (its number) reached the orchestrator.
    Interrupted(i32),
    /// The run took longer than its budget.
    TimedOut,
}

/// Watch `kids` until the main one (`kids[main]`) ends, any other one fails, a stop signal
/// arrives or `budget` passes; `tick` runs on every look (about every 20 ms).
pub(crate) fn watch(
    kids: &mut [Kid],
    main: usize,
    signals: StopSignals,
    budget: Duration,
    mut tick: impl FnMut(&mut [Kid]),
) -> Watch {
    let start = Instant::now();
    loop {
        if let Some(sig) = signals.caught() {
            return Watch::Interrupted(sig);
        }
        for (i, k) in kids.iter_mut().enumerate() {
            match k.poll() {
                Some(st) if i == main && st.success() => return Watch::Ended,
                Some(st) if !st.success() => return Watch::Failed(i),
                _ => {}
            }
        }
        if start.elapsed() > budget {
            return Watch::TimedOut;
        }
        tick(kids);
        std::thread::sleep(POLL);
    }
}

/// How long the recorder has to open its ports and its first file before the run starts
/// without it.
pub(crate) const RECORDER_READY: Duration = Duration::from_secs(20);
/// How long the recorder has to write the last frames after the other children ended (it
/// ends by itself on the controller's last journal frame).
pub(crate) const RECORDER_PATIENCE: Duration = Duration::from_secs(15);

/// Wait until the recorder `kid` has written `ready` (its ports exist, so the controller's
/// first journal frame reaches it), it ended, or [`RECORDER_READY`] passed. Returns whether
/// it is ready.
pub(crate) fn await_ready(kid: &mut Kid, ready: &Path) -> bool {
    let start = Instant::now();
    while start.elapsed() < RECORDER_READY {
        if ready.is_file() {
            return true;
        }
        if kid.poll().is_some() {
            return false;
        }
        std::thread::sleep(POLL);
    }
    false
}

/// Start `ehactl record {args} --out {dir}` (output in `{dir}/record.log`) as a child of this
/// process and wait until it is ready ([`await_ready`]); a recorder that does not get ready
/// is left running and the caller goes on.
pub(crate) fn start_recorder(
    exe: &Path,
    args: &[std::ffi::OsString],
    dir: &Path,
) -> std::io::Result<Kid> {
    std::fs::create_dir_all(dir)?;
    let ready = dir.join(crate::record::recorder::READY_FILE);
    let _ = std::fs::remove_file(&ready);
    let _ = std::fs::remove_file(dir.join("record_summary.json"));
    let log = std::fs::File::create(dir.join("record.log"))?;
    let log2 = log.try_clone()?;
    let mut cmd = Command::new(exe);
    as_child(&mut cmd)
        .arg("record")
        .args(args)
        .arg("--out")
        .arg(dir)
        .stdin(std::process::Stdio::null())
        .stdout(log)
        .stderr(log2);
    let mut kid = Kid::new(cmd.spawn()?, "record", dir, "record_summary.json");
    if !await_ready(&mut kid, &ready) {
        eprintln!(
            "warning: the recorder is not ready; going on without waiting (see {})",
            kid.log.display()
        );
    }
    Ok(kid)
}

/// Stop every child still running, in the order of `kids` (the controller first).
pub(crate) fn stop_all(kids: &mut [Kid]) {
    for k in kids {
        k.stop();
    }
}

/// The verdict on a run: `ok`, or the reasons it is not.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Verdict {
    /// True when nothing below is wrong.
    pub ok: bool,
    /// What is wrong, one sentence each.
    pub reasons: Vec<String>,
}

/// What a run is judged on.
#[derive(Clone, Debug, Default)]
pub struct RunFacts<'a> {
    /// The controller's summary (`null` if missing).
    pub controller: Option<&'a serde_json::Value>,
    /// Samples the run should have had.
    pub expected_samples: u64,
    /// Samples the I/O side (plant or fake driver) did, from its summary.
    pub samples_done: Option<u64>,
    /// Rows of the merged trace, if one was merged.
    pub trace_rows: Option<usize>,
    /// Children that failed (their failure sentences).
    pub failures: Vec<String>,
    /// The signal that interrupted the run.
    pub interrupted: Option<i32>,
    /// The recorder's `record_summary.json`, if the run was recorded (`null` if it wrote
    /// none).
    pub recording: Option<&'a serde_json::Value>,
}

/// The samples of a run of `duration_s` at `sample_period_s`: `k = 0 … round(duration/T_s)`.
pub fn expected_samples(duration_s: f64, sample_period_s: f64) -> u64 {
    (duration_s / sample_period_s).round() as u64 + 1
}

/// Judge a run: not ok when it was interrupted, a child failed, the controller ended in
/// SafeHold (or wrote no summary), the I/O side did or the merged trace holds less than
/// [`MIN_SAMPLE_SHARE`] of the samples, or most frames were lost or rejected.
pub fn judge(f: &RunFacts) -> Verdict {
    let mut reasons = Vec::new();
    if let Some(sig) = f.interrupted {
        reasons.push(format!("interrupted by {}", rt::signal_name(sig)));
    }
    reasons.extend(f.failures.iter().cloned());
    let short = |n: u64, of: u64| (n as f64) < MIN_SAMPLE_SHARE * of as f64;
    match f.controller.filter(|c| !c.is_null()) {
        None => reasons.push("the controller wrote no summary".into()),
        Some(c) => {
            if c["state"] == "safe_hold" {
                reasons.push(format!(
                    "the controller ended in SafeHold (fault {})",
                    c["fault"].as_str().unwrap_or("?")
                ));
            }
            let k = &c["counters"];
            let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
            let (lost, rejected) = (n(&k["lost_frames"]), n(&k["rejected_frames"]));
            let frames = f.samples_done.unwrap_or(f.expected_samples).max(1);
            if 2 * (lost + rejected) > frames {
                reasons.push(format!(
                    "most frames were lost or rejected ({lost} lost, {rejected} rejected of {frames})"
                ));
            }
        }
    }
    match f.samples_done {
        Some(n) if short(n, f.expected_samples) => reasons.push(format!(
            "the I/O side did {n} of the run's {} samples",
            f.expected_samples
        )),
        None => reasons.push("the I/O side wrote no summary".into()),
        _ => {}
    }
    if let Some(r) = f.recording {
        if r.is_null() {
            reasons.push("the recorder wrote no summary".into());
        } else {
            let gaps = r["gaps"].as_u64().unwrap_or(0);
            if gaps > 0 {
                reasons.push(format!(
                    "the recording lost {gaps} frame(s): the recorder fell behind (record_summary.json)"
                ));
            }
            if let Some(e) = r["write_failed"].as_str() {
                reasons.push(format!("the recording failed: {e}"));
            }
        }
    }
    if let Some(rows) = f.trace_rows {
        let of = f.expected_samples.min(TRACE_ROWS_CAP);
        if short(rows as u64, of) {
            reasons.push(format!(
                "the merged trace holds {rows} of the run's {of} samples"
            ));
        }
    }
    Verdict {
        ok: reasons.is_empty(),
        reasons,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_judged_on_its_end_state_its_samples_and_its_frames() {
        let good = serde_json::json!({
            "state": "running", "fault": "none",
            "counters": {"lost_frames": 0, "rejected_frames": 0}
        });
        let mut f = RunFacts {
            controller: Some(&good),
            expected_samples: 1001,
            samples_done: Some(1001),
            trace_rows: Some(1001),
            ..RunFacts::default()
        };
        assert_eq!(
            judge(&f),
            Verdict {
                ok: true,
                reasons: vec![]
            }
        );
        f.trace_rows = Some(800);
        let v = judge(&f);
        assert!(!v.ok);
        assert_eq!(
            v.reasons,
            ["the merged trace holds 800 of the run's 1001 samples"]
        );
        let held = serde_json::json!({
            "state": "safe_hold", "fault": "sensor_stale",
            "counters": {"lost_frames": 600, "rejected_frames": 0}
        });
        f.controller = Some(&held);
        f.trace_rows = Some(1001);
        f.interrupted = Some(rt::STOP_SIGNALS[0]);
        let v = judge(&f);
        assert_eq!(
            v.reasons,
            [
                "interrupted by SIGINT",
                "the controller ended in SafeHold (fault sensor_stale)",
                "most frames were lost or rejected (600 lost, 0 rejected of 1001)"
            ]
        );
    }
}
