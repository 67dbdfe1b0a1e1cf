//! The round-off sensitivity of a study's figures: the same study with the plant's initial
//! state moved by one ulp (each component up and down, then all of them together), and every
//! number of its `summary.json` reported with the range those runs give (`spread.json`).
//!
//! A closed loop sampled fast amplifies round-off: a last-bit change of the initial state
//! moves a figure as much as any change of the code's operation order would, so only the
//! digits a figure keeps across these runs are reproducible (the reproduction reports quote
//! figures to those digits). Deterministic; not real-time.

use serde::Serialize;
use serde_json::Value;

use crate::model::perturb::Perturbation;

/// The perturbations of a study of a plant with `dim` state components: `+1` and `−1` ulp on
/// each component, then on all of them.
pub fn one_ulp_set(dim: usize) -> Vec<Perturbation> {
    let mut v = Vec::with_capacity(2 * dim + 2);
    for i in 0..dim {
        for ulps in [1, -1] {
            v.push(Perturbation {
                ulps,
                index: Some(i),
            });
        }
    }
    for ulps in [1, -1] {
        v.push(Perturbation { ulps, index: None });
    }
    v
}

/// One figure across the runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FigureSpread {
    /// The unperturbed run's value.
    pub nominal: f64,
    /// The smallest over the unperturbed and the perturbed runs.
    pub min: f64,
    /// The largest.
    pub max: f64,
    /// `(max − min)/2/|nominal|` (0 when all are equal, NaN for a zero nominal that moved).
    pub rel_half_range: f64,
    /// The significant digits that survive: the most for which one unit of the last digit is
    /// at least the half-range (16 when nothing moved).
    pub digits: u32,
}

/// `spread.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// The perturbations run (besides the unperturbed run): `[ulps, index]`, index `null` for
    /// every component.
    pub perturbations: Vec<(i64, Option<usize>)>,
    /// Every finite number of `summary.json` by its path (`variants.ndo.sste`, arrays by
    /// index), the integers included.
    pub figures: std::collections::BTreeMap<String, FigureSpread>,
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, f64)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64()
                && x.is_finite()
            {
                out.push((prefix.to_string(), x));
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&key(&i.to_string()), x, out);
            }
        }
        Value::Object(m) => {
            for (k, x) in m {
                flatten(&key(k), x, out);
            }
        }
        _ => {}
    }
}

/// The spread of every number of `nominal` over `runs` (the summaries serialised as JSON; a
/// number missing from a run, or not finite there, leaves that run out of its figure).
pub fn spread<S: Serialize>(nominal: &S, runs: &[(Perturbation, S)]) -> Spread {
    let to_flat = |s: &S| {
        let mut out = Vec::new();
        flatten(
            "",
            &serde_json::to_value(s).unwrap_or(Value::Null),
            &mut out,
        );
        out
    };
    let mut figures: std::collections::BTreeMap<String, FigureSpread> = to_flat(nominal)
        .into_iter()
        .map(|(k, x)| {
            (
                k,
                FigureSpread {
                    nominal: x,
                    min: x,
                    max: x,
                    rel_half_range: 0.0,
                    digits: 16,
                },
            )
        })
        .collect();
    for (_, r) in runs {
        for (k, x) in to_flat(r) {
            if let Some(f) = figures.get_mut(&k) {
                f.min = f.min.min(x);
                f.max = f.max.max(x);
            }
        }
    }
    for f in figures.values_mut() {
        let half = 0.5 * (f.max - f.min);
        f.rel_half_range = if half == 0.0 {
            0.0
        } else {
            half / f.nominal.abs()
        };
        // The last digit kept is the smallest whose unit still covers the half-range:
        // `10^(e − d + 1) ≥ half` with `e = ⌊log₁₀|nominal|⌋`.
        f.digits = if half == 0.0 {
            16
        } else if f.nominal != 0.0 && half.is_finite() {
            (f.nominal.abs().log10().floor() + 1.0 - half.log10())
                .floor()
                .clamp(0.0, 16.0) as u32
        } else {
            0
        };
    }
    Spread {
        perturbations: runs.iter().map(|(p, _)| (p.ulps, p.index)).collect(),
        figures,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spread_is_the_range_over_the_runs_by_path() {
        let nominal = serde_json::json!({"a": {"x": 1.0, "n": 3}, "b": [2.0, 4.0]});
        let runs = [
            (
                Perturbation::NONE,
                serde_json::json!({"a": {"x": 1.02, "n": 3}, "b": [2.0, 4.0]}),
            ),
            (
                Perturbation::NONE,
                serde_json::json!({"a": {"x": 0.99, "n": 3}, "b": [2.0, 3.0]}),
            ),
        ];
        let s = spread(&nominal, &runs);
        let x = &s.figures["a.x"];
        assert_eq!((x.min, x.max), (0.99, 1.02));
        assert!((x.rel_half_range - 0.015).abs() < 1e-12);
        // 1.00 ± 0.015: the second digit's unit (0.1) covers it, the third's (0.01) does not.
        assert_eq!(x.digits, 2);
        assert_eq!(s.figures["a.n"].digits, 16);
        assert_eq!(s.figures["b.1"].min, 3.0);
        assert_eq!(one_ulp_set(2).len(), 6);
    }
}
