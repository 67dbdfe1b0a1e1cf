//! The parameter service's wire types (docs/parameters.md): requests and responses of the
//! iceoryx2 request-response service `{prefix}/param` and the change records of
//! `{prefix}/param_log`.
//!
//! Text travels as UTF-8 in fixed-size byte arrays with an explicit length: a request's
//! `text` is `[axis.]key=value` assignments, one per line (`list` and `get` take keys or
//! nothing); a response's `text` is JSON (one object per line for `list` and `get`, one object
//! for `set`); a change record's `text` is one JSON object. The layouts follow the rules of
//! [`crate::wire`] (`#[repr(C)]`, no implicit padding, `layout_version` first).

use super::{LAYOUT_VERSION, WireType};

/// Bytes of a request's text.
pub const PARAM_REQUEST_TEXT: usize = 2048;
/// Bytes of a response's or a change record's text.
pub const PARAM_TEXT: usize = 4096;
/// Bytes of the requester's name.
pub const PARAM_WHO: usize = 64;

/// What a [`ParamRequest`] asks for.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamOp {
    /// Every parameter (or those whose key starts with a line of `text`), with unit, range,
    /// value and whether it may change while running.
    List = 1,
    /// The named keys' current values.
    Get = 2,
    /// One atomic change of every assignment in `text`.
    Set = 3,
}

impl ParamOp {
    /// The operation with wire value `v`, or `None`.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::List),
            2 => Some(Self::Get),
            3 => Some(Self::Set),
            _ => None,
        }
    }
}

/// A request to the parameter service, client → controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamRequest {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ParamOp`] as `u32`.
    pub op: u32,
    /// Chosen by the client; echoed in every response.
    pub request_id: u64,
    /// Send instant, `CLOCK_MONOTONIC` \[ns\].
    pub t_request_ns: u64,
    /// Valid bytes of `who`.
    pub who_len: u32,
    /// Valid bytes of `text`.
    pub text_len: u32,
    /// Who asks (`user@host pid N`, as the client says; recorded with the change).
    pub who: [u8; PARAM_WHO],
    /// UTF-8: one `[axis.]key=value` (set) or key (get, list) per line.
    pub text: [u8; PARAM_REQUEST_TEXT],
}

/// What a [`ParamResponse`] carries.
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamReply {
    /// Parameter entries (JSON lines); more responses follow.
    Entries = 1,
    /// The change was taken: `version`, `first_seq`, `t_first_ns`; `text` lists the changes.
    Accepted = 2,
    /// Refused: `refusal` says the class, `text` the reason.
    Refused = 3,
    /// The last response of a `list` or `get`.
    Done = 4,
}

impl ParamReply {
    /// The kind with wire value `v`, or `None`.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::Entries),
            2 => Some(Self::Accepted),
            3 => Some(Self::Refused),
            4 => Some(Self::Done),
            _ => None,
        }
    }
}

/// Why a request was refused ([`ParamResponse::refusal`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ParamRefusal {
    /// Not refused.
    None = 0,
    /// The request cannot be read: not UTF-8, a line without `=`, a value that is not TOML,
    /// another layout version, an unknown operation, a key given twice.
    Malformed = 1,
    /// No such parameter (or no such axis).
    UnknownKey = 2,
    /// A value outside its declared range.
    OutOfRange = 3,
    /// The parameter may not change while running (sample period, axis count, mode, …).
    NotLive = 4,
    /// The values break a rule between fields (e.g. thresholds not increasing).
    CrossField = 5,
    /// The controller's state forbids a change now (starting, stopping, or the last change
    /// still ramping).
    StateForbids = 6,
}

impl ParamRefusal {
    /// Every class, in wire order.
    pub const ALL: [ParamRefusal; 7] = [
        Self::None,
        Self::Malformed,
        Self::UnknownKey,
        Self::OutOfRange,
        Self::NotLive,
        Self::CrossField,
        Self::StateForbids,
    ];

    /// The class with wire value `v`, or `None`.
    pub const fn from_u32(v: u32) -> Option<Self> {
        if (v as usize) < Self::ALL.len() {
            Some(Self::ALL[v as usize])
        } else {
            None
        }
    }

