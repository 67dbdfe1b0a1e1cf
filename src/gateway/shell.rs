//! `ehactl gateway`'s process: the controller's iceoryx2 services on one side, a Zenoh
//! session on the other (`docs/fleet.md`).
//!
//! Not real-time, and nothing of it reaches the controller's loop: it reads the status
//! service (latest value) and the telemetry service as a viewer (a small queue of its own:
//! a gateway that stalls or dies loses frames, the controller never waits for it), the
//! parameter service like `ehactl param`, and sends requests on the control service like
//! `ehactl stop`. One thread polls everything every [`POLL`] when nothing came.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde_json::json;
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::query::Query;

use crate::gateway::core::{StatusGate, newest};
use crate::gateway::keys::{self, Op};
use crate::gateway::payload::{
    GatewayFields, RemoteAnswer, RemoteRequest, param_who, parse_request, status_json,
    telemetry_json,
};
use crate::gateway::session;
use crate::ipc::IpcConfig;
use crate::ipc::services;
use crate::ipc::wire::{ParamOp, ParamReply, ParamRequest};
use crate::process::{operator, param_client};
use crate::record::channels::state_text;
use crate::rt;
use crate::wire::{ControlRequest, ControllerState, FaultCode, StatusFrame};

/// How long the gateway sleeps when nothing came.
pub const POLL: Duration = Duration::from_millis(5);

/// The queue of the gateway's telemetry viewer \[frames\] (0.128 s at 1 kHz).
pub const VIEWER_FRAMES: usize = 128;

/// How many recordings the `recordings` queryable names.
pub const RECENT_RECORDINGS: usize = 20;

/// What `ehactl gateway` is given.
#[derive(Clone, Debug)]
pub struct GatewaySettings {
    /// The controller's iceoryx2 settings.
    pub ipc: IpcConfig,
    /// The rig's name on the network.
    pub rig: String,
    /// Status puts at least this often \[Hz\] (and on every change).
    pub status_hz: f64,
    /// Telemetry puts at most this often, of sample time \[Hz\].
    pub telemetry_hz: f64,
    /// No status frame for this long and the controller is called silent \[s\].
    pub silent_after_s: f64,
    /// Forward remote requests.
    pub remote_ops: bool,
    /// How long a forwarded request waits for the controller.
    pub request_timeout: Duration,
    /// Where the recordings are (`*.mcap`), for the `recordings` queryable.
    pub record_dir: Option<PathBuf>,
}

/// Why the gateway stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    /// The Zenoh session or a declaration failed.
    #[error("Zenoh ({what}): {message}")]
    Zenoh {
        /// What was being done.
        what: &'static str,
        /// The cause.
        message: String,
    },
    /// iceoryx2 could not be set up or read.
    #[error("iceoryx2 ({what}): {message}")]
    Ipc {
        /// What was being done.
        what: &'static str,
        /// The cause.
        message: String,
    },
}

fn zerr(what: &'static str) -> impl FnOnce(zenoh::Error) -> GatewayError {
    move |e| GatewayError::Zenoh {
        what,
        message: e.to_string(),
    }
}

fn ierr<E: std::fmt::Display>(what: &'static str) -> impl FnOnce(E) -> GatewayError {
    move |e| GatewayError::Ipc {
        what,
        message: e.to_string(),
    }
}

/// What a gateway did, when it ends.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct GatewayReport {
    /// Status payloads put.
    pub status_puts: u64,
    /// Telemetry payloads put.
    pub telemetry_puts: u64,
    /// Payload bytes put (status and telemetry).
    pub bytes_put: u64,
    /// Queries answered (status, parameters, recordings).
    pub queries: u64,
    /// Remote requests the controller carried out.
    pub remote_accepted: u64,
    /// Remote requests refused (off, unreadable, or refused by the controller).
    pub remote_refused: u64,
    /// Seconds it ran.
    pub elapsed_s: f64,
}

/// Unix-epoch ns minus `CLOCK_MONOTONIC` ns, now.
fn epoch_offset_ns() -> i128 {
    let mono = rt::now_ns();
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - i128::from(mono)
}

fn unix_ns(offset: i128, mono_ns: u64) -> u64 {
    (i128::from(mono_ns) + offset).clamp(0, i128::from(u64::MAX)) as u64
}

