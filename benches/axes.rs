//! Instruction counts of the controller's whole core per cycle for 1, 2, 4, 8 and 16 axes
//! under callgrind (gungraun library benchmarks), to see whether the cost per axis is flat.
//! See `benches/README.md`; needs `gungraun-runner` at the version of `gungraun` in
//! `Cargo.lock` and valgrind.
//!
//! The setup (not counted) closes `config/rig.toml`'s loop through a `ControllerCore` with `n`
//! simulated P1 rigs, one per axis (seeds `seed + i`, so the axes see different noise), for
//! `WARMUP + N` cycles and records every sensor frame. A second, identical core then takes the
//! first `WARMUP` frames; everything is deterministic, so it is in the state the first one was
//! in at the window and the recorded window is exactly what it would see in closed loop.
//!
//! The counted function gives it the next `N` frames, each cycle as the shell's timer mode
//! does (`src/process/controller/mod.rs`): `on_frame`, `stamp_command`, `fill_telemetry`,
//! `on_overrun`, `end_cycle` (and `fill_status` when a status frame is due), `take_journal`
//! and `journal_published`. **Divide by `N·n`** for the instructions per axis-cycle.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::controller::ControllerSettings;
use ehactl::config::realtime::Mode;
use ehactl::metrics::instruments::LoopInstruments;
use ehactl::model::p1::P1Rig;
use ehactl::process::controller::ControllerCore;
use ehactl::wire::{ControllerState, MAX_AXES, SensorFrame};
use gungraun::{library_benchmark, library_benchmark_group, main};

/// Cycles before the counted window (the 2 s transient of the loop).
const WARMUP: u64 = 2000;

/// Counted cycles.
const N: u64 = 1000;

/// The sample period of `config/rig.toml` in ns (checked in `settings`).
const T_S_NS: u64 = 1_000_000;

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

/// `config/rig.toml` with `run.axes = n` (every axis the same settings) and the core's
/// settings from it.
fn settings(n: usize) -> (ClosedLoopConfig, ControllerSettings) {
    let mut cfg: ClosedLoopConfig = ehactl::config::load(&config_dir().join("rig.toml"))
        .unwrap_or_else(|e| panic!("config/rig.toml: {e}"))
        .0;
    cfg.run.axes = n as u32;
    assert_eq!(cfg.run.sample_period_s, T_S_NS as f64 * 1e-9);
    let s = ControllerSettings::from_config(&cfg, &config_dir(), Mode::Timer)
        .unwrap_or_else(|e| panic!("config/rig.toml: {e}"));
    (cfg, s)
}

/// A connected core (`Armed`, its announcement taken).
fn core(s: &ControllerSettings) -> ControllerCore {
    let mut core = ControllerCore::new(s.core.clone(), (WARMUP + N) as usize);
    core.connected();
    let _ = core.announce(0);
    core
}

/// One cycle as the shell's timer mode runs it, at sample `f.seq`.
#[inline]
fn cycle(core: &mut ControllerCore, inst: &LoopInstruments, f: &SensorFrame) -> f64 {
    let t = f.t_sample_ns;
    core.on_frame(f, t + 20_000);
    let u = core.stamp_command(t + 60_000).axes[0].u_v;
    black_box(core.fill_telemetry(t + 10_000, t + 60_000));
    core.on_overrun(false);
    if core.end_cycle() {
        black_box(core.fill_status(inst, t + 70_000));
    }
    let seq = core.next_journal_seq();
    black_box(core.take_journal(t + 10_000, false));
    core.journal_published(seq, t + 80_000);
    u
}

/// A core at `WARMUP` cycles into `config/rig.toml`'s closed loop on `n` axes, and the next
/// `N` frames it sees.
/// The core is boxed so that handing it to the counted function moves a pointer, not the
/// core's tens of kB (that copy would be counted as the core's).
fn core_and_window(n: usize) -> (Box<ControllerCore>, Vec<SensorFrame>, LoopInstruments) {
    assert!(
        (1..=MAX_AXES).contains(&n),
        "{n} axes: this build has {MAX_AXES}"
    );
    let (cfg, s) = settings(n);
    let PlantConfig::P1(p) = &cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    let inst = LoopInstruments::new();
    let mut rigs: Vec<P1Rig> = (0..n as u64)
        .map(|i| P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed + i))
        .collect();
    let mut live = core(&s);
    let mut frames = Vec::with_capacity((WARMUP + N) as usize);
    let mut at_window = *live.command();
    for k in 0..WARMUP + N {
        let mut f = SensorFrame::zeroed();
        f.axis_count = n as u32;
        f.seq = k;
        f.t_sample_ns = k * T_S_NS;
        for (a, rig) in f.axes.iter_mut().zip(&mut rigs) {
            let z = rig.measure();
            (a.y_m, a.p_l_pa, a.v_e_v) = (z.y_m, z.p_l_pa, z.v_e_v);
        }
        cycle(&mut live, &inst, &f);
        let c = live.command();
        if k == WARMUP - 1 {
            at_window = *c;
        }
        assert_eq!(
            c.controller_state,
            ControllerState::Running as u32,
            "{n} axes, cycle {k}: the loop left Running"
        );
        for (a, rig) in c.axes.iter().zip(&mut rigs) {
            rig.step(a.u_v);
        }
        frames.push(f);
    }
    let mut replayed = core(&s);
    for f in &frames[..WARMUP as usize] {
        cycle(&mut replayed, &inst, f);
    }
    let (a, b) = (replayed.command(), &at_window);
    assert!(
        a.seq == b.seq
            && a.axes
                .iter()
                .zip(&b.axes)
                .all(|(x, y)| x.u_v.to_bits() == y.u_v.to_bits()),
        "the replayed core is not where the live one was"
    );
    (Box::new(replayed), frames.split_off(WARMUP as usize), inst)
}

#[library_benchmark]
#[bench::one(args = (1), setup = core_and_window)]
#[bench::two(args = (2), setup = core_and_window)]
#[bench::four(args = (4), setup = core_and_window)]
#[bench::eight(args = (8), setup = core_and_window)]
#[bench::sixteen(args = (16), setup = core_and_window)]
fn cycles_1000(input: (Box<ControllerCore>, Vec<SensorFrame>, LoopInstruments)) -> f64 {
    let (mut core, frames, inst) = input;
    let mut sum = 0.0;
    for f in &frames {
        sum += cycle(&mut core, &inst, black_box(f));
    }
    sum
}

library_benchmark_group!(
    name = core;
    benchmarks = cycles_1000
);

main!(library_benchmark_groups = core);
