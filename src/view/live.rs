//! `ehactl view`'s process: a run's iceoryx2 services, as the recording's channels, served
//! live by a [`LiveServer`].
//!
//! Not real-time: one thread polls the subscribers (every [`POLL`] when nothing came),
//! converts each frame with [`record::channels`](crate::record::channels) into the channel's
//! JSON, and publishes it; the server decimates and serves. The view first waits for the
//! controller's status service to show a frame, and opens the journal, telemetry and plant
//! services only then, as a viewer (a small queue of its own, the service as the run created
//! it): a view started before the run never creates those services with its small buffers.
//!
//! The telemetry channel's JSON carries `param_version` and `param_changes` beside `axes` (so
//! a panel plots the parameter version with the signals), the status channel's carries
//! `param_version`, `param_changes` and `param_ramp_left`, and `/ehactl/params` gets every
//! change taken from `{prefix}/param_log` (opened with the run's QoS; its history gives a late
//! view the last changes).
//!
//! Log times (the `messageData` timestamps) are Unix-epoch \[ns\], like a recording's: the
//! frames' `CLOCK_MONOTONIC` instants plus the offset between the two clocks taken at start.
//! Each message's instant is its sample's when it has one (telemetry, plant, a cycle that
//! took a frame), else its own (a cycle without a frame: its wake-up; status: its instant).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Serialize;

use super::protocol::{Channel, ServerInfo};
use super::server::{BindError, LiveServer, Options, Stats};
use crate::ipc::services::{self, IpcConfig};
use crate::record::channels::{
    CHANNELS, CYCLE, CycleMsg, EVENTS, EventMsg, PARAMS, PLANT, ParamsMsg, PlantMsg, STATUS,
    StatusMsg, TELEMETRY, TelemetryMsg,
};
use crate::rt;
use crate::wire::{JOURNAL_FRAME, StatusFrame};

/// How long the view sleeps when no frame came.
pub const POLL: Duration = Duration::from_millis(5);

/// The queue of each of the view's subscribers \[frames\] (0.128 s at 1 kHz: the view polls
/// every 5 ms; what a stalled view misses is overwritten, the run never waits for it).
pub const VIEWER_FRAMES: usize = 128;

/// What `ehactl view` is given.
#[derive(Clone, Debug)]
pub struct ViewSettings {
    /// The run's iceoryx2 settings (prefix, root).
    pub ipc: IpcConfig,
    /// Where to listen.
    pub listen: SocketAddr,
    /// Messages per second of message time, per channel \[Hz\].
    pub rate_hz: f64,
    /// Clients served at once.
    pub max_clients: usize,
}

/// Why the view could not run.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// The WebSocket server could not start.
    #[error("the live view's server: {0}")]
    Bind(#[from] BindError),
    /// iceoryx2 could not be set up or read.
    #[error("iceoryx2 ({what}): {message}")]
    Ipc {
        /// What was being done.
        what: &'static str,
        /// The cause.
        message: String,
    },
}

fn ipc_err(what: &'static str) -> impl FnOnce(String) -> ViewError {
    move |message| ViewError::Ipc { what, message }
}

/// What a view did, when it ends.
#[derive(Clone, Copy, Debug, Default)]
pub struct ViewReport {
    /// Frames converted and published, per channel (the [`CHANNELS`] order).
    pub published: [u64; CHANNELS.len()],
    /// The server's counters.
    pub stats: Stats,
}

/// The channels of [`CHANNELS`] as the server advertises them.
pub fn live_channels() -> Vec<Channel> {
    CHANNELS
        .iter()
        .map(|c| Channel {
            topic: c.topic.to_owned(),
            schema_name: c.schema_name.to_owned(),
            schema: (c.schema)().to_string(),
        })
        .collect()
}

/// Unix-epoch ns minus `CLOCK_MONOTONIC` ns, now (the monotonic clock read on both sides
/// of the wall clock, their mean taken).
fn epoch_offset_ns() -> i128 {
    let before = rt::now_ns();
    let wall = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    let after = rt::now_ns();
    wall - (i128::from(before) + i128::from(after)) / 2
}

