//! The offline comparison on the presets: the paper's claims that reproduce, the tuned
//! preset, and determinism (docs/maths.md §1.9).

mod common;

use ehactl::sim::observers::{StateRms, run};

/// With P1's own gains (`p1-paper.toml`), the claims docs/maths.md §1.9 found reproducible hold:
/// A+HSMO's P_L error is below the manual HSMO's, and A+HSMO's gains grow more slowly over
/// the last half than AHSMO's.
#[test]
fn p1_paper_reproduces_the_claims_that_reproduce() {
    let cfg = common::preset("p1-paper.toml");
    let s = run(&cfg).summary;
    let (h, a, p) = (&s.observers.hsmo, &s.observers.ahsmo, &s.observers.aplus);
    let (ph, pp) = (h.rms_after_transient.p_l_pa, p.rms_after_transient.p_l_pa);
    println!(
        "P_L RMS: hsmo {ph:.4e}, ahsmo {:.4e}, aplus {pp:.4e}",
        a.rms_after_transient.p_l_pa
    );
    assert!(pp < ph, "A+HSMO P_L error {pp} not below HSMO's {ph}");
    let (sa, sp) = (
        a.gains.p_l.last_half_slope_per_s,
        p.gains.p_l.last_half_slope_per_s,
    );
    println!("P_L gain slope over the last half: ahsmo {sa:.4e}/s, aplus {sp:.4e}/s");
    assert!(sp < sa, "A+HSMO slope {sp} not below AHSMO's {sa}");
    // Every channel: A+HSMO's slope is at most AHSMO's.
    for (ga, gp) in [(a.gains.y, p.gains.y), (a.gains.v_e, p.gains.v_e)] {
        assert!(gp.last_half_slope_per_s <= ga.last_half_slope_per_s);
    }
}

fn states(r: &StateRms) -> [(&'static str, f64); 5] {
    [
        ("y", r.y_m),
        ("y_dot", r.y_dot_m_s),
        ("p_l", r.p_l_pa),
        ("v_e", r.v_e_v),
        ("v_e_dot", r.v_e_dot_v_s),
    ]
}

/// `p1-tuned.toml` beats `p1-paper.toml` on every state's RMS error for the A+HSMO.
#[test]
fn p1_tuned_beats_p1_paper_on_every_state_for_the_a_plus_hsmo() {
    let paper = run(&common::preset("p1-paper.toml"))
        .summary
        .observers
        .aplus;
    let tuned = run(&common::preset("p1-tuned.toml"))
        .summary
        .observers
        .aplus;
    for ((name, p), (_, t)) in states(&paper.rms_after_transient)
        .into_iter()
        .zip(states(&tuned.rms_after_transient))
    {
        println!("{name}: paper {p:.4e}, tuned {t:.4e}");
        assert!(t < p, "{name}: tuned {t} not below paper {p}");
    }
}

/// The same seed gives a bit-identical trace and summary; another seed gives another trace.
#[test]
fn the_same_seed_gives_a_bit_identical_trace() {
    let mut cfg = common::preset("p1-tuned.toml");
    cfg.run.duration_s = 3.0;
    cfg.run.transient_s = 0.5;
    let csv = |cfg: &ehactl::config::observers::ObserverStudyConfig| {
        let r = run(cfg);
        let mut out = Vec::new();
        r.trace.write_csv(&mut out).unwrap();
        (out, serde_json::to_string(&r.summary).unwrap())
    };
    let (a, sa) = csv(&cfg);
    let (b, sb) = csv(&cfg);
    assert!(a == b, "two runs with seed {} differ", cfg.run.seed);
    assert_eq!(sa, sb);
    cfg.run.seed += 1;
    let (c, _) = csv(&cfg);
    assert!(a != c, "a different seed gave the same trace");
    assert!(a.len() > 100_000);
}

/// The round-off sensitivity study (`--ulp-spread`): no perturbation is the plain run bit for
/// bit; one ulp on P2's chamber-1 pressure moves the 10 kHz closed loop's figures, within a
/// few per cent (the reports quote them to the digits that survive); the open-loop observer
/// study keeps its figures to 1e-12. Short horizons: the move of test 1 starts at 0.5 s.
#[test]
fn a_one_ulp_perturbation_moves_p2s_loop_a_little_and_the_observers_not_at_all() {
    use ehactl::sim::closed_loop::{Perturbation, run_perturbed};
    use ehactl::sim::spread::spread;
    let base = common::root().join("config");
    let mut cfg = common::closed_loop("p2-paper.toml");
    cfg.run.duration_s = 1.5;
    let a = ehactl::sim::closed_loop::run(&cfg, &base).unwrap().summary;
    let none = run_perturbed(&cfg, &base, Perturbation::NONE)
        .unwrap()
        .summary;
    // Debug strings: the P2 summary holds a NaN (no spool bias), and NaN ≠ NaN.
    assert_eq!(format!("{a:?}"), format!("{none:?}"));
    let p = Perturbation {
        ulps: 1,
        index: Some(2),
    };
    let b = run_perturbed(&cfg, &base, p).unwrap().summary;
    assert_ne!(
        format!("{a:?}"),
        format!("{b:?}"),
        "one ulp of p₁ changes the trajectory"
    );
    for ((n, x), (_, y)) in a.variants.0.iter().zip(&b.variants.0) {
        assert!(
            (y.sste / x.sste - 1.0).abs() < 0.2,
            "{n}: {} → {}",
            x.sste,
            y.sste
        );
        assert!(
            (y.ssci / x.ssci - 1.0).abs() < 0.01,
            "{n}: {} → {}",
            x.ssci,
            y.ssci
        );
    }
    let s = spread(&a, &[(p, b)]);
    let f = &s.figures["variants.conventional.sste"];
    assert!(f.min <= f.nominal && f.nominal <= f.max && f.digits < 16);

    let mut ocfg = common::preset("p1-tuned.toml");
    ocfg.run.duration_s = 3.0;
    let o = run(&ocfg).summary;
    for p in ehactl::sim::spread::one_ulp_set(9) {
        let q = ehactl::sim::observers::run_perturbed(&ocfg, p).summary;
        let s = spread(&o, &[(p, q)]);
        for (k, f) in &s.figures {
            assert!(
                f.max - f.min <= 2e-12 * f.nominal.abs(),
                "{k} moved by {:e} under {p:?}",
                f.rel_half_range
            );
        }
    }
}