    /// The name printed and recorded.
    pub const fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Malformed => "malformed",
            Self::UnknownKey => "unknown_key",
            Self::OutOfRange => "out_of_range",
            Self::NotLive => "not_live",
            Self::CrossField => "cross_field",
            Self::StateForbids => "state_forbids",
        }
    }
}

/// A response of the parameter service, controller → client.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamResponse {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ParamReply`] as `u32`.
    pub kind: u32,
    /// The request's `request_id`.
    pub request_id: u64,
    /// [`ParamRefusal`] as `u32` (0 unless `Refused`).
    pub refusal: u32,
    /// The active parameter set's version after this request.
    pub version: u32,
    /// `Accepted`: `seq` of the first sensor frame computed with the new values
    /// ([`crate::wire::NO_SAMPLE`] if none came yet).
    pub first_seq: u64,
    /// `Accepted`: when that frame was taken, `CLOCK_MONOTONIC` \[ns\] (0 if none yet).
    pub t_first_ns: u64,
    /// +1 per response of one request, from 0.
    pub part: u32,
    /// Valid bytes of `text`.
    pub text_len: u32,
    /// UTF-8 JSON (see the module docs).
    pub text: [u8; PARAM_TEXT],
}

/// Where a change came from ([`ParamLog::source`]).
#[repr(u32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ParamSource {
    /// A `set` on the parameter service.
    Request = 1,
    /// The config's `[[schedule]]`.
    Schedule = 2,
}

/// One parameter change as taken, controller → recorders (`{prefix}/param_log`). `text` is a
/// JSON object `{"changes": [{"key", "axis", "old", "new"}, …]}` (values as TOML text);
/// `ehactl replay` re-applies `new` at the journal step whose `param_version` is `version`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamLog {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`ParamSource`] as `u32`.
    pub source: u32,
    /// The version the change made active.
    pub version: u32,
    /// Valid bytes of `who`.
    pub who_len: u32,
    /// `seq` of the first sensor frame computed with it ([`crate::wire::NO_SAMPLE`] if none).
    pub first_seq: u64,
    /// The request's send instant (0 for a scheduled change) \[ns\].
    pub t_request_ns: u64,
    /// When the first frame computed with it was taken (0 if none) \[ns\].
    pub t_first_ns: u64,
    /// The request's `request_id` (0 for a scheduled change).
    pub request_id: u64,
    /// Who asked, as the request said.
    pub who: [u8; PARAM_WHO],
    /// Valid bytes of `text`.
    pub text_len: u32,
    /// Zero.
    pub _reserved: u32,
    /// UTF-8 JSON (see above).
    pub text: [u8; PARAM_TEXT],
}

/// `bytes[..len]` as text, `None` if `len` is too long or it is not UTF-8.
pub fn text_of(bytes: &[u8], len: u32) -> Option<&str> {
    std::str::from_utf8(bytes.get(..len as usize)?).ok()
}

/// `bytes[..len]` (clamped) as text, invalid UTF-8 replaced.
pub(super) fn lossy(bytes: &[u8], len: u32) -> String {
    String::from_utf8_lossy(&bytes[..(len as usize).min(bytes.len())]).into_owned()
}

/// Copy `s` into `buf` (cut at a character boundary if too long); returns the length written.
pub fn put_text(buf: &mut [u8], s: &str) -> u32 {
    let mut n = s.len().min(buf.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&s.as_bytes()[..n]);
    buf[n..].fill(0);
    n as u32
}

impl ParamRequest {
    /// A request of `op` with `text` (cut at [`PARAM_REQUEST_TEXT`] bytes) from `who`.
    pub fn new(op: ParamOp, request_id: u64, t_request_ns: u64, who: &str, text: &str) -> Self {
        let mut r = Self {
            layout_version: LAYOUT_VERSION,
            op: op as u32,
            request_id,
            t_request_ns,
            who_len: 0,
            text_len: 0,
            who: [0; PARAM_WHO],
            text: [0; PARAM_REQUEST_TEXT],
        };
        r.who_len = put_text(&mut r.who, who);
        r.text_len = put_text(&mut r.text, text);
        r
    }

