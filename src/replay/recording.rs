//! Replaying a recording through the controller's core: a fresh [`ControllerCore`], built as
//! the controller builds it, is given what the recorded one was given — journal frame by
//! journal frame (`/ehactl/cycle`), in the order the shell gave it — and every answer and
//! telemetry frame is compared with the recorded one, bit for bit.
//!
//! The order within one journal frame is the shell's (`process::controller`): `connected`
//! (and its announcement) → the operator requests → a parameter change (`events.params`: the
//! `/ehactl/params` record of the step's `param_version`, checked on the replay's config and
//! handed to [`ControllerCore::take_change`], as the controller's parameter thread and loop
//! do) → at the cycle boundary a pending announcement (only with a frame or a stale cycle: a lockstep controller holds it back
//! while idle) → the frame (`on_frame`, `stamp_command` with the recorded `t_command_ns`,
//! `fill_telemetry`, `on_overrun` if the check ran, `end_cycle`) or the stale cycle (and its
//! announcement, `end_cycle`) or the input timeout (and its announcement) → at `finished`,
//! `finish`. Announcements are stamped with the frame's wake-up: their time reaches no
//! answer.
//!
//! With the run's own config the replay must reproduce every command exactly
//! (`bit_identical`). With another config (`changed`) the new core's observers are given what
//! the rig applied — the recorded previous command ([`ControllerCore::set_applied`]) — rather
//! than their own, so the differences are those of one step, not of a diverging loop.
//!
//! The config's own `[[schedule]]` is applied by the core itself, as in the run. With
//! `--config` the recorded changes go onto the new config; one that no longer checks there (or
//! that the core refuses), and a step whose change has no record, end the replay
//! ([`ParamReplayError`]).
//!
//! A gap in the journal's `seq` (frames the recorder lost) is reported; the replay goes on,
//! and what follows it is counted apart (`*_after_gap`): the core missed what the frames held.
//!
//! Several axes (`run.axes` > 1): the core steps every axis, every axis's command and
//! telemetry is compared, and an answer is identical only when every axis is (and its state,
//! fault and fault axis). `summary.json` has the figures of each axis (`axes`), and
//! `trace.csv` the columns of `ehactl sim closed-loop` for every axis (`default_*`, then
//! `axis{i}_*`), then [`EXTRA_COLS`] of axis 0 and `axis{i}_`-prefixed ones of the others.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::LoadError;
use crate::config::closed_loop::ClosedLoopConfig;
use crate::config::controller::{ControllerSettings, ControllerSettingsError};
use crate::config::live::{Assignment, LiveConfig, parse_value, split_axis};
use crate::config::realtime::Mode;
use crate::process::controller::ControllerCore;
use crate::record::channels::{
    self, CycleMsg, ParamsMsg, PlantMsg, TELEMETRY_FIELDS, TelemetryAxisMsg, TelemetryMsg,
};
use crate::record::export::axis_names;
use crate::replay::source::{self, Recording, SourceError};
use crate::safety::state::StateName;
use crate::sim::closed_loop::{column_names, plot};
use crate::sim::trace::Trace;
use crate::wire::{
    CommandFrame, ControllerState, JOURNAL_CONNECTED, JOURNAL_FINISHED, JOURNAL_FRAME,
    JOURNAL_INPUT_TIMEOUT, JOURNAL_OVERRAN, JOURNAL_OVERRUN_CHECKED, JOURNAL_PARAMS, JOURNAL_STALE,
    JournalFrame, MAX_AXES, NO_AXIS, TelemetryFrame,
};

/// Columns `trace.csv` has beyond those of `ehactl sim closed-loop` (variant `default`), for
/// axis 0; axis `i` ≥ 1 has them again, prefixed `axis{i}_`.
pub const EXTRA_COLS: [&str; 3] = ["u_recorded_v", "du_v", "d_y_hat_m"];

