//! Which kind of config a TOML file is, told by its sections before it is parsed (for
//! `ehactl check-config`, which takes any of them).

/// The kinds of config file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigKind {
    /// An observer study ([`super::observers::ObserverStudyConfig`], e.g. `p1-tuned.toml`).
    ObserverStudy,
    /// A closed loop: the offline study and the real-time processes
    /// ([`super::closed_loop::ClosedLoopConfig`], e.g. `rig.toml`).
    ClosedLoop,
    /// P3's manipulator study ([`super::manipulator::ManipulatorConfig`]).
    Manipulator,
}

/// The kind of the config in `src`: a manipulator when a line says `kind = "two_link"` or
/// `kind = "single_link"`, a closed loop when a `[controller…]` section opens, else an
/// observer study.
pub fn kind_of(src: &str) -> ConfigKind {
    let manipulator = src.lines().any(|l| {
        let l = l.split('#').next().unwrap_or("").replace(' ', "");
        l == "kind=\"two_link\"" || l == "kind=\"single_link\""
    });
    let closed_loop = src
        .lines()
        .any(|l| l.trim_start().starts_with("[controller"));
    if manipulator {
        ConfigKind::Manipulator
    } else if closed_loop {
        ConfigKind::ClosedLoop
    } else {
        ConfigKind::ObserverStudy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kind_is_told_by_the_sections() {
        assert_eq!(
            kind_of("[plant]\nkind = \"two_link\" # P3\n"),
            ConfigKind::Manipulator
        );
        assert_eq!(kind_of("[plant]\n[controller]\n"), ConfigKind::ClosedLoop);
        assert_eq!(kind_of("  [controller.gains]\n"), ConfigKind::ClosedLoop);
        assert_eq!(kind_of("[plant]\n[observer]\n"), ConfigKind::ObserverStudy);
        assert_eq!(
            kind_of("# kind = \"two_link\"\n"),
            ConfigKind::ObserverStudy
        );
    }
}
