//! Tests of [`super`]: the configuration, the setup's error paths (need no privilege), and
//! the real setup (skips what is not permitted).

use super::*;
use crate::rt::procfs::parse_cpu_list;
use crate::rt::{Tick, Ticker};

const P: u64 = 1_000_000; // 1 ms

// ---- Configuration ---------------------------------------------------------------------

#[test]
fn config_defaults_and_toml() {
    let d = RtConfig::default();
    assert_eq!(d.cpu, Some(1));
    assert_eq!(d.fifo_priority, Some(80));
    assert!(d.lock_memory && d.hold_dma_latency && !d.strict);
    assert_eq!(d.prefault_stack_bytes, 256 * 1024);
    assert_eq!(d.prefault_heap_bytes, 8 * 1024 * 1024);
    assert_eq!(d.validate(), Ok(()));

    let empty: RtConfig = toml::from_str("").unwrap();
    assert_eq!(empty, d);
    let c: RtConfig =
        toml::from_str("cpu = \"none\"\nfifo_priority = false\nstrict = true").unwrap();
    assert_eq!((c.cpu, c.fifo_priority, c.strict), (None, None, true));
    let c: RtConfig = toml::from_str("cpu = 0\nfifo_priority = 49").unwrap();
    assert_eq!((c.cpu, c.fifo_priority), (Some(0), Some(49)));

    // Round trips, also with None.
    for cfg in [
        d.clone(),
        RtConfig {
            cpu: None,
            fifo_priority: None,
            ..d.clone()
        },
    ] {
        let text = toml::to_string(&cfg).unwrap();
        assert_eq!(toml::from_str::<RtConfig>(&text).unwrap(), cfg, "{text}");
    }

    assert!(
        toml::from_str::<RtConfig>("cpus = 1").is_err(),
        "unknown key accepted"
    );
    assert!(toml::from_str::<RtConfig>("fifo_priority = 300").is_err());
    assert!(toml::from_str::<RtConfig>("cpu = -1").is_err());
    assert!(toml::from_str::<RtConfig>("cpu = \"first\"").is_err());
    assert!(toml::from_str::<RtConfig>("cpu = true").is_err());

    let bad = RtConfig {
        fifo_priority: Some(0),
        ..d.clone()
    };
    assert_eq!(bad.validate(), Err(RtConfigError::FifoPriority(0)));
    let bad = RtConfig {
        cpu: Some(4096),
        ..d
    };
    assert_eq!(bad.validate(), Err(RtConfigError::Cpu(4096)));
}

// ---- Setup: error paths (need no privilege) ------------------------------------------

/// Nothing: every step off.
fn nothing() -> RtConfig {
    RtConfig {
        cpu: None,
        fifo_priority: None,
        lock_memory: false,
        prefault_stack_bytes: 0,
        prefault_heap_bytes: 0,
        hold_dma_latency: false,
        strict: false,
    }
}

/// Run `f` on a fresh thread (its affinity and policy end with it).
fn on_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::spawn(f).join().unwrap()
}

#[test]
fn nothing_requested_is_all_ok() {
    let r = on_thread(|| setup_current_thread(&nothing()).unwrap());
    assert!(r.steps.is_empty() && r.all_ok() && r.warnings().is_empty());
    assert!(
        r.summary().starts_with("not pinned, SCHED_"),
        "{}",
        r.summary()
    );
    assert!(
        r.summary()
            .ends_with("memory not locked, DMA latency not held")
    );
}

#[test]
fn missing_cpu_is_reported_not_fatal() {
    let cfg = RtConfig {
        cpu: Some(999),
        ..nothing()
    };
    let r = on_thread(move || setup_current_thread(&cfg).unwrap());
    let s = r.step(step::AFFINITY).unwrap();
    assert!(!s.ok);
    assert!(s.detail.contains("CPU 999 does not exist"), "{}", s.detail);
    assert_eq!(r.pinned_cpu(), None);
    let w = r.warnings();
    assert_eq!(w.len(), 1);
    assert!(w[0].starts_with("rt: affinity failed: CPU 999"), "{}", w[0]);
    assert!(r.summary().contains("not pinned") && r.summary().contains("failed: affinity"));
}

