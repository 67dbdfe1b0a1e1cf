//! Taking a live parameter change allocates and frees nothing on the real-time thread: a
//! counting global allocator (allocations and frees) on the test's thread around the loop's
//! side of a change — the box taken from the handoff, `ControllerCore::take_change` (gains and
//! a new reference), the box given back, then the frames of the ramp and the reference's
//! crossfade with their telemetry, status and journal frames, `ParamShared::after_cycle` and
//! `take_param_outcome`, a refused change among them — and around a `[[schedule]]` entry that
//! the core applies itself.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use ehactl::config::closed_loop::{ClosedLoopConfig, PlantConfig};
use ehactl::config::controller::ControllerSettings;
use ehactl::config::live::{LiveConfig, ScheduledChange, parse_assignments};
use ehactl::config::realtime::Mode;
use ehactl::metrics::instruments::LoopInstruments;
use ehactl::model::p1::P1Rig;
use ehactl::process::controller::ControllerCore;
use ehactl::process::controller::params::{ParamOffer, ParamShared};
use ehactl::rt::handoff::Handoff;
use ehactl::wire::{ControllerState, JOURNAL_PARAMS, SensorFrame};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static FREES: Cell<u64> = const { Cell::new(0) };
}

fn count(which: &'static std::thread::LocalKey<Cell<u64>>) {
    // try_with: the thread-locals may be gone during thread teardown.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = which.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(&ALLOCS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(&ALLOCS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count(&FREES);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(&ALLOCS);
        count(&FREES);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Run `f` with this thread's allocations and frees counted: `(allocations, frees, f())`.
fn counted<R>(f: impl FnOnce() -> R) -> (u64, u64, R) {
    ALLOCS.with(|c| c.set(0));
    FREES.with(|c| c.set(0));
    COUNTING.with(|on| on.set(true));
    let r = f();
    COUNTING.with(|on| on.set(false));
    (ALLOCS.with(Cell::get), FREES.with(Cell::get), r)
}

#[test]
fn the_counter_sees_allocations_and_frees() {
    let (a, f, _) = counted(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!((a, f), (1, 1));
    let (a, f, _) = counted(|| drop(std::hint::black_box(Box::new(7u64))));
    assert_eq!((a, f), (1, 1));
}

fn core_of(cfg: &ClosedLoopConfig) -> ControllerCore {
    let s = ControllerSettings::from_config(cfg, &common::root().join("config"), Mode::Lockstep)
        .unwrap();
    let mut core = ControllerCore::new(s.core, 20_000);
    core.connected();
    let _ = core.announce(0);
    core
}

/// `n` frames of the rig closed through a core of `cfg` that takes no change (made before
/// counting starts, so the plant's simulation is not counted).
fn frames(cfg: &ClosedLoopConfig, n: u64) -> Vec<SensorFrame> {
    let PlantConfig::P1(p) = &cfg.plant else {
        panic!("rig.toml is the P1 rig")
    };
    let mut rig = P1Rig::new(*p, cfg.run.sample_period_s, cfg.run.seed);
    let mut core = core_of(cfg);
    let mut out = Vec::with_capacity(n as usize);
    for k in 0..n {
        let z = rig.measure();
        let mut f = SensorFrame::zeroed();
        f.axis_count = 1;
        f.seq = k;
        f.t_sample_ns = k * 1_000_000;
        f.axes[0].y_m = z.y_m;
        f.axes[0].p_l_pa = z.p_l_pa;
        f.axes[0].v_e_v = z.v_e_v;
        let u = core.on_frame(&f, f.t_sample_ns).axes[0].u_v;
        core.end_cycle();
        rig.step(u);
        out.push(f);
    }
    out
}

/// One loop step on `f`, as the controller's loop makes it; the journal's events.
#[inline]
fn step(
    core: &mut ControllerCore,
    shared: &ParamShared,
    inst: &LoopInstruments,
    f: &SensorFrame,
) -> u32 {
    let t = f.t_sample_ns + 1000;
    core.on_frame(f, t);
    core.stamp_command(t + 1000);
    std::hint::black_box(core.fill_telemetry(t, t + 1000));
    if core.end_cycle() {
        std::hint::black_box(core.fill_status(inst, t + 2000));
    }
    shared.after_cycle(core);
    core.take_journal(t, false).map_or(0, |j| j.events)
}

#[test]
fn taking_a_change_and_running_its_ramp_and_crossfade_neither_allocates_nor_frees() {
    let cfg = common::closed_loop("rig.toml");
    let dir = common::root().join("config");
    let live = LiveConfig::new(&cfg, &dir.join("rig.toml"), &dir).unwrap();
    let n = 8000;
    let frames = frames(&cfg, n);
    let mut core = core_of(&cfg);
    let shared = ParamShared::default();
    let inst = LoopInstruments::new();
    // Running, on the sine from 6 s.
    let at = 6125;
    for f in &frames[..at] {
        step(&mut core, &shared, &inst, f);
    }
    assert_eq!(core.state(), ControllerState::Running);
    let p = live
        .prepare(
            &parse_assignments("controller.k_per_s=2000.0\nreference.parts[1].amplitude_m=0.03")
                .unwrap(),
        )
        .unwrap();
    assert!(p.change.reference.is_some() && p.change.axes_changed & 1 == 1);
    let handoff: Handoff<ParamOffer> = Handoff::new();
    handoff
        .offer(Box::new(ParamOffer {
            change: (*p.change).clone(),
            result: None,
        }))
        .unwrap_or_else(|_| panic!("the slot is empty"));
    let mut refused = (*p.change).clone();
    refused.base_version = 1;
    refused.reference = None;
    let (allocs, frees, (taken, ramp_at_take, events, outcome, refusal, left)) = counted(|| {
        // The cycle boundary: what ParamShared::take does with an offered box.
        shared.take(&mut core);
        let mut b = handoff.take().expect("offered");
        let r = core.take_change(&mut b.change);
        b.result = Some(r);
        handoff.give_back(b);
        let ramp_at_take = core.ramp_left();
        let mut events = 0;
        let mut outcome = None;
        let mut refusal = None;
        for (i, f) in frames[at..at + 1100].iter().enumerate() {
            events |= step(&mut core, &shared, &inst, f);
            outcome = outcome.or(core.take_param_outcome());
            if i == 10 {
                // Still ramping: refused, on the real-time thread too.
                refusal = Some(core.take_change(&mut refused));
            }
        }
        (r, ramp_at_take, events, outcome, refusal, core.ramp_left())
    });
    // Off the real-time thread: the box comes back with the old programme, freed here.
    let back = handoff.reclaim().expect("given back");
    assert_eq!(back.result, Some(Ok(1)));
    assert!(
        back.change.reference.is_some(),
        "the old programme, to drop here"
    );
    drop(back);
    println!("{allocs} allocations, {frees} frees while taking the change and 1100 cycles");
    assert_eq!(taken, Ok(1));
    assert!(
        ramp_at_take >= 1000,
        "a ramp and a crossfade: {ramp_at_take}"
    );
    assert!(events & JOURNAL_PARAMS != 0, "the journal saw the change");
    assert!(refusal.is_some_and(|r| r.is_err()), "{refusal:?}");
    assert_eq!(
        left, 0,
        "the crossfade (1000 samples) and the ramp ended in the window"
    );
    // ParamShared::after_cycle took the outcome (and reported it) after the first frame.
    assert!(outcome.is_none());
    assert_eq!(core.param_version(), 1);
    assert_eq!(allocs, 0, "allocations on the real-time path of a change");
    assert_eq!(frees, 0, "frees on the real-time path of a change");
}

#[test]
fn take_param_outcome_itself_neither_allocates_nor_frees() {
    let cfg = common::closed_loop("rig.toml");
    let dir = common::root().join("config");
    let live = LiveConfig::new(&cfg, &dir.join("rig.toml"), &dir).unwrap();
    let frames = frames(&cfg, 700);
    let mut core = core_of(&cfg);
    let inst = LoopInstruments::new();
    let shared = ParamShared::default();
    for f in &frames[..500] {
        step(&mut core, &shared, &inst, f);
    }
    let p = live
        .prepare(
            &parse_assignments("reference.parts[1].frequency_hz=0.6\ncontroller.eta_m_s3=350.0")
                .unwrap(),
        )
        .unwrap();
    let mut change = (*p.change).clone();
    let (allocs, frees, (r, outcome)) = counted(|| {
        let r = core.take_change(&mut change);
        let t = frames[500].t_sample_ns + 1000;
        core.on_frame(&frames[500], t);
        core.end_cycle();
        let o = core.take_param_outcome();
        for f in &frames[501..700] {
            core.on_frame(f, f.t_sample_ns);
            core.end_cycle();
            std::hint::black_box(core.take_param_outcome());
        }
        (r, o)
    });
    assert_eq!(r, Ok(1));
    let o = outcome.expect("the outcome of the first frame");
    assert_eq!((o.version, o.first_seq), (1, 500));
    assert!(change.reference.is_some(), "the old programme came back");
    assert_eq!((allocs, frees), (0, 0));
}

#[test]
fn a_scheduled_change_with_a_new_reference_neither_allocates_nor_frees() {
    let mut cfg = common::closed_loop("rig.toml");
    cfg.schedule = vec![ScheduledChange {
        at_s: 6.2,
        set: [
            ("controller.k_per_s".to_string(), toml::Value::Float(2000.0)),
            (
                "reference.parts[1].amplitude_m".to_string(),
                toml::Value::Float(0.03),
            ),
        ]
        .into_iter()
        .collect(),
    }];
    let frames = frames(&common::closed_loop("rig.toml"), 7500);
    let mut core = core_of(&cfg);
    let shared = ParamShared::default();
    let inst = LoopInstruments::new();
    for f in &frames[..6000] {
        step(&mut core, &shared, &inst, f);
    }
    assert_eq!(core.schedule_left(), 1);
    let (allocs, frees, ()) = counted(|| {
        for f in &frames[6000..7500] {
            shared.take(&mut core);
            step(&mut core, &shared, &inst, f);
        }
    });
    assert_eq!(core.schedule_left(), 0);
    assert_eq!(core.param_version(), 1);
    assert_eq!(core.ramp_left(), 0, "ramp and crossfade over");
    assert_eq!((allocs, frees), (0, 0), "allocations, frees");
}
