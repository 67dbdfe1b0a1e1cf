//! The key expressions of the lab network (`docs/fleet.md`, "Key expressions").
//!
//! Every rig lives under `lab/ehactl/<rig>/`:
//!
//! | key | what | how |
//! |---|---|---|
//! | `lab/ehactl/<rig>/status` | the controller's status, with the gateway's own fields | put on every change and at `status_hz`; a queryable answers the newest |
//! | `lab/ehactl/<rig>/telemetry` | one telemetry frame, decimated to `telemetry_hz` | put |
//! | `lab/ehactl/<rig>/params` | the parameter list (every key, value, unit, range, live) | queryable |
//! | `lab/ehactl/<rig>/recordings` | the newest recordings' file names | queryable |
//! | `lab/ehactl/<rig>/cmd/<user>/<op>` | a remote request (`stop`, `rearm`, `param`) of `<user>` | queryable; the access-control rules let user `<user>` alone query it |
//!
//! Putting the user name in the key lets the access-control rules of the gateway's Zenoh
//! config bind it to the user-password authentication: a peer authenticated as `alice` may
//! query `…/cmd/alice/**` and nothing else under `cmd`, so the gateway knows who asked from the
//! key it was asked on. Pure: strings only.

/// The root of every key.
pub const ROOT: &str = "lab/ehactl";

/// The longest rig or user name (bytes).
pub const MAX_NAME: usize = 64;

/// Why a rig or user name cannot be one chunk of a key expression.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// Empty.
    #[error("`{0}` must not be empty")]
    Empty(&'static str),
    /// Too long.
    #[error("`{what}` `{name}` is longer than {MAX_NAME} bytes")]
    TooLong {
        /// Rig or user.
        what: &'static str,
        /// The name.
        name: String,
    },
    /// A character that is not a letter, digit, `-`, `_` or `.`.
    #[error(
        "`{what}` `{name}`: only letters, digits, `-`, `_` and `.` (one chunk of a key expression)"
    )]
    Chars {
        /// Rig or user.
        what: &'static str,
        /// The name.
        name: String,
    },
}

/// `name` as one chunk of a key (`what` names it in the error): ASCII letters, digits, `-`,
/// `_`, `.`; no `/`, `*`, `$`, `?`, `#`.
pub fn check_name(what: &'static str, name: &str) -> Result<(), NameError> {
    if name.is_empty() {
        return Err(NameError::Empty(what));
    }
    if name.len() > MAX_NAME {
        return Err(NameError::TooLong {
            what,
            name: name.to_owned(),
        });
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(NameError::Chars {
            what,
            name: name.to_owned(),
        });
    }
    Ok(())
}

/// `lab/ehactl/<rig>/status`.
pub fn status(rig: &str) -> String {
    format!("{ROOT}/{rig}/status")
}

/// `lab/ehactl/<rig>/telemetry`.
pub fn telemetry(rig: &str) -> String {
    format!("{ROOT}/{rig}/telemetry")
}

/// `lab/ehactl/<rig>/params`.
pub fn params(rig: &str) -> String {
    format!("{ROOT}/{rig}/params")
}

/// `lab/ehactl/<rig>/recordings`.
pub fn recordings(rig: &str) -> String {
    format!("{ROOT}/{rig}/recordings")
}

/// Every rig's status: `lab/ehactl/*/status`.
pub const ALL_STATUS: &str = "lab/ehactl/*/status";

/// Every rig's telemetry: `lab/ehactl/*/telemetry`.
pub const ALL_TELEMETRY: &str = "lab/ehactl/*/telemetry";

/// The gateway's queryable for every remote request to `rig`: `lab/ehactl/<rig>/cmd/*/*`.
pub fn commands(rig: &str) -> String {
    format!("{ROOT}/{rig}/cmd/*/*")
}

/// A remote request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// SafeHold(operator_stop).
    Stop,
    /// Leave SafeHold.
    Rearm,
    /// A parameter change.
    Param,
}

impl Op {
    /// Its chunk in the key.
    pub fn name(self) -> &'static str {
        match self {
            Op::Stop => "stop",
            Op::Rearm => "rearm",
            Op::Param => "param",
        }
    }

    /// The op of a key chunk.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "stop" => Some(Op::Stop),
            "rearm" => Some(Op::Rearm),
            "param" => Some(Op::Param),
            _ => None,
        }
    }
}

/// `lab/ehactl/<rig>/cmd/<user>/<op>`.
pub fn command(rig: &str, user: &str, op: Op) -> String {
    format!("{ROOT}/{rig}/cmd/{user}/{}", op.name())
}

/// The rig of a key `lab/ehactl/<rig>/<leaf>` whose last chunk is `leaf`.
pub fn rig_of<'a>(key: &'a str, leaf: &str) -> Option<&'a str> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let rig = rest.strip_suffix(leaf)?.strip_suffix('/')?;
    (!rig.is_empty() && !rig.contains('/')).then_some(rig)
}

/// The user and op of a command key `lab/ehactl/<rig>/cmd/<user>/<op>` of `rig` (`None` for
/// another rig's, another shape, or an unknown op).
pub fn parse_command<'a>(rig: &str, key: &'a str) -> Option<(&'a str, Option<Op>)> {
    let rest = key
        .strip_prefix(ROOT)?
        .strip_prefix('/')?
        .strip_prefix(rig)?
        .strip_prefix("/cmd/")?;
    let (user, op) = rest.split_once('/')?;
    (!user.is_empty() && !op.contains('/')).then_some((user, Op::parse(op)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_their_parts() {
        assert_eq!(status("rig-a"), "lab/ehactl/rig-a/status");
        assert_eq!(rig_of("lab/ehactl/rig-a/status", "status"), Some("rig-a"));
        assert_eq!(rig_of("lab/ehactl/a/b/status", "status"), None);
        assert_eq!(rig_of("lab/other/a/status", "status"), None);
        assert_eq!(
            command("r1", "alice", Op::Stop),
            "lab/ehactl/r1/cmd/alice/stop"
        );
        assert_eq!(
            parse_command("r1", "lab/ehactl/r1/cmd/alice/stop"),
            Some(("alice", Some(Op::Stop)))
        );
        assert_eq!(
            parse_command("r1", "lab/ehactl/r1/cmd/alice/fly"),
            Some(("alice", None))
        );
        assert_eq!(parse_command("r2", "lab/ehactl/r1/cmd/alice/stop"), None);
    }

    #[test]
    fn names_are_one_plain_chunk() {
        assert!(check_name("--rig", "bench_3.left-A").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", "ü"] {
            assert!(check_name("--rig", bad).is_err(), "{bad}");
        }
        assert!(check_name("--rig", &"x".repeat(65)).is_err());
    }
}