/// Run the gateway on an open `zenoh` session until `stop` is set; `ready` is called once
/// everything is declared.
pub fn run(
    settings: &GatewaySettings,
    zenoh: &zenoh::Session,
    stop: &AtomicBool,
    ready: impl FnOnce(),
) -> Result<GatewayReport, GatewayError> {
    let rig = settings.rig.as_str();
    let offset = epoch_offset_ns();
    let started = rt::now_ns();
    let status_pub = zenoh
        .declare_publisher(keys::status(rig))
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(zerr("declaring the status publisher"))?;
    let telemetry_pub = zenoh
        .declare_publisher(keys::telemetry(rig))
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(zerr("declaring the telemetry publisher"))?;
    let status_q = zenoh
        .declare_queryable(keys::status(rig))
        .wait()
        .map_err(zerr("declaring the status queryable"))?;
    let params_q = zenoh
        .declare_queryable(keys::params(rig))
        .wait()
        .map_err(zerr("declaring the parameter queryable"))?;
    let recordings_q = zenoh
        .declare_queryable(keys::recordings(rig))
        .wait()
        .map_err(zerr("declaring the recordings queryable"))?;
    let command_q = zenoh
        .declare_queryable(keys::commands(rig))
        .wait()
        .map_err(zerr("declaring the request queryable"))?;

    let ipc = &settings.ipc;
    let node = services::create_node(ipc, &format!("gateway-{}", std::process::id()))
        .map_err(ierr("creating the node"))?;
    let status_sub =
        services::status_subscriber(&node, ipc).map_err(ierr("opening the status service"))?;
    let mut telemetry = None;
    let ns = |s: f64| (s * 1e9) as u64;
    let mut gate = StatusGate::new(ns(1.0 / settings.status_hz), ns(settings.silent_after_s));
    let telemetry_period_ns = ns(1.0 / settings.telemetry_hz);
    let mut last_telemetry: Option<u64> = None;
    let mut report = GatewayReport::default();
    let fields = |seq, seen, age_s, err| GatewayFields {
        rig: rig.to_owned(),
        prefix: ipc.prefix.clone(),
        gateway_seq: seq,
        t_unix_ns: unix_ns(offset, rt::now_ns()),
        controller_seen: seen,
        status_age_s: age_s,
        tracking_err_max_m: err,
        remote_ops: settings.remote_ops,
        telemetry_hz: settings.telemetry_hz,
    };
    ready();
    while !stop.load(Ordering::Relaxed) {
        let mut got = 0;
        let now = rt::now_ns();
        got += services::receive_each(&status_sub, |s| gate.on_frame(s, now))
            .map_err(ierr("reading status"))?;
        if telemetry.is_none() && gate.latest().is_some() {
            telemetry = Some(
                services::telemetry_viewer(&node, ipc, VIEWER_FRAMES)
                    .map_err(ierr("opening the telemetry service"))?,
            );
        }
        if let Some(sub) = &telemetry {
            let mut newest_frame = None;
            got += services::receive_each(sub, |t| {
                let due = last_telemetry
                    .is_none_or(|l| t.t_sample_ns.saturating_sub(l) >= telemetry_period_ns)
                    || t.t_sample_ns < last_telemetry.unwrap_or(0);
                if due {
                    last_telemetry = Some(t.t_sample_ns);
                    newest_frame = Some(telemetry_json(t, rig, unix_ns(offset, t.t_sample_ns)));
                }
            })
            .map_err(ierr("reading telemetry"))?;
            if let Some(bytes) = newest_frame {
                report.bytes_put += bytes.len() as u64;
                report.telemetry_puts += 1;
                telemetry_pub
                    .put(bytes)
                    .wait()
                    .map_err(zerr("putting telemetry"))?;
            }
        }
        if let Some(d) = gate.due(rt::now_ns()) {
            let bytes = status_json(
                d.frame.as_ref(),
                &fields(d.seq, d.seen, d.age_s, d.err_max_m),
            );
            report.bytes_put += bytes.len() as u64;
            report.status_puts += 1;
            status_pub
                .put(bytes)
                .wait()
                .map_err(zerr("putting the status"))?;
        }
        while let Ok(Some(q)) = status_q.try_recv() {
            got += 1;
            report.queries += 1;
            let bytes = status_json(
                gate.latest(),
                &fields(
                    gate.last_seq(),
                    gate.latest().is_some(),
                    None,
                    gate.latest()
                        .map(crate::gateway::payload::tracking_err_max_m),
                ),
            );
            reply(&q, keys::status(rig), bytes);
        }
        while let Ok(Some(q)) = params_q.try_recv() {
            got += 1;
            report.queries += 1;
            match param_client::call(ipc, ParamOp::List, "", settings.request_timeout) {
                Ok(a) => {
                    let body = json!({"rig": rig, "version": a.version, "entries": a.entries});
                    reply(&q, keys::params(rig), body.to_string().into_bytes());
                }
                Err(e) => reply_err(&q, json!({"rig": rig, "message": e.to_string()})),
            }
        }
        while let Ok(Some(q)) = recordings_q.try_recv() {
            got += 1;
            report.queries += 1;
            let body = json!({
                "rig": rig,
                "dir": settings.record_dir.as_ref().map(|d| d.display().to_string()),
                "files": recordings(settings.record_dir.as_deref()),
            });
            reply(&q, keys::recordings(rig), body.to_string().into_bytes());
        }
        while let Ok(Some(q)) = command_q.try_recv() {
            got += 1;
            let accepted = handle_request(settings, offset, &q);
            if accepted {
                report.remote_accepted += 1;
            } else {
                report.remote_refused += 1;
            }
        }
        if got == 0 {
            std::thread::sleep(POLL);
        }
    }
    report.elapsed_s = rt::now_ns().saturating_sub(started) as f64 / 1e9;
    Ok(report)
}

