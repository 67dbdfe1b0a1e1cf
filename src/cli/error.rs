//! The CLI's one error type and its exit statuses.

use std::error::Error as StdError;

use crate::config::{EXIT_BAD_CONFIG, LoadError};

/// The exit statuses of `ehactl`, each with what it means (the `--help` text is made from
/// this table).
pub const EXIT_STATUSES: [(u8, &str); 12] = [
    (
        exit::SUCCESS,
        "success (check-rt: fit for `rt.strict = true`)",
    ),
    (
        exit::RUNTIME,
        "runtime failure (a service, a child process, a file, a signal handler)",
    ),
    (
        exit::UNFIT,
        "check-rt: a check is bad, a real-time setup step would fail",
    ),
    (
        exit::INPUT_TIMEOUT,
        "lockstep: a peer heard nothing within realtime.lockstep_timeout_s; outputs written",
    ),
    (
        exit::BAD_VERDICT,
        "the run ended but its verdict is bad; outputs written, summary.json says why",
    ),
    (
        exit::REFUSED,
        "param, fleet: the controller or a gateway refused the request; the reason is printed",
    ),
    (exit::USAGE, "usage error: bad arguments (EX_USAGE)"),
    (
        exit::BAD_DATA,
        "the input data is unusable: which rows and why are printed (EX_DATAERR)",
    ),
    (
        exit::BAD_CONFIG,
        "bad configuration: every error with file, line and key (EX_CONFIG)",
    ),
    (
        exit::SIGHUP,
        "interrupted by SIGHUP (128 + 1): children stopped, controller first; outputs written",
    ),
    (
        exit::SIGINT,
        "interrupted by SIGINT (128 + 2): children stopped, controller first; outputs written",
    ),
    (
        exit::SIGTERM,
        "interrupted by SIGTERM (128 + 15): children stopped, controller first; outputs written",
    ),
];

/// The exit statuses by name.
pub mod exit {
    /// Success.
    pub const SUCCESS: u8 = 0;
    /// A runtime failure.
    pub const RUNTIME: u8 = 1;
    /// `check-rt`: unfit for strict real-time mode.
    pub const UNFIT: u8 = crate::rt::check::EXIT_UNFIT_FOR_STRICT;
    /// A lockstep peer (controller or plant) heard nothing for its timeout (outputs written).
    pub const INPUT_TIMEOUT: u8 = crate::process::controller::EXIT_LOCKSTEP_TIMEOUT;
    /// `demo`, `soak`, `udp-demo`: the run ended, but its verdict is bad (outputs written).
    pub const BAD_VERDICT: u8 = 5;
    /// `param set` / `param get`: the controller refused the request (the reason printed).
    pub const REFUSED: u8 = 6;
    /// Bad arguments (`EX_USAGE` of sysexits.h).
    pub const USAGE: u8 = 64;
    /// Unusable input data, e.g. a replayed log's rows (`EX_DATAERR` of sysexits.h).
    pub const BAD_DATA: u8 = 65;
    /// A bad configuration (`EX_CONFIG` of sysexits.h).
    pub const BAD_CONFIG: u8 = super::EXIT_BAD_CONFIG as u8;
    /// An orchestrating command stopped by SIGHUP (128 + 1).
    pub const SIGHUP: u8 = 129;
    /// An orchestrating command stopped by SIGINT (128 + 2).
    pub const SIGINT: u8 = 130;
    /// An orchestrating command stopped by SIGTERM (128 + 15).
    pub const SIGTERM: u8 = 143;
}

/// The exit status of a command a stop signal ended: 128 + its number.
pub fn interrupted_status(signal: i32) -> u8 {
    u8::try_from(128 + signal).unwrap_or(exit::RUNTIME)
}

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A config file is missing, unreadable or invalid: exit [`exit::BAD_CONFIG`].
    #[error("bad configuration\n{0}")]
    BadConfig(#[from] LoadError),
    /// Arguments that parse but do not fit together: exit [`exit::USAGE`].
    #[error("{0}")]
    Usage(String),
    /// Input data that cannot be used (the message names the rows and why): exit
    /// [`exit::BAD_DATA`].
    #[error("{0}")]
    BadData(String),
    /// `check-rt` found a bad check (its report says which): exit [`exit::UNFIT`].
    #[error("not fit for `rt.strict = true`: {bad} check(s) bad")]
    Unfit {
        /// How many checks are bad.
        bad: usize,
    },
    /// A run that ended on its input timeout after writing its outputs: exit
    /// [`exit::INPUT_TIMEOUT`].
    #[error("{0}")]
    InputTimeout(String),
    /// A run that ended with a bad verdict after writing its outputs: exit
    /// [`exit::BAD_VERDICT`].
    #[error("{0}")]
    BadVerdict(String),
    /// The controller refused a parameter request: exit [`exit::REFUSED`].
    #[error("{0}")]
    Refused(String),
    /// An orchestrating command a stop signal ended after stopping its children and writing
    /// what there was: exit 128 + the signal's number ([`interrupted_status`]).
    #[error("{what}")]
    Interrupted {
        /// The signal's number.
        signal: i32,
        /// What was interrupted, and where the outputs are.
        what: String,
    },
    /// A runtime failure, with what was being done: exit [`exit::RUNTIME`].
    #[error("{context}")]
    Context {
        /// What was being done.
        context: String,
        /// The cause.
        #[source]
        source: Box<dyn StdError + Send + Sync>,
    },
    /// A runtime failure: exit [`exit::RUNTIME`].
    #[error(transparent)]
    Runtime(Box<dyn StdError + Send + Sync>),
}

