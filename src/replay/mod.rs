//! Replay: the controller's pipeline run offline over recorded or foreign rig data.
//!
//! * [`csv`]: a CSV log another system wrote, its columns mapped by `--columns`, streamed and
//!   checked row by row.
//! * [`offline`]: the pure runner, the controller's [`AxisPipeline`](crate::pipeline) over
//!   the samples with the recorded command fed back.
//! * [`replay_csv`] (here): the two together under the `--on-bad-row` policy, with the
//!   outputs of `sim closed-loop` (`trace.csv`, `summary.json`, a plot). `docs/replay.md`
//!   describes the command.

pub mod csv;
pub mod offline;

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use self::csv::{ColumnSpec, CsvError, CsvLog, Item, Problem, Sample};
use self::offline::{OfflineRunner, ReplayInput, ReplayScore, ReplayStep};
use crate::config::controller::CoreSettings;
use crate::telemetry::plot::{Panel, PlotError, Series, plot_panels};

/// What to do with a row that has an empty or non-finite field, and with missing periods.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BadRowPolicy {
    /// Refuse the file (nothing written).
    #[default]
    Refuse,
    /// Repeat the last good sample for each bad row and missing period, and list them.
    Hold,
}

/// Problems listed in the refusal (the count says how many there were in all).
pub const PROBLEMS_LISTED: usize = 20;

/// Progress is reported every this many rows.
pub const PROGRESS_EVERY_ROWS: u64 = 1_000_000;

/// The rows kept for the plot: at most twice this many (every `2^j`-th row).
const PLOT_ROWS: usize = 50_000;

/// One `--on-bad-row hold` entry of `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HeldRow {
    /// The row (for a gap: the row after it).
    pub line: u64,
    /// Sample periods held for it.
    pub periods: u64,
    /// Why.
    pub reason: String,
}

/// `summary.json` of a CSV replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CsvReplaySummary {
    /// The log.
    pub source: String,
    /// `--columns` as understood.
    pub columns: String,
    /// `--on-bad-row`.
    pub on_bad_row: BadRowPolicy,
    /// The config's sample period \[s\].
    pub sample_period_s: f64,
    /// Whether the reference is the log's own (else the config's).
    pub reference_from_log: bool,
    /// Data lines read (the header not counted).
    pub rows: u64,
    /// Rows, and missing periods, held (the last good sample repeated).
    pub held_rows: Vec<HeldRow>,
    /// Bad rows before the first good one, left out (`hold` only).
    pub skipped_rows: Vec<u64>,
    /// The figures: samples, `u_new − u_recorded`, tracking, estimates.
    #[serde(flatten)]
    pub score: ReplayScore,
}

/// Why a replay did not produce its outputs.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The log could not be opened, read or understood.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// Rows refuse the file under the policy; nothing was written.
    #[error("{}: the input data is unusable ({total} problem(s){}; nothing written):\n{}",
        path.display(),
        if *total > listed.len() as u64 { format!(", the first {} listed", listed.len()) } else { String::new() },
        listed.iter().map(|p| format!("  {}: {p}", path.display())).collect::<Vec<_>>().join("\n"))]
    Unusable {
        /// The log.
        path: PathBuf,
        /// The first [`PROBLEMS_LISTED`] problems.
        listed: Vec<Problem>,
        /// All of them.
        total: u64,
    },
    /// No good row at all.
    #[error("{}: the input data is unusable: no good row after the header", path.display())]
    NoSamples {
        /// The log.
        path: PathBuf,
    },
    /// An output could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

impl ReplayError {
    /// Whether the input's content is to blame (exit 65).
    pub fn is_data(&self) -> bool {
        match self {
            ReplayError::Csv(e) => e.is_data(),
            ReplayError::Unusable { .. } | ReplayError::NoSamples { .. } => true,
            ReplayError::Write { .. } | ReplayError::Plot(_) => false,
        }
    }
}

/// A CSV replay's inputs.
#[derive(Clone, Copy, Debug)]
pub struct CsvReplay<'a> {
    /// The log.
    pub csv: &'a Path,
    /// Its columns.
    pub columns: &'a ColumnSpec,
    /// The controller's settings (pipeline, reference, sample period, limits).
    pub settings: &'a CoreSettings,
    /// The tracking error is scored apart after this long \[s\].
    pub transient_s: f64,
    /// Bad rows and gaps.
    pub policy: BadRowPolicy,
    /// The output folder.
    pub out: &'a Path,
}

