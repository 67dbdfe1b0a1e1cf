//! Tests of `ehactl check-rt`: parsing and judging on sample text (no system calls), and the
//! option checks of [`run`].

use super::*;
use crate::rt::setup::CAP_IPC_LOCK_BIT;

const STAT_KTHREAD: &str = "21 (migration/1) S 2 0 0 0 -1 69238848 0 0 0 0 0 3 0 0 -100 0 \
        1 0 3 0 0 18446744073709551615 0 0 0 0 0 0 0 2147483647 0 0 0 0 17 1 99 1 0 0 0 0 0 0 \
        0 0 0 0 0";
const STAT_USER_FIFO: &str = "4242 (my (odd) rt) S 1 4242 4242 0 -1 4194560 100 0 0 0 5 \
        2 0 0 -51 0 3 0 500 10000000 300 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 17 0 50 1 \
        0 0 0 0 0 0 0 0 0 0 0";
const STATUS: &str = "Name:\tcat\nUmask:\t0022\nCapEff:\t000001fffeffffff\n\
        Cpus_allowed:\t3\nCpus_allowed_list:\t0-1\nMems_allowed_list:\t0\n";

fn ok_trial() -> Result<String, String> {
    Ok("fine".to_owned())
}

#[test]
fn task_stat_is_parsed_from_the_last_parenthesis() {
    let k = parse_task_stat(STAT_KTHREAD).unwrap();
    assert_eq!(k.comm, "migration/1");
    assert_eq!((k.policy, k.rt_priority), (1, 99));
    assert_ne!(k.flags & PF_KTHREAD, 0);
    let u = parse_task_stat(STAT_USER_FIFO).unwrap();
    assert_eq!(u.comm, "my (odd) rt");
    assert_eq!((u.policy, u.rt_priority), (1, 50));
    assert_eq!(u.flags & PF_KTHREAD, 0);
    assert_eq!(parse_task_stat("12 (short) S 1 2"), None);
    assert_eq!(parse_task_stat(""), None);
}

#[test]
fn status_fields() {
    assert_eq!(parse_cpus_allowed(STATUS), Some(vec![0, 1]));
    assert_eq!(parse_cap_eff(STATUS), Some(0x1fffeffffff));
    assert_eq!(status_field(STATUS, "Cpus_allowed"), Some("3"));
    assert_eq!(status_field(STATUS, "Nope"), None);
}

#[test]
fn kernel_command_line() {
    let c = "BOOT_IMAGE=/vmlinuz root=/dev/sda1 isolcpus=managed_irq,domain,2-3 \
                 nohz_full=2-3 rcu_nocbs=2-3 quiet -- --init-arg rcu_nocbs=9";
    assert_eq!(
        cmdline_param(c, "rcu_nocbs"),
        Some("2-3"),
        "init args ignored"
    );
    assert_eq!(cmdline_param(c, "quiet"), Some(""));
    assert_eq!(cmdline_param(c, "irqaffinity"), None);
    assert_eq!(
        isolcpus_list(cmdline_param(c, "isolcpus").unwrap()),
        Some(vec![2, 3])
    );
    assert_eq!(
        cmdline_param("a=1 a=2", "a"),
        Some("2"),
        "the last one wins"
    );
}

#[test]
fn hex_masks_and_preempt_modes() {
    assert_eq!(parse_hex_mask("3\n"), Some(vec![0, 1]));
    assert_eq!(parse_hex_mask("1,00000000"), Some(vec![32]));
    assert_eq!(parse_hex_mask("a"), Some(vec![1, 3]));
    assert_eq!(parse_hex_mask("xyz"), None);
    assert_eq!(
        current_preempt_mode("none voluntary (full) lazy"),
        Some("full")
    );
    assert_eq!(current_preempt_mode("none voluntary full"), None);
    assert_eq!(
        preemption_model("#1 SMP PREEMPT_RT Debian 6.1.119-1"),
        "PREEMPT_RT"
    );
    assert_eq!(
        preemption_model("#1 SMP PREEMPT_DYNAMIC @0"),
        "PREEMPT_DYNAMIC"
    );
    assert_eq!(preemption_model("#1 SMP PREEMPT Tue Jan 1"), "PREEMPT");
    assert_eq!(preemption_model("#1 SMP Tue Jan 1"), "none or voluntary");
}

