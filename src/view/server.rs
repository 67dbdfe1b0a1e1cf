//! The live-view server: a WebSocket server of the Foxglove protocol on `std::net` and
//! tungstenite, one thread accepting connections (and beating the decimators), one thread per
//! client.
//!
//! [`LiveServer::publish`] never waits for a client: it decimates the message per channel
//! ([`super::decimate`]) and puts what leaves into the bounded queue of every client
//! subscribed to that channel; a full queue drops the message for that client and counts it
//! ([`Stats::dropped`]). Each client thread writes its queue to its socket and reads the
//! client's requests; a client that breaks the protocol is closed alone, an unknown request is
//! answered with a warning. Connections that do not offer the subprotocol
//! `foxglove.websocket.v1`, and those beyond [`Options::max_clients`], are refused with an
//! HTTP error that says why.

use std::collections::BTreeMap;
use std::io;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::http::{HeaderValue, StatusCode};
use tungstenite::protocol::frame::CloseFrame;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::protocol::{WebSocket, WebSocketConfig};
use tungstenite::{Error as WsError, Message};

use super::decimate::Decimator;
use super::protocol::{self, Channel, ClientMessage, ServerInfo, StatusLevel, Subscription};

/// The highest decimation rate \[Hz\] (a window of 1 ms).
pub const MAX_RATE_HZ: f64 = 1000.0;

/// The most clients a server may be configured for.
pub const MAX_CLIENTS: usize = 64;

/// How long a client thread waits for its queue before it looks at what the client sent.
const POLL: Duration = Duration::from_millis(5);

/// Client messages handled per look (the rest wait for the next).
const MAX_INBOX: usize = 16;

/// How long the accepting thread sleeps when no connection is waiting.
const ACCEPT_POLL: Duration = Duration::from_millis(5);

/// How long a connection may take to send its HTTP upgrade request.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// How long one write to a client may block before the client is given up.
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);

/// Connections in their handshake at once; more are closed at once (a flood of idle
/// connections must not cost a thread each).
const MAX_HANDSHAKES: usize = 16;

/// How a server is set up.
#[derive(Clone, Debug)]
pub struct Options {
    /// At most this many messages per second of message time on each channel \[Hz\].
    pub rate_hz: f64,
    /// Clients served at once; one more is refused (HTTP 503).
    pub max_clients: usize,
    /// Messages waiting for one client; beyond, that client's messages are dropped.
    pub queue_len: usize,
    /// The largest message a client may send \[bytes\]; a larger one closes that client.
    pub max_client_message_bytes: usize,
    /// What `serverInfo` says.
    pub info: ServerInfo,
}

impl Options {
    /// The defaults at `rate_hz`: 4 clients, 256 queued messages each, client messages of up
    /// to 64 KiB, the name `ehactl`.
    pub fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            max_clients: 4,
            queue_len: 256,
            max_client_message_bytes: 64 * 1024,
            info: ServerInfo {
                name: "ehactl".into(),
                metadata: BTreeMap::new(),
                session_id: String::new(),
            },
        }
    }
}

/// Why a server could not start.
#[derive(Debug, thiserror::Error)]
pub enum BindError {
    /// The listening socket could not be set up.
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// The cause.
        source: io::Error,
    },
    /// The rate is not in (0, [`MAX_RATE_HZ`]].
    #[error("the rate must be in (0, {MAX_RATE_HZ}] Hz, got {0}")]
    Rate(f64),
    /// A limit is out of its range.
    #[error("{what} must be in 1..={max}, got {got}")]
    Limit {
        /// Which limit.
        what: &'static str,
        /// Its highest value.
        max: usize,
        /// The value given.
        got: usize,
    },
    /// The accepting thread could not be started.
    #[error("starting the server thread: {0}")]
    Thread(io::Error),
}

/// Why a message could not be published.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PublishError {
    /// The channel index is not one of the server's.
    #[error("no channel {channel} (the server has {count})")]
    UnknownChannel {
        /// The index given.
        channel: usize,
        /// How many channels there are.
        count: usize,
    },
}

/// The counters of a server.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Clients connected now (handshake done, not yet gone).
    pub clients: usize,
    /// `messageData` messages written to clients.
    pub sent: u64,
    /// Messages dropped because a client's queue was full.
    pub dropped: u64,
    /// Messages thinned out by the decimation.
    pub decimated: u64,
    /// Connections refused (no subprotocol, too many clients, a failed handshake).
    pub refused: u64,
    /// Clients closed for breaking the protocol (malformed or oversized messages).
    pub closed_for_errors: u64,
}

