//! The messages of the Foxglove WebSocket protocol (subprotocol `foxglove.websocket.v1`) that
//! the live view speaks, built and parsed with serde_json.
//!
//! Server → client: `serverInfo`, `advertise` and `status` as JSON text messages, and the
//! binary `messageData` (opcode `0x01`, the subscription id as u32 little-endian, the receive
//! timestamp \[ns\] as u64 little-endian, then the payload). Client → server: `subscribe` and
//! `unsubscribe`; any other `op` is [`ClientMessage::Unknown`] (the server answers it with a
//! warning), and a text that is not a JSON object with a string `op`, or a known `op` with
//! fields of the wrong shape, is a [`ClientMessageError`] (the server closes that client).
//!
//! Pure: no I/O, no clock.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::{Value, json};

/// The WebSocket subprotocol a client must offer (`Sec-WebSocket-Protocol`).
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// The opcode of a binary `messageData` message (server → client).
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// Bytes before the payload of a `messageData` message: opcode, subscription id, timestamp.
pub const MESSAGE_DATA_HEADER: usize = 1 + 4 + 8;

/// The message encoding of every channel the live view advertises.
pub const MESSAGE_ENCODING: &str = "json";

/// The schema encoding of every channel the live view advertises.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The level of a `status` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StatusLevel {
    /// 0: for information.
    Info,
    /// 1: something the client asked for was ignored.
    Warning,
    /// 2: the client broke the protocol (it is closed after this).
    Error,
}

impl StatusLevel {
    /// The number the protocol sends.
    pub fn code(self) -> u8 {
        match self {
            StatusLevel::Info => 0,
            StatusLevel::Warning => 1,
            StatusLevel::Error => 2,
        }
    }
}

/// A channel as the server advertises it; its id is its index in the server's list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    /// The topic, e.g. `/ehactl/telemetry`.
    pub topic: String,
    /// The schema's name.
    pub schema_name: String,
    /// The JSON Schema of the messages, as JSON text.
    pub schema: String,
}

/// What the server says about itself in `serverInfo`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServerInfo {
    /// A free-form name shown by the client.
    pub name: String,
    /// Key/value facts (the run's prefix, the rate, the version).
    pub metadata: BTreeMap<String, String>,
    /// Tells a reconnecting client whether this is the same server instance.
    pub session_id: String,
}

/// The `serverInfo` message: no optional capability, no client-side encodings.
pub fn server_info(info: &ServerInfo) -> String {
    json!({
        "op": "serverInfo",
        "name": info.name,
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": info.metadata,
        "sessionId": info.session_id,
    })
    .to_string()
}

