//! The fleet view's Zenoh side: every rig's status and telemetry subscribed, the current
//! status asked for at start (so a view started between two puts shows the rigs at once), and
//! the remote requests sent to one rig's gateway.

use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::fleet::table::Fleet;
use crate::gateway::keys::{self, Op};
use crate::gateway::payload::{RemoteAnswer, RemoteRequest};
use crate::rt;

/// Why the fleet view could not watch.
#[derive(Debug, thiserror::Error)]
#[error("Zenoh ({what}): {message}")]
pub struct WatchError {
    /// What was being done.
    pub what: &'static str,
    /// The cause.
    pub message: String,
}

/// Every rig's status and telemetry, as they come.
pub struct Watcher {
    status: Subscriber<FifoChannelHandler<Sample>>,
    telemetry: Subscriber<FifoChannelHandler<Sample>>,
    fleet: Fleet,
}

impl Watcher {
    /// Subscribe on `session`; a rig is stale after `stale_after` without a status.
    pub fn new(session: &zenoh::Session, stale_after: Duration) -> Result<Self, WatchError> {
        let sub = |key: &'static str, what| {
            session
                .declare_subscriber(key)
                .wait()
                .map_err(|e| WatchError {
                    what,
                    message: e.to_string(),
                })
        };
        Ok(Self {
            status: sub(keys::ALL_STATUS, "subscribing to the status")?,
            telemetry: sub(keys::ALL_TELEMETRY, "subscribing to the telemetry")?,
            fleet: Fleet::new(stale_after.as_nanos().min(u128::from(u64::MAX)) as u64),
        })
    }

    /// Ask every gateway for its rig's current status (answers within `timeout`).
    pub fn query(&mut self, session: &zenoh::Session, timeout: Duration) {
        let Ok(replies) = session.get(keys::ALL_STATUS).timeout(timeout).wait() else {
            return;
        };
        let deadline = Instant::now() + timeout + Duration::from_millis(100);
        while let Ok(Some(r)) = replies.recv_deadline(deadline) {
            if let Ok(s) = r.result() {
                self.status_sample(s);
            }
        }
    }

    fn status_sample(&mut self, s: &Sample) {
        if let Some(rig) = keys::rig_of(s.key_expr().as_str(), "status") {
            let rig = rig.to_owned();
            self.fleet
                .on_status(&rig, &s.payload().to_bytes(), rt::now_ns());
        }
    }

    /// Take what came, for `span` (at least once).
    pub fn pump(&mut self, span: Duration) {
        let deadline = Instant::now() + span;
        loop {
            let mut got = false;
            while let Ok(Some(s)) = self.status.try_recv() {
                self.status_sample(&s);
                got = true;
            }
            while let Ok(Some(s)) = self.telemetry.try_recv() {
                if let Some(rig) = keys::rig_of(s.key_expr().as_str(), "telemetry") {
                    self.fleet.on_telemetry(rig);
                }
                got = true;
            }
            if Instant::now() >= deadline {
                return;
            }
            if !got {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }

    /// The table.
    pub fn fleet(&self) -> &Fleet {
        &self.fleet
    }
}

/// Why a remote request did not come back accepted.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// No status of the rig was heard: its gateway is not reachable from here (or this
    /// peer could not authenticate to it).
    #[error(
        "rig `{rig}` not heard within {timeout_s} s (is its gateway reachable, and are this view's credentials valid there?)"
    )]
    NotHeard {
        /// The rig.
        rig: String,
        /// The wait.
        timeout_s: f64,
    },
    /// The rig is heard but its gateway gave no answer: its access control refused user
    /// `user` the request.
    #[error(
        "no answer from rig `{rig}` within {timeout_s} s: its gateway's access control does not let user `{user}` send `{op}`"
    )]
    NoAnswer {
        /// The rig.
        rig: String,
        /// The user.
        user: String,
        /// The request.
        op: &'static str,
        /// The wait.
        timeout_s: f64,
    },
    /// The gateway answered no: remote operation off, or the controller refused.
    #[error("rig `{}` refused `{}`: {}", .0.rig, .0.op, .0.message)]
    Refused(Box<RemoteAnswer>),
    /// Zenoh failed.
    #[error("Zenoh: {0}")]
    Zenoh(String),
}

/// Send `op` with `request` to `rig`'s gateway as `user`, after hearing the rig (each wait up
/// to `timeout`); the gateway's answer.
pub fn remote(
    session: &zenoh::Session,
    rig: &str,
    user: &str,
    op: Op,
    request: &RemoteRequest,
    timeout: Duration,
) -> Result<RemoteAnswer, RemoteError> {
    let z = |e: zenoh::Error| RemoteError::Zenoh(e.to_string());
    // A session just opened has no route yet: wait for the rig's status (subscribed, and
    // asked for) before the request, so that "no answer" means refused, not "not connected".
    let status = session
        .declare_subscriber(keys::status(rig))
        .wait()
        .map_err(z)?;
    let start = Instant::now();
    let mut heard = false;
    while !heard && start.elapsed() < timeout {
        if let Ok(replies) = session
            .get(keys::status(rig))
            .timeout(Duration::from_millis(300))
            .wait()
        {
            while let Ok(r) = replies.recv() {
                heard |= r.result().is_ok();
            }
        }
        heard |= matches!(status.recv_timeout(Duration::from_millis(100)), Ok(Some(_)));
    }
    if !heard {
        return Err(RemoteError::NotHeard {
            rig: rig.to_owned(),
            timeout_s: timeout.as_secs_f64(),
        });
    }
    let body = serde_json::to_vec(request).unwrap_or_default();
    let replies = session
        .get(keys::command(rig, user, op))
        .payload(body)
        .encoding(Encoding::APPLICATION_JSON)
        .timeout(timeout)
        .wait()
        .map_err(z)?;
    // The first reply is the answer (one gateway answers for its rig).
    if let Ok(r) = replies.recv() {
        return match r.result() {
            Ok(s) => serde_json::from_slice(&s.payload().to_bytes())
                .map_err(|e| RemoteError::Zenoh(format!("unreadable answer: {e}"))),
            Err(e) => {
                let answer: RemoteAnswer = serde_json::from_slice(&e.payload().to_bytes())
                    .unwrap_or_else(|_| RemoteAnswer {
                        rig: rig.to_owned(),
                        op: op.name().to_owned(),
                        user: user.to_owned(),
                        message: e.payload().try_to_string().unwrap_or_default().into_owned(),
                        ..RemoteAnswer::default()
                    });
                Err(RemoteError::Refused(Box::new(answer)))
            }
        };
    }
    Err(RemoteError::NoAnswer {
        rig: rig.to_owned(),
        user: user.to_owned(),
        op: op.name(),
        timeout_s: timeout.as_secs_f64(),
    })
}
