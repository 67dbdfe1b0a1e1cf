//! Export: a run's merged trace made from its recording alone — the rows, columns and number
//! formatting of the `trace.csv` that `ehactl demo` writes (the columns of `ehactl sim
//! closed-loop`: variant `default` for one axis; with `run.axes` > 1 the 13 columns of every
//! axis, named as `sim closed-loop` names them — `default_*` for axis 0, `axis{i}_*` for axis
//! `i` ([`axis_name`]) — each block in the order of its columns), and its tracking figures
//! ([`Scorer`], per axis).
//!
//! What goes into a row of sample `seq`, for each axis `i` of the run's `run.axes`:
//!
//! * `t_s` = `seq·T_s` (`run.sample_period_s` of the run's embedded config), once;
//! * `y_m`: the plant's truth of axis `i` (`/ehactl/plant`) when the recording has it, else
//!   the measured position of axis `i` in the cycle's sensor frame; with plant truth, a sample
//!   without it has no row (as the demo's merge drops it);
//! * the controller columns from axis `i` of the cycle's telemetry (`/ehactl/telemetry`,
//!   matched by `sample_seq` and `t_command_ns`), `u_v` from the cycle's command; a cycle
//!   whose pipelines did not run (refused frame, Armed, SafeHold) has only `u_v` and NaN
//!   elsewhere. An axis a message lacks is NaN.
//!
//! The exporter is fed message by message ([`Exporter::push`]) and holds only the samples of
//! the last [`WINDOW_NS`] of log time (the three topics of one sample reach the recorder in
//! any order, and a sample answered twice keeps its last answer, as the demo's merge does):
//! a few thousand rows, whatever the recording's length. With plots the whole trace is kept
//! for them (1 + 13 per axis columns × 8 B per row: ~400 MB per hour at 1 kHz for one axis,
//! ~5 GB for 16).
//!
//! No clock, no file of its own: it writes to the [`std::io::Write`] it is given, and the
//! plots into the folder [`Exporter::finish`] is given.

use std::collections::{BTreeMap, VecDeque};
use std::io::{self, Write};
use std::path::Path;

use serde::Serialize;

use crate::config::closed_loop::ClosedLoopConfig;
use crate::record::channels::{self, CycleMsg, PlantMsg, TelemetryMsg};
use crate::sim::closed_loop::{axis_name, column_names};
use crate::sim::trace::Trace;
use crate::wire::{ControllerState, MAX_AXES};

/// Log time a sample stays open for messages of its other topics \[ns\].
pub const WINDOW_NS: u64 = 2_000_000_000;

/// Columns of a merged row of one axis (`t_s` and the 13 of variant `default`).
pub const MERGED_COLS: usize = 14;

/// The names under which the axes of a run with `axes` axes appear in the trace (those of
/// `ehactl sim closed-loop`: `default`, `axis1`, …).
pub fn axis_names(axes: usize) -> Vec<String> {
    (0..axes.max(1)).map(axis_name).collect()
}

/// Tracking and observer figures of a merged trace (the figures of `ehactl demo`'s
/// `summary.json` `tracking`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Tracking {
    /// Samples in the merged trace.
    pub samples: usize,
    /// RMS of `y − y_d` after `transient_s` \[m\].
    pub rms_error_m: f64,
    /// Largest `|y − y_d|` after `transient_s` \[m\].
    pub peak_error_m: f64,
    /// RMS of `ŷ − y` over the run \[m\].
    pub observer_rms_y_m: f64,
    /// Largest `|u|` \[V\].
    pub peak_abs_u_v: f64,
    /// Total variation of `u` per second \[V/s\].
    pub chattering_v_per_s: f64,
}

/// The demo's scoring of a merged trace, row by row: tracking after `transient_s`, the
/// observer, the command; rows where the controller was not Running count as samples, not in
/// the figures.
// lead: call export::score from demo::merge (Scorer::push per row, Scorer::finish), and make
// DemoTracking this Tracking.
#[derive(Clone, Copy, Debug)]
pub struct Scorer {
    transient_s: f64,
    samples: usize,
    sq_after: f64,
    n_after: usize,
    peak_after: f64,
    sq_obs: f64,
    peak_u: f64,
    tv: f64,
    u_prev: Option<f64>,
}

impl Scorer {
    /// A scorer counting tracking errors from `transient_s` on.
    pub fn new(transient_s: f64) -> Self {
        Self {
            transient_s,
            samples: 0,
            sq_after: 0.0,
            n_after: 0,
            peak_after: 0.0,
            sq_obs: 0.0,
            peak_u: 0.0,
            tv: 0.0,
            u_prev: None,
        }
    }