/// The trace's columns for a run of `axes` axes: those of `ehactl sim closed-loop`, then
/// [`EXTRA_COLS`] per axis (unprefixed for axis 0, as a one-axis trace has them).
pub fn trace_columns(axes: usize) -> Vec<String> {
    let names = axis_names(axes);
    let mut cols = column_names(&names);
    for (i, name) in names.iter().enumerate() {
        cols.extend(EXTRA_COLS.iter().map(|c| {
            if i == 0 {
                (*c).to_string()
            } else {
                format!("{name}_{c}")
            }
        }));
    }
    cols
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The config cannot drive the controller.
    #[error(transparent)]
    Settings(#[from] ControllerSettingsError),
    /// A recorded message could not be decoded.
    #[error("{topic} message {index}: {source}")]
    Decode {
        /// Its topic.
        topic: &'static str,
        /// Its position among that topic's messages (from 0).
        index: usize,
        /// The cause.
        source: serde_json::Error,
    },
    /// The recording holds no journal (`/ehactl/cycle`).
    #[error("the recording has no /ehactl/cycle messages: nothing to replay")]
    NoJournal,
    /// A recorded parameter change cannot be applied again.
    #[error(transparent)]
    Params(#[from] ParamReplayError),
}

/// Why a recorded parameter change could not be applied again (bad data: the recording, or
/// the recording with the `--config` given).
#[derive(Debug, thiserror::Error)]
pub enum ParamReplayError {
    /// A journal step took a change the recording has no `/ehactl/params` record of.
    #[error(
        "journal frame {journal_seq} took parameter change version {version}, but the recording has no /ehactl/params record of it"
    )]
    Missing {
        /// The journal frame's `seq`.
        journal_seq: u64,
        /// The version it names.
        version: u32,
    },
    /// The replay's config cannot take live changes (it has no observer).
    #[error("journal frame {journal_seq} took parameter change version {version}: {reason}")]
    NoLiveSet {
        /// The journal frame's `seq`.
        journal_seq: u64,
        /// The version.
        version: u32,
        /// Why.
        reason: String,
    },
    /// The change no longer checks on the replay's config.
    #[error(
        "parameter change version {version} ({change}, journal frame {journal_seq}) does not check on this config: {reason}"
    )]
    Refused {
        /// The journal frame's `seq`.
        journal_seq: u64,
        /// The version.
        version: u32,
        /// The change, `[axis.]key=value` joined by `, `.
        change: String,
        /// What the check said.
        reason: String,
    },
    /// The core refused the change (its state, or a ramp still running).
    #[error(
        "parameter change version {version} ({change}, journal frame {journal_seq}): the controller core refused it: {reason}"
    )]
    CoreRefused {
        /// The journal frame's `seq`.
        journal_seq: u64,
        /// The version.
        version: u32,
        /// The change.
        change: String,
        /// What the core said.
        reason: String,
    },
}

/// One recorded parameter change as the replay applied it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayedChange {
    /// Its version in the recording.
    pub version: u32,
    /// The version the replay's core made active (the same with the run's own config).
    pub replay_version: u32,
    /// The journal frame that took it.
    pub journal_seq: u64,
    /// Who asked.
    pub who: String,
    /// `[axis.]key=value` of every change, in order.
    pub set: Vec<String>,
    /// `seq` of the first sensor frame the replay computed with it.
    pub first_seq: Option<u64>,
    /// The recorded `first_seq`.
    pub first_seq_recorded: Option<u64>,
}

/// Why `ehactl replay REC.mcap|DIR` failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordingReplayError {
    /// The recording could not be read.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// No `--config` and the recording carries none.
    #[error(
        "the recording carries no config (metadata ehactl.run, attachment config.toml); give --config"
    )]
    NoConfig,
    /// The config (given or embedded) is not valid.
    #[error(transparent)]
    Config(#[from] LoadError),
    /// The replay could not run.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// A recorded parameter change cannot be applied again (bad data).
    #[error(transparent)]
    Params(ParamReplayError),
    /// Writing the outputs failed.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The plots could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::sim::observers::WriteError),
}

/// Journal frames the recording lacks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Gap {
    /// The last journal `seq` before the gap.
    pub after_seq: u64,
    /// Frames missing.
    pub missing: u64,
}