/// The trace's columns.
pub const TRACE_COLS: [&str; 22] = [
    "t_s",
    "line",
    "held",
    "t_log_s",
    "ref_y_m",
    "y_m",
    "e_m",
    "y_hat_m",
    "y_dot_hat_m_s",
    "p_l_pa",
    "p_l_hat_pa",
    "v_e_v",
    "v_e_hat_v",
    "x3_hat_m_s2",
    "d_hat_m_s3",
    "s_m_s2",
    "q_m_s3",
    "phi_m_s2",
    "bias_filtered_v",
    "u_recorded_v",
    "u_new_v",
    "du_v",
];

/// One trace row.
fn trace_row(line: u64, held: bool, x: &Sample, st: &ReplayStep) -> [f64; 22] {
    let o = &st.tel.observer;
    let c = &st.tel.control;
    [
        st.t_s,
        line as f64,
        f64::from(u8::from(held)),
        if held { f64::NAN } else { x.t_s },
        st.reference.y_m,
        x.y_m,
        x.y_m - st.reference.y_m,
        st.tel.x[0],
        st.tel.x[1],
        x.p_l_pa,
        o.x_hat[2],
        x.v_e_v,
        o.x_hat[3],
        st.tel.x[2],
        c.d_hat,
        c.s,
        c.q,
        c.phi,
        st.tel.spool_bias_filtered_v,
        st.u_recorded_v,
        st.u_new_v,
        st.du_v,
    ]
}

/// `trace.csv` written as the replay goes, under a temporary name until it is complete.
struct TraceFile {
    tmp: PathBuf,
    w: std::io::BufWriter<std::fs::File>,
}

impl TraceFile {
    fn create(dir: &Path) -> Result<Self, ReplayError> {
        let tmp = dir.join(".trace.csv.partial");
        let f = std::fs::File::create(&tmp).map_err(write_err(&tmp))?;
        let mut t = Self {
            w: std::io::BufWriter::with_capacity(1 << 16, f),
            tmp,
        };
        writeln!(t.w, "{}", TRACE_COLS.join(",")).map_err(write_err(&t.tmp))?;
        Ok(t)
    }

    fn push(&mut self, row: &[f64]) -> Result<(), ReplayError> {
        let w = &mut self.w;
        let r = row.iter().enumerate().try_for_each(|(i, v)| {
            if i > 0 {
                w.write_all(b",")?;
            }
            write!(w, "{v}")
        });
        r.and_then(|()| w.write_all(b"\n"))
            .map_err(write_err(&self.tmp))
    }

    fn finish(mut self, dir: &Path) -> Result<(), ReplayError> {
        self.w.flush().map_err(write_err(&self.tmp))?;
        let p = dir.join("trace.csv");
        std::fs::rename(&self.tmp, &p).map_err(write_err(&p))
    }

    fn discard(self) {
        let tmp = self.tmp.clone();
        drop(self.w);
        let _ = std::fs::remove_file(tmp);
    }
}

fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// Every `stride`-th trace row, the stride doubling whenever the rows reach 2·[`PLOT_ROWS`].
#[derive(Default)]
struct PlotRows {
    rows: Vec<[f64; 22]>,
    stride: u64,
    seen: u64,
}

impl PlotRows {
    fn push(&mut self, row: [f64; 22]) {
        let stride = self.stride.max(1);
        if self.seen.is_multiple_of(stride) {
            self.rows.push(row);
            if self.rows.len() >= 2 * PLOT_ROWS {
                let kept = self.rows.iter().step_by(2).copied().collect();
                self.rows = kept;
                self.stride = stride * 2;
            }
        }
        self.seen += 1;
    }

    fn col(&self, name: &str) -> Vec<f64> {
        let i = TRACE_COLS.iter().position(|c| *c == name).unwrap_or(0);
        self.rows.iter().map(|r| r[i]).collect()
    }
}

