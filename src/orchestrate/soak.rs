//! `ehactl soak`: a long run of the plant and the controller as two real processes, watched
//! for lost frames, non-finite or out-of-limit commands, state changes and memory growth.
//!
//! When it runs: by hand (an hour of rig time in lockstep, ten minutes in timer mode) and
//! briefly in the test suite. The children are `ehactl plant` and `ehactl controller` with
//! `--trace-rows 0` (a trace would grow memory by design); this process reads the
//! controller's status service for the progress bar and, once the controller is Running,
//! samples both children's resident memory (`VmRSS`). Memory counts as grown when the largest sample after the warm-up (the
//! first tenth of the run, at least one sample) exceeds the last warm-up sample by more than
//! [`GROWTH_TOLERANCE_BYTES`].

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::config::realtime::Mode;
use crate::ipc::services::{self, IpcConfig};
use crate::orchestrate::children::{RunFacts, Verdict, expected_samples, judge, watch};
use crate::orchestrate::demo::{
    DemoError, DemoOptions, finish_recorder, outcome, read_json, spawn, spawn_recorder, wind_down,
};
use crate::rt;
use crate::wire::{ControllerState, FaultCode, StatusFrame};

/// Growth of the resident memory after warm-up that still counts as flat \[bytes\]: a few
/// pages of allocator and stdio slack.
pub const GROWTH_TOLERANCE_BYTES: u64 = 256 * 1024;

/// Why the soak failed.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// A child failed or could not be started.
    #[error(transparent)]
    Child(#[from] DemoError),
    /// The status service could not be opened.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// The soak's settings.
#[derive(Clone, Debug)]
pub struct SoakOptions {
    /// The config file both children load.
    pub config: PathBuf,
    /// `lockstep`, `timer` or `triggered`.
    pub mode: Mode,
    /// Rig time \[s\].
    pub duration_s: f64,
    /// Sample period \[s\] (for the progress).
    pub sample_period_s: f64,
    /// The run folder.
    pub out: PathBuf,
    /// The iceoryx2 prefix (unique per run).
    pub prefix: String,
    /// `--fault …` arguments for both children.
    pub fault_args: Vec<String>,
    /// Record the run (`ehactl record` into `{out}/record`).
    pub record: bool,
}

/// What the progress callback is told, about every 200 ms.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Rig time done \[s\].
    pub rig_s: f64,
    /// Rig time in all \[s\].
    pub total_s: f64,
    /// Wall time so far \[s\].
    pub wall_s: f64,
    /// The controller's newest status, once one arrived.
    pub status: Option<StatusFrame>,
    /// The newest resident-memory samples (controller, plant) \[bytes\].
    pub rss: (Option<u64>, Option<u64>),
}

/// Width of [`Progress::line`]'s bar \[characters\].
pub const BAR_WIDTH: usize = 30;

/// The shortest time between two progress lines a terminal is shown.
pub const PROGRESS_EVERY: Duration = Duration::from_millis(250);

impl Progress {
    /// The progress as one line for a terminal: a bar, the percentage, rig and wall time, the
    /// estimated time left, the controller's state, lost and rejected frames, and both
    /// children's resident memory.
    pub fn line(&self) -> String {
        let frac = (self.rig_s / self.total_s).clamp(0.0, 1.0);
        let done = (frac * BAR_WIDTH as f64).round() as usize;
        let eta = if frac > 0.01 {
            format!("{:.0} s", self.wall_s * (1.0 - frac) / frac)
        } else {
            "?".into()
        };
        let (state, lost, rej) = self.status.map_or(("-", 0, 0), |s| {
            (state_name(&s), s.lost_frames, s.rejected_frames)
        });
        let mb = |b: Option<u64>| b.map_or("-".into(), |b| format!("{:.1}", b as f64 / 1048576.0));
        format!(
            "[{}{}] {:5.1} %  rig {:.0}/{:.0} s  wall {:.0} s  ETA {}  {}  lost {}  rejected {}  RSS ctl {} MiB plant {} MiB",
            "#".repeat(done),
            ".".repeat(BAR_WIDTH - done),
            100.0 * frac,
            self.rig_s,
            self.total_s,
            self.wall_s,
            eta,
            state,
            lost,
            rej,
            mb(self.rss.0),
            mb(self.rss.1)
        )
    }
}