/// The first answer that differs from the recorded one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CommandDifference {
    /// Journal `seq` of the frame.
    pub journal_seq: u64,
    /// The answered sensor `seq`.
    pub sample_seq: u64,
    /// After a gap in the journal.
    pub after_gap: bool,
    /// The first axis whose command differs (`None`: only state, fault or axes differ).
    pub axis: Option<usize>,
    /// The replay's command on that axis (axis 0 if none differs) \[V\].
    pub u_v: f64,
    /// The recorded one \[V\].
    pub u_recorded_v: f64,
    /// The replay's state.
    pub state: StateName,
    /// The recorded state.
    pub state_recorded: StateName,
    /// The replay's fault code (wire value).
    pub fault_code: u32,
    /// The recorded fault code.
    pub fault_code_recorded: u32,
    /// The replay's fault axis (`null`: none, or the whole rig's).
    pub fault_axis: Option<u32>,
    /// The recorded fault axis.
    pub fault_axis_recorded: Option<u32>,
}

/// The figures of one axis of a replay.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct AxisReplay {
    /// The axis (0-based).
    pub axis: usize,
    /// Its name in `trace.csv` (`default`, `axis1`, …).
    pub name: String,
    /// Answers whose command on this axis is the recorded one bit for bit.
    pub commands_identical: u64,
    /// Answers whose command on this axis differs.
    pub commands_different: u64,
    /// Largest `|u − u_recorded|` on this axis \[V\].
    pub max_abs_du_v: f64,
    /// RMS of `u − u_recorded` on this axis \[V\].
    pub rms_du_v: f64,
    /// Compared telemetry frames whose fields of this axis are all the recorded ones.
    pub telemetry_identical: u64,
    /// Compared telemetry frames where a field of this axis differs.
    pub telemetry_different: u64,
    /// RMS of the tracking error `y − y_d` of the replay's trace \[m\] (NaN-free rows).
    pub rms_error_m: f64,
    /// Sum and count behind `rms_du_v` and `rms_error_m`.
    #[serde(skip)]
    sums: (f64, u64, f64, u64),
}

/// The first telemetry value that differs from the recorded one.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TelemetryDifference {
    /// The sensor `seq` of the frame.
    pub sample_seq: u64,
    /// The axis.
    pub axis: usize,
    /// The field (telemetry name, units in it).
    pub field: &'static str,
    /// The replay's value.
    pub value: f64,
    /// The recorded value.
    pub recorded: f64,
}

/// `summary.json` of a replay.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReplaySummary {
    /// `embedded` (the run's own config) or the `--config` file.
    pub config: String,
    /// With the embedded config: whether every answer and telemetry frame matched bit for
    /// bit (`null` with another config).
    pub bit_identical: Option<bool>,
    /// Journal frames replayed.
    pub journal_frames: u64,
    /// Journal frames skipped: `seq` not above the last one (repeated).
    pub journal_repeated: u64,
    /// Frames answered (journal frames with a sensor frame).
    pub frames: u64,
    /// Answers identical to the recorded ones (every axis's `u` bit for bit, state, fault,
    /// answered sample).
    pub commands_identical: u64,
    /// Answers that differ.
    pub commands_different: u64,
    /// Answers whose command `seq` differs (announcements lost in a gap shift it).
    pub command_seq_mismatches: u64,
    /// The first answer that differs.
    pub first_difference: Option<CommandDifference>,
    /// Largest `|u − u_recorded|` over axes and answers \[V\].
    pub max_abs_du_v: f64,
    /// RMS of `u − u_recorded` over axes and answers \[V\].
    pub rms_du_v: f64,
    /// Telemetry frames of the replay matched with a recorded one (by `sample_seq` and
    /// `t_command_ns`).
    pub telemetry_compared: u64,
    /// Of those, identical in every field bit for bit.
    pub telemetry_identical: u64,
    /// Replay telemetry frames with no recorded counterpart, plus recorded ones the replay
    /// did not produce.
    pub telemetry_unmatched: u64,
    /// The first telemetry value that differs.
    pub first_telemetry_difference: Option<TelemetryDifference>,
    /// Gaps in the journal's `seq`.
    pub gaps: Vec<Gap>,
    /// Answers after the first gap (their figures are not those of the recorded run).
    pub frames_after_gap: u64,
    /// Of those, answers that differ.
    pub commands_different_after_gap: u64,
    /// The replay core's state at the end (before `Stopped`).
    pub state: Option<StateName>,
    /// Rows of `trace.csv`.
    pub trace_rows: usize,
    /// What ended a recording file early, if one did.
    pub truncated: Option<String>,
    /// The recorded parameter changes applied again, in order.
    pub param_changes: Vec<ReplayedChange>,
    /// Axes replayed (the config's `run.axes`).
    pub axis_count: usize,
    /// The figures of every axis, in axis order.
    pub axes: Vec<AxisReplay>,
}