/// `replay.png`: position, commands, their difference, `D̂` and `S`.
fn plot(rows: &PlotRows, dir: &Path) -> Result<(), PlotError> {
    let t = rows.col("t_s");
    let c: Vec<(&str, Vec<f64>)> = [
        "y_m",
        "y_hat_m",
        "ref_y_m",
        "u_recorded_v",
        "u_new_v",
        "du_v",
        "d_hat_m_s3",
        "s_m_s2",
    ]
    .into_iter()
    .map(|n| (n, rows.col(n)))
    .collect();
    let s = |i: usize, name: &'static str| Series {
        name,
        t_s: &t,
        values: &c[i].1,
    };
    let panel = |title, y_label, series| Panel {
        title,
        y_label,
        series,
        log_y: false,
    };
    let panels = [
        panel(
            "position: logged y, estimate y_hat, reference",
            "m",
            vec![s(0, "y (log)"), s(1, "y_hat"), s(2, "reference")],
        ),
        panel(
            "valve command: recorded and ours",
            "V",
            vec![s(3, "u recorded"), s(4, "u new")],
        ),
        panel("u_new - u_recorded", "V", vec![s(5, "difference")]),
        panel("disturbance estimate D_hat", "m/s^3", vec![s(6, "D_hat")]),
        panel("sliding variable S", "m/s^2", vec![s(7, "S")]),
    ];
    plot_panels(
        &dir.join("replay.png"),
        "Replay: the pipeline over a logged run",
        "t [s]",
        &panels,
    )
}

/// The replay in progress.
struct Run<'a> {
    runner: OfflineRunner<'a>,
    trace: TraceFile,
    plot: PlotRows,
}

impl Run<'_> {
    fn step(&mut self, line: u64, held: bool, x: &Sample) -> Result<(), ReplayError> {
        let input = ReplayInput {
            y_m: x.y_m,
            p_l_pa: x.p_l_pa,
            v_e_v: x.v_e_v,
            u_recorded_v: x.u_v,
            reference_m: x.reference_m,
        };
        let st = self.runner.step(&input, held);
        let row = trace_row(line, held, x, &st);
        self.trace.push(&row)?;
        self.plot.push(row);
        Ok(())
    }
}

