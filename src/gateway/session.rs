//! Opening a Zenoh session from a config file (JSON5, Zenoh's own format; the examples are
//! in `config/zenoh/`), and what the gateway asks of a config before it forwards remote
//! requests. The one place, with the gateway's and the fleet view's shells, that opens Zenoh.

use std::path::{Path, PathBuf};

use zenoh::Wait;

/// Why a Zenoh config cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    /// The file is missing, unreadable or not a valid Zenoh config.
    #[error("{file}: {message}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Zenoh's message.
        message: String,
    },
    /// Remote operation asked for on a config without authentication and access control.
    #[error("{file}: key `{key}`: {message}")]
    Insecure {
        /// The file (or `(defaults)`).
        file: PathBuf,
        /// The key that is missing or off.
        key: &'static str,
        /// Why it is needed.
        message: String,
    },
}

/// Why the session could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("opening the Zenoh session: {0}")]
pub struct OpenError(pub String);

/// The config of `path` (Zenoh's defaults without one: peer mode, multicast scouting).
pub fn load(path: Option<&Path>) -> Result<zenoh::Config, ZenohConfigError> {
    match path {
        None => Ok(zenoh::Config::default()),
        Some(p) => {
            if let Err(e) = std::fs::metadata(p) {
                return Err(ZenohConfigError::Invalid {
                    file: p.to_path_buf(),
                    message: format!("cannot read: {e}"),
                });
            }
            zenoh::Config::from_file(p).map_err(|e| ZenohConfigError::Invalid {
                file: p.to_path_buf(),
                message: e.to_string(),
            })
        }
    }
}

/// A JSON value of the config at `key` (`null` when unset).
fn get(config: &zenoh::Config, key: &str) -> serde_json::Value {
    config
        .get_json(key)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// The user this config authenticates as (`transport/auth/usrpwd/user`), if any.
pub fn user(config: &zenoh::Config) -> Option<String> {
    get(config, "transport/auth/usrpwd/user")
        .as_str()
        .map(str::to_owned)
}

/// Remote requests are forwarded only by a gateway whose config authenticates every peer
/// (a user-password dictionary) and enables access control with `deny` by default.
pub fn check_secure(config: &zenoh::Config, file: Option<&Path>) -> Result<(), ZenohConfigError> {
    let file = file.map_or_else(|| PathBuf::from("(Zenoh defaults)"), Path::to_path_buf);
    let insecure = |key, message: &str| ZenohConfigError::Insecure {
        file: file.clone(),
        key,
        message: format!("{message}; remote operation needs it (docs/fleet.md, \"Security\")"),
    };
    if get(config, "transport/auth/usrpwd/dictionary_file").is_null() {
        return Err(insecure(
            "transport.auth.usrpwd.dictionary_file",
            "no user-password dictionary: peers are not authenticated",
        ));
    }
    if get(config, "access_control/enabled") != serde_json::Value::Bool(true) {
        return Err(insecure(
            "access_control.enabled",
            "access control is off: any peer could send a stop",
        ));
    }
    if get(config, "access_control/default_permission").as_str() != Some("deny") {
        return Err(insecure(
            "access_control.default_permission",
            "must be \"deny\": what no rule allows is refused",
        ));
    }
    Ok(())
}

/// Open a session on `config`.
pub fn open(config: zenoh::Config) -> Result<zenoh::Session, OpenError> {
    zenoh::open(config)
        .wait()
        .map_err(|e| OpenError(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_gateway_config_is_secure_and_the_defaults_are_not() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/zenoh");
        let gw = root.join("gateway.json5");
        let c = load(Some(&gw)).unwrap();
        check_secure(&c, Some(&gw)).unwrap();
        let e = check_secure(&zenoh::Config::default(), None).unwrap_err();
        assert!(e.to_string().contains("dictionary_file"), "{e}");
        let op = load(Some(&root.join("fleet-operator.json5"))).unwrap();
        assert_eq!(user(&op).as_deref(), Some("operator"));
        let missing = load(Some(&root.join("nope.json5"))).unwrap_err();
        assert!(missing.to_string().contains("nope.json5"), "{missing}");
    }
}
