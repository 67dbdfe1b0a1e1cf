//! The live view's WebSocket server against a tungstenite client, both in this test: what the
//! client receives is decoded by the published Foxglove WebSocket protocol (subprotocol
//! `foxglove.websocket.v1`) here, independently of the server's own encoder.
//!
//! Nothing here measures wall-clock time: the client learns that the server has handled its
//! requests from the server's reply to a request it does not support (replies come in order),
//! and a burst's end from a last message far in message time. The sockets' read timeout only
//! turns a hang into a failure.
//!
//! The last test views a real run: `ehactl demo` (plant and controller over iceoryx2) and
//! `ehactl view` on its services, the client checking what it receives against the run's own
//! trace.

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use ehactl::view::{Channel, LiveServer, Options};
use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::{Message, WebSocket};

/// A wait longer than any this test needs: when it passes, the test fails.
const HANG: Duration = Duration::from_secs(30);

fn channels(n: usize) -> Vec<Channel> {
    (0..n)
        .map(|i| Channel {
            topic: format!("/test/ch{i}"),
            schema_name: format!("test.Ch{i}"),
            schema: json!({"type": "object", "properties": {"k": {"type": "integer"}}}).to_string(),
        })
        .collect()
}

fn server(n: usize, options: Options) -> LiveServer {
    LiveServer::bind_with("127.0.0.1:0".parse().unwrap(), channels(n), options).unwrap()
}

type Ws = WebSocket<TcpStream>;

/// The client's handshake with the given `Sec-WebSocket-Protocol` header (none: `None`).
fn handshake(addr: SocketAddr, protocol: Option<&str>) -> Result<Ws, tungstenite::Error> {
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(HANG)).unwrap();
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    if let Some(p) = protocol {
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", p.parse().unwrap());
    }
    match tungstenite::client(req, stream) {
        Ok((ws, resp)) => {
            assert_eq!(
                resp.headers()["Sec-WebSocket-Protocol"],
                "foxglove.websocket.v1"
            );
            Ok(ws)
        }
        Err(tungstenite::HandshakeError::Failure(e)) => Err(e),
        Err(tungstenite::HandshakeError::Interrupted(_)) => panic!("a blocking handshake"),
    }
}

/// A client that offers the subprotocol, past `serverInfo` and `advertise` (both checked).
fn client(addr: SocketAddr, n: usize) -> Ws {
    let mut ws = handshake(addr, Some("foxglove.websocket.v1")).expect("the handshake");
    let info = json_of(&mut ws);
    assert_eq!(info["op"], "serverInfo", "{info}");
    assert!(info["name"].is_string(), "{info}");
    assert_eq!(info["capabilities"], json!([]), "{info}");
    assert!(info["metadata"].is_object(), "{info}");
    assert!(info["sessionId"].is_string(), "{info}");
    let adv = json_of(&mut ws);
    assert_eq!(adv["op"], "advertise", "{adv}");
    let chans = adv["channels"].as_array().expect("channels");
    assert_eq!(chans.len(), n);
    for (i, c) in chans.iter().enumerate() {
        assert_eq!(c["id"], i, "{c}");
        assert_eq!(c["topic"], format!("/test/ch{i}"), "{c}");
        assert_eq!(c["encoding"], "json", "{c}");
        assert_eq!(c["schemaName"], format!("test.Ch{i}"), "{c}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
        let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
        assert_eq!(schema["type"], "object");
    }
    ws
}

/// What the server sent next.
#[derive(Debug)]
enum In {
    Json(Value),
    /// A `messageData`: subscription id, receive time \[ns\], payload.
    Data(u32, u64, Vec<u8>),
    Closed(Option<CloseCode>),
}

fn next(ws: &mut Ws) -> In {
    loop {
        match ws.read() {
            Ok(Message::Text(t)) => return In::Json(serde_json::from_str(t.as_str()).unwrap()),
            Ok(Message::Binary(b)) => {
                // The spec: opcode 0x01, u32 LE subscription id, u64 LE timestamp, payload.
                assert!(b.len() >= 13, "a short messageData: {b:?}");
                assert_eq!(b[0], 0x01, "opcode");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                return In::Data(sub, t, b[13..].to_vec());
            }
            Ok(Message::Close(f)) => return In::Closed(f.map(|f| f.code)),
            Ok(_) => {}
            Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                return In::Closed(None);
            }
            Err(tungstenite::Error::Io(e)) => {
                assert!(
                    !matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ),
                    "nothing came from the server within {HANG:?}"
                );
                return In::Closed(None);
            }
            Err(e) => panic!("reading: {e}"),
        }
    }
}