#[test]
fn preemption() {
    let rt = judge_preemption(
        Some("1"),
        Some("#1 SMP PREEMPT_RT"),
        Some("6.12.0-rt"),
        None,
    );
    assert_eq!(rt.verdict, Verdict::Ok);
    assert!(rt.value.starts_with("PREEMPT_RT"));
    let by_flag = judge_preemption(Some("1\n"), Some("#1 SMP"), None, None);
    assert_eq!(
        by_flag.verdict,
        Verdict::Ok,
        "/sys/kernel/realtime alone decides"
    );
    let dynamic = judge_preemption(
        None,
        Some("#1 SMP PREEMPT_DYNAMIC @0"),
        Some("6.18.0"),
        Some("none voluntary (full) lazy"),
    );
    assert_eq!(dynamic.verdict, Verdict::Warn);
    assert!(
        dynamic
            .value
            .contains("PREEMPT_DYNAMIC (current mode: full)"),
        "{}",
        dynamic.value
    );
    assert!(dynamic.reason.contains("PREEMPT_RT"));
}

#[test]
fn cpu_presence_and_affinity() {
    assert_eq!(
        judge_cpu(1, Some("0-3"), Some(&[0, 1, 2, 3])).verdict,
        Verdict::Ok
    );
    let missing = judge_cpu(7, Some("0-3"), Some(&[0, 1, 2, 3]));
    assert_eq!(missing.verdict, Verdict::Bad);
    assert!(missing.reason.contains("not online"));
    let masked = judge_cpu(1, Some("0-3"), Some(&[0]));
    assert_eq!(masked.verdict, Verdict::Bad);
    assert!(masked.reason.contains("affinity mask"));
    assert_eq!(
        judge_cpu(1, None, None).verdict,
        Verdict::Ok,
        "unknown is not bad"
    );
}

#[test]
fn isolation() {
    let full = judge_isolation(2, Some("2-3"), Some("2-3"), "rcu_nocbs=2-3");
    assert_eq!(full.verdict, Verdict::Ok, "{full:?}");
    let none = judge_isolation(1, Some(""), None, "quiet");
    assert_eq!(none.verdict, Verdict::Warn);
    assert!(
        none.reason.contains("isolcpus, nohz_full, rcu_nocbs"),
        "{}",
        none.reason
    );
    assert!(none.reason.contains("isolcpus=1 nohz_full=1 rcu_nocbs=1"));
    assert_eq!(none.value, "isolated none; nohz_full none; rcu_nocbs none");
    let from_cmdline = judge_isolation(2, None, Some("2"), "isolcpus=domain,2 rcu_nocbs=2");
    assert_eq!(from_cmdline.verdict, Verdict::Ok, "{from_cmdline:?}");
    let partial = judge_isolation(2, Some("2"), Some("(null)"), "");
    assert_eq!(partial.verdict, Verdict::Warn);
    assert!(
        partial.reason.contains("lacks nohz_full, rcu_nocbs"),
        "{}",
        partial.reason
    );
}

#[test]
fn irqs() {
    let irqs = [
        Irq {
            irq: 4,
            cpus: vec![0],
        },
        Irq {
            irq: 11,
            cpus: vec![1],
        },
    ];
    let w = judge_irqs(1, &irqs, Some("1"));
    assert_eq!(w.verdict, Verdict::Warn);
    assert!(
        w.value
            .starts_with("1 of 2 IRQs may be delivered to CPU 1 (11)"),
        "{}",
        w.value
    );
    let ok = judge_irqs(2, &irqs, Some("3"));
    assert_eq!(ok.verdict, Verdict::Ok, "{ok:?}");
    assert_eq!(
        judge_irqs(0, &[], Some("1")).verdict,
        Verdict::Warn,
        "new IRQs default to CPU 0"
    );
}

#[test]
fn governor_and_smt() {
    assert_eq!(
        judge_governor(1, Some("performance\n")).verdict,
        Verdict::Ok
    );
    assert_eq!(judge_governor(1, Some("powersave")).verdict, Verdict::Warn);
    let none = judge_governor(1, None);
    assert_eq!(
        (none.verdict, none.value.as_str()),
        (Verdict::Warn, "no cpufreq interface")
    );

    assert_eq!(judge_smt(1, Some("0"), None, &[]).verdict, Verdict::Ok);
    let shared = judge_smt(1, Some("1"), Some("1,5"), &[1]);
    assert_eq!(shared.verdict, Verdict::Warn);
    assert!(
        shared.value.contains("shares its core with 5"),
        "{}",
        shared.value
    );
    assert_eq!(
        judge_smt(1, Some("1"), Some("1,5"), &[1, 5]).verdict,
        Verdict::Ok
    );
    assert_eq!(judge_smt(1, Some("1"), Some("1"), &[]).verdict, Verdict::Ok);
    assert_eq!(judge_smt(1, None, None, &[]).verdict, Verdict::Warn);
}