/// One resident-memory sample.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RssSample {
    /// Wall time since the start \[s\].
    pub wall_s: f64,
    /// The controller's `VmRSS` \[bytes\] (0 once it ended).
    pub controller_bytes: u64,
    /// The plant's `VmRSS` \[bytes\] (0 once it ended).
    pub plant_bytes: u64,
}

/// Memory figures of one process.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct MemoryVerdict {
    /// The last sample of the warm-up \[bytes\].
    pub after_warmup_bytes: u64,
    /// The largest sample after it \[bytes\].
    pub max_after_warmup_bytes: u64,
    /// Their difference (0 if it shrank) \[bytes\].
    pub growth_bytes: u64,
    /// Growth beyond [`GROWTH_TOLERANCE_BYTES`].
    pub grew: bool,
}

/// `soak_summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SoakSummary {
    /// Whether the run is good, and why not (lost frames alone are in `anything_lost`).
    pub verdict: Verdict,
    /// The signal that interrupted the run, `null` if none.
    pub interrupted: Option<String>,
    /// The mode.
    pub mode: Mode,
    /// Rig time \[s\].
    pub duration_s: f64,
    /// Wall time \[s\].
    pub wall_s: f64,
    /// Sensor frames the plant published.
    pub samples: u64,
    /// Commands the controller published.
    pub commands: u64,
    /// Sensor frames the controller never saw (`seq` gaps).
    pub lost_frames: u64,
    /// Samples the plant's command did not arrive in time for (timer mode).
    pub late_commands: u64,
    /// Non-finite sensor values the controller refused.
    pub non_finite_inputs: u64,
    /// Commands published or applied that were not finite or outside the limits.
    pub bad_commands: u64,
    /// State changes of the controller (Armed → Running → … → Stopped).
    pub state_changes: u64,
    /// Entries into SafeHold.
    pub safe_holds: u64,
    /// The last SafeHold reason.
    pub fault: FaultCode,
    /// True when any frame was lost, any command was bad, or it entered SafeHold.
    pub anything_lost: bool,
    /// The controller's memory.
    pub controller_memory: MemoryVerdict,
    /// The plant's memory.
    pub plant_memory: MemoryVerdict,
    /// Every memory sample.
    pub rss: Vec<RssSample>,
    /// The controller's summary.
    pub controller: serde_json::Value,
    /// The plant's summary.
    pub plant: serde_json::Value,
    /// The recorder's summary (`record/record_summary.json`: gaps, messages, size per hour,
    /// CPU), if the run was recorded.
    pub recording: Option<serde_json::Value>,
}

fn verdict(samples: &[RssSample], pick: impl Fn(&RssSample) -> u64) -> MemoryVerdict {
    let live: Vec<u64> = samples.iter().map(&pick).filter(|&b| b > 0).collect();
    if live.is_empty() {
        return MemoryVerdict::default();
    }
    let warm = (live.len() / 10).max(1).min(live.len()) - 1;
    let after = live[warm];
    let max = live[warm..].iter().copied().max().unwrap_or(after);
    let growth = max.saturating_sub(after);
    MemoryVerdict {
        after_warmup_bytes: after,
        max_after_warmup_bytes: max,
        growth_bytes: growth,
        grew: growth > GROWTH_TOLERANCE_BYTES,
    }
}

