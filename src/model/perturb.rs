//! A perturbation of a plant's initial state by a whole number of ulps: the round-off
//! sensitivity study of the reproduction reports (`ehactl sim … --perturb-ulp N`).
//!
//! A closed loop sampled fast can amplify round-off: a change of the initial state in its last
//! bit moves the figures by as much as a change of the code's operation order would. Running
//! the same study with the initial state moved by ±1 ulp (one component at a time, or all at
//! once) and reading the spread of a figure tells how many of its digits are reproducible.
//! Pure: no I/O, no allocation.

/// Which initial-state components move, and by how many ulps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Perturbation {
    /// Ulps to move by: `+n` is `n` steps towards `+∞`, `−n` towards `−∞` (0: none, the
    /// run is bit for bit the unperturbed one).
    pub ulps: i64,
    /// The component (the plant's own state order, see its `perturb`), or `None` for all.
    pub index: Option<usize>,
}

impl Perturbation {
    /// No perturbation.
    pub const NONE: Self = Self {
        ulps: 0,
        index: None,
    };

    /// The same perturbation for the components that follow the first `n` (component `n`
    /// becomes 0; an index below `n` names none of them).
    pub fn after(&self, n: usize) -> Self {
        Self {
            index: self.index.map(|i| i.checked_sub(n).unwrap_or(usize::MAX)),
            ..*self
        }
    }

    /// Apply to the components of `x` this perturbation names (an index past the end moves
    /// nothing).
    pub fn apply(&self, x: &mut [f64]) {
        if self.ulps == 0 {
            return;
        }
        for (i, v) in x.iter_mut().enumerate() {
            if self.index.is_none_or(|j| j == i) {
                *v = step_ulps(*v, self.ulps);
            }
        }
    }
}

/// `x` moved by `n` ulps (`f64::next_up`/`next_down`, `|n|` times; zero steps to the smallest
/// subnormal, a non-finite `x` stays).
pub fn step_ulps(x: f64, n: i64) -> f64 {
    let mut v = x;
    for _ in 0..n.unsigned_abs() {
        v = if n > 0 { v.next_up() } else { v.next_down() };
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_ulp_is_the_neighbouring_float() {
        assert_eq!(step_ulps(1.0, 1), 1.0 + f64::EPSILON);
        assert_eq!(step_ulps(1.0, -1), 1.0 - f64::EPSILON / 2.0);
        assert_eq!(step_ulps(step_ulps(3e6, 2), -2), 3e6);
        let mut x = [1.0, 2.0, 3.0];
        Perturbation {
            ulps: 1,
            index: Some(1),
        }
        .apply(&mut x);
        assert_eq!(x, [1.0, 2.0_f64.next_up(), 3.0]);
        Perturbation::NONE.apply(&mut x);
        assert_eq!(x, [1.0, 2.0_f64.next_up(), 3.0]);
    }
}
