//! A client of a controller's parameter service (`ehactl param`, tests; docs/parameters.md):
//! one request, its responses collected and read.

use std::time::Duration;

use crate::ipc::IpcConfig;
use crate::ipc::param::{self, ParamCallError, ParamOpenError};
use crate::ipc::services::{self, NodeError};
use crate::ipc::wire::{NO_SAMPLE, ParamOp, ParamRefusal, ParamReply, ParamRequest};

/// Why a parameter request got no answer.
#[derive(Debug, thiserror::Error)]
pub enum ParamClientError {
    /// The iceoryx2 node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The service could not be opened.
    #[error(transparent)]
    Open(#[from] ParamOpenError),
    /// The call failed or timed out.
    #[error(transparent)]
    Call(#[from] ParamCallError),
    /// The responses cannot be read.
    #[error("unreadable response: {0}")]
    Response(String),
}

/// The controller's answer.
#[derive(Clone, Debug, PartialEq)]
pub struct Answer {
    /// `Accepted`, `Refused` or `Done`.
    pub kind: ParamReply,
    /// Why refused (`None` otherwise).
    pub refusal: ParamRefusal,
    /// The reason of a refusal.
    pub reason: Option<String>,
    /// The version in force after the request.
    pub version: u32,
    /// `set`: the first sample computed with the change ([`NO_SAMPLE`] if none yet).
    pub first_seq: u64,
    /// When that sample was taken \[ns\].
    pub t_first_ns: u64,
    /// When the request was sent \[ns\].
    pub t_request_ns: u64,
    /// `list`/`get`: one JSON object per parameter.
    pub entries: Vec<serde_json::Value>,
    /// `set`: the changes, `key: old → new`.
    pub changes: Vec<String>,
    /// The last response's text (JSON).
    pub text: String,
}

impl Answer {
    /// Request sent → first sample taken with the new set \[ns\] (`set`, same machine clock).
    pub fn latency_ns(&self) -> Option<u64> {
        (self.first_seq != NO_SAMPLE && self.t_first_ns > 0)
            .then(|| self.t_first_ns.saturating_sub(self.t_request_ns))
    }

    /// The answer as one JSON object.
    pub fn json(&self) -> serde_json::Value {
        serde_json::json!({
            "kind": format!("{:?}", self.kind).to_lowercase(),
            "refusal": self.refusal.name(),
            "reason": self.reason,
            "version": self.version,
            "first_seq": (self.first_seq != NO_SAMPLE).then_some(self.first_seq),
            "latency_ns": self.latency_ns(),
            "changes": serde_json::from_str::<serde_json::Value>(&self.text)
                .ok()
                .and_then(|v| v.get("changes").cloned()),
        })
    }
}

/// Who this process is, as recorded with a change: `user@host pid N`.
pub fn who() -> String {
    let user = std::env::var("USER")
        .or_else(|_| std::env::var("LOGNAME"))
        .unwrap_or_else(|_| "?".into());
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "?".into());
    format!("{user}@{host} pid {}", std::process::id())
}

/// One request of `op` with `text` to the controller on `ipc`'s prefix, waiting at most
/// `timeout` for its answer.
pub fn call(
    ipc: &IpcConfig,
    op: ParamOp,
    text: &str,
    timeout: Duration,
) -> Result<Answer, ParamClientError> {
    let node = services::create_node(ipc, "param-client")?;
    let client = param::param_client(&node, ipc)?;
    let t_request_ns = crate::rt::now_ns();
    let id = t_request_ns ^ (u64::from(std::process::id()) << 40);
    let req = ParamRequest::new(op, id, t_request_ns, &who(), text);
    let rs = param::call(&client, &req, timeout)?;
    let last = rs
        .last()
        .ok_or_else(|| ParamClientError::Response("no response".into()))?;
    let kind = ParamReply::from_u32(last.kind)
        .ok_or_else(|| ParamClientError::Response(format!("kind {}", last.kind)))?;
    let text = last.text().unwrap_or("").to_string();
    let mut entries = Vec::new();
    for r in &rs {
        if ParamReply::from_u32(r.kind) == Some(ParamReply::Entries) {
            for line in r.text().unwrap_or("").lines() {
                if let Ok(v) = serde_json::from_str(line) {
                    entries.push(v);
                }
            }
        }
    }
    let parsed: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let changes = parsed["changes"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|c| {
                    let key = match c["axis"].as_u64() {
                        Some(ax) => format!("{ax}.{}", c["key"].as_str().unwrap_or("")),
                        None => c["key"].as_str().unwrap_or("").to_string(),
                    };
                    format!(
                        "{key}: {} → {}",
                        c["old"].as_str().unwrap_or(""),
                        c["new"].as_str().unwrap_or("")
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(Answer {
        kind,
        refusal: ParamRefusal::from_u32(last.refusal).unwrap_or(ParamRefusal::Malformed),
        reason: parsed["reason"].as_str().map(String::from),
        version: last.version,
        first_seq: last.first_seq,
        t_first_ns: last.t_first_ns,
        t_request_ns,
        entries,
        changes,
        text,
    })
}
