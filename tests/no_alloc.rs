//! The per-cycle path never allocates and is pure: a counting global allocator over many
//! pipeline steps, and bit-identical outputs for identical inputs (issue 3 "Must show";
//! DESIGN §5 "the RT path never allocates").

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use ehactl::config::closed_loop::PlantConfig;
use ehactl::model::eha::Measurement;
use ehactl::model::p1::P1Rig;
use ehactl::pipeline::AxisPipeline;

/// Counts allocations made while `COUNTING` is set (on any thread; the test binary runs this
/// file's tests one after another through a lock).
struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Recorded rig samples and a reference, prepared before counting starts.
fn recorded(
    n: usize,
) -> (
    AxisPipeline,
    Vec<Measurement>,
    ehactl::control::reference::Reference,
) {
    let cfg = common::closed_loop("rig.toml");
    let PlantConfig::P1(p) = cfg.plant else {
        panic!("P1 rig")
    };
    let mut rig = P1Rig::new(p, cfg.run.sample_period_s, 5);
    let reference = cfg.reference.build(&common::root().join("config")).unwrap();
    let z0 = rig.measure();
    let mut pipe = AxisPipeline::new(
        cfg.observer_params().unwrap(),
        cfg.controller_for(&cfg.variants()[0]),
        cfg.mapping,
        &z0,
    );
    let mut samples = Vec::with_capacity(n);
    let mut z = z0;
    let mut u = 0.0;
    let mut probe = pipe;
    for k in 0..n {
        samples.push(z);
        let r = reference.at(k as f64 * cfg.run.sample_period_s);
        u = probe.step(&z, &r, u).control.u_v;
        rig.step(u);
        z = rig.measure();
    }
    // A NaN burst in the middle exercises the rejection path too.
    for s in &mut samples[n / 2..n / 2 + 5] {
        s.p_l_pa = f64::NAN;
    }
    pipe.reinit(&z0);
    (pipe, samples, reference)
}

#[test]
fn the_pipeline_step_does_not_allocate() {
    let _g = SERIAL.lock().unwrap();
    let n = 20_000;
    let (mut pipe, samples, reference) = recorded(n);
    let mut u = 0.0;
    let mut checksum = 0.0;
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for (k, z) in samples.iter().enumerate() {
        let r = reference.at(k as f64 * 1e-3);
        let tel = pipe.step(z, &r, u);
        u = tel.control.u_v;
        checksum += u;
    }
    COUNTING.store(false, Ordering::SeqCst);
    assert!(checksum.is_finite());
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations in {n} pipeline steps"
    );
}

#[test]
fn the_counting_allocator_does_count() {
    let _g = SERIAL.lock().unwrap();
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let v = std::hint::black_box(vec![1u8; 64]);
    COUNTING.store(false, Ordering::SeqCst);
    drop(v);
    assert!(ALLOCATIONS.load(Ordering::SeqCst) >= 1);
}

/// The same inputs give bit-identical outputs: two pipelines fed the same samples agree to the
/// bit on every intermediate.
#[test]
fn the_pipeline_step_is_pure() {
    let _g = SERIAL.lock().unwrap();
    let (a0, samples, reference) = recorded(5000);
    let (mut a, mut b) = (a0, a0);
    let (mut ua, mut ub) = (0.0, 0.0);
    for (k, z) in samples.iter().enumerate() {
        let r = reference.at(k as f64 * 1e-3);
        let ta = *a.step(z, &r, ua);
        let tb = *b.step(z, &r, ub);
        let bits = |t: &ehactl::pipeline::AxisTelemetry| {
            let c = t.control;
            [
                c.u_v, c.s, c.q, c.phi, c.d_hat, c.e_d, t.f_hat, t.g_model, t.x[0], t.x[1], t.x[2],
            ]
            .map(f64::to_bits)
        };
        assert_eq!(bits(&ta), bits(&tb), "sample {k}");
        assert_eq!(
            ta.observer.x_hat.map(f64::to_bits),
            tb.observer.x_hat.map(f64::to_bits)
        );
        ua = ta.control.u_v;
        ub = tb.control.u_v;
        assert!(ua.is_finite(), "sample {k}: non-finite command");
    }
}