/// Replay a CSV log: read it row by row, step the pipeline per sample period, write
/// `trace.csv`, `summary.json` and `replay.png` into `a.out` (created if missing).
/// `progress(rows)` is called every [`PROGRESS_EVERY_ROWS`] rows.
///
/// A structural problem — and, under [`BadRowPolicy::Refuse`], a bad row or a gap — refuses
/// the file: the rest is still scanned so the refusal lists every problem (the first
/// [`PROBLEMS_LISTED`]), and nothing is left in `a.out` (the partial trace is removed, a
/// folder this call created too).
pub fn replay_csv(
    a: &CsvReplay<'_>,
    progress: &mut dyn FnMut(u64),
) -> Result<CsvReplaySummary, ReplayError> {
    let dt = a.settings.sample_period_s;
    let mut log = CsvLog::open(a.csv, a.columns, dt)?;
    let created = !a.out.exists();
    std::fs::create_dir_all(a.out).map_err(write_err(a.out))?;
    let cleanup = |run: Run<'_>| {
        run.trace.discard();
        if created {
            let _ = std::fs::remove_dir(a.out);
        }
    };
    let mut run = Run {
        runner: OfflineRunner::new(a.settings, a.transient_s),
        trace: match TraceFile::create(a.out) {
            Ok(t) => t,
            Err(e) => {
                if created {
                    let _ = std::fs::remove_dir(a.out);
                }
                return Err(e);
            }
        },
        plot: PlotRows::default(),
    };
    let mut listed = Vec::new();
    let mut total = 0u64;
    let mut last_good: Option<Sample> = None;
    let mut held_rows = Vec::new();
    let mut skipped_rows = Vec::new();
    let mut next_progress = PROGRESS_EVERY_ROWS;
    let result = (|| -> Result<(), ReplayError> {
        while let Some(item) = log.next_item()? {
            if log.rows() >= next_progress {
                progress(log.rows());
                next_progress += PROGRESS_EVERY_ROWS;
            }
            let refused = match &item {
                Item::Structural(p) => Some(p),
                Item::Bad(p) | Item::Gap(p) if a.policy == BadRowPolicy::Refuse => Some(p),
                _ => None,
            };
            if let Some(p) = refused {
                total += 1;
                if listed.len() < PROBLEMS_LISTED {
                    listed.push(p.clone());
                }
                continue;
            }
            if total > 0 {
                continue; // refused already: scan only
            }
            match item {
                Item::Sample { line, sample } => {
                    run.step(line, false, &sample)?;
                    last_good = Some(sample);
                }
                Item::Bad(p) | Item::Gap(p) => {
                    let periods = match p.kind {
                        csv::ProblemKind::Gap { missing, .. } => missing,
                        _ => 1,
                    };
                    let Some(g) = last_good else {
                        skipped_rows.push(p.line);
                        continue;
                    };
                    for _ in 0..periods {
                        run.step(p.line, true, &g)?;
                    }
                    held_rows.push(HeldRow {
                        line: p.line,
                        periods,
                        reason: p.to_string(),
                    });
                }
                Item::Structural(_) => unreachable!("refused above"),
            }
        }
        Ok(())
    })();
    if let Err(e) = result {
        cleanup(run);
        return Err(e);
    }
    if total > 0 {
        cleanup(run);
        return Err(ReplayError::Unusable {
            path: a.csv.to_path_buf(),
            listed,
            total,
        });
    }
    if last_good.is_none() {
        cleanup(run);
        return Err(ReplayError::NoSamples {
            path: a.csv.to_path_buf(),
        });
    }
    let Run {
        runner,
        trace,
        plot: rows,
    } = run;
    trace.finish(a.out)?;
    let summary = CsvReplaySummary {
        source: a.csv.display().to_string(),
        columns: a.columns.to_string(),
        on_bad_row: a.policy,
        sample_period_s: dt,
        reference_from_log: a.columns.get(csv::Quantity::Reference).is_some(),
        rows: log.rows(),
        held_rows,
        skipped_rows,
        score: runner.score(),
    };
    let p = a.out.join("summary.json");
    crate::telemetry::write_json(&p, &summary).map_err(write_err(&p))?;
    plot(&rows, a.out)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::closed_loop::ClosedLoopConfig;
    use crate::config::controller::ControllerSettings;
    use crate::config::realtime::Mode;

    fn settings() -> CoreSettings {
        let cfg: ClosedLoopConfig = crate::config::from_str(
            Path::new("config/rig.toml"),
            include_str!("../../config/rig.toml"),
        )
        .unwrap();
        let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        ControllerSettings::from_config(&cfg, &base, Mode::Timer)
            .unwrap()
            .core
    }

    fn run_on(
        name: &str,
        text: &str,
        policy: BadRowPolicy,
    ) -> Result<CsvReplaySummary, ReplayError> {
        let dir = std::env::temp_dir().join(format!("ehactl-replay-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("log.csv");
        std::fs::write(&csv, text).unwrap();
        let columns =
            ColumnSpec::parse("time=t:s,position=y:m,pressure=p:Pa,spool=v:V,command=u:V").unwrap();
        let s = settings();
        let out = dir.join("out");
        let r = replay_csv(
            &CsvReplay {
                csv: &csv,
                columns: &columns,
                settings: &s,
                transient_s: 0.0,
                policy,
                out: &out,
            },
            &mut |_| {},
        );
        assert_eq!(out.join("summary.json").is_file(), r.is_ok(), "{name}");
        if r.is_err() {
            assert!(!out.exists(), "{name}: a refused replay leaves no folder");
        }
        let _ = std::fs::remove_dir_all(&dir);
        r
    }

    /// Under `hold`, bad rows before the first good one are skipped and listed; a file
    /// without a good row is refused under either policy.
    #[test]
    fn leading_bad_rows_are_skipped_and_a_file_without_good_rows_is_refused() {
        let text = "t,y,p,v,u\n0,,0,0,0\n0.001,0,0,0,0\n0.002,0,0,0,0.1\n";
        let s = run_on("lead", text, BadRowPolicy::Hold).unwrap();
        assert_eq!(s.skipped_rows, [2]);
        assert!(s.held_rows.is_empty());
        assert_eq!((s.rows, s.score.samples), (3, 2));
        let e = run_on("lead-refuse", text, BadRowPolicy::Refuse).unwrap_err();
        assert!(e.is_data());
        assert!(e.to_string().contains("row 2, column `y`: empty"), "{e}");
        for policy in [BadRowPolicy::Hold, BadRowPolicy::Refuse] {
            let e = run_on("none", "t,y,p,v,u\n", policy).unwrap_err();
            assert!(matches!(e, ReplayError::NoSamples { .. }), "{e}");
        }
    }
}
