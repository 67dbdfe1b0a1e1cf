//! The controller's parameter thread (docs/parameters.md): it serves `{prefix}/param`, checks
//! every change off the real-time thread ([`LiveConfig::prepare`]), hands the prepared set to
//! the loop through a [`Handoff`], waits for the loop to take it at a cycle boundary and for the
//! first frame computed with it, answers, and logs the change on `{prefix}/param_log`.
//!
//! Nothing here runs on the real-time path; the loop's side is two calls per cycle
//! ([`ParamShared::take`] at the cycle boundary, [`ParamShared::after_cycle`] after the answer).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::{Duration, Instant};

use crate::config::live::{LiveConfig, Prepared, Refused, parse_assignments};
use crate::ipc::IpcConfig;
use crate::ipc::param::{self, ParamActive};
use crate::ipc::services;
use crate::ipc::wire::{
    LAYOUT_VERSION, NO_SAMPLE, ParamLog, ParamOp, ParamRefusal, ParamReply, ParamRequest,
    ParamResponse, ParamSource,
};
use crate::rt::handoff::Handoff;

use super::core::{ChangeRefused, ControllerCore};
use crate::config::live::ParamChange;

/// How long the thread waits for the loop to take a change (it takes it at its next cycle
/// boundary; lockstep: at its next poll) before withdrawing it.
pub const TAKE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long it then waits for the first frame computed with the change before answering
/// without its `seq` (a loop with no input).
pub const FIRST_FRAME_TIMEOUT: Duration = Duration::from_secs(2);
/// The wait between polls of the service when idle.
const IDLE_POLL: Duration = Duration::from_micros(500);

/// A change on its way to the loop and back.
pub struct ParamOffer {
    /// The prepared change (after the loop: the old reference, if it changed).
    pub change: ParamChange,
    /// Set by the loop: the version it made active, or why not.
    pub result: Option<Result<u32, ChangeRefused>>,
}

/// What the loop and the parameter thread share.
pub struct ParamShared {
    handoff: Handoff<ParamOffer>,
    version: AtomicU32,
    schedule_left: AtomicU32,
    /// The loop's node and ports are up: the thread creates its own node only then, so the
    /// two never clean the iceoryx2 root of dead processes' leftovers at the same time.
    ready: AtomicBool,
}

impl Default for ParamShared {
    fn default() -> Self {
        Self {
            handoff: Handoff::new(),
            version: AtomicU32::new(0),
            schedule_left: AtomicU32::new(0),
            ready: AtomicBool::new(false),
        }
    }
}

impl ParamShared {
    /// The loop's ports are open (after `Controller::connect`); not real-time.
    pub fn set_ready(&self) {
        self.ready.store(true, Ordering::Release);
    }

    /// At the cycle boundary: give the core an offered change, if any, and hand the box back
    /// (no allocation, no free). Real-time path.
    #[inline]
    pub fn take(&self, core: &mut ControllerCore) {
        if let Some(mut b) = self.handoff.take() {
            b.result = Some(core.take_change(&mut b.change));
            self.handoff.give_back(b);
        }
    }

    /// After a cycle: report the first frame computed with a change, and the version in force.
    /// Real-time path.
    #[inline]
    pub fn after_cycle(&self, core: &mut ControllerCore) {
        if let Some(o) = core.take_param_outcome() {
            self.handoff
                .report(u64::from(o.version), o.first_seq, o.t_first_ns);
        }
        self.version.store(core.param_version(), Ordering::Relaxed);
        self.schedule_left
            .store(core.schedule_left() as u32, Ordering::Relaxed);
    }
}