/// A replay's result: the summary and the rows of `trace.csv`.
#[derive(Clone, Debug)]
pub struct ReplayOutcome {
    /// The figures.
    pub summary: ReplaySummary,
    /// The trace: the columns of `ehactl sim closed-loop` (variant `default`) and
    /// [`EXTRA_COLS`], one row per answered frame.
    pub trace: Trace,
}

/// The mode the recorded controller ran in, as far as the core is concerned: stale cycles or
/// overrun checks come only from a clocked one.
fn mode_of(cycles: &[CycleMsg]) -> Mode {
    if cycles
        .iter()
        .any(|c| c.events.stale || c.events.overrun_checked)
    {
        Mode::Timer
    } else {
        Mode::Lockstep
    }
}

/// Decode every message of `channel`.
fn decode<T: serde::de::DeserializeOwned>(
    rec: &Recording,
    channel: usize,
) -> Result<Vec<T>, ReplayError> {
    rec.messages(channel)
        .iter()
        .enumerate()
        .map(|(index, m)| {
            serde_json::from_slice(&m.data).map_err(|source| ReplayError::Decode {
                topic: channels::CHANNELS[channel].topic,
                index,
                source,
            })
        })
        .collect()
}

/// Both NaN, or the same bits.
#[inline]
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// The fields of a telemetry axis in [`TELEMETRY_FIELDS`] order.
fn fields(a: &TelemetryAxisMsg) -> [f64; 21] {
    [
        a.ref_y_m.0,
        a.ref_y_dot_m_s.0,
        a.y_hat_m.0,
        a.y_dot_hat_m_s.0,
        a.p_l_hat_pa.0,
        a.v_e_hat_v.0,
        a.v_e_dot_hat_v_s.0,
        a.x3_hat_m_s2.0,
        a.phi2_hat_m_s2.0,
        a.phi3_hat_pa_s.0,
        a.phi5_hat_v_s2.0,
        a.m_y.0,
        a.m_p_l.0,
        a.m_v_e.0,
        a.s_m_s2.0,
        a.q_m_s3.0,
        a.phi_bl_m_s2.0,
        a.d_hat_m_s3.0,
        a.d_f_m_s3.0,
        a.bias_filtered_v.0,
        a.u_v.0,
    ]
}

/// The first differing (field index, ours, recorded) of each axis of two telemetry frames,
/// into `out` (`None` where the axis is identical); an axis count that differs makes every
/// axis differ.
fn telemetry_differences(
    ours: &TelemetryFrame,
    rec: &TelemetryMsg,
    out: &mut [Option<(usize, f64, f64)>],
) {
    let n = (ours.axis_count as usize).min(MAX_AXES);
    out.fill(None);
    if ours.axis_count != rec.axis_count || rec.axes.len() != n {
        out.fill(Some((0, f64::NAN, f64::NAN)));
        return;
    }
    for ((a, b), d) in ours.axes[..n].iter().zip(&rec.axes).zip(out.iter_mut()) {
        let (fa, fb) = (fields(&TelemetryAxisMsg::from(a)), fields(b));
        *d = (0..fa.len())
            .find(|&k| !same(fa[k], fb[k]))
            .map(|k| (k, fa[k], fb[k]));
    }
}