/// Serves the run on `settings.ipc` until `stop` is set; `listening` is told the address
/// first (port 0 gets a free port).
pub fn serve(
    settings: &ViewSettings,
    stop: &AtomicBool,
    listening: impl FnOnce(SocketAddr),
) -> Result<ViewReport, ViewError> {
    let offset = epoch_offset_ns();
    let mut options = Options::new(settings.rate_hz);
    options.max_clients = settings.max_clients;
    options.info = ServerInfo {
        name: format!("ehactl {} live view", env!("CARGO_PKG_VERSION")),
        metadata: BTreeMap::from([
            ("prefix".to_owned(), settings.ipc.prefix.clone()),
            ("rate_hz".to_owned(), settings.rate_hz.to_string()),
            (
                "layout_version".to_owned(),
                crate::wire::LAYOUT_VERSION.to_string(),
            ),
        ]),
        session_id: (offset + i128::from(rt::now_ns())).to_string(),
    };
    let server = LiveServer::bind_with(settings.listen, live_channels(), options)?;
    listening(server.local_addr());
    let mut out = Out {
        server: &server,
        offset,
        published: [0; CHANNELS.len()],
        last_state: None,
    };
    let ipc = &settings.ipc;
    let node = services::create_node(ipc, &format!("view-{}", std::process::id()))
        .map_err(|e| ipc_err("creating the node")(e.to_string()))?;
    let status = services::status_subscriber(&node, ipc)
        .map_err(|e| ipc_err("opening the status service")(e.to_string()))?;
    let mut viewers = None;
    while !stop.load(Ordering::Relaxed) {
        let mut got = 0;
        got += services::receive_each(&status, |s| out.status(s))
            .map_err(|e| ipc_err("reading status")(e.to_string()))?;
        if viewers.is_none() && out.last_state.is_some() {
            let open = |what: &'static str| {
                move |e: services::SubscriberOpenError| ipc_err(what)(e.to_string())
            };
            viewers = Some((
                services::journal_viewer(&node, ipc, VIEWER_FRAMES)
                    .map_err(open("opening the journal service"))?,
                services::telemetry_viewer(&node, ipc, VIEWER_FRAMES)
                    .map_err(open("opening the telemetry service"))?,
                services::plant_viewer(&node, ipc, VIEWER_FRAMES)
                    .map_err(open("opening the plant service"))?,
                services::param_log_subscriber(&node, ipc)
                    .map_err(open("opening the parameter change log"))?,
            ));
        }
        if let Some((journal, telemetry, plant, param_log)) = &viewers {
            let read = |e: services::ReceiveError| ipc_err("reading frames")(e.to_string());
            got += services::receive_each(journal, |j| {
                let t = if j.has(JOURNAL_FRAME) {
                    j.command.t_sample_ns
                } else {
                    j.t_wake_ns
                };
                out.publish(CYCLE, t, &CycleMsg::from(j));
            })
            .map_err(read)?;
            got += services::receive_each(telemetry, |f| {
                out.publish(TELEMETRY, f.t_sample_ns, &TelemetryMsg::from(f));
            })
            .map_err(read)?;
            got += services::receive_each(plant, |p| {
                out.publish(PLANT, p.t_sample_ns, &PlantMsg::from(p));
            })
            .map_err(read)?;
            got += services::receive_each(param_log, |p| {
                if let Ok(m) = ParamsMsg::from_log(p) {
                    let t = if p.t_first_ns != 0 {
                        p.t_first_ns
                    } else {
                        rt::now_ns()
                    };
                    out.publish(PARAMS, t, &m);
                }
            })
            .map_err(read)?;
        }
        if got == 0 {
            std::thread::sleep(POLL);
        }
    }
    Ok(ViewReport {
        published: out.published,
        stats: server.stats(),
    })
}

/// The publishing side of [`serve`].
struct Out<'a> {
    server: &'a LiveServer,
    offset: i128,
    published: [u64; CHANNELS.len()],
    /// The controller's state in the last status frame (none yet: `None`).
    last_state: Option<u32>,
}

impl Out<'_> {
    fn publish(&mut self, channel: usize, t_monotonic_ns: u64, msg: &impl Serialize) {
        let t = (i128::from(t_monotonic_ns) + self.offset).clamp(0, i128::from(u64::MAX)) as u64;
        // The messages are plain data: serialising them cannot fail.
        let Ok(json) = serde_json::to_vec(msg) else {
            return;
        };
        // The channel indices are those of CHANNELS, the server's channels.
        if self.server.publish(channel, t, &json).is_ok() {
            self.published[channel] += 1;
        }
    }

    /// A status frame, and an event when the controller's state changed.
    fn status(&mut self, s: &StatusFrame) {
        let msg = StatusMsg::from(s);
        if self.last_state != Some(s.state) {
            let event = EventMsg {
                t_ns: s.t_status_ns,
                kind: "state".to_owned(),
                message: match self.last_state {
                    None => format!("the view sees the controller in {}", msg.state_name),
                    Some(_) => format!("the controller is now {}", msg.state_name),
                },
                state_name: Some(msg.state_name.clone()),
                fault_name: Some(msg.fault_name.clone()),
            };
            self.publish(EVENTS, s.t_status_ns, &event);
            self.last_state = Some(s.state);
        }
        self.publish(STATUS, s.t_status_ns, &msg);
    }
}