/// The running parameter thread.
pub struct ParamThread {
    done: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl ParamThread {
    /// Stop serving and wait for the thread.
    pub fn stop(mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The set the thread starts from: the config's, or, with a `[[schedule]]`, the set it leaves
/// (live changes are refused until the loop has taken every scheduled one).
pub struct ParamStart {
    /// The set in force once the schedule is done.
    pub live: LiveConfig,
    /// Scheduled changes (taken by the loop itself).
    pub scheduled: u32,
    /// Each scheduled change's first sample and what it changes, for the change log.
    pub schedule_log: Vec<(u64, Vec<crate::config::live::ChangeEntry>)>,
    /// Scheduled changes logged so far.
    logged: u32,
}

impl ParamStart {
    /// The start of a controller loaded from `cfg` (`file`, relative paths from `base_dir`).
    pub fn for_config(
        cfg: &crate::config::closed_loop::ClosedLoopConfig,
        file: &std::path::Path,
        base_dir: &std::path::Path,
    ) -> Result<Self, String> {
        let live = LiveConfig::new(cfg, file, base_dir).map_err(|e| e.to_string())?;
        let entries = live
            .schedule_entries(&cfg.schedule)
            .map_err(|(k, m)| format!("{k}: {m}"))?;
        let (changes, live) = live
            .after_schedule(&cfg.schedule)
            .map_err(|(k, m)| format!("{k}: {m}"))?;
        Ok(Self {
            live,
            scheduled: changes.len() as u32,
            schedule_log: changes.iter().map(|c| c.at_seq).zip(entries).collect(),
            logged: 0,
        })
    }
}

/// Start the parameter thread on `ipc`'s prefix; it opens its own iceoryx2 node. Returns at
/// once; opening errors are printed by the thread (the loop runs without live parameters).
pub fn spawn(ipc: IpcConfig, start: ParamStart, shared: Arc<ParamShared>) -> ParamThread {
    let done = Arc::new(AtomicBool::new(false));
    let d = Arc::clone(&done);
    let handle = std::thread::Builder::new()
        .name("ehactl-params".into())
        .spawn(move || {
            if let Err(e) = serve(&ipc, start, &shared, &d) {
                eprintln!("controller: parameter service: {e}");
            }
        })
        .ok();
    ParamThread { done, handle }
}

fn serve(
    ipc: &IpcConfig,
    mut start: ParamStart,
    shared: &ParamShared,
    done: &AtomicBool,
) -> Result<(), String> {
    while !shared.ready.load(Ordering::Acquire) {
        if done.load(Ordering::Relaxed) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let node = services::create_node(ipc, "controller-params").map_err(|e| e.to_string())?;
    let server = param::param_server(&node, ipc).map_err(|e| e.to_string())?;
    let log = services::param_log_publisher(&node, ipc).map_err(|e| e.to_string())?;
    while !done.load(Ordering::Relaxed) {
        drop(shared.handoff.reclaim());
        log_scheduled(&mut start, shared, &log);
        match server.receive() {
            Ok(Some(active)) => {
                let responses = answer(&active, &mut start, shared, &log);
                param::respond(&active, &responses);
            }
            Ok(None) => std::thread::sleep(IDLE_POLL),
            Err(e) => {
                eprintln!("controller: parameter service: {e}");
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
    Ok(())
}

type LogPublisher =
    iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, ParamLog, ()>;

/// Log the scheduled changes the loop has taken (versions `1..=scheduled`, taken before any
/// live change: those are refused until the schedule is done).
fn log_scheduled(start: &mut ParamStart, shared: &ParamShared, log: &LogPublisher) {
    let version = shared.version.load(Ordering::Relaxed);
    while start.logged < start.scheduled && start.logged < version {
        let (at_seq, entries) = &start.schedule_log[start.logged as usize];
        start.logged += 1;
        let v = start.logged;
        let (tag, seq, t) = shared.handoff.reported();
        let (first_seq, t_first_ns) = if tag == u64::from(v) {
            (seq, t)
        } else {
            (*at_seq, 0)
        };
        let text = serde_json::json!({
            "version": v,
            "first_seq": first_seq,
            "changes": entries,
        })
        .to_string();
        let mut rec = ParamLog::new(ParamSource::Schedule, v, "config [[schedule]]", &text);
        rec.first_seq = first_seq;
        rec.t_first_ns = t_first_ns;
        if let Err(e) = services::send_copy(log, &rec) {
            eprintln!("controller: parameter log: {e}");
        }
    }
}

fn refused(id: u64, version: u32, r: &Refused) -> ParamResponse {
    let text = serde_json::json!({ "refusal": r.class.name(), "reason": r.reason }).to_string();
    let mut out = ParamResponse::new(ParamReply::Refused, id, &text);
    out.refusal = r.class as u32;
    out.version = version;
    out
}

/// JSON lines packed into responses of at most `PARAM_TEXT` bytes, then `Done`.
fn entries_responses(id: u64, version: u32, lines: &[String]) -> Vec<ParamResponse> {
    let cap = crate::wire::param::PARAM_TEXT;
    let mut out = Vec::new();
    let mut buf = String::new();
    for l in lines {
        if !buf.is_empty() && buf.len() + l.len() + 1 > cap {
            out.push(ParamResponse::new(ParamReply::Entries, id, &buf));
            buf.clear();
        }
        buf.push_str(l);
        buf.push('\n');
    }
    if !buf.is_empty() {
        out.push(ParamResponse::new(ParamReply::Entries, id, &buf));
    }
    let done = serde_json::json!({ "entries": lines.len(), "version": version }).to_string();
    out.push(ParamResponse::new(ParamReply::Done, id, &done));
    for (i, r) in out.iter_mut().enumerate() {
        r.part = i as u32;
        r.version = version;
    }
    out
}

fn lines_of(text: &str) -> Vec<String> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect()
}

fn answer(
    active: &ParamActive<iceoryx2::service::ipc::Service>,
    start: &mut ParamStart,
    shared: &ParamShared,
    log: &LogPublisher,
) -> Vec<ParamResponse> {
    let req: ParamRequest = *active.payload();
    let id = req.request_id;
    let version = shared.version.load(Ordering::Relaxed);
    let malformed = |reason: String| {
        vec![refused(
            id,
            version,
            &Refused {
                class: ParamRefusal::Malformed,
                reason,
            },
        )]
    };
    if req.layout_version != LAYOUT_VERSION {
        return malformed(format!(
            "layout version {}; this controller speaks {LAYOUT_VERSION}",
            req.layout_version
        ));
    }
    let Some(text) = req.text() else {
        return malformed("the text is not UTF-8 (or text_len is too long)".into());
    };
    match ParamOp::from_u32(req.op) {
        Some(ParamOp::List) => {
            let lines: Vec<String> = start
                .live
                .entries(&lines_of(text))
                .iter()
                .map(|e| serde_json::to_string(e).unwrap_or_default())
                .collect();
            entries_responses(id, version, &lines)
        }
        Some(ParamOp::Get) => match start.live.get(&lines_of(text)) {
            Ok(es) => {
                let lines: Vec<String> = es
                    .iter()
                    .map(|e| serde_json::to_string(e).unwrap_or_default())
                    .collect();
                entries_responses(id, version, &lines)
            }
            Err(r) => vec![refused(id, version, &r)],
        },
        Some(ParamOp::Set) => match set(&req, text, start, shared, log) {
            Ok(r) => vec![r],
            Err(r) => vec![refused(id, shared.version.load(Ordering::Relaxed), &r)],
        },
        None => malformed(format!("unknown operation {}", req.op)),
    }
}

fn state_forbids(reason: impl Into<String>) -> Refused {
    Refused {
        class: ParamRefusal::StateForbids,
        reason: reason.into(),
    }
}

fn set(
    req: &ParamRequest,
    text: &str,
    start: &mut ParamStart,
    shared: &ParamShared,
    log: &LogPublisher,
) -> Result<ParamResponse, Refused> {
    let asg = parse_assignments(text)?;
    let left = shared.schedule_left.load(Ordering::Relaxed);
    if left > 0 {
        return Err(state_forbids(format!(
            "the config's [[schedule]] has {left} change(s) still to come; live changes wait for it"
        )));
    }
    let version = shared.version.load(Ordering::Relaxed);
    if version != start.live.version() {
        return Err(state_forbids(format!(
            "the loop's parameter set is version {version}, this thread knows {}",
            start.live.version()
        )));
    }
    let prepared: Prepared = start.live.prepare(&asg)?;
    let offer = Box::new(ParamOffer {
        change: (*prepared.change).clone(),
        result: None,
    });
    drop(shared.handoff.reclaim());
    if shared.handoff.offer(offer).is_err() {
        return Err(state_forbids("another change is on its way to the loop"));
    }
    let t0 = Instant::now();
    let back = loop {
        if let Some(b) = shared.handoff.reclaim() {
            break b;
        }
        if t0.elapsed() > TAKE_TIMEOUT && shared.handoff.withdraw().is_some() {
            return Err(state_forbids(format!(
                "the loop did not take the change within {TAKE_TIMEOUT:?} (is it running?)"
            )));
        }
        std::thread::sleep(Duration::from_micros(50));
    };
    let new_version = match back.result {
        Some(Ok(v)) => v,
        Some(Err(e)) => return Err(state_forbids(e.to_string())),
        None => return Err(state_forbids("the loop gave the change back untaken")),
    };
    drop(back);
    let entries = prepared.entries.clone();
    start.live.commit(prepared, new_version);
    let t1 = Instant::now();
    let (first_seq, t_first_ns) = loop {
        let (tag, seq, t) = shared.handoff.reported();
        if tag == u64::from(new_version) {
            break (seq, t);
        }
        if t1.elapsed() > FIRST_FRAME_TIMEOUT {
            break (NO_SAMPLE, 0);
        }
        std::thread::sleep(Duration::from_micros(50));
    };
    let changes = serde_json::json!({
        "version": new_version,
        "first_seq": (first_seq != NO_SAMPLE).then_some(first_seq),
        "changes": entries,
    })
    .to_string();
    let who = req.who();
    let mut rec = ParamLog::new(ParamSource::Request, new_version, &who, &changes);
    rec.first_seq = first_seq;
    rec.t_request_ns = req.t_request_ns;
    rec.t_first_ns = t_first_ns;
    rec.request_id = req.request_id;
    if let Err(e) = services::send_copy(log, &rec) {
        eprintln!("controller: parameter log: {e}");
    }
    let mut r = ParamResponse::new(ParamReply::Accepted, req.request_id, &changes);
    r.version = new_version;
    r.first_seq = first_seq;
    r.t_first_ns = t_first_ns;
    Ok(r)
}
