//! Wall-clock cost of the observer and the simulated plant (criterion). See `benches/README.md`.
//!
//! * `observer_step/{differentiator,model}/{hsmo,ahsmo,aplus}`: ONE `EhaObserver::step` (one
//!   axis, three channels) on the `p1-tuned` preset, for each gain law and each reading. The
//!   input is a pre-recorded 4096-sample window of the P1 rig (after the 2 s transient), cycled
//!   through inside `iter`; at the end of the window the observer is restored from a copy taken
//!   at its start, so every pass replays the same steps bit for bit and nothing is re-simulated.
//! * `pipeline/step_rig`: ONE `AxisPipeline::step` (A+HSMO + mapping + NDO-SMC, one axis) on
//!   `config/rig.toml`, replaying a recorded 4096-sample window of its closed loop after 2 s.
//! * `plant/period`: ONE `P1Rig::step` (one 1 ms period, 10 RK4 sub-steps) replaying the
//!   recorded commands over the same window, the rig restored at the end of it.
//! * `offline/run_p1_tuned`: the whole 20 s `ehactl::sim::observers::run` (plant + 3 observers
//!   + scoring + trace), small sample size; real-time factor = 20 s / median.

mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ehactl::observer::Form;

use common::{
    VARIANTS, WARMUP, WINDOW, config, form_name, fresh_observer, preset, record, step_stats,
    warmed_observer,
};

fn observer_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("observer_step");
    for form in [Form::Differentiator, Form::Model] {
        let cfg = config(form);
        let rec = record(&cfg);
        let window = rec.window();
        for variant in VARIANTS {
            let obs0 = warmed_observer(&cfg, variant, &rec);
            let st = step_stats(&obs0, window);
            let tr = step_stats(&fresh_observer(&cfg, variant, &rec), rec.warmup());
            eprintln!(
                "observer_step/{}/{variant}: gains change at {} of the {WINDOW} timed samples \
                 ({} of the {WARMUP} warm-up samples); diverged reported at {} timed samples",
                form_name(form),
                st.gain_changes,
                tr.gain_changes,
                st.diverged
            );
            g.bench_function(BenchmarkId::new(form_name(form), variant), |b| {
                let mut obs = obs0;
                let mut i = 0;
                b.iter(|| {
                    if i == WINDOW {
                        obs = obs0;
                        i = 0;
                    }
                    let s = &window[i];
                    i += 1;
                    black_box(obs.step(black_box(&s.z), black_box(s.u_applied_v))).is_ok()
                })
            });
        }
    }
    g.finish();
}

fn plant_period(c: &mut Criterion) {
    let cfg = preset();
    let rec = record(&cfg);
    let window = rec.window();
    let rig0 = rec.rig_at_window.clone();
    let mut g = c.benchmark_group("plant");
    g.bench_function("period", |b| {
        let mut rig = rig0.clone();
        let mut i = 0;
        b.iter(|| {
            if i == WINDOW {
                rig.clone_from(&rig0);
                i = 0;
            }
            rig.step(black_box(window[i].u_applied_v));
            i += 1;
            black_box(rig.rig_state());
        })
    });
    g.finish();
}

fn offline_run(c: &mut Criterion) {
    let cfg = preset();
    let mut g = c.benchmark_group("offline");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(15));
    g.bench_function("run_p1_tuned", |b| {
        b.iter(|| black_box(ehactl::sim::observers::run(black_box(&cfg))))
    });
    g.finish();
}

fn pipeline_step(c: &mut Criterion) {
    let (pipe0, window) = common::record_loop();
    let mut g = c.benchmark_group("pipeline");
    g.bench_function("step_rig", |b| {
        let mut pipe = pipe0;
        let mut i = 0;
        b.iter(|| {
            if i == WINDOW {
                pipe = pipe0;
                i = 0;
            }
            let s = &window[i];
            i += 1;
            black_box(
                pipe.step(black_box(&s.z), black_box(&s.r), black_box(s.u_applied_v))
                    .control
                    .u_v,
            )
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    observer_step,
    pipeline_step,
    plant_period,
    offline_run
);
criterion_main!(benches);