#[test]
fn fifo_permission() {
    let user = Limit {
        soft: Some(0),
        hard: Some(0),
    };
    let denied = judge_fifo(80, Some(user), Some(0), 1000, &Err("EPERM".to_owned()));
    assert_eq!(denied.verdict, Verdict::Bad);
    assert!(
        denied
            .value
            .contains("RLIMIT_RTPRIO 0; CAP_SYS_NICE no; not root")
    );
    assert!(
        denied.reason.contains("LimitRTPRIO=80"),
        "{}",
        denied.reason
    );
    let granted = judge_fifo(
        80,
        Some(Limit {
            soft: Some(90),
            hard: Some(90),
        }),
        Some(0),
        1000,
        &ok_trial(),
    );
    assert_eq!(granted.verdict, Verdict::Ok);
    assert!(granted.reason.contains("RLIMIT_RTPRIO ≥ 80"));
    let root = judge_fifo(80, Some(user), Some(1 << CAP_SYS_NICE_BIT), 0, &ok_trial());
    assert_eq!(root.verdict, Verdict::Ok);
    assert!(root.value.contains("CAP_SYS_NICE yes; root"));
}

#[test]
fn memory_lock() {
    let finite = |n| {
        Some(Limit {
            soft: Some(n),
            hard: Some(n),
        })
    };
    let small = judge_mlock(finite(8 << 20), Some(0), &ok_trial());
    assert_eq!(small.verdict, Verdict::Bad, "{small:?}");
    assert!(
        small
            .value
            .starts_with("RLIMIT_MEMLOCK 8 MiB; CAP_IPC_LOCK no")
    );
    assert_eq!(
        judge_mlock(finite(8 << 20), Some(1 << CAP_IPC_LOCK_BIT), &ok_trial()).verdict,
        Verdict::Ok,
        "CAP_IPC_LOCK lifts the limit"
    );
    assert_eq!(
        judge_mlock(finite(4 << 30), Some(0), &ok_trial()).verdict,
        Verdict::Warn
    );
    let unlimited = Some(Limit {
        soft: None,
        hard: None,
    });
    assert_eq!(
        judge_mlock(unlimited, Some(0), &ok_trial()).verdict,
        Verdict::Ok
    );
    let failed = judge_mlock(unlimited, Some(0), &Err("ENOMEM".to_owned()));
    assert_eq!(failed.verdict, Verdict::Bad);
    assert!(failed.reason.contains("LimitMEMLOCK=infinity"));
}

#[test]
fn dma_throttling_clocksource() {
    assert_eq!(judge_dma_latency(&ok_trial()).verdict, Verdict::Ok);
    assert_eq!(
        judge_dma_latency(&Err("permission denied".to_owned())).verdict,
        Verdict::Bad
    );
    let t = judge_throttling(Some("950000\n"), Some("1000000\n"));
    assert_eq!(
        (t.verdict, t.value.as_str()),
        (Verdict::Ok, "950000 of every 1000000 µs")
    );
    assert_eq!(
        judge_throttling(Some("-1"), Some("1000000")).verdict,
        Verdict::Warn
    );
    assert_eq!(
        judge_throttling(Some("0"), Some("1000000")).verdict,
        Verdict::Bad
    );
    assert_eq!(
        judge_throttling(Some("500000"), Some("1000000")).verdict,
        Verdict::Warn
    );
    assert_eq!(judge_throttling(None, None).verdict, Verdict::Warn);
    assert_eq!(
        judge_clocksource(Some("tsc\n"), Some("tsc hpet")).verdict,
        Verdict::Ok
    );
    let kvm = judge_clocksource(Some("kvm-clock"), Some("kvm-clock tsc"));
    assert_eq!(kvm.verdict, Verdict::Warn);
    assert!(kvm.reason.contains("bare metal"));
    assert_eq!(judge_clocksource(Some("hpet"), None).verdict, Verdict::Warn);
}