/// Replay `rec` through a fresh core built from `cfg` (`base_dir` resolves the reference's
/// files); `changed` says `cfg` is not the run's own (the observers then get the recorded
/// commands as applied). Not real-time: it allocates freely.
pub fn replay(
    rec: &Recording,
    cfg: &ClosedLoopConfig,
    base_dir: &Path,
    changed: bool,
) -> Result<ReplayOutcome, ReplayError> {
    let cycles: Vec<CycleMsg> = decode(rec, channels::CYCLE)?;
    if cycles.is_empty() {
        return Err(ReplayError::NoJournal);
    }
    let telemetry: Vec<TelemetryMsg> = decode(rec, channels::TELEMETRY)?;
    let plant: Vec<PlantMsg> = decode(rec, channels::PLANT)?;
    let recorded_params: Vec<ParamsMsg> = decode(rec, channels::PARAMS)?;
    let mut params = Params::new(&recorded_params, cfg, base_dir);
    let settings = ControllerSettings::from_config(cfg, base_dir, mode_of(&cycles))?;
    let mut core = ControllerCore::new(settings.core, 0);
    let ts = cfg.run.sample_period_s;

    let mut by_answer: HashMap<(u64, u64), usize> = HashMap::with_capacity(telemetry.len());
    for (i, t) in telemetry.iter().enumerate() {
        by_answer.insert((t.sample_seq, t.t_command_ns), i);
    }
    let mut used = vec![false; telemetry.len()];
    let truth: HashMap<u64, Vec<f64>> = plant
        .iter()
        .map(|p| (p.seq, p.axes.iter().map(|a| a.y_true_m.0).collect()))
        .collect();

    let axes = cfg.axes();
    let names = axis_names(axes);
    let mut trace = Trace::new(trace_columns(axes), cycles.len());
    let mut per_axis: Vec<AxisReplay> = names
        .iter()
        .enumerate()
        .map(|(axis, name)| AxisReplay {
            axis,
            name: name.clone(),
            ..AxisReplay::default()
        })
        .collect();
    let mut tel_diff = vec![None; axes];
    let mut row: Vec<f64> = Vec::with_capacity(trace_columns(axes).len());
    let mut s = ReplaySummary {
        config: if changed {
            String::new()
        } else {
            "embedded".into()
        },
        truncated: rec.truncated.clone(),
        ..ReplaySummary::default()
    };
    let (mut sq_du, mut n_du) = (0.0, 0u64);
    let mut expected: Option<u64> = None;
    let mut after_gap = false;
    let mut prev_applied: Option<[f64; MAX_AXES]> = None;

    for m in &cycles {
        let j: JournalFrame = m.to_frame();
        if let Some(e) = expected {
            if j.seq < e {
                s.journal_repeated += 1;
                continue;
            }
            if j.seq > e {
                s.gaps.push(Gap {
                    after_seq: e - 1,
                    missing: j.seq - e,
                });
                after_gap = true;
            }
        } else if j.seq > 0 {
            // Lost before the first frame recorded.
            s.gaps.push(Gap {
                after_seq: u64::MAX,
                missing: j.seq,
            });
            after_gap = true;
        }
        expected = Some(j.seq + 1);
        s.journal_frames += 1;
        let has = |bit: u32| j.events & bit != 0;
        let t = j.t_wake_ns;
        if has(JOURNAL_CONNECTED) {
            core.connected();
            core.announce(t);
        }
        for r in j.requests() {
            core.on_request(r);
        }
        if has(JOURNAL_PARAMS) {
            s.param_changes
                .push(params.apply(&mut core, j.seq, j.param_version)?);
        }
        if has(JOURNAL_FRAME) || has(JOURNAL_STALE) {
            core.announce(t);
        }
        if has(JOURNAL_FRAME) {
            let n = (j.sensor.axis_count as usize).clamp(1, MAX_AXES);
            if changed && let Some(u) = &prev_applied {
                core.set_applied(&u[..n]);
            }
            core.on_frame(&j.sensor, j.t_taken_ns);
            if let Some(o) = core.take_param_outcome()
                && let Some(c) = s
                    .param_changes
                    .iter_mut()
                    .rev()
                    .find(|c| c.replay_version == o.version)
            {
                c.first_seq.get_or_insert(o.first_seq);
            }
            let cmd: CommandFrame = *core.stamp_command(j.command.t_command_ns);
            let ours_tel = core
                .fill_telemetry(j.t_wake_ns, j.command.t_command_ns)
                .copied();
            if has(JOURNAL_OVERRUN_CHECKED) {
                core.on_overrun(has(JOURNAL_OVERRAN));
            }
            core.end_cycle();
            let recorded = j.command;
            let mut applied = [0.0; MAX_AXES];
            for (a, c) in applied.iter_mut().zip(&recorded.axes) {
                *a = c.u_v;
            }
            prev_applied = Some(applied);

            // The answer.
            s.frames += 1;
            if after_gap {
                s.frames_after_gap += 1;
            }
            let na = (cmd.axis_count.max(recorded.axis_count) as usize).min(MAX_AXES);
            let mut first_axis = None;
            for i in 0..na {
                let (u, ur) = (cmd.axes[i].u_v, recorded.axes[i].u_v);
                let differs = !same(u, ur);
                if differs {
                    first_axis.get_or_insert(i);
                }
                let du = u - ur;
                if du.is_finite() {
                    sq_du += du * du;
                    n_du += 1;
                    s.max_abs_du_v = s.max_abs_du_v.max(du.abs());
                }
                if let Some(a) = per_axis.get_mut(i) {
                    if differs {
                        a.commands_different += 1;
                    } else {
                        a.commands_identical += 1;
                    }
                    if du.is_finite() {
                        a.sums.0 += du * du;
                        a.sums.1 += 1;
                        a.max_abs_du_v = a.max_abs_du_v.max(du.abs());
                    }
                }
            }
            let identical = first_axis.is_none()
                && cmd.axis_count == recorded.axis_count
                && cmd.controller_state == recorded.controller_state
                && cmd.fault_code == recorded.fault_code
                && cmd.fault_axis == recorded.fault_axis
                && cmd.sample_seq == recorded.sample_seq;
            if cmd.seq != recorded.seq {
                s.command_seq_mismatches += 1;
            }
            if identical {
                s.commands_identical += 1;
            } else {
                s.commands_different += 1;
                if after_gap {
                    s.commands_different_after_gap += 1;
                }
                let ax = first_axis.unwrap_or(0);
                let state = |v: u32| {
                    ControllerState::from_u32(v).map_or(StateName::Stopped, StateName::from)
                };
                s.first_difference.get_or_insert(CommandDifference {
                    journal_seq: j.seq,
                    sample_seq: j.sensor.seq,
                    after_gap,
                    axis: first_axis,
                    u_v: cmd.axes[ax].u_v,
                    u_recorded_v: recorded.axes[ax].u_v,
                    state: state(cmd.controller_state),
                    state_recorded: state(recorded.controller_state),
                    fault_code: cmd.fault_code,
                    fault_code_recorded: recorded.fault_code,
                    fault_axis: (cmd.fault_axis != NO_AXIS).then_some(cmd.fault_axis),
                    fault_axis_recorded: (recorded.fault_axis != NO_AXIS)
                        .then_some(recorded.fault_axis),
                });
            }

            // Its telemetry.
            let rec_tel = by_answer
                .get(&(j.sensor.seq, recorded.t_command_ns))
                .copied();
            if let Some(i) = rec_tel {
                used[i] = true;
            }
            match (&ours_tel, rec_tel) {
                (Some(o), Some(i)) => {
                    s.telemetry_compared += 1;
                    telemetry_differences(o, &telemetry[i], &mut tel_diff);
                    for (a, d) in per_axis.iter_mut().zip(&tel_diff) {
                        match d {
                            None => a.telemetry_identical += 1,
                            Some(_) => a.telemetry_different += 1,
                        }
                    }
                    match tel_diff
                        .iter()
                        .enumerate()
                        .find_map(|(a, d)| d.map(|d| (a, d)))
                    {
                        None => s.telemetry_identical += 1,
                        Some((axis, (k, value, recorded))) => {
                            s.first_telemetry_difference
                                .get_or_insert(TelemetryDifference {
                                    sample_seq: j.sensor.seq,
                                    axis,
                                    field: TELEMETRY_FIELDS[k],
                                    value,
                                    recorded,
                                });
                        }
                    }
                }
                (Some(_), None) => s.telemetry_unmatched += 1,
                _ => {}
            }

            // The trace row: the sim's columns of every axis, then the extras of every axis.
            let nan = f64::NAN;
            let t_s = j.sensor.seq as f64 * ts;
            let truth_y = truth.get(&j.sensor.seq);
            row.clear();
            row.push(t_s);
            let mut extras = [[nan; 3]; MAX_AXES];
            for (i, extra) in extras.iter_mut().enumerate().take(axes) {
                let y = truth_y
                    .and_then(|v| v.get(i).copied())
                    .unwrap_or(j.sensor.axes[i].y_m);
                let (u, ur) = (cmd.axes[i].u_v, recorded.axes[i].u_v);
                let y_hat_rec = rec_tel.map_or(nan, |r| {
                    telemetry[r].axes.get(i).map_or(nan, |a| a.y_hat_m.0)
                });
                let y_hat = match &ours_tel {
                    Some(tm) => {
                        let a = &tm.axes[i];
                        let r = a.ref_y_m;
                        row.extend([
                            r,
                            y,
                            a.y_hat_m,
                            y - r,
                            u,
                            a.s_m_s2,
                            a.q_m_s3,
                            a.phi_bl_m_s2,
                            a.d_hat_m_s3,
                            a.d_f_m_s3,
                            a.x3_hat_m_s2,
                            a.bias_filtered_v,
                            nan,
                        ]);
                        let e = y - r;
                        if e.is_finite() {
                            per_axis[i].sums.2 += e * e;
                            per_axis[i].sums.3 += 1;
                        }
                        a.y_hat_m
                    }
                    None => {
                        row.extend([nan, y, nan, nan, u]);
                        row.extend([nan; 8]);
                        nan
                    }
                };
                *extra = [ur, u - ur, y_hat - y_hat_rec];
            }
            for e in &extras[..axes] {
                row.extend_from_slice(e);
            }
            trace.push(&row);
        } else if has(JOURNAL_STALE) {
            if core.on_stale_cycle() {
                core.announce(t);
            }
            core.end_cycle();
        } else if has(JOURNAL_INPUT_TIMEOUT) {
            core.on_input_timeout();
            core.announce(t);
        }
        if has(JOURNAL_FINISHED) {
            s.state = Some(core.state().into());
            core.finish(t);
        }
    }
    s.state.get_or_insert(core.state().into());
    s.telemetry_unmatched += used.iter().filter(|u| !**u).count() as u64;
    s.rms_du_v = (sq_du / n_du.max(1) as f64).sqrt();
    for a in &mut per_axis {
        a.rms_du_v = (a.sums.0 / a.sums.1.max(1) as f64).sqrt();
        a.rms_error_m = (a.sums.2 / a.sums.3.max(1) as f64).sqrt();
    }
    s.axis_count = axes;
    s.axes = per_axis;
    s.trace_rows = trace.len();
    if !changed {
        s.bit_identical = Some(
            s.commands_different == 0
                && s.telemetry_compared == s.telemetry_identical
                && s.telemetry_unmatched == 0
                && s.gaps.is_empty(),
        );
    }
    Ok(ReplayOutcome { summary: s, trace })
}