/// Run the soak; `progress` is called about every 200 ms. SIGINT, SIGTERM and SIGHUP stop
/// the children (the controller first); the summary is written with what there is.
pub fn run(
    exe: &Path,
    opts: &SoakOptions,
    mut progress: impl FnMut(&Progress),
) -> Result<SoakSummary, SoakError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| SoakError::Io { path, source }
    };
    std::fs::create_dir_all(&opts.out).map_err(io(&opts.out))?;
    let mut child_args = vec!["--trace-rows".to_string(), "0".to_string()];
    child_args.extend(opts.fault_args.iter().cloned());
    let demo = DemoOptions {
        config: opts.config.clone(),
        mode: opts.mode,
        duration_s: opts.duration_s,
        sample_period_s: opts.sample_period_s,
        out: opts.out.clone(),
        prefix: opts.prefix.clone(),
        child_args,
        record: opts.record,
    };
    let (cdir, pdir) = (opts.out.join("controller"), opts.out.join("plant"));
    let ipc = IpcConfig {
        prefix: opts.prefix.clone(),
        ..IpcConfig::default()
    };
    let node = services::create_node(&ipc, &format!("soak-{}", std::process::id()))
        .map_err(|e| SoakError::Ipc(e.to_string()))?;
    let status =
        services::status_subscriber(&node, &ipc).map_err(|e| SoakError::Ipc(e.to_string()))?;
    let signals =
        rt::StopSignals::install().map_err(|e| SoakError::Child(DemoError::Signals(e)))?;
    let started = Instant::now();
    let mut recorder = match opts.record {
        true => Some(spawn_recorder(exe, &demo, &opts.out.join("record"))?),
        false => None,
    };
    let mut kids = vec![spawn(
        exe,
        "controller",
        &demo,
        &cdir,
        "controller_summary.json",
    )?];
    kids.push(spawn(exe, "plant", &demo, &pdir, "plant_summary.json")?);
    let (cpid, ppid) = (kids[0].child.id(), kids[1].child.id());
    // Memory: about 200 samples per run, at least every 5 s, at most every 100 ms.
    // Lockstep runs as fast as the processes go: about 50x real time on two cores, about 20x
    // with the recorder as a third busy process beside them.
    let expect_wall_s = if opts.mode == Mode::Lockstep {
        opts.duration_s / if opts.record { 10.0 } else { 25.0 }
    } else {
        opts.duration_s
    };
    let every = Duration::from_secs_f64((expect_wall_s / 200.0).clamp(0.1, 5.0));
    let mut rss = Vec::new();
    let mut last_rss = started;
    let mut last_look = None::<Instant>;
    let mut newest: Option<StatusFrame> = None;
    let mut now_rss = (None, None);
    let budget = Duration::from_secs_f64(expect_wall_s * 3.0 + 60.0);
    let how = watch(&mut kids, 1, signals, budget, |_| {
        if last_look.is_some_and(|t| t.elapsed() < Duration::from_millis(200).min(every)) {
            return;
        }
        last_look = Some(Instant::now());
        if let Ok(Some(s)) = services::receive_latest(&status) {
            newest = Some(s);
        }
        // Memory is sampled once the loop runs (before that the children are still starting).
        let running = newest.is_some_and(|s| s.state == ControllerState::Running as u32);
        if running && (last_rss.elapsed() >= every || rss.is_empty()) {
            last_rss = Instant::now();
            now_rss = (rt::rss_bytes(cpid), rt::rss_bytes(ppid));
            rss.push(RssSample {
                wall_s: started.elapsed().as_secs_f64(),
                controller_bytes: now_rss.0.unwrap_or(0),
                plant_bytes: now_rss.1.unwrap_or(0),
            });
        }
        let wall_s = started.elapsed().as_secs_f64();
        let rig_s = match (opts.mode, newest) {
            (Mode::Lockstep, Some(s)) => s.last_sample_seq as f64 * opts.sample_period_s,
            (Mode::Lockstep, None) => 0.0,
            _ => wall_s.min(opts.duration_s),
        };
        progress(&Progress {
            rig_s,
            total_s: opts.duration_s,
            wall_s,
            status: newest,
            rss: now_rss,
        });
    });
    wind_down(how, &mut kids);
    let recording = finish_recorder(recorder.as_mut());
    let (interrupted, failures) = outcome(how, &kids, 1)?;
    let interrupted = interrupted.or(signals.caught());
    let wall_s = started.elapsed().as_secs_f64();
    let c = read_json(&cdir.join("controller_summary.json"));
    let p = read_json(&pdir.join("plant_summary.json"));
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let state_changes = n(&c["supervisor"]["state_changes"]);
    let safe_holds = n(&c["supervisor"]["safe_holds"]);
    let lost_frames = n(&c["counters"]["lost_frames"]);
    let bad_commands = n(&c["commands_out_of_limits"]) + n(&p["bad_commands"]);
    let fault = match c["fault"].as_str() {
        Some(name) => FaultCode::ALL
            .iter()
            .copied()
            .find(|f| f.name() == name)
            .unwrap_or(FaultCode::None),
        None => FaultCode::None,
    };
    let summary = SoakSummary {
        mode: opts.mode,
        duration_s: opts.duration_s,
        wall_s,
        samples: n(&p["samples"]),
        commands: n(&c["commands_sent"]),
        lost_frames,
        late_commands: n(&p["late_commands"]),
        non_finite_inputs: n(&c["rejections"]["non_finite"]),
        bad_commands,
        state_changes,
        safe_holds,
        fault,
        anything_lost: lost_frames > 0 || bad_commands > 0 || safe_holds > 0,
        verdict: judge(&RunFacts {
            controller: Some(&c),
            expected_samples: expected_samples(opts.duration_s, opts.sample_period_s),
            samples_done: p["samples"].as_u64(),
            trace_rows: None,
            failures,
            interrupted,
            recording: recording.as_ref(),
        }),
        interrupted: interrupted.map(rt::signal_name),
        controller_memory: verdict(&rss, |s| s.controller_bytes),
        plant_memory: verdict(&rss, |s| s.plant_bytes),
        rss,
        controller: c,
        plant: p,
        recording,
    };
    let path = opts.out.join("soak_summary.json");
    crate::telemetry::write_json(&path, &summary).map_err(io(&path))?;
    Ok(summary)
}