fn json_of(ws: &mut Ws) -> Value {
    match next(ws) {
        In::Json(v) => v,
        other => panic!("expected a JSON message, got {other:?}"),
    }
}

fn data_of(ws: &mut Ws) -> (u32, u64, Vec<u8>) {
    match next(ws) {
        In::Data(s, t, p) => (s, t, p),
        other => panic!("expected messageData, got {other:?}"),
    }
}

fn send(ws: &mut Ws, v: Value) {
    ws.send(Message::text(v.to_string())).unwrap();
}

/// Waits until the server has handled everything sent before: it answers an op it does not
/// know with a warning, in order.
fn sync(ws: &mut Ws) {
    send(ws, json!({"op": "ehactlTestSync"}));
    let v = json_of(ws);
    assert_eq!(v["op"], "status", "{v}");
    assert_eq!(v["level"], 1, "{v}");
    assert!(
        v["message"].as_str().unwrap().contains("ehactlTestSync"),
        "{v}"
    );
}

fn payload(ch: usize, k: u64) -> Vec<u8> {
    json!({"ch": ch, "k": k, "x": k as f64 * 0.125 - 1.0})
        .to_string()
        .into_bytes()
}

const MS: u64 = 1_000_000;

#[test]
fn subscriptions_get_their_channels_messages_decoded_by_the_spec() {
    let srv = server(3, Options::new(1000.0));
    let mut ws = client(srv.local_addr(), 3);
    send(
        &mut ws,
        json!({"op": "subscribe", "subscriptions": [
            {"id": 10, "channelId": 0}, {"id": 11, "channelId": 2}]}),
    );
    sync(&mut ws);
    // One message per 1 ms window: the decimation at 1 kHz keeps every one.
    let n = 50;
    for k in 0..n {
        for ch in 0..3 {
            srv.publish(ch, (k + 1) * MS, &payload(ch, k)).unwrap();
        }
    }
    let mut got = [Vec::new(), Vec::new()];
    for _ in 0..2 * n {
        let (sub, t, p) = data_of(&mut ws);
        let i = match sub {
            10 => 0,
            11 => 1,
            _ => panic!("subscription id {sub}: channel 1 is not subscribed"),
        };
        got[i].push((t, p));
    }
    for (i, ch) in [(0, 0), (1, 2)] {
        assert_eq!(got[i].len() as u64, n);
        for (k, (t, p)) in got[i].iter().enumerate() {
            let k = k as u64;
            assert_eq!(*t, (k + 1) * MS, "channel {ch}");
            assert_eq!(*p, payload(ch, k), "channel {ch}, k {k}");
            let v: Value = serde_json::from_slice(p).unwrap();
            assert_eq!(v["k"], k);
        }
    }

    // Unsubscribed: channel 0's messages stop, channel 2's go on.
    send(
        &mut ws,
        json!({"op": "unsubscribe", "subscriptionIds": [10]}),
    );
    sync(&mut ws);
    for k in n..2 * n {
        for ch in 0..3 {
            srv.publish(ch, (k + 1) * MS, &payload(ch, k)).unwrap();
        }
    }
    // Last messages far later: channel 0's leaves no later than channel 2's.
    srv.publish(0, 1_000_000 * MS, b"{\"end\":0}").unwrap();
    srv.publish(2, 1_000_000 * MS, b"{\"end\":2}").unwrap();
    let mut ks = Vec::new();
    loop {
        let (sub, t, p) = data_of(&mut ws);
        assert_eq!(sub, 11, "only subscription 11 is left");
        if p == b"{\"end\":2}" {
            break;
        }
        ks.push(t / MS - 1);
        assert_eq!(p, payload(2, t / MS - 1));
    }
    assert_eq!(ks, (n..2 * n).collect::<Vec<_>>());
    let s = srv.stats();
    assert_eq!(s.clients, 1);
    assert_eq!(s.dropped, 0);
    assert!(s.sent >= 3 * n, "{s:?}");
}