/// The recorded parameter changes and the live set the replay checks them on (built at the
/// first change: a recording without any replays on any config).
struct Params<'a> {
    by_version: HashMap<u32, &'a ParamsMsg>,
    cfg: &'a ClosedLoopConfig,
    base_dir: &'a Path,
    live: Option<LiveConfig>,
}

impl<'a> Params<'a> {
    fn new(recorded: &'a [ParamsMsg], cfg: &'a ClosedLoopConfig, base_dir: &'a Path) -> Self {
        Self {
            // A version recorded twice (a restarted controller): the first is the one taken.
            // Scheduled changes are the core's own (from the config), not the journal's.
            by_version: recorded
                .iter()
                .rev()
                .filter(|m| m.source != "schedule")
                .map(|m| (m.version, m))
                .collect(),
            cfg,
            base_dir,
            live: None,
        }
    }

    /// The set in force once the config's `[[schedule]]` is taken (as the parameter thread
    /// starts from).
    fn live(
        &mut self,
        journal_seq: u64,
        version: u32,
    ) -> Result<&mut LiveConfig, ParamReplayError> {
        if self.live.is_none() {
            let no = |reason: String| ParamReplayError::NoLiveSet {
                journal_seq,
                version,
                reason,
            };
            let file = self.base_dir.join("config.toml");
            let live =
                LiveConfig::new(self.cfg, &file, self.base_dir).map_err(|e| no(e.to_string()))?;
            let (_, live) = live
                .after_schedule(&self.cfg.schedule)
                .map_err(|(k, m)| no(format!("{k}: {m}")))?;
            self.live = Some(live);
        }
        Ok(self.live.as_mut().expect("set above"))
    }