/// The controller's state name for a status frame (for the progress line).
pub fn state_name(s: &StatusFrame) -> &'static str {
    match ControllerState::from_u32(s.state) {
        Some(ControllerState::Starting) => "Starting",
        Some(ControllerState::Armed) => "Armed",
        Some(ControllerState::Running) => "Running",
        Some(ControllerState::SafeHold) => "SafeHold",
        Some(ControllerState::Stopped) => "Stopped",
        None => "?",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(c: &[u64]) -> Vec<RssSample> {
        c.iter()
            .enumerate()
            .map(|(i, &b)| RssSample {
                wall_s: i as f64,
                controller_bytes: b,
                plant_bytes: 0,
            })
            .collect()
    }

    #[test]
    fn the_progress_line_has_a_bar_and_the_figures() {
        let p = Progress {
            rig_s: 30.0,
            total_s: 60.0,
            wall_s: 10.0,
            status: None,
            rss: (Some(3 << 20), None),
        };
        let l = p.line();
        let bar = format!(
            "[{}{}]",
            "#".repeat(BAR_WIDTH / 2),
            ".".repeat(BAR_WIDTH / 2)
        );
        assert!(l.starts_with(&bar), "{l}");
        assert!(
            l.contains(" 50.0 %  rig 30/60 s  wall 10 s  ETA 10 s  -  lost 0"),
            "{l}"
        );
        assert!(l.ends_with("RSS ctl 3.0 MiB plant - MiB"), "{l}");
    }

    #[test]
    fn memory_growth_is_judged_after_the_warm_up() {
        let mb = 1 << 20;
        // Warm-up growth (first tenth) does not count; flat after it is flat.
        let mut flat = vec![10 * mb; 20];
        flat[0] = 5 * mb;
        let v = verdict(&samples(&flat), |s| s.controller_bytes);
        assert!(!v.grew && v.growth_bytes == 0, "{v:?}");
        let rising: Vec<u64> = (0..20).map(|i| 10 * mb + i * mb / 10).collect();
        let v = verdict(&samples(&rising), |s| s.controller_bytes);
        assert!(v.grew, "{v:?}");
        assert_eq!(v.growth_bytes, 19 * mb / 10 - mb / 10, "{v:?}");
        let v = verdict(&samples(&[0, 0]), |s| s.controller_bytes);
        assert!(!v.grew);
    }
}
