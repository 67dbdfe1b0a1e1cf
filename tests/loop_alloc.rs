//! The controller loop's own code allocates nothing : a counting
//! allocator on the loop's thread over 10,000 lockstep cycles against a real plant process.
//! iceoryx2 0.10 allocates once per loaned sample (an `Rc` for the sample's shared state,
//! notes/platform.md); those allocations are counted separately and must be exactly one per
//! loan, so anything more is ours.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::AtomicBool;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn counted() {
    // try_with: the thread-local may be gone during thread teardown.
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        counted();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        counted();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn the_loop_allocates_only_iceoryx2s_one_allocation_per_loan() {
    let dir = common::scratch("rt-alloc");
    let mut cfg = common::closed_loop("rig.toml");
    cfg.ipc.prefix = format!("ehactl-alloc-test-{}", std::process::id());
    cfg.realtime.mode = ehactl::config::realtime::Mode::Lockstep;
    cfg.realtime.controller.lock_memory = false;
    cfg.realtime.controller.hold_dma_latency = false;
    let cycles = 11_001u64;
    let mut controller = ehactl::process::controller::Controller::new(
        &cfg,
        &common::root().join("config"),
        cfg.realtime.mode,
        cycles as usize,
    )
    .unwrap();
    let ports = ehactl::process::controller::Controller::connect(&cfg.ipc).unwrap();
    let rig = common::root().join("config/rig.toml");
    let mut plant = std::process::Command::new(env!("CARGO_BIN_EXE_ehactl"))
        .args([
            "plant",
            "--mode",
            "lockstep",
            "--duration",
            "11s",
            "--prefix",
            &cfg.ipc.prefix,
            "--config",
        ])
        .arg(&rig)
        .arg("--out")
        .arg(dir.join("plant"))
        .current_dir(&dir)
        .spawn()
        .unwrap();
    let stop = AtomicBool::new(false);
    // Warm-up, not counted: the first cycles map the peer's shared memory (iceoryx2 connects
    // lazily on the first send/receive after a peer attaches, notes/platform.md).
    let warm = controller.run_with(&ports, &stop, 100).unwrap();
    COUNT.with(|c| c.set(0));
    COUNTING.with(|on| on.set(true));
    let result = controller.run_with(&ports, &stop, u64::MAX);
    COUNTING.with(|on| on.set(false));
    let allocations = COUNT.with(|c| c.get());
    controller.finish(&ports);
    let status = plant.wait().unwrap();
    let summary = result.unwrap();
    assert!(status.success());
    let cycles = summary.counters.cycles - warm.counters.cycles;
    let loans = summary.loans - warm.loans;
    println!("{cycles} counted cycles, {loans} loans, {allocations} allocations");
    assert!(cycles >= 10_000, "{:?}", summary.counters);
    assert_eq!(
        allocations, loans,
        "allocations on the loop's thread beyond iceoryx2's one per loaned sample"
    );
}