    /// Check the change recorded as `version` on the replay's set and hand it to `core`.
    fn apply(
        &mut self,
        core: &mut ControllerCore,
        journal_seq: u64,
        version: u32,
    ) -> Result<ReplayedChange, ParamReplayError> {
        let m = *self
            .by_version
            .get(&version)
            .ok_or(ParamReplayError::Missing {
                journal_seq,
                version,
            })?;
        let set: Vec<String> = m
            .changes
            .iter()
            .map(|c| match c.axis {
                Some(a) => format!("{a}.{}={}", c.key, c.new),
                None => format!("{}={}", c.key, c.new),
            })
            .collect();
        let change = set.join(", ");
        let refused = |reason: String| ParamReplayError::Refused {
            journal_seq,
            version,
            change: change.clone(),
            reason,
        };
        let mut asg = Vec::with_capacity(m.changes.len());
        for c in &m.changes {
            let name = match c.axis {
                Some(a) => format!("{a}.{}", c.key),
                None => c.key.clone(),
            };
            let (axis, key) = split_axis(&name).map_err(|e| refused(e.to_string()))?;
            let value = parse_value(&name, &c.new).map_err(|e| refused(e.to_string()))?;
            asg.push(Assignment { axis, key, value });
        }
        if asg.is_empty() {
            return Err(refused("the record changes nothing".into()));
        }
        let live = self.live(journal_seq, version)?;
        let prepared = live.prepare(&asg).map_err(|e| refused(e.to_string()))?;
        let mut taken = (*prepared.change).clone();
        let replay_version =
            core.take_change(&mut taken)
                .map_err(|e| ParamReplayError::CoreRefused {
                    journal_seq,
                    version,
                    change: change.clone(),
                    reason: e.to_string(),
                })?;
        live.commit(prepared, replay_version);
        Ok(ReplayedChange {
            version,
            replay_version,
            journal_seq,
            who: m.who.clone(),
            set,
            first_seq: None,
            first_seq_recorded: m.first_seq,
        })
    }
}