impl CliError {
    /// The process exit status.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::BadConfig(_) => exit::BAD_CONFIG,
            CliError::Usage(_) => exit::USAGE,
            CliError::BadData(_) => exit::BAD_DATA,
            CliError::Unfit { .. } => exit::UNFIT,
            CliError::InputTimeout(_) => exit::INPUT_TIMEOUT,
            CliError::BadVerdict(_) => exit::BAD_VERDICT,
            CliError::Refused(_) => exit::REFUSED,
            CliError::Interrupted { signal, .. } => interrupted_status(*signal),
            CliError::Context { .. } | CliError::Runtime(_) => exit::RUNTIME,
        }
    }

    /// The message for stderr: this error and, for a runtime failure, each cause after a
    /// `: ` (a bad config's errors are complete as they are).
    pub fn report(&self) -> String {
        let mut s = format!("error: {self}");
        if !matches!(self, CliError::BadConfig(_)) {
            let mut cause = self.source();
            while let Some(c) = cause {
                s.push_str(&format!(": {c}"));
                cause = c.source();
            }
        }
        s
    }
}

/// Errors that become a [`CliError::Runtime`] by `?`.
macro_rules! runtime_errors {
    ($($t:ty),* $(,)?) => {$(
        impl From<$t> for CliError {
            fn from(e: $t) -> Self {
                CliError::Runtime(Box::new(e))
            }
        }
    )*};
}

runtime_errors!(
    std::io::Error,
    serde_json::Error,
    crate::bridge::fake_driver::FakeDriverError,
    crate::bridge::node::BridgeError,
    crate::orchestrate::demo::DemoError,
    crate::orchestrate::soak::SoakError,
    crate::process::controller::ControllerError,
    crate::process::operator::OperatorError,
    crate::process::param_client::ParamClientError,
    crate::process::plant::PlantError,
    crate::rt::check::CheckRtError,
);

impl From<crate::orchestrate::bench::BenchError> for CliError {
    fn from(e: crate::orchestrate::bench::BenchError) -> Self {
        match e {
            crate::orchestrate::bench::BenchError::Interrupted(signal) => CliError::Interrupted {
                signal,
                what: format!("bench: {e}"),
            },
            e => CliError::Runtime(Box::new(e)),
        }
    }
}

impl From<crate::orchestrate::udp_chain::ChainError> for CliError {
    fn from(e: crate::orchestrate::udp_chain::ChainError) -> Self {
        match e {
            crate::orchestrate::udp_chain::ChainError::Interrupted(signal) => {
                CliError::Interrupted {
                    signal,
                    what: format!("udp-demo: {e}"),
                }
            }
            e => CliError::Runtime(Box::new(e)),
        }
    }
}

/// `.context(…)` on any result: its error becomes a [`CliError::Context`].
pub trait Context<T> {
    /// Say what was being done when it failed.
    fn context(self, context: impl Into<String>) -> Result<T, CliError>;
}

impl<T, E: StdError + Send + Sync + 'static> Context<T> for Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T, CliError> {
        self.map_err(|e| CliError::Context {
            context: context.into(),
            source: Box::new(e),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_error_has_its_documented_status_and_a_runtime_one_its_causes() {
        let io = || std::io::Error::other("disk full");
        let e = Err::<(), _>(io()).context("writing out/x").unwrap_err();
        assert_eq!(e.exit_code(), 1);
        assert_eq!(e.report(), "error: writing out/x: disk full");
        assert_eq!(CliError::from(io()).report(), "error: disk full");
        assert_eq!(CliError::Usage("no".into()).exit_code(), 64);
        assert_eq!(CliError::Unfit { bad: 2 }.exit_code(), 3);
        let bad = CliError::from(LoadError::Read {
            path: "x.toml".into(),
            source: io(),
        });
        assert_eq!(bad.exit_code(), 78);
        assert_eq!(
            bad.report(),
            "error: bad configuration\ncannot read x.toml: disk full"
        );
        let codes: Vec<u8> = EXIT_STATUSES.iter().map(|(c, _)| *c).collect();
        assert_eq!(codes, [0, 1, 3, 4, 5, 6, 64, 65, 78, 129, 130, 143]);
        assert_eq!(CliError::BadData("x".into()).exit_code(), 65);
        assert_eq!(CliError::BadVerdict("x".into()).exit_code(), 5);
        for (sig, code) in crate::rt::STOP_SIGNALS.into_iter().zip([130, 143, 129]) {
            let e = CliError::Interrupted {
                signal: sig,
                what: "demo".into(),
            };
            assert_eq!(e.exit_code(), code);
            assert!(EXIT_STATUSES.iter().any(|(c, _)| *c == code));
        }
    }
}