#[test]
fn decimation_keeps_one_message_per_window_of_message_time() {
    // 20 Hz: windows of 50 ms of message time.
    let srv = server(1, Options::new(20.0));
    let mut ws = client(srv.local_addr(), 1);
    send(
        &mut ws,
        json!({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": 0}]}),
    );
    sync(&mut ws);
    // A burst of 1000 messages 1 ms apart, from 1 s on: they touch windows 20 to 39.
    let t0 = 1000 * MS;
    for k in 0..1000 {
        srv.publish(0, t0 + k * MS, &payload(0, k)).unwrap();
    }
    srv.publish(0, 1_000_000 * MS, b"{\"end\":true}").unwrap();
    let mut windows = Vec::new();
    loop {
        let (sub, t, p) = data_of(&mut ws);
        assert_eq!(sub, 3);
        if p == b"{\"end\":true}" {
            break;
        }
        assert_eq!(
            p,
            payload(0, (t - t0) / MS),
            "the message published at {t} ns"
        );
        windows.push(t / (50 * MS));
    }
    assert_eq!(
        windows,
        (20..40).collect::<Vec<_>>(),
        "one message per window, in order"
    );
    let s = srv.stats();
    assert_eq!(s.decimated, 1000 - 20, "{s:?}");
}

#[test]
fn a_slow_client_loses_messages_without_blocking_the_publisher_or_others() {
    let mut o = Options::new(1000.0);
    o.queue_len = 128;
    let srv = server(2, o);
    let mut slow = client(srv.local_addr(), 2);
    send(
        &mut slow,
        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 0}]}),
    );
    sync(&mut slow);
    let mut other = client(srv.local_addr(), 2);
    send(
        &mut other,
        json!({"op": "subscribe", "subscriptions": [{"id": 2, "channelId": 1}]}),
    );
    sync(&mut other);
    // 128 MiB for a client that reads nothing: more than its queue and the socket buffers
    // hold, so its thread blocks on the socket, its queue fills and the rest is dropped. The
    // publisher returns all the same.
    let big = vec![b' '; 16 * 1024];
    for k in 0..8192u64 {
        srv.publish(0, (k + 1) * MS, &big).unwrap();
    }
    let s = srv.stats();
    assert!(s.dropped > 0, "{s:?}");
    // Fewer messages than a queue holds, for the other client.
    for k in 0..64u64 {
        srv.publish(1, (k + 1) * 64 * MS, &payload(1, k * 64))
            .unwrap();
    }
    srv.publish(1, 1_000_000 * MS, b"{\"end\":1}").unwrap();
    // The other client gets every one of its messages.
    let mut got = 0;
    loop {
        let (sub, _, p) = data_of(&mut other);
        assert_eq!(sub, 2);
        if p == b"{\"end\":1}" {
            break;
        }
        assert_eq!(p, payload(1, got * 64));
        got += 1;
    }
    assert_eq!(got, 64);
    // The slow client is still served what was queued.
    let (sub, t, p) = data_of(&mut slow);
    assert_eq!((sub, p.len()), (1, big.len()));
    assert!(t >= MS);
}

#[test]
fn a_client_without_the_subprotocol_is_refused_with_a_reason() {
    let srv = server(1, Options::new(30.0));
    for offered in [
        None,
        Some("other.protocol.v2"),
        Some("foxglove.websocket.v2"),
    ] {
        match handshake(srv.local_addr(), offered) {
            Err(tungstenite::Error::Http(resp)) => {
                assert_eq!(resp.status(), 400, "{offered:?}");
                if let Some(body) = resp.body() {
                    let body = String::from_utf8_lossy(body);
                    assert!(
                        body.is_empty() || body.contains("foxglove.websocket.v1"),
                        "{body}"
                    );
                }
            }
            Err(e) => panic!("{offered:?}: refused with {e} instead of an HTTP error"),
            Ok(_) => panic!("{offered:?}: accepted"),
        }
    }
    // Offered among others, it is chosen.
    let mut ws = handshake(srv.local_addr(), Some("x.v1, foxglove.websocket.v1")).unwrap();
    assert_eq!(json_of(&mut ws)["op"], "serverInfo");
    assert!(srv.stats().refused >= 3);
}

