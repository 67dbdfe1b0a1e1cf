//! The per-cycle path never allocates and is pure: a counting global allocator over many
//! pipeline steps, and bit-identical outputs for identical inputs
//! (docs/design.md §5). Also P3's ANDO, Chen's NDO, BSMC, OBSMC and the
//! arms, and the pipeline with the adaptive NDO .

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

/// P3's maths over many steps on both arms: the ANDO (with its guard and backward
/// difference), Chen's NDO, BSMC, OBSMC and the arms' RK4 steps.
#[test]
fn the_ando_and_obsmc_steps_do_not_allocate() {
    use ehactl::control::obsmc::{Bsmc, JointReference, Obsmc, Switch};
    use ehactl::model::manipulator::{
        ArmPlant, Joint, JointMatrix, Manipulator, SingleLink, TwoLink,
    };
    use ehactl::observer::ando::{Ando, AndoInput, AndoParams, ChenNdo, SingularGuard};

    fn steps<const N: usize, A: Manipulator<N> + Copy>(arm: A, omega: f64, n: usize) -> f64 {
        let ts = 1e-3;
        let mut plant = ArmPlant::new(arm, Joint::<N>::zeros(), Joint::<N>::zeros(), ts, 1e-4);
        let params = AndoParams {
            eta_per_s: 10.0,
            mu_per_s: 5.0,
            guard: SingularGuard {
                det_min: 0.5,
                ..SingularGuard::default()
            },
        };
        let mut ando = Ando::<N>::new(params, JointMatrix::<N>::zeros());
        let mut ndo = ChenNdo::<N>::new(6.0);
        let lambda = Joint::<N>::from_element(10.0);
        let obsmc = Obsmc {
            lambda_per_s: lambda,
            gamma: 0.35,
            switch: Switch::Smooth(0.05),
        };
        let bsmc = Bsmc {
            lambda_per_s: lambda,
            rho0_nm: 8.0,
            switch: Switch::Sign,
        };
        let delta = Joint::<N>::from_element(0.2);
        let zero = Joint::<N>::zeros();
        let mut checksum = 0.0;
        for k in 0..n {
            let t = k as f64 * ts;
            let r = JointReference {
                theta_rad: Joint::<N>::from_element((omega * t).sin()),
                theta_dot_rad_s: Joint::<N>::from_element(omega * (omega * t).cos()),
                theta_ddot_rad_s2: Joint::<N>::from_element(-omega * omega * (omega * t).sin()),
            };
            let (q, w) = (*plant.theta_rad(), *plant.theta_dot_rad_s());
            let m = arm.mass_matrix(&q);
            let d_hat = ando.estimate(&m, &w);
            let jt = arm.payload_jt(&q, &w, plant.theta_ddot_rad_s2());
            let c = obsmc.torque(&arm, &q, &w, &r, &jt, &d_hat);
            checksum += bsmc.torque(&arm, &q, &w, &r).tau_nm.sum();
            let a = plant.acceleration_under(&c.tau_nm, &delta, &zero);
            let f = arm.f_term(&q, &w, &c.tau_nm);
            ando.update(
                &AndoInput {
                    m,
                    m_dot: arm.mass_matrix_dot(&q, &w),
                    theta_dot: w,
                    f,
                    jt: arm.payload_jt(&q, &w, &a),
                    jt_dot: None,
                },
                ts,
            );
            checksum += ndo.estimate(&w).sum();
            ndo.update(&w, &(m.try_inverse().unwrap() * f), ts);
            plant.step(&c.tau_nm, &delta, |s| {
                Joint::<N>::from_element(0.01 * s.sin())
            });
            checksum += d_hat.sum();
        }
        checksum
    }

    let _g = SERIAL.lock().unwrap();
    // One uncounted run first, as the other tests prepare their inputs: the other test
    // threads are then parked on SERIAL rather than starting up (and allocating) meanwhile.
    std::hint::black_box(steps::<2, _>(TwoLink::default(), 2.0, 10_000));
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    // P3's sin 2t on both joints crosses the singular Jᵀ (the guard's paths), and the single
    // link starts at the singular θ = 0.
    let a = steps::<2, _>(TwoLink::default(), 2.0, 10_000);
    let b = steps::<1, _>(SingleLink::default(), 1.0, 10_000);
    COUNTING.store(false, Ordering::SeqCst);
    assert!(a.is_finite() && b.is_finite(), "{a} {b}");
    assert_eq!(
        ALLOCATIONS.load(Ordering::SeqCst),
        0,
        "allocations in the P3 steps"
    );
}

/// The pipeline with `[controller.ndo] gain = "adaptive"` does not allocate either.
#[test]
fn the_pipeline_step_with_the_adaptive_ndo_does_not_allocate() {
    let _g = SERIAL.lock().unwrap();
    let (_, samples, reference) = recorded(5000);
    let cfg = common::closed_loop("rig.toml");
    let mut controller = cfg.controller_for(&cfg.variants()[0]);
    controller.ndo = ehactl::control::ndo::NdoGain::Adaptive {
        eta_per_s: 40.0,
        mu_per_s: 2.0,
    };
    let mut pipe = AxisPipeline::new(
        cfg.observer_params().unwrap(),
        controller,
        cfg.mapping,
        &samples[0],
    );
    let mut u = 0.0;
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    for (k, z) in samples.iter().enumerate() {
        let r = reference.at(k as f64 * 1e-3);
        u = pipe.step(z, &r, u).control.u_v;
    }
    COUNTING.store(false, Ordering::SeqCst);
    assert!(u.is_finite());
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0);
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