#[test]
fn strict_returns_the_first_failure() {
    let cfg = RtConfig {
        cpu: Some(999),
        fifo_priority: Some(0),
        strict: true,
        ..nothing()
    };
    let e = on_thread(move || setup_current_thread(&cfg).unwrap_err());
    let RtError::Strict {
        step: failed_step,
        detail,
    } = &e;
    assert_eq!(*failed_step, step::AFFINITY);
    assert!(detail.contains("999"));
    assert!(
        e.to_string()
            .starts_with("real-time setup step `affinity` failed")
    );
}

#[test]
fn out_of_range_priority_is_a_failure_and_leaves_the_policy() {
    for prio in [0u8, 100, 255] {
        let cfg = RtConfig {
            fifo_priority: Some(prio),
            ..nothing()
        };
        let (r, before) = on_thread(move || {
            let before = policy_of_current_thread();
            (setup_current_thread(&cfg).unwrap(), before)
        });
        let s = r.step(step::SCHED_FIFO).unwrap();
        assert!(!s.ok && s.detail.contains("outside 1..=99"), "{}", s.detail);
        assert_eq!(r.policy(), (before.0.as_str(), before.1));
    }
}

#[test]
fn stack_prefault_checks_the_room_left() {
    let cfg = RtConfig {
        prefault_stack_bytes: 1024 * 1024,
        ..nothing()
    };
    let r = std::thread::Builder::new()
        .stack_size(256 * 1024)
        .spawn(move || setup_current_thread(&cfg).unwrap())
        .unwrap()
        .join()
        .unwrap();
    let s = r.step(step::PREFAULT_STACK).unwrap();
    assert!(
        !s.ok && s.detail.contains("larger stack_size"),
        "{}",
        s.detail
    );

    let cfg = RtConfig {
        prefault_stack_bytes: 256 * 1024,
        ..nothing()
    };
    let r = std::thread::Builder::new()
        .stack_size(1024 * 1024)
        .spawn(move || setup_current_thread(&cfg).unwrap())
        .unwrap()
        .join()
        .unwrap();
    assert!(r.all_ok(), "{:?}", r.steps);

    // The largest prefault the check allows must not overflow the stack.
    let r = std::thread::Builder::new()
        .stack_size(2 * 1024 * 1024)
        .spawn(|| {
            let left = stack_left_bytes().unwrap();
            let max = (left - STACK_RESERVE_BYTES) / 65 * 64 - 4096;
            let cfg = RtConfig {
                prefault_stack_bytes: max,
                ..nothing()
            };
            setup_current_thread(&cfg).unwrap()
        })
        .unwrap()
        .join()
        .unwrap();
    assert!(r.all_ok(), "{:?}", r.steps);
}

#[test]
fn heap_prefault_runs() {
    let cfg = RtConfig {
        prefault_heap_bytes: 1024 * 1024 + 123,
        ..nothing()
    };
    let r = on_thread(move || setup_current_thread(&cfg).unwrap());
    let s = r.step(step::PREFAULT_HEAP).unwrap();
    assert!(s.detail.contains("1.0 MiB"), "{}", s.detail);
    if cfg!(target_env = "gnu") {
        assert!(s.ok, "{}", s.detail);
    }
}