#[test]
fn rt_threads() {
    let thread = |comm: &str, kernel: bool, prio: u32, allowed: Option<Vec<usize>>| RtThread {
        pid: 10,
        tid: 10,
        comm: comm.to_owned(),
        policy: 1,
        rt_priority: prio,
        kernel,
        allowed,
    };
    let kernel_only = [
        thread("migration/0", true, 99, Some(vec![0])),
        thread("migration/1", true, 99, Some(vec![1])),
    ];
    let c = judge_rt_threads(1, 80, &kernel_only);
    assert_eq!(c.verdict, Verdict::Ok);
    assert!(c.value.contains("0 user-space, 1 kernel"), "{}", c.value);
    assert!(c.value.contains("migration/1 (FIFO 99)"), "{}", c.value);
    let busy = [
        thread("audio", false, 85, Some(vec![0, 1])),
        thread("pinned-elsewhere", false, 90, Some(vec![0])),
        thread("unknown-mask", false, 10, None),
    ];
    let c = judge_rt_threads(1, 80, &busy);
    assert_eq!(c.verdict, Verdict::Warn);
    assert!(c.value.starts_with("2 user-space, 0 kernel"), "{}", c.value);
    assert!(c.value.contains("audio (pid 10, FIFO 85)"));
    assert!(!c.value.contains("pinned-elsewhere"));
    assert!(c.reason.contains("1 at priority ≥ 80"), "{}", c.reason);
}

/// A whole report from sample facts: a stock VM kernel that is fine for strict mode
/// except that nothing may hold the latency device.
#[test]
fn report_from_sample_facts() {
    let facts = Facts {
        realtime: None,
        kernel_version: Some("#1 SMP PREEMPT_DYNAMIC @0".into()),
        kernel_release: Some("6.18.0".into()),
        preempt_dynamic: None,
        cmdline: Some("console=ttyS0 quiet".into()),
        online: Some("0-1".into()),
        allowed: Some(vec![0, 1]),
        isolated: Some(String::new()),
        nohz_full: None,
        irqs: vec![Irq {
            irq: 4,
            cpus: vec![0],
        }],
        default_irq_affinity: Some("3".into()),
        governor: None,
        smt_active: Some("0".into()),
        thread_siblings: Some("1".into()),
        rlimit_rtprio: Some(Limit {
            soft: Some(0),
            hard: Some(0),
        }),
        rlimit_memlock: Some(Limit {
            soft: None,
            hard: None,
        }),
        cap_eff: Some(0),
        euid: 1000,
        fifo_trial: ok_trial(),
        mlock_trial: ok_trial(),
        dma_trial: Err("cannot open /dev/cpu_dma_latency: Permission denied".into()),
        rt_runtime_us: Some("950000".into()),
        rt_period_us: Some("1000000".into()),
        clocksource: Some("tsc".into()),
        available_clocksources: Some("tsc kvm-clock".into()),
        rt_threads: vec![],
    };
    let r = CheckReport::new(1, 80, judge(&facts, 1, 80));
    let names: Vec<&str> = r.checks.iter().map(|c| c.name).collect();
    assert_eq!(
        names,
        [
            "kernel_preemption",
            "cpu",
            "isolation",
            "irq_affinity",
            "cpu_governor",
            "smt",
            "sched_fifo",
            "memory_lock",
            "dma_latency",
            "rt_throttling",
            "clocksource",
            "rt_threads"
        ]
    );
    assert_eq!(
        r.counts,
        Counts {
            ok: 7,
            warn: 4,
            bad: 1
        }
    );
    assert!(!r.fit_for_strict);
    assert_eq!(r.exit_code(), EXIT_UNFIT_FOR_STRICT);
    let text = r.to_text();
    assert!(text.contains("  bad   dma_latency"), "{text}");
    assert!(text.contains("verdict: UNFIT for strict mode (1 bad, 4 warn, 7 ok); exit status 3"));
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["checks"][8]["verdict"], "bad");
    assert_eq!(json["fit_for_strict"], false);

    let fine = CheckReport::new(1, 80, vec![]);
    assert!(fine.fit_for_strict);
    assert_eq!(fine.exit_code(), 0);
}

#[test]
fn bad_options_are_refused_before_touching_anything() {
    assert_eq!(
        run(1, 0).unwrap_err(),
        CheckRtError::Options(RtConfigError::FifoPriority(0))
    );
    assert!(matches!(
        run(5000, 80),
        Err(CheckRtError::Options(RtConfigError::Cpu(5000)))
    ));
}