/// The `advertise` message of `channels`, channel `i` with id `i`.
pub fn advertise(channels: &[Channel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .enumerate()
        .map(|(id, c)| {
            json!({
                "id": id,
                "topic": c.topic,
                "encoding": MESSAGE_ENCODING,
                "schemaName": c.schema_name,
                "schema": c.schema,
                "schemaEncoding": SCHEMA_ENCODING,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": list }).to_string()
}

/// A `status` message.
pub fn status(level: StatusLevel, message: &str) -> String {
    json!({ "op": "status", "level": level.code(), "message": message }).to_string()
}

/// Writes a binary `messageData` message into `out` (cleared first).
pub fn message_data(subscription: u32, receive_time_ns: u64, payload: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(MESSAGE_DATA_HEADER + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&receive_time_ns.to_le_bytes());
    out.extend_from_slice(payload);
}

/// One subscription a client asks for: its own id, and the channel's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Subscription {
    /// Chosen by the client; it is the id in every `messageData` of this subscription.
    pub id: u32,
    /// An advertised channel id.
    pub channel_id: u32,
}

/// A text message from a client. Fields the protocol does not define are ignored (a newer
/// client may send more), fields it defines must have its types.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ClientMessage {
    /// `subscribe`: start these subscriptions.
    Subscribe(Vec<Subscription>),
    /// `unsubscribe`: end the subscriptions of these ids.
    Unsubscribe(Vec<u32>),
    /// Any other `op` (client publishing, parameters, services: none is offered).
    Unknown(String),
}

/// Why a client's text message is not a message of the protocol.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ClientMessageError {
    /// The text is not JSON.
    #[error("not JSON: {0}")]
    NotJson(String),
    /// JSON, but not an object with a string field `op`.
    #[error("not a JSON object with a string field `op`")]
    NoOp,
    /// A known `op` whose other fields are not those the protocol defines.
    #[error("`{op}` with malformed fields: {reason}")]
    Fields {
        /// The op.
        op: String,
        /// What serde said.
        reason: String,
    },
}

#[derive(Deserialize)]
struct SubscribeBody {
    subscriptions: Vec<Subscription>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct UnsubscribeBody {
    subscription_ids: Vec<u32>,
}

/// Parses a client's text message.
pub fn parse_client(text: &str) -> Result<ClientMessage, ClientMessageError> {
    let v: Value =
        serde_json::from_str(text).map_err(|e| ClientMessageError::NotJson(e.to_string()))?;
    let op = v
        .get("op")
        .and_then(Value::as_str)
        .ok_or(ClientMessageError::NoOp)?
        .to_owned();
    let fields = |e: serde_json::Error| ClientMessageError::Fields {
        op: op.clone(),
        reason: e.to_string(),
    };
    match op.as_str() {
        "subscribe" => {
            let b: SubscribeBody = serde_json::from_value(v).map_err(fields)?;
            Ok(ClientMessage::Subscribe(b.subscriptions))
        }
        "unsubscribe" => {
            let b: UnsubscribeBody = serde_json::from_value(v).map_err(fields)?;
            Ok(ClientMessage::Unsubscribe(b.subscription_ids))
        }
        _ => Ok(ClientMessage::Unknown(op)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn message_data_is_opcode_then_little_endian_id_and_time() {
        let mut out = vec![9; 3];
        message_data(0x0403_0201, 0x0c0b_0a09_0807_0605, b"{}", &mut out);
        assert_eq!(
            out,
            [1, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, b'{', b'}'],
            "{out:?}"
        );
    }

    #[test]
    fn server_messages_have_the_fields_of_the_spec() {
        let info = ServerInfo {
            name: "ehactl".into(),
            metadata: BTreeMap::from([("prefix".into(), "p".into())]),
            session_id: "42".into(),
        };
        let v: Value = serde_json::from_str(&server_info(&info)).unwrap();
        assert_eq!(v["op"], "serverInfo");
        assert_eq!(v["capabilities"], json!([]));
        assert_eq!(v["metadata"]["prefix"], "p");
        assert_eq!(v["sessionId"], "42");
        let ch = Channel {
            topic: "/a".into(),
            schema_name: "A".into(),
            schema: r#"{"type":"object"}"#.into(),
        };
        let v: Value = serde_json::from_str(&advertise(&[ch.clone(), ch])).unwrap();
        assert_eq!(v["op"], "advertise");
        assert_eq!(v["channels"][1]["id"], 1);
        assert_eq!(v["channels"][0]["encoding"], "json");
        assert_eq!(v["channels"][0]["schemaEncoding"], "jsonschema");
        assert_eq!(v["channels"][0]["schema"], r#"{"type":"object"}"#);
        let v: Value = serde_json::from_str(&status(StatusLevel::Warning, "x")).unwrap();
        assert_eq!(v, json!({"op": "status", "level": 1, "message": "x"}));
    }

    #[test]
    fn client_messages_parse_or_say_why_not() {
        assert_eq!(
            parse_client(r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2}]}"#),
            Ok(ClientMessage::Subscribe(vec![Subscription {
                id: 7,
                channel_id: 2
            }]))
        );
        assert_eq!(
            parse_client(r#"{"op":"unsubscribe","subscriptionIds":[7,8]}"#),
            Ok(ClientMessage::Unsubscribe(vec![7, 8]))
        );
        assert_eq!(
            parse_client(r#"{"op":"getParameters","parameterNames":[]}"#),
            Ok(ClientMessage::Unknown("getParameters".into()))
        );
        assert!(matches!(
            parse_client("{not json"),
            Err(ClientMessageError::NotJson(_))
        ));
        for no_op in ["[1]", r#"{"op":3}"#, "\"subscribe\""] {
            assert_eq!(
                parse_client(no_op),
                Err(ClientMessageError::NoOp),
                "{no_op}"
            );
        }
        for bad in [
            r#"{"op":"subscribe"}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":0}]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":4294967296,"channelId":0}]}"#,
            r#"{"op":"unsubscribe","subscriptionIds":"all"}"#,
        ] {
            assert!(
                matches!(parse_client(bad), Err(ClientMessageError::Fields { .. })),
                "{bad}"
            );
        }
    }
}
