//! Instruction counts of the observer and the plant under callgrind (gungraun library
//! benchmarks). See `benches/README.md`; needs `gungraun-runner` at the version of `gungraun`
//! in `Cargo.lock` and valgrind.
//!
//! Every setup function (not counted) builds the `p1-tuned` preset (reading A, Taylor
//! discretisation), records the P1 rig and steps the observer through the 2 s transient, so
//! the counted function sees the observer in the state it is in at t = 2 s of `run`.
//!
//! * `step`: ONE `EhaObserver::step` on the first sample of the window.
//! * `steps_1000`: 1000 consecutive steps; divide by 1000 for the average step, which
//!   includes the samples where an adaptive gain changes and its roots are recomputed.
//! * `period` / `periods_1000`: one / 1000 `P1Rig::step` (1 ms, 10 RK4 sub-steps).
//! * `steps_1000::aplus_transient`: the first 1000 samples from t = 0 with the initial error.
//! * `baseline`: the same argument passing and `black_box` with no step, to subtract.
//! * `pipeline_steps_1000`: 1000 `AxisPipeline::step` (A+HSMO + NDO-SMC) of `config/rig.toml`.
//! * `run`: the whole 20 s `ehactl::sim::observers::run` on `p1-tuned` (where its time goes).

mod common;

use std::hint::black_box;

use ehactl::config::observers::ObserverStudyConfig;
use ehactl::model::p1::P1Rig;
use ehactl::observer::{EhaObserver, Form};
use gungraun::{library_benchmark, library_benchmark_group, main};

use common::{Sample, config, fresh_observer, preset, record, warmed_observer};

/// Steps in the averaged benchmarks.
const N: usize = 1000;

/// A warmed observer of `variant` (reading `form`) and the next sample it is fed.
fn observer_and_sample(variant: &str, form: Form) -> (EhaObserver, Sample) {
    let cfg = config(form);
    let rec = record(&cfg);
    let obs = warmed_observer(&cfg, variant, &rec);
    (obs, rec.window()[0])
}

fn reading_a(variant: &str) -> (EhaObserver, Sample) {
    observer_and_sample(variant, Form::Differentiator)
}

fn reading_b(variant: &str) -> (EhaObserver, Sample) {
    observer_and_sample(variant, Form::Model)
}

/// A warmed observer of `variant` (reading `form`) and the next `N` samples.
fn observer_and_window(variant: &str, form: Form) -> (EhaObserver, Vec<Sample>) {
    let cfg = config(form);
    let rec = record(&cfg);
    let obs = warmed_observer(&cfg, variant, &rec);
    (obs, rec.window()[..N].to_vec())
}

fn window_a(variant: &str) -> (EhaObserver, Vec<Sample>) {
    observer_and_window(variant, Form::Differentiator)
}

fn window_b(variant: &str) -> (EhaObserver, Vec<Sample>) {
    observer_and_window(variant, Form::Model)
}

/// A fresh observer of `variant` (reading A) as `run` starts it, with the initial error, and
/// the first `N` samples: the transient, where the gains adapt.
fn observer_at_start(variant: &str) -> (EhaObserver, Vec<Sample>) {
    let cfg = config(Form::Differentiator);
    let rec = record(&cfg);
    let obs = fresh_observer(&cfg, variant, &rec);
    (obs, rec.samples[..N].to_vec())
}

/// The rig at the start of the window and the command of its next period.
fn rig_and_command() -> (P1Rig, f64) {
    let cfg = preset();
    let rec = record(&cfg);
    (rec.rig_at_window.clone(), rec.window()[0].u_applied_v)
}

/// The rig at the start of the window and the commands of its next `N` periods.
fn rig_and_commands() -> (P1Rig, Vec<f64>) {
    let cfg = preset();
    let rec = record(&cfg);
    let u = rec.window()[..N].iter().map(|s| s.u_applied_v).collect();
    (rec.rig_at_window.clone(), u)
}

#[library_benchmark]
#[bench::aplus(args = ("aplus"), setup = reading_a)]
#[bench::ahsmo(args = ("ahsmo"), setup = reading_a)]
#[bench::hsmo(args = ("hsmo"), setup = reading_a)]
#[bench::model_aplus(args = ("aplus"), setup = reading_b)]
fn step(input: (EhaObserver, Sample)) -> bool {
    let (mut obs, s) = input;
    black_box(obs.step(black_box(&s.z), black_box(s.u_applied_v))).is_ok()
}

#[library_benchmark]
#[bench::aplus(args = ("aplus"), setup = reading_a)]
fn baseline(input: (EhaObserver, Sample)) -> bool {
    let (obs, s) = input;
    black_box(&s);
    black_box(&obs).is_diverged()
}

#[library_benchmark]
#[bench::aplus(args = ("aplus"), setup = window_a)]
#[bench::ahsmo(args = ("ahsmo"), setup = window_a)]
#[bench::hsmo(args = ("hsmo"), setup = window_a)]
#[bench::model_aplus(args = ("aplus"), setup = window_b)]
#[bench::model_ahsmo(args = ("ahsmo"), setup = window_b)]
#[bench::model_hsmo(args = ("hsmo"), setup = window_b)]
#[bench::aplus_transient(args = ("aplus"), setup = observer_at_start)]
fn steps_1000(input: (EhaObserver, Vec<Sample>)) -> usize {
    let (mut obs, samples) = input;
    let mut ok = 0;
    for s in &samples {
        if black_box(obs.step(black_box(&s.z), black_box(s.u_applied_v))).is_ok() {
            ok += 1;
        }
    }
    ok
}

#[library_benchmark]
#[bench::one(setup = rig_and_command)]
fn period(input: (P1Rig, f64)) {
    let (mut rig, u) = input;
    rig.step(black_box(u));
    black_box(rig.rig_state());
}

#[library_benchmark]
#[bench::thousand(setup = rig_and_commands)]
fn periods_1000(input: (P1Rig, Vec<f64>)) {
    let (mut rig, u) = input;
    for &u in &u {
        rig.step(black_box(u));
    }
    black_box(rig.rig_state());
}

library_benchmark_group!(
    name = observer;
    benchmarks = step, baseline, steps_1000
);

#[library_benchmark]
#[bench::p1_tuned(setup = preset)]
fn run(cfg: ObserverStudyConfig) -> usize {
    let r = ehactl::sim::observers::run(black_box(&cfg));
    black_box(&r);
    r.trace.len()
}

/// The pipeline of `config/rig.toml` at 2 s into its closed loop and its next `N` inputs.
fn pipeline_and_window() -> (ehactl::pipeline::AxisPipeline, Vec<common::LoopSample>) {
    let (pipe, window) = common::record_loop();
    (pipe, window[..N].to_vec())
}

#[library_benchmark]
#[bench::rig(setup = pipeline_and_window)]
fn pipeline_steps_1000(input: (ehactl::pipeline::AxisPipeline, Vec<common::LoopSample>)) -> f64 {
    let (mut pipe, window) = input;
    let mut sum = 0.0;
    for s in &window {
        sum += pipe
            .step(black_box(&s.z), black_box(&s.r), black_box(s.u_applied_v))
            .control
            .u_v;
    }
    sum
}

library_benchmark_group!(
    name = pipeline;
    benchmarks = pipeline_steps_1000
);

library_benchmark_group!(
    name = plant;
    benchmarks = period, periods_1000
);

library_benchmark_group!(
    name = offline;
    benchmarks = run
);

main!(
    library_benchmark_groups = observer,
    pipeline,
    plant,
    offline
);