fn reply(q: &Query, key: String, bytes: Vec<u8>) {
    // A querier that went away is no error of the gateway's.
    let _ = q
        .reply(key, bytes)
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

fn reply_err(q: &Query, body: serde_json::Value) {
    let _ = q
        .reply_err(body.to_string().into_bytes())
        .encoding(Encoding::APPLICATION_JSON)
        .wait();
}

/// The `*.mcap` files of `dir` (recursively one level: a run folder's `record/`), newest first.
fn recordings(dir: Option<&std::path::Path>) -> serde_json::Value {
    let mut files = Vec::new();
    let Some(dir) = dir else {
        return json!([]);
    };
    let mut visit = |d: &std::path::Path, prefix: &str| -> Vec<PathBuf> {
        let mut sub = Vec::new();
        for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
            let p = e.path();
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                sub.push(p);
            } else if p.extension().is_some_and(|x| x == "mcap") {
                let t = m
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
                    .map_or(0.0, |d| d.as_secs_f64());
                let name = format!("{prefix}{}", e.file_name().to_string_lossy());
                files.push((name, t, m.len()));
            }
        }
        sub
    };
    for sub in visit(dir, "") {
        let prefix = format!("{}/", sub.file_name().unwrap_or_default().to_string_lossy());
        visit(&sub, &prefix);
    }
    json!(
        newest(files, RECENT_RECORDINGS)
            .into_iter()
            .map(|(name, t, bytes)| json!({"name": name, "modified_unix_s": t, "bytes": bytes}))
            .collect::<Vec<_>>()
    )
}

fn state_of(s: &StatusFrame) -> (Option<String>, Option<String>) {
    (
        ControllerState::from_u32(s.state).map(|x| state_text(x).to_owned()),
        FaultCode::from_u32(s.fault_code).map(|f| f.name().to_owned()),
    )
}