#[test]
fn clients_beyond_the_limit_are_refused() {
    let mut o = Options::new(30.0);
    o.max_clients = 2;
    let srv = server(1, o);
    let a = client(srv.local_addr(), 1);
    let _b = client(srv.local_addr(), 1);
    match handshake(srv.local_addr(), Some("foxglove.websocket.v1")) {
        Err(tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 503),
        Err(e) => panic!("refused with {e} instead of HTTP 503"),
        Ok(_) => panic!("a third client was accepted"),
    }
    // When one leaves, its place is free again (once the server has seen it go).
    drop(a);
    let mut admitted = false;
    for _ in 0..1000 {
        match handshake(srv.local_addr(), Some("foxglove.websocket.v1")) {
            Ok(_) => {
                admitted = true;
                break;
            }
            Err(tungstenite::Error::Http(resp)) if resp.status() == 503 => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert!(admitted, "the place of a client that left stays taken");
}

#[test]
fn garbage_from_a_client_closes_only_that_client() {
    let mut o = Options::new(1000.0);
    o.max_client_message_bytes = 1024;
    let srv = server(1, o);
    let addr = srv.local_addr();
    let mut good = client(addr, 1);
    send(
        &mut good,
        json!({"op": "subscribe", "subscriptions": [{"id": 0, "channelId": 0}]}),
    );
    sync(&mut good);

    // Requests the server does not offer are answered with warnings; the client stays.
    let mut b = client(addr, 1);
    send(
        &mut b,
        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99}]}),
    );
    let v = json_of(&mut b);
    assert_eq!(
        (v["op"].as_str(), v["level"].as_u64()),
        (Some("status"), Some(1))
    );
    assert!(v["message"].as_str().unwrap().contains("99"), "{v}");
    send(
        &mut b,
        json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 0}, {"id": 1, "channelId": 0}]}),
    );
    let v = json_of(&mut b);
    assert!(v["message"].as_str().unwrap().contains("already"), "{v}");
    send(&mut b, json!({"op": "unsubscribe", "subscriptionIds": [5]}));
    assert_eq!(json_of(&mut b)["level"], 1);
    b.send(Message::binary(vec![0x01, 0xff, 0x00, 0x13, 0x37]))
        .unwrap();
    let v = json_of(&mut b);
    assert_eq!(v["level"], 1, "{v}");
    assert!(v["message"].as_str().unwrap().contains("0x01"), "{v}");
    sync(&mut b);
    // Not JSON: an error status, then the server closes this client.
    b.send(Message::text("{\"op\": \"subscribe\", nope"))
        .unwrap();
    let v = json_of(&mut b);
    assert_eq!(v["level"], 2, "{v}");
    assert!(matches!(next(&mut b), In::Closed(Some(CloseCode::Invalid))));

    // Too large a message: closed too.
    let mut c = client(addr, 1);
    c.send(Message::text(format!(
        "{{\"op\":\"x\",\"pad\":\"{}\"}}",
        "a".repeat(4096)
    )))
    .unwrap();
    let v = json_of(&mut c);
    assert_eq!(v["level"], 2, "{v}");
    assert!(matches!(next(&mut c), In::Closed(Some(CloseCode::Size))));

    // Not even HTTP.
    let mut raw = TcpStream::connect(addr).unwrap();
    raw.set_read_timeout(Some(HANG)).unwrap();
    raw.write_all(b"\x00\x01garbage\r\n\r\n").unwrap();
    let mut sink = Vec::new();
    let _ = raw.read_to_end(&mut sink);

    // The well-behaved client is still served, and new clients are welcome.
    srv.publish(0, MS, &payload(0, 1)).unwrap();
    srv.publish(0, 1_000_000 * MS, b"{}").unwrap();
    let (sub, t, p) = data_of(&mut good);
    assert_eq!((sub, t, p), (0, MS, payload(0, 1)));
    assert_eq!(data_of(&mut good).2, b"{}");
    let mut d = client(addr, 1);
    sync(&mut d);
    sync(&mut good);
    let s = srv.stats();
    assert_eq!(s.closed_for_errors, 2, "{s:?}");
    assert!(s.refused >= 1, "{s:?}");
}

/// A child process that gets SIGTERM and is waited for if the test ends without that.
struct Reap(Option<Child>);

impl Reap {
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().unwrap()
    }

    fn take(&mut self) -> Child {
        self.0.take().unwrap()
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            term(&c);
            let _ = c.wait();
        }
    }
}

fn term(c: &Child) {
    let _ = Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status();
}

/// The prefix of the run whose controller created `{prefix}/status` in the iceoryx2 root
/// `root` (its service files name their services).
fn run_prefix(root: &Path) -> Option<String> {
    for e in std::fs::read_dir(root.join("services")).ok()?.flatten() {
        let text = std::fs::read_to_string(e.path()).unwrap_or_default();
        for line in text.lines() {
            if let Some(name) = line
                .strip_prefix("service_name = \"")
                .and_then(|n| n.strip_suffix("/status\""))
            {
                return Some(name.to_owned());
            }
        }
    }
    None
}