    /// One merged row (`t, r, y, ŷ, e, u, …`) and the controller's state column (wire value).
    pub fn push(&mut self, row: &[f64; MERGED_COLS], state: f64) {
        self.samples += 1;
        if state != f64::from(ControllerState::Running as u32) {
            return;
        }
        let (t, y, y_hat, e, u) = (row[0], row[2], row[3], row[4], row[5]);
        if t >= self.transient_s {
            self.sq_after += e * e;
            self.n_after += 1;
            self.peak_after = self.peak_after.max(e.abs());
        }
        self.sq_obs += (y_hat - y) * (y_hat - y);
        self.peak_u = self.peak_u.max(u.abs());
        if let Some(up) = self.u_prev {
            self.tv += (u - up).abs();
        }
        self.u_prev = Some(u);
    }

    /// The figures; `duration_s` scales the chattering.
    pub fn finish(&self, duration_s: f64) -> Tracking {
        Tracking {
            samples: self.samples,
            rms_error_m: (self.sq_after / self.n_after.max(1) as f64).sqrt(),
            peak_error_m: self.peak_after,
            observer_rms_y_m: (self.sq_obs / self.samples.max(1) as f64).sqrt(),
            peak_abs_u_v: self.peak_u,
            chattering_v_per_s: self.tv / duration_s,
        }
    }
}

/// Score whole rows at once ([`Scorer`]); `rows` yields each merged row with its state.
pub fn score<'a>(
    rows: impl IntoIterator<Item = (&'a [f64; MERGED_COLS], f64)>,
    transient_s: f64,
    duration_s: f64,
) -> Tracking {
    let mut s = Scorer::new(transient_s);
    for (r, state) in rows {
        s.push(r, state);
    }
    s.finish(duration_s)
}