    /// The text, `None` if it is not UTF-8 or `text_len` is too long.
    pub fn text(&self) -> Option<&str> {
        text_of(&self.text, self.text_len)
    }

    /// Who asked (lossy).
    pub fn who(&self) -> String {
        lossy(&self.who, self.who_len)
    }
}

impl ParamResponse {
    /// A response of `kind` to `request_id` with `text` (cut at [`PARAM_TEXT`] bytes).
    pub fn new(kind: ParamReply, request_id: u64, text: &str) -> Self {
        let mut r = Self {
            layout_version: LAYOUT_VERSION,
            kind: kind as u32,
            request_id,
            refusal: 0,
            version: 0,
            first_seq: super::NO_SAMPLE,
            t_first_ns: 0,
            part: 0,
            text_len: 0,
            text: [0; PARAM_TEXT],
        };
        r.text_len = put_text(&mut r.text, text);
        r
    }

    /// The text, `None` if it is not UTF-8 or `text_len` is too long.
    pub fn text(&self) -> Option<&str> {
        text_of(&self.text, self.text_len)
    }
}

impl ParamLog {
    /// A record of a change.
    pub fn new(source: ParamSource, version: u32, who: &str, text: &str) -> Self {
        let mut r = Self {
            layout_version: LAYOUT_VERSION,
            source: source as u32,
            version,
            who_len: 0,
            first_seq: super::NO_SAMPLE,
            t_request_ns: 0,
            t_first_ns: 0,
            request_id: 0,
            who: [0; PARAM_WHO],
            text_len: 0,
            _reserved: 0,
            text: [0; PARAM_TEXT],
        };
        r.who_len = put_text(&mut r.who, who);
        r.text_len = put_text(&mut r.text, text);
        r
    }

    /// The text, `None` if it is not UTF-8 or `text_len` is too long.
    pub fn text(&self) -> Option<&str> {
        text_of(&self.text, self.text_len)
    }

    /// Who asked (lossy).
    pub fn who(&self) -> String {
        lossy(&self.who, self.who_len)
    }
}

impl WireType for ParamRequest {
    const TYPE_NAME: &'static str = "ehactl.ParamRequest.v4";
}
impl WireType for ParamResponse {
    const TYPE_NAME: &'static str = "ehactl.ParamResponse.v4";
}
impl WireType for ParamLog {
    const TYPE_NAME: &'static str = "ehactl.ParamLog.v4";
}

const _: () = {
    use core::mem::size_of;
    assert!(size_of::<ParamRequest>() == 2 * 4 + 2 * 8 + 2 * 4 + PARAM_WHO + PARAM_REQUEST_TEXT);
    assert!(size_of::<ParamResponse>() == 2 * 4 + 8 + 2 * 4 + 2 * 8 + 2 * 4 + PARAM_TEXT);
    assert!(size_of::<ParamLog>() == 4 * 4 + 4 * 8 + PARAM_WHO + 2 * 4 + PARAM_TEXT);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_cut_at_a_character_boundary() {
        let mut buf = [0u8; 5];
        assert_eq!(put_text(&mut buf, "ab€c"), 5);
        assert_eq!(text_of(&buf, 5), Some("ab€"));
        assert_eq!(put_text(&mut buf, "aaaa€"), 4);
        assert_eq!(text_of(&buf, 4), Some("aaaa"));
        assert_eq!(text_of(&buf, 9), None);
    }

    #[test]
    fn codes_round_trip() {
        for (i, r) in ParamRefusal::ALL.iter().enumerate() {
            assert_eq!(ParamRefusal::from_u32(i as u32), Some(*r));
        }
        assert_eq!(ParamRefusal::from_u32(7), None);
        for op in [ParamOp::List, ParamOp::Get, ParamOp::Set] {
            assert_eq!(ParamOp::from_u32(op as u32), Some(op));
        }
        assert_eq!(ParamOp::from_u32(0), None);
        let r = ParamRequest::new(ParamOp::Set, 7, 9, "me", "controller.k_per_s=15");
        assert_eq!(r.text(), Some("controller.k_per_s=15"));
        assert_eq!(r.who(), "me");
    }
}