/// The rows of a CSV with a `seq` column, by seq: column name → value.
fn trace_by_seq(path: &Path) -> BTreeMap<u64, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let mut out = BTreeMap::new();
    for line in lines {
        let row: BTreeMap<String, f64> = header
            .iter()
            .zip(line.split(','))
            .map(|(h, v)| ((*h).to_owned(), v.parse::<f64>().unwrap()))
            .collect();
        out.insert(row["seq"] as u64, row);
    }
    out
}

fn num(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("a finite number expected, got {v}"))
}

#[test]
fn a_demo_run_is_viewed_live_with_its_own_values() {
    let dir = common::scratch("live_view_demo");
    let root = dir.join("iox");
    std::fs::create_dir_all(dir.join("config")).unwrap();
    std::fs::copy(
        common::root().join("config/iceoryx2.toml"),
        dir.join("config/iceoryx2.toml"),
    )
    .unwrap();
    let base = ehactl::orchestrate::unique_prefix("lv", "t");
    let mut text = std::fs::read_to_string(common::root().join("config/rig.toml")).unwrap();
    text.push_str(&format!(
        "\n[ipc]\nroot_path = \"{}/\"\nprefix = \"{base}\"\n",
        root.display()
    ));
    std::fs::write(dir.join("rig.toml"), text).unwrap();
    let cfg = common::closed_loop("rig.toml");
    let exe = env!("CARGO_BIN_EXE_ehactl");
    let log = |name: &str| std::fs::File::create(dir.join(name)).unwrap();
    let mut demo = Reap(Some(
        Command::new(exe)
            .args(["demo", "--mode", "timer", "--duration", "4s"])
            .args(["--config", "rig.toml", "--out", "run"])
            .current_dir(&dir)
            .stdout(log("demo.out"))
            .stderr(log("demo.err"))
            .spawn()
            .unwrap(),
    ));
    // The demo adds a unique suffix to the prefix: its services in the root tell it.
    let mut prefix = None;
    for _ in 0..2000 {
        prefix = run_prefix(&root);
        if prefix.is_some() || demo.child().try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let prefix = prefix.expect("the demo's controller created its status service");
    assert!(prefix.starts_with(&base), "{prefix}");

    let mut view = Reap(Some(
        Command::new(exe)
            .args(["view", "--prefix", &prefix, "--ipc-root"])
            .arg(&root)
            .args(["--listen", "127.0.0.1:0", "--rate-hz", "50"])
            .args(["--config", "rig.toml"])
            .current_dir(&dir)
            .stdout(Stdio::piped())
            .stderr(log("view.err"))
            .spawn()
            .unwrap(),
    ));
    let mut out = BufReader::new(view.child().stdout.take().unwrap());
    let mut first = String::new();
    out.read_line(&mut first).unwrap();
    let addr: SocketAddr = first
        .strip_prefix("listening on ws://")
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("the view's first line: {first:?}"))
        .parse()
        .unwrap();

    let mut ws = handshake(addr, Some("foxglove.websocket.v1")).unwrap();
    let info = json_of(&mut ws);
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["metadata"]["prefix"], prefix.as_str());
    let adv = json_of(&mut ws);
    let ids: BTreeMap<String, u64> = adv["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            assert_eq!(c["encoding"], "json");
            assert_eq!(c["schemaEncoding"], "jsonschema");
            (
                c["topic"].as_str().unwrap().to_owned(),
                c["id"].as_u64().unwrap(),
            )
        })
        .collect();
    for t in [
        "/ehactl/cycle",
        "/ehactl/telemetry",
        "/ehactl/status",
        "/ehactl/plant",
        "/ehactl/events",
        "/ehactl/params",
    ] {
        assert!(ids.contains_key(t), "{t} not advertised: {adv}");
    }
    send(
        &mut ws,
        json!({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": ids["/ehactl/telemetry"]},
            {"id": 2, "channelId": ids["/ehactl/cycle"]}]}),
    );
    let (mut tel, mut cyc) = (Vec::new(), Vec::new());
    while tel.len() < 40 || cyc.len() < 40 {
        match next(&mut ws) {
            In::Data(sub, t, p) => {
                let v: Value = serde_json::from_slice(&p).unwrap();
                match sub {
                    1 => tel.push((t, v)),
                    2 => cyc.push((t, v)),
                    _ => panic!("subscription {sub}"),
                }
            }
            In::Json(v) => assert_ne!(v["level"], 2, "{v}"),
            In::Closed(c) => panic!(
                "the view closed ({c:?}) after {} telemetry and {} cycle messages",
                tel.len(),
                cyc.len()
            ),
        }
    }
    drop(ws);

    let status = demo.take().wait().unwrap();
    assert!(status.success(), "demo: {status:?}");
    let mut v = view.take();
    term(&v);
    let status = v.wait().unwrap();
    let mut rest = String::new();
    out.read_to_string(&mut rest).unwrap();
    assert_eq!(status.code(), Some(0), "view: {status:?}\n{rest}");
    assert!(rest.contains("view stopped"), "{rest}");

    // Every telemetry message is a sample of the run, with the values of its trace.
    let trace = trace_by_seq(&dir.join("run/controller/controller_trace.csv"));
    let ehactl::config::closed_loop::PlantConfig::P1(rig) = &cfg.plant else {
        panic!("config/rig.toml is the P1 rig");
    };
    let (lo, hi) = (rig.stroke_min_m, rig.stroke_max_m);
    let u_max = cfg.controller.u_max_v;
    let mut offsets = Vec::new();
    let mut last_seq = None;
    for (t, m) in &tel {
        let seq = m["sample_seq"].as_u64().unwrap();
        assert!(last_seq < Some(seq), "sample_seq {seq} after {last_seq:?}");
        // The parameter version beside the signals (no change in this run).
        assert_eq!(m["param_version"], 0, "{m}");
        assert_eq!(m["param_changes"], 0, "{m}");
        last_seq = Some(seq);
        let row = trace
            .get(&seq)
            .unwrap_or_else(|| panic!("sample_seq {seq} is not in the run's trace"));
        let a = &m["axes"][0];
        for (field, column) in [
            ("ref_y_m", "ref_y_m"),
            ("y_hat_m", "y_hat_m"),
            ("u_v", "u_v"),
        ] {
            assert_eq!(num(&a[field]), row[column], "seq {seq}: {field}");
        }
        for field in ["ref_y_m", "y_hat_m"] {
            let y = num(&a[field]);
            assert!(
                (lo..=hi).contains(&y),
                "seq {seq}: {field} {y} outside [{lo}, {hi}]"
            );
        }
        assert!(num(&a["u_v"]).abs() <= u_max, "seq {seq}: u_v");
        offsets.push(i128::from(*t) - i128::from(m["t_sample_ns"].as_u64().unwrap()));
    }
    // The cycle messages carry the same commands.
    let commands: BTreeMap<u64, f64> = cyc
        .iter()
        .filter_map(|(t, m)| {
            let c = m.get("command").filter(|c| !c.is_null())?;
            offsets.push(i128::from(*t) - i128::from(c["t_sample_ns"].as_u64().unwrap()));
            Some((c["sample_seq"].as_u64().unwrap(), num(&c["u_v"][0])))
        })
        .collect();
    let mut matched = 0;
    for (_, m) in &tel {
        if let Some(u) = commands.get(&m["sample_seq"].as_u64().unwrap()) {
            assert_eq!(*u, num(&m["axes"][0]["u_v"]), "{m}");
            matched += 1;
        }
    }
    eprintln!(
        "{matched} of {} telemetry messages have their cycle message",
        tel.len()
    );
    assert!(
        matched * 2 >= tel.len(),
        "{matched} of {} telemetry messages have their cycle message",
        tel.len()
    );
    // Timestamps: the sample instants moved to the Unix epoch by one offset.
    assert!(offsets.windows(2).all(|w| w[0] == w[1]), "{offsets:?}");
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i128;
    let t = i128::from(tel[0].0);
    assert!(
        (now - t).abs() < 86_400 * 1_000_000_000,
        "{t} is not a Unix-epoch time of today"
    );
}

#[test]
fn the_view_refuses_bad_arguments_and_a_taken_port() {
    let dir = common::scratch("live_view_args");
    for bad in [
        vec!["--rate-hz", "0"],
        vec!["--rate-hz", "1e9"],
        vec!["--rate-hz", "NaN"],
        vec!["--max-clients", "0"],
        vec!["--max-clients", "65"],
        vec!["--listen", "localhost"],
        vec!["--prefix", "/bad/"],
    ] {
        let mut args = vec!["view"];
        args.extend(&bad);
        let o = common::ehactl(&args, &dir);
        assert_eq!(o.status.code(), Some(64), "{bad:?}: {o:?}");
    }
    // The server binds before anything else: a taken port is a runtime error that says so.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let o = common::ehactl(&["view", "--prefix", "lv-taken", "--listen", &addr], &dir);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("cannot listen on {addr}")), "{err}");
}