/// One message for one client: subscription id, log time \[ns\], payload (shared).
type Outgoing = (u32, u64, Arc<[u8]>);

/// A connected client as the publisher sees it.
struct Client {
    id: u64,
    queue: SyncSender<Outgoing>,
    /// (subscription id, channel id).
    subscriptions: Vec<(u32, u32)>,
}

#[derive(Default)]
struct Counters {
    sent: AtomicU64,
    dropped: AtomicU64,
    decimated: AtomicU64,
    refused: AtomicU64,
    closed_for_errors: AtomicU64,
}

struct Shared {
    options: Options,
    server_info: String,
    advertise: String,
    channel_count: usize,
    decimators: Vec<Mutex<Decimator>>,
    clients: Mutex<Vec<Client>>,
    /// Clients admitted (a thread serving or handshaking them).
    admitted: AtomicUsize,
    handshaking: AtomicUsize,
    stop: AtomicBool,
    counters: Counters,
}

/// A lock that survives a panicked holder (the data are counters and lists, still sound).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    /// Puts a message that left the decimator of `channel` into the queues of its subscribers.
    fn deliver(&self, channel: usize, t_ns: u64, data: Vec<u8>) {
        let clients = lock(&self.clients);
        let mut payload: Option<Arc<[u8]>> = None;
        for c in clients.iter() {
            for &(sub, ch) in &c.subscriptions {
                if ch as usize != channel {
                    continue;
                }
                let p = payload.get_or_insert_with(|| Arc::from(data.as_slice()));
                match c.queue.try_send((sub, t_ns, Arc::clone(p))) {
                    Ok(()) | Err(TrySendError::Disconnected(_)) => {}
                    Err(TrySendError::Full(_)) => {
                        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
    }

    /// The beat of every decimator.
    fn tick(&self) {
        for (channel, d) in self.decimators.iter().enumerate() {
            let mut d = lock(d);
            if let Some((t, data)) = d.tick() {
                self.deliver(channel, t, data);
            }
        }
    }
}

/// A running live-view server; dropping it closes every client and joins its threads.
pub struct LiveServer {
    shared: Arc<Shared>,
    local: SocketAddr,
    thread: Option<JoinHandle<()>>,
}

impl LiveServer {
    /// Listens on `addr` (port 0: any free port, see [`LiveServer::local_addr`]) and serves
    /// `channels` (channel `i` has id `i`) decimated to `rate_hz`, with the other
    /// [`Options`] at their defaults.
    pub fn bind(
        addr: SocketAddr,
        channels: Vec<Channel>,
        rate_hz: f64,
    ) -> Result<LiveServer, BindError> {
        Self::bind_with(addr, channels, Options::new(rate_hz))
    }

    /// [`LiveServer::bind`] with every option given.
    pub fn bind_with(
        addr: SocketAddr,
        channels: Vec<Channel>,
        options: Options,
    ) -> Result<LiveServer, BindError> {
        if !(options.rate_hz > 0.0 && options.rate_hz <= MAX_RATE_HZ) {
            return Err(BindError::Rate(options.rate_hz));
        }
        for (what, max, got) in [
            ("max_clients", MAX_CLIENTS, options.max_clients),
            ("queue_len", 1 << 16, options.queue_len),
            (
                "max_client_message_bytes",
                1 << 24,
                options.max_client_message_bytes,
            ),
        ] {
            if got == 0 || got > max {
                return Err(BindError::Limit { what, max, got });
            }
        }
        let listen = |source| BindError::Listen { addr, source };
        let listener = TcpListener::bind(addr).map_err(listen)?;
        listener.set_nonblocking(true).map_err(listen)?;
        let local = listener.local_addr().map_err(listen)?;
        // At MAX_RATE_HZ the period is 1e6 ns; the cast of a value ≥ 1e6 is exact enough.
        let period_ns = (1e9 / options.rate_hz).round() as u64;
        let shared = Arc::new(Shared {
            server_info: protocol::server_info(&options.info),
            advertise: protocol::advertise(&channels),
            channel_count: channels.len(),
            decimators: channels
                .iter()
                .map(|_| Mutex::new(Decimator::new(period_ns)))
                .collect(),
            options,
            clients: Mutex::new(Vec::new()),
            admitted: AtomicUsize::new(0),
            handshaking: AtomicUsize::new(0),
            stop: AtomicBool::new(false),
            counters: Counters::default(),
        });
        let beat = Duration::from_nanos(period_ns).clamp(ACCEPT_POLL, Duration::from_secs(1));
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("view-accept".into())
            .spawn(move || accept_loop(&s, &listener, beat))
            .map_err(BindError::Thread)?;
        Ok(LiveServer {
            shared,
            local,
            thread: Some(thread),
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Offers a message of `channel` at log time `log_time_ns` \[ns\] (the receive timestamp
    /// clients get) with the JSON bytes `json`. Never waits for a client: the message is
    /// decimated and queued for the subscribers of the channel, or dropped.
    pub fn publish(
        &self,
        channel: usize,
        log_time_ns: u64,
        json: &[u8],
    ) -> Result<(), PublishError> {
        let d = self
            .shared
            .decimators
            .get(channel)
            .ok_or(PublishError::UnknownChannel {
                channel,
                count: self.shared.channel_count,
            })?;
        let mut d = lock(d);
        let offered = d.offer(log_time_ns, json);
        if offered.discarded {
            self.shared
                .counters
                .decimated
                .fetch_add(1, Ordering::Relaxed);
        }
        if let Some((t, data)) = offered.release {
            self.shared.deliver(channel, t, data);
        }
        Ok(())
    }

    /// The counters now.
    pub fn stats(&self) -> Stats {
        let c = &self.shared.counters;
        Stats {
            clients: lock(&self.shared.clients).len(),
            sent: c.sent.load(Ordering::Relaxed),
            dropped: c.dropped.load(Ordering::Relaxed),
            decimated: c.decimated.load(Ordering::Relaxed),
            refused: c.refused.load(Ordering::Relaxed),
            closed_for_errors: c.closed_for_errors.load(Ordering::Relaxed),
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The accepting thread: takes connections, beats the decimators, and at the stop joins the
/// client threads.
fn accept_loop(shared: &Arc<Shared>, listener: &TcpListener, beat: Duration) {
    let mut threads: Vec<JoinHandle<()>> = Vec::new();
    let mut next_beat = Instant::now() + beat;
    let mut next_id = 0u64;
    while !shared.stop.load(Ordering::Relaxed) {
        let mut accepted = false;
        match listener.accept() {
            Ok((stream, _)) => {
                accepted = true;
                next_id += 1;
                if let Some(t) = start_client(shared, stream, next_id) {
                    threads.push(t);
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
            // A connection that failed before it was taken (reset, no descriptors left):
            // nothing to serve, try again at the next poll.
            Err(_) => {}
        }
        let now = Instant::now();
        if now >= next_beat {
            shared.tick();
            next_beat = now + beat;
        }
        threads.retain(|t| !t.is_finished());
        if !accepted {
            std::thread::sleep(ACCEPT_POLL);
        }
    }
    for t in threads {
        let _ = t.join();
    }
}

/// Starts the thread of a new connection, or closes it at once when too many are in their
/// handshake (or no thread can be had).
fn start_client(shared: &Arc<Shared>, stream: TcpStream, id: u64) -> Option<JoinHandle<()>> {
    if shared.handshaking.load(Ordering::Relaxed) >= MAX_HANDSHAKES {
        shared.counters.refused.fetch_add(1, Ordering::Relaxed);
        return None;
    }
    // Only this thread admits, so the count cannot pass the limit between load and add.
    let admit = shared.admitted.load(Ordering::Relaxed) < shared.options.max_clients;
    if admit {
        shared.admitted.fetch_add(1, Ordering::Relaxed);
    }
    shared.handshaking.fetch_add(1, Ordering::Relaxed);
    let s = Arc::clone(shared);
    let spawned = std::thread::Builder::new()
        .name(format!("view-client-{id}"))
        .spawn(move || {
            serve(&s, stream, id, admit);
            if admit {
                s.admitted.fetch_sub(1, Ordering::Relaxed);
            }
        });
    match spawned {
        Ok(t) => Some(t),
        Err(_) => {
            shared.handshaking.fetch_sub(1, Ordering::Relaxed);
            if admit {
                shared.admitted.fetch_sub(1, Ordering::Relaxed);
            }
            shared.counters.refused.fetch_add(1, Ordering::Relaxed);
            None
        }
    }
}

/// An HTTP refusal with a plain-text reason.
fn refusal(status: StatusCode, reason: String) -> ErrorResponse {
    let mut r = ErrorResponse::new(Some(reason.clone()));
    *r.status_mut() = status;
    let h = r.headers_mut();
    h.insert(
        "Content-Type",
        HeaderValue::from_static("text/plain; charset=utf-8"),
    );
    h.insert("Connection", HeaderValue::from_static("close"));
    if let Ok(v) = HeaderValue::from_str(&reason.len().to_string()) {
        h.insert("Content-Length", v);
    }
    r
}

/// Whether the request offers our subprotocol (any `Sec-WebSocket-Protocol` header, each a
/// comma-separated list).
fn offers_subprotocol(request: &Request) -> bool {
    request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == protocol::SUBPROTOCOL)
}

/// One connection: the handshake, then the client until it leaves or the server stops.
fn serve(shared: &Shared, stream: TcpStream, id: u64, admit: bool) {
    let max_clients = shared.options.max_clients;
    let negotiate = |request: &Request, mut response: Response| {
        if !offers_subprotocol(request) {
            return Err(refusal(
                StatusCode::BAD_REQUEST,
                format!(
                    "this is a Foxglove WebSocket server: offer the subprotocol {} \
                     (Sec-WebSocket-Protocol)\n",
                    protocol::SUBPROTOCOL
                ),
            ));
        }
        if !admit {
            return Err(refusal(
                StatusCode::SERVICE_UNAVAILABLE,
                format!("this live view serves at most {max_clients} clients at once\n"),
            ));
        }
        response.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(protocol::SUBPROTOCOL),
        );
        Ok(response)
    };
    let ready = stream.set_nonblocking(false).is_ok()
        && stream.set_nodelay(true).is_ok()
        && stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT)).is_ok()
        && stream.set_write_timeout(Some(WRITE_TIMEOUT)).is_ok();
    let max = shared.options.max_client_message_bytes;
    let config = WebSocketConfig::default()
        .max_message_size(Some(max))
        .max_frame_size(Some(max));
    let handshake = if ready {
        tungstenite::accept_hdr_with_config(stream, negotiate, Some(config)).ok()
    } else {
        None
    };
    shared.handshaking.fetch_sub(1, Ordering::Relaxed);
    let Some(mut ws) = handshake else {
        shared.counters.refused.fetch_add(1, Ordering::Relaxed);
        return;
    };
    let (tx, rx) = mpsc::sync_channel(shared.options.queue_len);
    let greeted = ws
        .send(Message::text(shared.server_info.clone()))
        .and_then(|()| ws.send(Message::text(shared.advertise.clone())));
    if greeted.is_err() {
        return;
    }
    lock(&shared.clients).push(Client {
        id,
        queue: tx,
        subscriptions: Vec::new(),
    });
    let mut session = Session { shared, id, ws };
    session.run(&rx);
    lock(&shared.clients).retain(|c| c.id != id);
}

/// How a client's session ended or goes on.
enum Step {
    Go,
    End,
}

struct Session<'a> {
    shared: &'a Shared,
    id: u64,
    ws: WebSocket<TcpStream>,
}

impl Session<'_> {
    fn run(&mut self, rx: &Receiver<Outgoing>) {
        while !self.shared.stop.load(Ordering::Relaxed) {
            // Wait for messages to send (at most a poll), then send every one queued.
            let mut next = match rx.recv_timeout(POLL) {
                Ok(m) => Some(m),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => return,
            };
            let wrote = next.is_some();
            while let Some((sub, t, payload)) = next {
                let mut frame = Vec::new();
                protocol::message_data(sub, t, &payload, &mut frame);
                if self.ws.write(Message::binary(frame)).is_err() {
                    return;
                }
                self.shared.counters.sent.fetch_add(1, Ordering::Relaxed);
                next = rx.try_recv().ok();
            }
            if wrote && self.ws.flush().is_err() {
                return;
            }
            // Then what the client sent, without waiting for it.
            let (inbox, failure) = self.read_available();
            for m in inbox {
                if matches!(self.on_message(m), Step::End) {
                    return;
                }
            }
            if let Some(e) = failure {
                self.on_read_error(e);
                return;
            }
        }
        let _ = self.ws.close(Some(CloseFrame {
            code: CloseCode::Away,
            reason: "the live view stops".into(),
        }));
        let _ = self.ws.flush();
    }

    /// The messages the client has sent so far (at most [`MAX_INBOX`]), and the error that
    /// ended the reading if it was not "nothing more yet". The socket is non-blocking only
    /// meanwhile, so replies are written blocking.
    fn read_available(&mut self) -> (Vec<Message>, Option<WsError>) {
        let mut inbox = Vec::new();
        if let Err(e) = self.ws.get_ref().set_nonblocking(true) {
            return (inbox, Some(WsError::Io(e)));
        }
        let mut failure = None;
        while inbox.len() < MAX_INBOX {
            match self.ws.read() {
                Ok(m) => inbox.push(m),
                Err(WsError::Io(e)) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        if let Err(e) = self.ws.get_ref().set_nonblocking(false) {
            failure.get_or_insert(WsError::Io(e));
        }
        (inbox, failure)
    }

    /// A client that sent what the WebSocket layer refuses is told why and closed; one that
    /// went away is just gone.
    fn on_read_error(&mut self, e: WsError) {
        match e {
            WsError::Capacity(e) => {
                self.refuse(
                    CloseCode::Size,
                    &format!("message too large ({e}); this client is closed"),
                );
            }
            WsError::Protocol(e) => {
                self.refuse(
                    CloseCode::Protocol,
                    &format!("WebSocket protocol error ({e}); this client is closed"),
                );
            }
            WsError::Utf8(e) => {
                self.refuse(
                    CloseCode::Invalid,
                    &format!("a text message that is not UTF-8 ({e}); this client is closed"),
                );
            }
            _ => {}
        }
    }

    fn on_message(&mut self, m: Message) -> Step {
        match m {
            Message::Text(text) => match protocol::parse_client(text.as_str()) {
                Ok(ClientMessage::Subscribe(subs)) => self.subscribe(&subs),
                Ok(ClientMessage::Unsubscribe(ids)) => self.unsubscribe(&ids),
                Ok(ClientMessage::Unknown(op)) => self.warn(&format!(
                    "op `{op}` is not supported here (this server offers no capabilities)"
                )),
                Err(e) => self.refuse(
                    CloseCode::Invalid,
                    &format!("malformed message: {e}; this client is closed"),
                ),
            },
            Message::Binary(b) => self.warn(&format!(
                "binary messages from clients (opcode {}) are not supported here \
                 (this server offers no clientPublish)",
                b.first()
                    .map_or("none".to_string(), |o| format!("0x{o:02x}"))
            )),
            // Pings are answered by tungstenite; a close is answered at the next write and
            // the next read ends the session.
            Message::Ping(_) | Message::Pong(_) | Message::Close(_) | Message::Frame(_) => Step::Go,
        }
    }

    fn subscribe(&mut self, subs: &[Subscription]) -> Step {
        let mut problems = Vec::new();
        {
            let mut clients = lock(&self.shared.clients);
            let Some(me) = clients.iter_mut().find(|c| c.id == self.id) else {
                return Step::End;
            };
            for s in subs {
                if s.channel_id as usize >= self.shared.channel_count {
                    problems.push(format!(
                        "subscription {}: no channel {}",
                        s.id, s.channel_id
                    ));
                } else if me.subscriptions.iter().any(|&(id, _)| id == s.id) {
                    problems.push(format!("subscription id {} is already in use", s.id));
                } else if me.subscriptions.iter().any(|&(_, ch)| ch == s.channel_id) {
                    problems.push(format!(
                        "subscription {}: channel {} is already subscribed",
                        s.id, s.channel_id
                    ));
                } else {
                    me.subscriptions.push((s.id, s.channel_id));
                }
            }
        }
        self.warn_all(&problems)
    }

    fn unsubscribe(&mut self, ids: &[u32]) -> Step {
        let mut problems = Vec::new();
        {
            let mut clients = lock(&self.shared.clients);
            let Some(me) = clients.iter_mut().find(|c| c.id == self.id) else {
                return Step::End;
            };
            for &id in ids {
                let before = me.subscriptions.len();
                me.subscriptions.retain(|&(s, _)| s != id);
                if me.subscriptions.len() == before {
                    problems.push(format!("no subscription {id} to end"));
                }
            }
        }
        self.warn_all(&problems)
    }

    fn warn_all(&mut self, problems: &[String]) -> Step {
        if problems.is_empty() {
            Step::Go
        } else {
            self.warn(&problems.join("; "))
        }
    }

    fn warn(&mut self, message: &str) -> Step {
        match self.ws.send(Message::text(protocol::status(
            StatusLevel::Warning,
            message,
        ))) {
            Ok(()) => Step::Go,
            Err(_) => Step::End,
        }
    }

    /// Says why in an error status and a close frame, and ends the session.
    fn refuse(&mut self, code: CloseCode, message: &str) -> Step {
        self.shared
            .counters
            .closed_for_errors
            .fetch_add(1, Ordering::Relaxed);
        let _ = self
            .ws
            .send(Message::text(protocol::status(StatusLevel::Error, message)));
        let _ = self.ws.close(Some(CloseFrame {
            code,
            reason: "protocol error".into(),
        }));
        let _ = self.ws.flush();
        Step::End
    }
}
