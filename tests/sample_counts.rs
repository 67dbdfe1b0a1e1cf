//! Timers count whole samples: a duration of `N` sample periods lasts exactly `N` samples at
//! 1, 4 and 10 kHz, and one that is not a whole number of periods lasts the nearest whole
//! number (`math::samples`: round to nearest, ties away from zero). Summing the period into a
//! float timer made the varying boundary layer's 20 ms dwell last 201 samples at 10 kHz.

use ehactl::control::reference::RefSample;
use ehactl::control::smc::BandSelector;
use ehactl::math::samples;
use ehactl::metrics::ConvergenceClock;

const RATES_HZ: [f64; 3] = [1000.0, 4000.0, 10000.0];
/// Durations as a config states them: decimal seconds, each a whole number of periods at
/// every rate above.
const DURATIONS_S: [f64; 7] = [0.001, 0.003, 0.01, 0.02, 0.05, 0.2, 1.7];

/// The sample at which the band selector, fed a new band from sample 1 on, takes it.
fn dwell_samples(dwell_s: f64, dt: f64) -> u64 {
    let eps = [0.15, 0.5];
    let mut b = BandSelector::default();
    assert_eq!(b.update(0.3, eps, dwell_s, dt), 1);
    for k in 1..=10_000_000u64 {
        if b.update(1.0, eps, dwell_s, dt) == 2 {
            return k;
        }
    }
    panic!("the band never changed");
}

#[test]
fn a_duration_of_n_periods_is_n_samples_at_every_rate() {
    for rate in RATES_HZ {
        let dt = 1.0 / rate;
        for d in DURATIONS_S {
            let n = (d * rate).round() as u64;
            assert_eq!(samples(d, dt), n, "{d} s at {rate} Hz");
        }
    }
    // The 10 kHz case of the float timer: 0.02 / 1e-4 is 200.00000000000003.
    assert_eq!(samples(0.02, 1e-4), 200);
    // Not a whole number of periods: the nearest, ties away from zero.
    assert_eq!(samples(0.0014, 1e-3), 1);
    assert_eq!(samples(0.0016, 1e-3), 2);
    assert_eq!(samples(0.000_375, 2.5e-4), 2);
    assert_eq!(samples(0.0, 1e-3), 0);
    assert_eq!(samples(-1.0, 1e-3), 0);
    assert_eq!(samples(f64::NAN, 1e-3), 0);
    assert_eq!(samples(f64::INFINITY, 1e-3), ehactl::math::MAX_SAMPLES);
}

#[test]
fn the_varying_layers_dwell_lasts_exactly_its_samples() {
    for rate in RATES_HZ {
        let dt = 1.0 / rate;
        for d in DURATIONS_S {
            let n = (d * rate).round() as u64;
            assert_eq!(dwell_samples(d, dt), n, "dwell {d} s at {rate} Hz");
        }
        // The config's 20 ms, P2's 10 kHz: 200 samples, not 201.
        assert_eq!(dwell_samples(0.02, 1e-4), 200);
        // A dwell of 0 or one period: the new band at once.
        assert_eq!(dwell_samples(0.0, dt), 1);
        assert_eq!(dwell_samples(dt, dt), 1);
    }
    // Between whole periods: 2.4 periods is 2 samples, 2.6 is 3.
    assert_eq!(dwell_samples(0.0024, 1e-3), 2);
    assert_eq!(dwell_samples(0.0026, 1e-3), 3);
}

#[test]
fn a_convergence_hold_of_n_periods_is_n_samples_at_every_rate() {
    for rate in RATES_HZ {
        let dt = 1.0 / rate;
        for d in DURATIONS_S {
            let n = samples(d, dt);
            // In tolerance from sample 7 for exactly n further samples, then out: converged
            // (at sample 7's time); one sample fewer: not.
            for (held, converges) in [(n, true), (n - 1, false)] {
                let mut c = ConvergenceClock::new(1.0, n);
                let t = |k: u64| k as f64 * dt;
                for k in 0..7 {
                    c.push(t(k), 2.0);
                }
                for k in 7..=7 + held {
                    c.push(t(k), 0.5);
                }
                c.push(t(8 + held), 2.0);
                assert_eq!(
                    c.converged_at(),
                    converges.then(|| t(7)),
                    "hold {d} s at {rate} Hz, {held} samples held"
                );
            }
        }
    }
}

#[test]
fn a_fading_offset_over_n_periods_ends_at_sample_n_exactly() {
    // The re-arm blend evaluated on whole samples: the offset at sample k of n is faded with
    // t = k·T_s over n·T_s (the same product at k = n, so τ is exactly 1 there).
    let base = RefSample::at_rest(0.01);
    for rate in RATES_HZ {
        let dt = 1.0 / rate;
        for d in DURATIONS_S {
            let n = samples(d, dt);
            let fade = n as f64 * dt;
            for k in 0..=n + 2 {
                let r = base.with_fading_offset(0.003, k as f64 * dt, fade);
                assert_eq!(r == base, k >= n, "{d} s at {rate} Hz, sample {k}");
            }
        }
    }
}