/// The merged row of sample `seq` at `t_s` with position `y_m` from the controller's trace
/// row `c` (`controller_trace.csv` columns: seq, ref, ŷ, u, S, Q, φ, D̂, D_f, x̂₃, bias, state,
/// fault).
pub fn merged_row(t_s: f64, y_m: f64, c: &[f64; 13]) -> [f64; MERGED_COLS] {
    let (r, y_hat, u) = (c[1], c[2], c[3]);
    [
        t_s,
        r,
        y_m,
        y_hat,
        y_m - r,
        u,
        c[4],
        c[5],
        c[6],
        c[7],
        c[8],
        c[9],
        c[10],
        f64::NAN,
    ]
}

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A message could not be decoded.
    #[error("{topic} message {index}: {source}")]
    Decode {
        /// Its topic.
        topic: &'static str,
        /// Its position among that topic's messages (from 0).
        index: u64,
        /// The cause.
        source: serde_json::Error,
    },
    /// The recording carries no config (metadata `ehactl.run` or attachment `config.toml`).
    #[error("the recording carries no config (metadata ehactl.run, attachment config.toml)")]
    NoConfig,
    /// The embedded config does not parse or is not valid.
    #[error("the recording's config: {0}")]
    Config(crate::config::LoadError),
    /// Writing the CSV failed.
    #[error("writing the trace: {0}")]
    Write(#[from] io::Error),
    /// Drawing the plots failed.
    #[error(transparent)]
    Plot(#[from] crate::sim::observers::WriteError),
}

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ExportSummary {
    /// Rows written.
    pub rows: u64,
    /// Cycle messages with a sensor frame taken.
    pub frames: u64,
    /// Telemetry messages.
    pub telemetry: u64,
    /// Plant truth messages (0: `y_m` is the measured position).
    pub plant: u64,
    /// Samples answered more than once (the last answer is in the trace).
    pub answered_twice: u64,
    /// Frames with no row: with plant truth, no truth for their sample.
    pub frames_without_row: u64,
    /// Axes in the trace (the run's `run.axes`).
    pub axes: usize,
    /// The demo's tracking figures of the rows (axis 0).
    pub tracking: Tracking,
    /// The same figures for every axis, in axis order (the first is `tracking`).
    pub tracking_axes: Vec<Tracking>,
}

/// The time base and scoring of the run, from its config.
#[derive(Clone, Copy, Debug)]
struct Run {
    sample_period_s: f64,
    transient_s: f64,
    duration_s: f64,
    /// Axes of the trace.
    axes: usize,
}

/// One cycle's answer, as the trace needs it (per axis: NaN where the message has none).
#[derive(Clone, Copy, Debug)]
struct Answer {
    t_command_ns: u64,
    u_v: [f64; MAX_AXES],
    state: u32,
    fault: u32,
    y_measured_m: [f64; MAX_AXES],
}

/// What is known of one sample so far.
#[derive(Clone, Debug, Default)]
struct Sample {
    answer: Option<Answer>,
    /// Controller columns of the telemetry frames of this sample, per axis in the frame, with
    /// their `t_command_ns`.
    telemetry: Vec<(u64, Vec<[f64; 10]>)>,
    /// The plant's truth per axis in its message.
    plant_y_m: Option<Vec<f64>>,
}

/// `values` in the first slots of a NaN array.
fn per_axis(values: impl Iterator<Item = f64>) -> [f64; MAX_AXES] {
    let mut a = [f64::NAN; MAX_AXES];
    for (d, v) in a.iter_mut().zip(values) {
        *d = v;
    }
    a
}

/// The streaming exporter: feed it the recording's messages in file order
/// ([`Exporter::push`], [`Exporter::set_config`]), then [`Exporter::finish`].
pub struct Exporter<W: Write> {
    out: io::BufWriter<W>,
    run: Option<Run>,
    header_written: bool,
    open: BTreeMap<u64, Sample>,
    order: VecDeque<(u64, u64)>,
    now_ns: u64,
    plant_seen: bool,
    last_fault: u32,
    scorers: Vec<Scorer>,
    keep: bool,
    kept: Option<Trace>,
    line: Vec<f64>,
    counts: [u64; channels::CHANNELS.len()],
    summary: ExportSummary,
}

impl<W: Write> Exporter<W> {
    /// An exporter writing CSV to `out`; `keep_trace` keeps every row for the plots.
    pub fn new(out: W, keep_trace: bool) -> Self {
        Self {
            out: io::BufWriter::with_capacity(1 << 16, out),
            run: None,
            header_written: false,
            open: BTreeMap::new(),
            order: VecDeque::new(),
            now_ns: 0,
            plant_seen: false,
            last_fault: 0,
            scorers: Vec::new(),
            keep: keep_trace,
            kept: None,
            line: Vec::new(),
            counts: [0; channels::CHANNELS.len()],
            summary: ExportSummary::default(),
        }
    }

    /// Whether the run's config is known yet.
    pub fn has_config(&self) -> bool {
        self.run.is_some()
    }

    /// The run's config (its TOML text, as embedded): the time base and the scoring. The
    /// first one given counts (a split recording embeds it in every file).
    pub fn set_config(&mut self, toml: &str) -> Result<(), ExportError> {
        if self.run.is_some() {
            return Ok(());
        }
        let cfg: ClosedLoopConfig =
            crate::config::from_str(Path::new("config.toml (embedded)"), toml)
                .map_err(|e| ExportError::Config(crate::config::LoadError::Invalid(e)))?;
        let r = &cfg.run;
        let run = Run {
            sample_period_s: r.sample_period_s,
            transient_s: r.transient_s.min(0.5 * r.duration_s),
            duration_s: r.duration_s,
            axes: cfg.axes(),
        };
        self.scorers = vec![Scorer::new(run.transient_s); run.axes];
        if self.keep {
            self.kept = Some(Trace::new(column_names(&axis_names(run.axes)), 0));
        }
        self.run = Some(run);
        Ok(())
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.summary.rows
    }

    /// One message of channel `channel` ([`channels::CHANNELS`] order) logged at
    /// `log_time_ns`; rows older than [`WINDOW_NS`] of log time are written.
    pub fn push(
        &mut self,
        channel: usize,
        log_time_ns: u64,
        data: &[u8],
    ) -> Result<(), ExportError> {
        let Some(count) = self.counts.get_mut(channel) else {
            return Ok(());
        };
        let index = *count;
        *count += 1;
        let topic = channels::CHANNELS[channel].topic;
        let dec = |source| ExportError::Decode {
            topic,
            index,
            source,
        };
        self.now_ns = self.now_ns.max(log_time_ns);
        match channel {
            channels::CYCLE => {
                let m: CycleMsg = serde_json::from_slice(data).map_err(dec)?;
                if let (Some(s), Some(c)) = (&m.sensor, &m.command) {
                    self.summary.frames += 1;
                    let a = Answer {
                        t_command_ns: c.t_command_ns,
                        u_v: per_axis(c.u_v.iter().map(|u| u.0)),
                        state: c.state,
                        fault: c.fault_code,
                        y_measured_m: per_axis(s.axes.iter().map(|a| a.y_m.0)),
                    };
                    let e = self.sample(s.seq, log_time_ns);
                    if e.answer.replace(a).is_some() {
                        self.summary.answered_twice += 1;
                    }
                }
            }
            channels::TELEMETRY => {
                let m: TelemetryMsg = serde_json::from_slice(data).map_err(dec)?;
                self.summary.telemetry += 1;
                if !m.axes.is_empty() {
                    let cols = m
                        .axes
                        .iter()
                        .map(|a| {
                            [
                                a.ref_y_m.0,
                                a.y_hat_m.0,
                                a.u_v.0,
                                a.s_m_s2.0,
                                a.q_m_s3.0,
                                a.phi_bl_m_s2.0,
                                a.d_hat_m_s3.0,
                                a.d_f_m_s3.0,
                                a.x3_hat_m_s2.0,
                                a.bias_filtered_v.0,
                            ]
                        })
                        .collect();
                    let t = m.t_command_ns;
                    self.sample(m.sample_seq, log_time_ns)
                        .telemetry
                        .push((t, cols));
                }
            }
            channels::PLANT => {
                let m: PlantMsg = serde_json::from_slice(data).map_err(dec)?;
                self.summary.plant += 1;
                self.plant_seen = true;
                if !m.axes.is_empty() {
                    let y = m.axes.iter().map(|a| a.y_true_m.0).collect();
                    self.sample(m.seq, log_time_ns).plant_y_m = Some(y);
                }
            }
            _ => {}
        }
        self.flush(false)
    }

    /// The open sample `seq`, opened at `log_time_ns` if new.
    fn sample(&mut self, seq: u64, log_time_ns: u64) -> &mut Sample {
        self.open.entry(seq).or_insert_with(|| {
            self.order.push_back((seq, log_time_ns));
            Sample::default()
        })
    }

    /// Write the samples opened more than [`WINDOW_NS`] ago (all with `all`).
    fn flush(&mut self, all: bool) -> Result<(), ExportError> {
        let Some(run) = self.run else {
            return Ok(());
        };
        while let Some(&(seq, opened)) = self.order.front() {
            if !all && opened.saturating_add(WINDOW_NS) >= self.now_ns {
                break;
            }
            self.order.pop_front();
            let Some(s) = self.open.remove(&seq) else {
                continue;
            };
            self.write_sample(run, seq, &s)?;
        }
        Ok(())
    }

    /// The row of sample `seq`, if it has one.
    fn write_sample(&mut self, run: Run, seq: u64, s: &Sample) -> Result<(), ExportError> {
        let Some(a) = s.answer else {
            return Ok(());
        };
        if a.fault != 0 {
            self.last_fault = a.fault;
        }
        let y = if self.plant_seen {
            match &s.plant_y_m {
                Some(y) => per_axis(y.iter().copied()),
                None => {
                    self.summary.frames_without_row += 1;
                    return Ok(());
                }
            }
        } else {
            a.y_measured_m
        };
        let running = f64::from(ControllerState::Running as u32);
        let tel = s
            .telemetry
            .iter()
            .find(|(t, _)| *t == a.t_command_ns)
            .map(|(_, axes)| axes);
        let t_s = seq as f64 * run.sample_period_s;
        let nan = f64::NAN;
        self.line.clear();
        self.line.push(t_s);
        for (i, (&u, &y_i)) in a.u_v.iter().zip(&y).enumerate().take(run.axes) {
            let c: [f64; 13] = match tel {
                Some(axes) => {
                    let t = axes.get(i).copied().unwrap_or([nan; 10]);
                    [
                        seq as f64, t[0], t[1], u, t[3], t[4], t[5], t[6], t[7], t[8], t[9],
                        running, 0.0,
                    ]
                }
                None => [
                    seq as f64,
                    nan,
                    nan,
                    u,
                    nan,
                    nan,
                    nan,
                    nan,
                    nan,
                    nan,
                    nan,
                    f64::from(a.state),
                    f64::from(self.last_fault),
                ],
            };
            let row = merged_row(t_s, y_i, &c);
            self.line.extend_from_slice(&row[1..]);
            if let Some(sc) = self.scorers.get_mut(i) {
                sc.push(&row, c[11]);
            }
        }
        if !self.header_written {
            let names = column_names(&axis_names(run.axes));
            writeln!(self.out, "{}", names.join(","))?;
            self.header_written = true;
        }
        for (i, v) in self.line.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b",")?;
            }
            write!(self.out, "{v}")?;
        }
        self.out.write_all(b"\n")?;
        if let Some(t) = &mut self.kept {
            t.push(&self.line);
        }
        self.summary.rows += 1;
        Ok(())
    }

    /// Write what is left and the plots (into `plots`, if given and the trace was kept);
    /// the summary.
    pub fn finish(mut self, plots: Option<&Path>) -> Result<ExportSummary, ExportError> {
        let run = self.run.ok_or(ExportError::NoConfig)?;
        self.flush(true)?;
        let names = axis_names(run.axes);
        if !self.header_written {
            writeln!(self.out, "{}", column_names(&names).join(","))?;
        }
        self.out.flush()?;
        self.summary.axes = run.axes;
        self.summary.tracking_axes = self
            .scorers
            .iter()
            .map(|s| s.finish(run.duration_s))
            .collect();
        self.summary.tracking = self
            .summary
            .tracking_axes
            .first()
            .copied()
            .unwrap_or_else(|| Scorer::new(run.transient_s).finish(run.duration_s));
        if let (Some(dir), Some(t)) = (plots, &self.kept) {
            crate::sim::closed_loop::plot(t, &names, dir)?;
        }
        Ok(self.summary)
    }
}