/// The arguments of `ehactl replay REC.mcap|DIR`.
#[derive(Clone, Debug, Default)]
pub struct RecordingReplayArgs {
    /// The recording: one `.mcap` file or a folder of split files.
    pub input: PathBuf,
    /// Another config to replay with (`--config`); `None`: the recording's own.
    pub config: Option<PathBuf>,
    /// The folder resolving the embedded config's relative file paths (the reference's
    /// table); `None`: the recording's folder.
    pub base_dir: Option<PathBuf>,
    /// The output folder (`--out`).
    pub out: PathBuf,
}

/// `ehactl replay REC.mcap|DIR [--config NEW.toml] [--out DIR]`: read the recording, replay
/// it ([`replay`]) with its embedded config or `--config`, and write `trace.csv`,
/// `summary.json` and the plots into `out`.
pub fn run_recording(args: &RecordingReplayArgs) -> Result<ReplaySummary, RecordingReplayError> {
    let files = source::recording_files(&args.input)?;
    let rec = source::read_recording(&files)?;
    let folder = if args.input.is_dir() {
        args.input.clone()
    } else {
        args.input
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
    };
    let (cfg, base, changed, name) = match &args.config {
        Some(p) => {
            let (cfg, _) = crate::config::load::<ClosedLoopConfig>(p)?;
            let base = p
                .parent()
                .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
            (cfg, base, true, p.display().to_string())
        }
        None => {
            let toml = rec.config_toml().ok_or(RecordingReplayError::NoConfig)?;
            let cfg: ClosedLoopConfig =
                crate::config::from_str(&folder.join("config.toml (embedded)"), &toml)
                    .map_err(LoadError::Invalid)?;
            let base = args.base_dir.clone().unwrap_or_else(|| folder.clone());
            (cfg, base, false, "embedded".to_string())
        }
    };
    let mut out = replay(&rec, &cfg, &base, changed).map_err(|e| match e {
        ReplayError::Params(p) => RecordingReplayError::Params(p),
        e => RecordingReplayError::Replay(e),
    })?;
    out.summary.config = name;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RecordingReplayError::Io { path, source }
    };
    std::fs::create_dir_all(&args.out).map_err(io(&args.out))?;
    let p = args.out.join("trace.csv");
    out.trace
        .write_csv(std::fs::File::create(&p).map_err(io(&p))?)
        .map_err(io(&p))?;
    let p = args.out.join("summary.json");
    crate::telemetry::write_json(&p, &out.summary).map_err(io(&p))?;
    plot(&out.trace, &axis_names(cfg.axes()), &args.out)?;
    Ok(out.summary)
}