#[test]
fn helpers() {
    assert_eq!(parse_cpu_list("0-1\n"), Some(vec![0, 1]));
    assert_eq!(parse_cpu_list("0,2-4,7"), Some(vec![0, 2, 3, 4, 7]));
    assert_eq!(parse_cpu_list("x"), None);
    assert_eq!(fmt_cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
    assert_eq!(fmt_cpu_list(&[]), "none");
    assert_eq!(fmt_bytes(8 * 1024 * 1024), "8 MiB");
    assert_eq!(fmt_bytes(256 * 1024), "256 KiB");
    assert_eq!(fmt_bytes(1000), "1000 B");
    assert!(status_kib("VmSize:").is_some_and(|k| k > 0));
    assert!(DmaLatencyGuard::request_at(Path::new("/nonexistent/dma"), 0).is_err());
}

// ---- Setup: the real thing (skips what is not permitted) -----------------------------

/// The last CPU this thread may run on (CPU 1 on the 2-core VM).
fn some_allowed_cpu() -> usize {
    core_affinity::get_core_ids().unwrap().last().unwrap().id
}

#[test]
fn fifo_setup_in_a_spawned_thread() {
    let main_before = policy_of_current_thread();
    let cpu = some_allowed_cpu();
    let cfg = RtConfig {
        cpu: Some(cpu),
        fifo_priority: Some(80),
        prefault_stack_bytes: 64 * 1024,
        hold_dma_latency: true,
        ..nothing()
    };
    let (r, inside) = on_thread(move || {
        let r = setup_current_thread(&cfg).unwrap();
        (r, policy_of_current_thread())
    });
    println!("fifo_setup_in_a_spawned_thread: {}", r.summary());
    assert_eq!(r.pinned_cpu(), Some(cpu), "{:?}", r.steps);
    let fifo = r.step(step::SCHED_FIFO).unwrap();
    if fifo.ok {
        assert_eq!(inside, ("SCHED_FIFO".to_owned(), 80));
        assert_eq!(r.policy(), ("SCHED_FIFO", 80));
        assert!(
            r.summary()
                .starts_with(&format!("pinned to CPU {cpu}, SCHED_FIFO 80"))
        );
    } else {
        println!(
            "note: SCHED_FIFO not permitted here, skipped: {}",
            fifo.detail
        );
        assert_eq!(inside, main_before);
    }
    match r.dma_latency() {
        Some(g) => {
            assert_eq!(g.requested_us(), 0);
            assert_eq!(g.system_target_us(), Some(0));
        }
        None => println!("note: {}", r.warnings().join("; ")),
    }
    // The test thread itself never changed.
    assert_eq!(policy_of_current_thread(), main_before);
}

const CHILD_ENV: &str = "EHACTL_RT_SETUP_CHILD";

/// The full default setup, `mlockall` included, in a child process (`mlockall` and
/// malloc tuning are process-wide and permanent): re-runs this test binary on
/// [`child_full_setup`] only.
#[test]
fn full_setup_in_a_child_process() {
    let module = module_path!()
        .split_once("::")
        .map_or(module_path!(), |(_, m)| m);
    let out = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            &format!("{module}::child_full_setup"),
            "--exact",
            "--nocapture",
        ])
        .args(["--test-threads", "1"])
        .env(CHILD_ENV, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    assert!(
        out.status.success(),
        "child failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("child summary:"),
        "the child test did not run: {stdout}"
    );
}

/// Only does something when started by [`full_setup_in_a_child_process`].
#[test]
fn child_full_setup() {
    if std::env::var_os(CHILD_ENV).is_none() {
        return;
    }
    let cpu = some_allowed_cpu();
    let cfg = RtConfig {
        cpu: Some(cpu),
        ..RtConfig::default()
    };
    let r = std::thread::spawn(move || {
        let r = setup_current_thread(&cfg).unwrap();
        // A few real ticks under whatever policy we got (sleeps; never spins).
        let mut t = Ticker::aligned(P, 0).unwrap();
        let ticks: Vec<Tick> = (0..20).map(|_| t.wait()).collect();
        for w in ticks.windows(2) {
            assert_eq!(w[1].deadline_ns - w[0].deadline_ns, (1 + w[1].skipped) * P);
        }
        // Allocations after mlockall still work (the limit was checked).
        let v = vec![1u8; 32 * 1024 * 1024];
        assert_eq!(std::hint::black_box(&v)[12345], 1);
        r
    })
    .join()
    .unwrap();
    for s in &r.steps {
        println!("child step {}: ok={} {}", s.name, s.ok, s.detail);
    }
    for w in r.warnings() {
        println!("child warning: {w}");
    }
    println!("child summary: {}", r.summary());
    assert_eq!(r.pinned_cpu(), Some(cpu));
    assert!(r.step(step::PREFAULT_STACK).unwrap().ok);
    if r.memory_locked() {
        assert!(status_kib("VmLck:").is_some_and(|k| k > 0));
    }
}