/// One remote request: logged (stderr, one JSON line before and one after), forwarded when
/// remote operation is on, answered. Returns whether the controller carried it out.
fn handle_request(settings: &GatewaySettings, offset: i128, q: &Query) -> bool {
    let rig = settings.rig.as_str();
    let key = q.key_expr().as_str().to_owned();
    let payload = q
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let Some((user, op)) = keys::parse_command(rig, &key) else {
        reply_err(
            q,
            json!({"rig": rig, "accepted": false, "message": format!("`{key}` is not a request key")}),
        );
        return false;
    };
    let user = user.to_owned();
    let request = parse_request(&payload);
    let who = request.as_ref().map(|r| r.who.clone()).unwrap_or_default();
    let op_name = op.map_or("unknown", Op::name);
    eprintln!(
        "{}",
        json!({"t_unix_ns": unix_ns(offset, rt::now_ns()), "rig": rig, "remote_request": op_name,
               "user": user, "who": who, "key": key})
    );
    let mut answer = RemoteAnswer {
        rig: rig.to_owned(),
        op: op_name.to_owned(),
        user: user.clone(),
        ..RemoteAnswer::default()
    };
    match (op, request) {
        (None, _) => answer.message = "unknown request (stop, rearm or param)".into(),
        (_, Err(e)) => answer.message = e,
        (Some(_), Ok(_)) if !settings.remote_ops => {
            answer.message =
                "remote operation is off on this gateway (started without --remote-ops)".into();
        }
        (Some(op @ (Op::Stop | Op::Rearm)), Ok(_)) => {
            let r = if op == Op::Stop {
                ControlRequest::Stop
            } else {
                ControlRequest::Rearm
            };
            match operator::request(
                &settings.ipc,
                r,
                &param_who(&user, &who),
                settings.request_timeout,
            ) {
                Ok(s) => {
                    answer.accepted = true;
                    (answer.state_name, answer.fault_name) = state_of(&s);
                    answer.param_version = Some(s.param_version);
                    answer.message = format!("{op_name} done");
                }
                Err(e) => answer.message = e.to_string(),
            }
        }
        (Some(Op::Param), Ok(req)) => param_set(settings, &user, &req, &mut answer),
    }
    eprintln!(
        "{}",
        json!({"t_unix_ns": unix_ns(offset, rt::now_ns()), "rig": rig, "remote_answer": answer})
    );
    let body = serde_json::to_vec(&answer).unwrap_or_default();
    if answer.accepted {
        reply(q, key, body);
    } else {
        let _ = q
            .reply_err(body)
            .encoding(Encoding::APPLICATION_JSON)
            .wait();
    }
    answer.accepted
}

/// A `param set` forwarded to the controller's parameter service, recorded there with `who`
/// = `zenoh:<user> <who>` (the controller's parameter log, the recording's `/ehactl/params`).
fn param_set(
    settings: &GatewaySettings,
    user: &str,
    req: &RemoteRequest,
    answer: &mut RemoteAnswer,
) {
    if req.assignments.is_empty() || req.assignments.iter().any(|a| !a.contains('=')) {
        answer.message = "expected `[axis.]key=value` assignments".into();
        return;
    }
    let ipc = &settings.ipc;
    let result = (|| -> Result<(ParamReply, u32, String), String> {
        let node = services::create_node(ipc, &format!("gateway-param-{}", std::process::id()))
            .map_err(|e| e.to_string())?;
        let client = crate::ipc::param::param_client(&node, ipc).map_err(|e| e.to_string())?;
        let t = rt::now_ns();
        let id = t ^ (u64::from(std::process::id()) << 40);
        let who = param_who(user, &req.who);
        let r = ParamRequest::new(ParamOp::Set, id, t, &who, &req.assignments.join("\n"));
        let rs = crate::ipc::param::call(&client, &r, settings.request_timeout)
            .map_err(|e| e.to_string())?;
        let last = rs.last().ok_or("no response")?;
        let kind = ParamReply::from_u32(last.kind).ok_or("unreadable response")?;
        Ok((kind, last.version, last.text().unwrap_or("").to_owned()))
    })();
    match result {
        Ok((ParamReply::Accepted, version, text)) => {
            answer.accepted = true;
            answer.param_version = Some(version);
            answer.message = text;
        }
        Ok((_, version, text)) => {
            answer.param_version = Some(version);
            answer.message = text;
        }
        Err(e) => answer.message = e,
    }
    if let Ok(s) = operator::read_status(ipc, Duration::from_millis(500)) {
        (answer.state_name, answer.fault_name) = state_of(&s);
    }
}

/// Open the session of `config` (see [`session::open`]).
pub fn open(config: zenoh::Config) -> Result<zenoh::Session, GatewayError> {
    session::open(config).map_err(|e| GatewayError::Zenoh {
        what: "opening the session",
        message: e.0,
    })
}
