//! The channels of a recording: topics, their JSON schemas, and the messages — each wire
//! frame as a JSON object with the wire's field names (units in the names), and back.
//!
//! Why JSON (message encoding `json`, schema encoding `jsonschema`): Foxglove and Lichtblick
//! decode it natively and offer every field for plotting by name; the Python `mcap` package
//! decodes it with `json.loads`, with no generated code on either side; the schema travels in
//! the file. It costs bytes (about three times the binary frame before compression; zstd takes
//! most of that back, `docs/recording.md` has the figures) and a print/parse per value, which
//! the recorder does off the real-time path. Numbers round-trip bit for bit: f64 are printed
//! shortest-exact and parsed exactly (`serde_json` with `float_roundtrip`), u64 as integers.
//! JSON has no NaN or infinity: those are written as the strings `"NaN"`, `"Infinity"` and
//! `"-Infinity"` (only refused sensor frames carry them in practice).
//!
//! | topic | schema | one message per | from |
//! |---|---|---|---|
//! | `/ehactl/cycle` | `ehactl.Cycle` | journal frame: what the controller's core was given in one step (requests, the sensor frame taken, its answer, stale cycle, overrun check, timeout) | `{prefix}/journal` |
//! | `/ehactl/telemetry` | `ehactl.Telemetry` | cycle whose pipelines ran: reference, estimates, gains, `S`, `Q`, `D̂`, `u` | `{prefix}/telemetry` |
//! | `/ehactl/status` | `ehactl.Status` | status frame (every `safety.status_every_cycles` cycles and on every change) | `{prefix}/status` |
//! | `/ehactl/plant` | `ehactl.PlantTruth` | simulated plant period: true position, applied command, latch | `{prefix}/plant` |
//! | `/ehactl/events` | `ehactl.Event` | state change, operator request, recorder note (start, gap, write failure, end) | the recorder |
//! | `/ehactl/params` | `ehactl.ParamChange` | parameter change taken (version, who, first sample, every key's old and new value) | `{prefix}/param_log` |
//!
//! Pure: no I/O, no clock.

use serde::de::{self, Deserializer, Visitor};
use serde::ser::Serializer;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::wire::{
    CommandAxis, CommandFrame, ControlFrame, ControlRequest, ControllerState, FaultCode,
    JOURNAL_CONNECTED, JOURNAL_FINISHED, JOURNAL_FRAME, JOURNAL_INPUT_TIMEOUT, JOURNAL_OVERRAN,
    JOURNAL_OVERRUN_CHECKED, JOURNAL_PARAMS, JOURNAL_REQUESTS, JOURNAL_REQUESTS_OVERFLOW,
    JOURNAL_STALE, JournalFrame, MAX_AXES, NO_AXIS, NO_SAMPLE, ParamLog, ParamSource, PlantAxis,
    PlantFrame, RecorderState, SensorAxis, SensorFrame, StatusAxis, StatusFrame, TelemetryAxis,
    TelemetryFrame,
};

/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// One channel of a recording.
#[derive(Clone, Copy, Debug)]
pub struct ChannelSpec {
    /// The MCAP topic.
    pub topic: &'static str,
    /// The schema's name.
    pub schema_name: &'static str,
    /// The JSON Schema of its messages.
    pub schema: fn() -> Value,
}

/// Index of `/ehactl/cycle` in [`CHANNELS`].
pub const CYCLE: usize = 0;
/// Index of `/ehactl/telemetry` in [`CHANNELS`].
pub const TELEMETRY: usize = 1;
/// Index of `/ehactl/status` in [`CHANNELS`].
pub const STATUS: usize = 2;
/// Index of `/ehactl/plant` in [`CHANNELS`].
pub const PLANT: usize = 3;
/// Index of `/ehactl/events` in [`CHANNELS`].
pub const EVENTS: usize = 4;
/// Index of `/ehactl/params` in [`CHANNELS`].
pub const PARAMS: usize = 5;

/// Every channel, in the order of the index constants.
pub const CHANNELS: [ChannelSpec; 6] = [
    ChannelSpec {
        topic: "/ehactl/cycle",
        schema_name: "ehactl.Cycle",
        schema: cycle_schema,
    },
    ChannelSpec {
        topic: "/ehactl/telemetry",
        schema_name: "ehactl.Telemetry",
        schema: telemetry_schema,
    },
    ChannelSpec {
        topic: "/ehactl/status",
        schema_name: "ehactl.Status",
        schema: status_schema,
    },
    ChannelSpec {
        topic: "/ehactl/plant",
        schema_name: "ehactl.PlantTruth",
        schema: plant_schema,
    },
    ChannelSpec {
        topic: "/ehactl/events",
        schema_name: "ehactl.Event",
        schema: event_schema,
    },
    ChannelSpec {
        topic: "/ehactl/params",
        schema_name: "ehactl.ParamChange",
        schema: params_schema,
    },
];

/// The index in [`CHANNELS`] of `topic`.
pub fn index(topic: &str) -> Option<usize> {
    CHANNELS.iter().position(|c| c.topic == topic)
}

// ------------------------------------------------------------------------------------------
// f64 that survive JSON
// ------------------------------------------------------------------------------------------

/// An `f64` written as a JSON number when finite, else as `"NaN"`, `"Infinity"` or
/// `"-Infinity"`; read back from either, bit for bit (NaN as the canonical quiet NaN).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Num(pub f64);

impl Serialize for Num {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("Infinity")
        } else {
            s.serialize_str("-Infinity")
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or \"NaN\", \"Infinity\", \"-Infinity\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Num, E> {
                match v {
                    "NaN" => Ok(Num(f64::NAN)),
                    "Infinity" => Ok(Num(f64::INFINITY)),
                    "-Infinity" => Ok(Num(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

// ------------------------------------------------------------------------------------------
// Messages
// ------------------------------------------------------------------------------------------

/// `/ehactl/cycle`: one [`JournalFrame`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleMsg {
    /// Journal `seq` (+1 per frame; gaps are lost frames).
    pub seq: u64,
    /// The controller's loop cycles after this step.
    pub cycles: u64,
    /// Wake-up of the step, `CLOCK_MONOTONIC` \[ns\].
    pub t_wake_ns: u64,
    /// When the sensor frame was taken (or the step ran) \[ns\].
    pub t_taken_ns: u64,
    /// What reached the core.
    pub events: EventsMsg,
    /// Operator requests handed to the core in this step, in order (before the frame).
    pub requests: Vec<RequestMsg>,
    /// The sensor frame taken (`events.frame`), all axis slots.
    pub sensor: Option<SensorMsg>,
    /// Its answer (`events.frame`).
    pub command: Option<CommandMsg>,
    /// With `events.params`: the version of the parameter change handed to the core in this
    /// step (its `/ehactl/params` record has the same `version`); 0 otherwise. Absent in
    /// recordings made before live parameters: 0.
    #[serde(default)]
    pub param_version: u32,
}

/// The `JOURNAL_*` bits of a [`CycleMsg`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventsMsg {
    /// The services were opened (`Starting → Armed`).
    pub connected: bool,
    /// A sensor frame was taken and answered.
    pub frame: bool,
    /// A cycle without a new frame (timer and triggered modes).
    pub stale: bool,
    /// The overrun check ran (timer and triggered modes).
    pub overrun_checked: bool,
    /// The command went out after the next period began.
    pub overran: bool,
    /// Lockstep: no frame for `realtime.lockstep_timeout_s`.
    pub input_timeout: bool,
    /// The controller's last journal frame.
    pub finished: bool,
    /// More requests came in this step than a journal frame holds.
    pub requests_overflow: bool,
    /// A parameter change was handed to the core at this step's cycle boundary, after the
    /// requests and before the frame (`param_version` names it).
    #[serde(default)]
    pub params: bool,
}

/// An operator request ([`ControlFrame`]).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RequestMsg {
    /// The frame's `layout_version`.
    pub layout_version: u32,
    /// The request code (1 re-arm, 2 stop).
    pub request: u32,
    /// `rearm`, `stop` or `unknown`.
    pub request_name: String,
    /// The sender's id.
    pub request_id: u64,
    /// Send instant \[ns\].
    pub t_request_ns: u64,
}

/// A [`SensorFrame`] as taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorMsg {
    /// The frame's `layout_version`.
    pub layout_version: u32,
    /// Axes the frame said it has.
    pub axis_count: u32,
    /// Sensor `seq`.
    pub seq: u64,
    /// Sample instant \[ns\].
    pub t_sample_ns: u64,
    /// The axis slots the frame says it uses (`axis_count`, at most [`MAX_AXES`]; all of them
    /// for a count above that): the core reads no other slot, so a replay needs no other.
    pub axes: Vec<SensorAxisMsg>,
}

/// One axis slot of a [`SensorMsg`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorAxisMsg {
    /// Measured position \[m\].
    pub y_m: Num,
    /// Measured load pressure \[Pa\].
    pub p_l_pa: Num,
    /// Measured spool signal \[V\].
    pub v_e_v: Num,
    /// Status bits (`STATUS_*`).
    pub status: u32,
}

/// A [`CommandFrame`] as sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandMsg {
    /// Axes in use.
    pub axis_count: u32,
    /// Command `seq`.
    pub seq: u64,
    /// The answered sensor `seq`.
    pub sample_seq: u64,
    /// That frame's sample instant \[ns\].
    pub t_sample_ns: u64,
    /// When the command was handed to iceoryx2 \[ns\].
    pub t_command_ns: u64,
    /// Controller state (wire value).
    pub state: u32,
    /// `starting`, `armed`, `running`, `safe_hold`, `stopped`.
    pub state_name: String,
    /// Fault code (wire value; 0 in Running).
    pub fault_code: u32,
    /// Its name.
    pub fault_name: String,
    /// The axis that caused the fault (0-based), `null` when the fault is the whole rig's
    /// or there is none (the wire's `NO_AXIS`).
    #[serde(default)]
    pub fault_axis: Option<u32>,
    /// Valve command per axis in use \[V\].
    pub u_v: Vec<Num>,
}

/// `/ehactl/telemetry`: one [`TelemetryFrame`] (axes in use only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TelemetryMsg {
    /// Telemetry `seq` (+1 per frame; gaps are lost frames).
    pub seq: u64,
    /// The sensor frame used.
    pub sample_seq: u64,
    /// Its sample instant \[ns\].
    pub t_sample_ns: u64,
    /// Controller wake-up \[ns\].
    pub t_wake_ns: u64,
    /// Sensor frame taken \[ns\].
    pub t_taken_ns: u64,
    /// Command sent \[ns\].
    pub t_command_ns: u64,
    /// Axes in use.
    pub axis_count: u32,
    /// The version of the parameter set this cycle was computed with (0: as started).
    #[serde(default)]
    pub param_version: u32,
    /// Parameter changes taken so far.
    #[serde(default)]
    pub param_changes: u32,
    /// Per axis in use.
    pub axes: Vec<TelemetryAxisMsg>,
}

/// The names of [`TelemetryAxis`]'s fields, in wire order (units in the names).
pub const TELEMETRY_FIELDS: [&str; 21] = [
    "ref_y_m",
    "ref_y_dot_m_s",
    "y_hat_m",
    "y_dot_hat_m_s",
    "p_l_hat_pa",
    "v_e_hat_v",
    "v_e_dot_hat_v_s",
    "x3_hat_m_s2",
    "phi2_hat_m_s2",
    "phi3_hat_pa_s",
    "phi5_hat_v_s2",
    "m_y",
    "m_p_l",
    "m_v_e",
    "s_m_s2",
    "q_m_s3",
    "phi_bl_m_s2",
    "d_hat_m_s3",
    "d_f_m_s3",
    "bias_filtered_v",
    "u_v",
];

/// One axis of a [`TelemetryMsg`]: the fields of [`TelemetryAxis`], same names and units.
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TelemetryAxisMsg {
    pub ref_y_m: Num,
    pub ref_y_dot_m_s: Num,
    pub y_hat_m: Num,
    pub y_dot_hat_m_s: Num,
    pub p_l_hat_pa: Num,
    pub v_e_hat_v: Num,
    pub v_e_dot_hat_v_s: Num,
    pub x3_hat_m_s2: Num,
    pub phi2_hat_m_s2: Num,
    pub phi3_hat_pa_s: Num,
    pub phi5_hat_v_s2: Num,
    pub m_y: Num,
    pub m_p_l: Num,
    pub m_v_e: Num,
    pub s_m_s2: Num,
    pub q_m_s3: Num,
    pub phi_bl_m_s2: Num,
    pub d_hat_m_s3: Num,
    pub d_f_m_s3: Num,
    pub bias_filtered_v: Num,
    pub u_v: Num,
}

/// `/ehactl/status`: one [`StatusFrame`], with names beside the codes.
#[allow(missing_docs)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusMsg {
    pub seq: u64,
    pub t_status_ns: u64,
    pub state: u32,
    pub state_name: String,
    pub fault_code: u32,
    pub fault_name: String,
    pub axis_count: u32,
    pub last_sample_seq: u64,
    pub cycles: u64,
    pub stale_cycles: u64,
    pub rejected_frames: u64,
    pub lost_frames: u64,
    pub overruns: u64,
    pub skipped_periods: u64,
    pub deadline_misses: u64,
    pub state_changes: u64,
    pub safe_holds: u64,
    pub rearms: u64,
    pub compute_last_ns: u64,
    pub compute_max_ns: u64,
    pub wake_late_max_ns: u64,
    /// Refusals per class, in the wire's order ([`REJECTION_CLASSES`]).
    pub rejections: Vec<u64>,
    pub recorder: u32,
    pub recorder_name: String,
    pub journal_dropped: u64,
    /// The version of the active parameter set (0: as started).
    #[serde(default)]
    pub param_version: u32,
    /// Parameter changes taken so far.
    #[serde(default)]
    pub param_changes: u64,
    /// Samples left in the ramp (or reference blend) of the last change.
    #[serde(default)]
    pub param_ramp_left: u64,
    /// The axis that caused the fault (0-based), `null` when the fault is the whole rig's or
    /// there is none.
    #[serde(default)]
    pub fault_axis: Option<u32>,
    /// Per axis in use (`axis_count`): what each did since the previous status frame and
    /// what it caused so far.
    #[serde(default)]
    pub axes: Vec<StatusAxisMsg>,
}

/// One axis of a [`StatusMsg`]: the fields of [`StatusAxis`], same names and units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StatusAxisMsg {
    /// Largest `|y_ref − y|` of the frames since the previous status frame \[m\].
    pub err_abs_max_m: Num,
    /// The axis's last command \[V\].
    pub u_v: Num,
    /// Sensor frames refused for this axis's values so far.
    pub refused: u32,
    /// SafeHolds this axis caused so far.
    pub faults: u32,
}

impl From<&StatusAxis> for StatusAxisMsg {
    fn from(a: &StatusAxis) -> Self {
        Self {
            err_abs_max_m: Num(a.err_abs_max_m),
            u_v: Num(a.u_v),
            refused: a.refused,
            faults: a.faults,
        }
    }
}

/// The wire's `fault_axis` as a message field: `None` for [`NO_AXIS`].
pub fn axis_of(fault_axis: u32) -> Option<u32> {
    (fault_axis != NO_AXIS).then_some(fault_axis)
}

/// The refusal classes of [`StatusMsg::rejections`], in order.
pub const REJECTION_CLASSES: [&str; 9] = [
    "layout",
    "non_finite",
    "out_of_range",
    "duplicate",
    "out_of_order",
    "jump",
    "time_backwards",
    "frozen",
    "flagged",
];

/// `/ehactl/plant`: one [`PlantFrame`] (axes in use only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantMsg {
    /// The sample's `seq`.
    pub seq: u64,
    /// The sample's instant \[ns\].
    pub t_sample_ns: u64,
    /// Axes in use.
    pub axis_count: u32,
    /// Per axis in use.
    pub axes: Vec<PlantAxisMsg>,
}

/// One axis of a [`PlantMsg`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlantAxisMsg {
    /// True position before sensor noise \[m\].
    pub y_true_m: Num,
    /// Command applied over the period \[V\].
    pub u_applied_v: Num,
    /// The plant's watchdog holds its safe command.
    pub latched: bool,
}

/// `/ehactl/events`: something worth a line in a log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    /// When, `CLOCK_MONOTONIC` \[ns\].
    pub t_ns: u64,
    /// `state`, `request`, `recorder`.
    pub kind: String,
    /// What happened, in words.
    pub message: String,
    /// The controller state after it (`state` events).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_name: Option<String>,
    /// The fault code's name (`state` events into SafeHold).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault_name: Option<String>,
}

/// `/ehactl/params`: one parameter change as taken ([`ParamLog`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamsMsg {
    /// The version the change made active (the journal step that took it carries it).
    pub version: u32,
    /// `request` (a `set` on the parameter service) or `schedule` (the config's
    /// `[[schedule]]`).
    pub source: String,
    /// Who asked, as the request said.
    pub who: String,
    /// `seq` of the first sensor frame computed with it (`null`: none came).
    pub first_seq: Option<u64>,
    /// The request's send instant (0 for a scheduled change) \[ns\].
    pub t_request_ns: u64,
    /// When the first frame computed with it was taken (0 if none) \[ns\].
    pub t_first_ns: u64,
    /// The request's id (0 for a scheduled change).
    pub request_id: u64,
    /// What changed, in the order given.
    pub changes: Vec<ParamChangeMsg>,
}

/// One key of a [`ParamsMsg`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParamChangeMsg {
    /// The dotted key (`controller.k_per_s`).
    pub key: String,
    /// The axis, or `null` for every axis.
    pub axis: Option<usize>,
    /// The value before, as TOML text (`absent` if the key was not set).
    pub old: String,
    /// The value after, as TOML text.
    pub new: String,
}

/// Why a [`ParamLog`] could not become a [`ParamsMsg`].
#[derive(Debug, thiserror::Error)]
pub enum ParamsMsgError {
    /// Its text is not UTF-8 (or its length is wrong).
    #[error("parameter change version {0}: the text is not UTF-8")]
    Text(u32),
    /// Its text is not the JSON object of changes.
    #[error("parameter change version {version}: {source}")]
    Json {
        /// The change's version.
        version: u32,
        /// The cause.
        source: serde_json::Error,
    },
}

impl ParamsMsg {
    /// The record of `p`, its JSON text parsed into `changes`.
    pub fn from_log(p: &ParamLog) -> Result<Self, ParamsMsgError> {
        #[derive(Deserialize)]
        struct Text {
            changes: Vec<ParamChangeMsg>,
        }
        let text = p.text().ok_or(ParamsMsgError::Text(p.version))?;
        let t: Text = serde_json::from_str(text).map_err(|source| ParamsMsgError::Json {
            version: p.version,
            source,
        })?;
        let source = match p.source {
            s if s == ParamSource::Request as u32 => "request".to_owned(),
            s if s == ParamSource::Schedule as u32 => "schedule".to_owned(),
            s => format!("unknown({s})"),
        };
        Ok(Self {
            version: p.version,
            source,
            who: p.who(),
            first_seq: (p.first_seq != NO_SAMPLE).then_some(p.first_seq),
            t_request_ns: p.t_request_ns,
            t_first_ns: p.t_first_ns,
            request_id: p.request_id,
            changes: t.changes,
        })
    }
}

// ------------------------------------------------------------------------------------------
// Frames ⇄ messages
// ------------------------------------------------------------------------------------------

/// The name of a controller state, as summaries write it (`safe_hold`, …).
pub fn state_text(s: ControllerState) -> &'static str {
    match s {
        ControllerState::Starting => "starting",
        ControllerState::Armed => "armed",
        ControllerState::Running => "running",
        ControllerState::SafeHold => "safe_hold",
        ControllerState::Stopped => "stopped",
    }
}

fn state_name(v: u32) -> String {
    ControllerState::from_u32(v).map_or_else(|| format!("unknown({v})"), |s| state_text(s).into())
}

fn fault_name(v: u32) -> String {
    FaultCode::from_u32(v).map_or_else(|| format!("unknown({v})"), |c| c.name().to_owned())
}

fn request_name(v: u32) -> &'static str {
    match ControlRequest::from_u32(v) {
        Some(ControlRequest::Rearm) => "rearm",
        Some(ControlRequest::Stop) => "stop",
        None => "unknown",
    }
}

fn active(axis_count: u32) -> usize {
    (axis_count as usize).min(MAX_AXES)
}

/// The sensor slots a message keeps: those in use, or every slot when the count is not one
/// a frame may have (0 or above [`MAX_AXES`]: a frame refused as layout keeps all it held).
fn active_or_all(axis_count: u32) -> usize {
    match axis_count as usize {
        n @ 1..=MAX_AXES => n,
        _ => MAX_AXES,
    }
}

impl From<&JournalFrame> for CycleMsg {
    fn from(j: &JournalFrame) -> Self {
        let frame = j.has(JOURNAL_FRAME);
        Self {
            seq: j.seq,
            cycles: j.cycles,
            t_wake_ns: j.t_wake_ns,
            t_taken_ns: j.t_taken_ns,
            events: EventsMsg {
                connected: j.has(JOURNAL_CONNECTED),
                frame,
                stale: j.has(JOURNAL_STALE),
                overrun_checked: j.has(JOURNAL_OVERRUN_CHECKED),
                overran: j.has(JOURNAL_OVERRAN),
                input_timeout: j.has(JOURNAL_INPUT_TIMEOUT),
                finished: j.has(JOURNAL_FINISHED),
                requests_overflow: j.has(JOURNAL_REQUESTS_OVERFLOW),
                params: j.has(JOURNAL_PARAMS),
            },
            requests: j
                .requests()
                .iter()
                .map(|r| RequestMsg {
                    layout_version: r.layout_version,
                    request: r.request,
                    request_name: request_name(r.request).to_owned(),
                    request_id: r.request_id,
                    t_request_ns: r.t_request_ns,
                })
                .collect(),
            sensor: frame.then(|| SensorMsg::from(&j.sensor)),
            command: frame.then(|| CommandMsg::from(&j.command)),
            param_version: j.param_version,
        }
    }
}

impl CycleMsg {
    /// The journal frame this message was made from (the round trip is exact for every
    /// field the controller's core reads).
    pub fn to_frame(&self) -> JournalFrame {
        let e = &self.events;
        let mut j = JournalFrame::zeroed();
        for (bit, on) in [
            (JOURNAL_CONNECTED, e.connected),
            (JOURNAL_FRAME, e.frame),
            (JOURNAL_STALE, e.stale),
            (JOURNAL_OVERRUN_CHECKED, e.overrun_checked),
            (JOURNAL_OVERRAN, e.overran),
            (JOURNAL_INPUT_TIMEOUT, e.input_timeout),
            (JOURNAL_FINISHED, e.finished),
            (JOURNAL_REQUESTS_OVERFLOW, e.requests_overflow),
            (JOURNAL_PARAMS, e.params),
        ] {
            if on {
                j.events |= bit;
            }
        }
        j.seq = self.seq;
        j.cycles = self.cycles;
        j.t_wake_ns = self.t_wake_ns;
        j.t_taken_ns = self.t_taken_ns;
        j.param_version = self.param_version;
        for (slot, r) in j.requests.iter_mut().zip(&self.requests) {
            *slot = ControlFrame {
                layout_version: r.layout_version,
                request: r.request,
                request_id: r.request_id,
                t_request_ns: r.t_request_ns,
            };
        }
        j.request_count = self.requests.len().min(JOURNAL_REQUESTS) as u32;
        if let Some(s) = &self.sensor {
            j.sensor = s.to_frame();
        }
        if let Some(c) = &self.command {
            j.command = c.to_frame();
        }
        j
    }
}

impl From<&SensorFrame> for SensorMsg {
    fn from(f: &SensorFrame) -> Self {
        Self {
            layout_version: f.layout_version,
            axis_count: f.axis_count,
            seq: f.seq,
            t_sample_ns: f.t_sample_ns,
            axes: f.axes[..active_or_all(f.axis_count)]
                .iter()
                .map(|a| SensorAxisMsg {
                    y_m: Num(a.y_m),
                    p_l_pa: Num(a.p_l_pa),
                    v_e_v: Num(a.v_e_v),
                    status: a.status,
                })
                .collect(),
        }
    }
}

impl SensorMsg {
    /// The sensor frame (reserved words zero; missing slots zero).
    pub fn to_frame(&self) -> SensorFrame {
        let mut f = SensorFrame::zeroed();
        f.layout_version = self.layout_version;
        f.axis_count = self.axis_count;
        f.seq = self.seq;
        f.t_sample_ns = self.t_sample_ns;
        for (slot, a) in f.axes.iter_mut().zip(&self.axes) {
            *slot = SensorAxis {
                y_m: a.y_m.0,
                p_l_pa: a.p_l_pa.0,
                v_e_v: a.v_e_v.0,
                status: a.status,
                _reserved: 0,
            };
        }
        f
    }
}

impl From<&CommandFrame> for CommandMsg {
    fn from(c: &CommandFrame) -> Self {
        Self {
            axis_count: c.axis_count,
            seq: c.seq,
            sample_seq: c.sample_seq,
            t_sample_ns: c.t_sample_ns,
            t_command_ns: c.t_command_ns,
            state: c.controller_state,
            state_name: state_name(c.controller_state),
            fault_code: c.fault_code,
            fault_name: fault_name(c.fault_code),
            fault_axis: axis_of(c.fault_axis),
            u_v: c.axes[..active(c.axis_count)]
                .iter()
                .map(|a| Num(a.u_v))
                .collect(),
        }
    }
}

impl CommandMsg {
    /// The command frame (slots above `axis_count` zero, as the controller sends them).
    pub fn to_frame(&self) -> CommandFrame {
        let mut c = CommandFrame::zeroed();
        c.axis_count = self.axis_count;
        c.seq = self.seq;
        c.sample_seq = self.sample_seq;
        c.t_sample_ns = self.t_sample_ns;
        c.t_command_ns = self.t_command_ns;
        c.controller_state = self.state;
        c.fault_code = self.fault_code;
        c.fault_axis = self.fault_axis.unwrap_or(NO_AXIS);
        for (slot, u) in c.axes.iter_mut().zip(&self.u_v) {
            *slot = CommandAxis { u_v: u.0 };
        }
        c
    }
}

impl From<&TelemetryAxis> for TelemetryAxisMsg {
    fn from(t: &TelemetryAxis) -> Self {
        Self {
            ref_y_m: Num(t.ref_y_m),
            ref_y_dot_m_s: Num(t.ref_y_dot_m_s),
            y_hat_m: Num(t.y_hat_m),
            y_dot_hat_m_s: Num(t.y_dot_hat_m_s),
            p_l_hat_pa: Num(t.p_l_hat_pa),
            v_e_hat_v: Num(t.v_e_hat_v),
            v_e_dot_hat_v_s: Num(t.v_e_dot_hat_v_s),
            x3_hat_m_s2: Num(t.x3_hat_m_s2),
            phi2_hat_m_s2: Num(t.phi2_hat_m_s2),
            phi3_hat_pa_s: Num(t.phi3_hat_pa_s),
            phi5_hat_v_s2: Num(t.phi5_hat_v_s2),
            m_y: Num(t.m_y),
            m_p_l: Num(t.m_p_l),
            m_v_e: Num(t.m_v_e),
            s_m_s2: Num(t.s_m_s2),
            q_m_s3: Num(t.q_m_s3),
            phi_bl_m_s2: Num(t.phi_bl_m_s2),
            d_hat_m_s3: Num(t.d_hat_m_s3),
            d_f_m_s3: Num(t.d_f_m_s3),
            bias_filtered_v: Num(t.bias_filtered_v),
            u_v: Num(t.u_v),
        }
    }
}

impl From<&TelemetryFrame> for TelemetryMsg {
    fn from(t: &TelemetryFrame) -> Self {
        Self {
            seq: t.seq,
            sample_seq: t.sample_seq,
            t_sample_ns: t.t_sample_ns,
            t_wake_ns: t.t_wake_ns,
            t_taken_ns: t.t_taken_ns,
            t_command_ns: t.t_command_ns,
            axis_count: t.axis_count,
            param_version: t.param_version,
            param_changes: t.param_changes,
            axes: t.active_axes().iter().map(TelemetryAxisMsg::from).collect(),
        }
    }
}

impl From<&StatusFrame> for StatusMsg {
    fn from(s: &StatusFrame) -> Self {
        Self {
            seq: s.seq,
            t_status_ns: s.t_status_ns,
            state: s.state,
            state_name: state_name(s.state),
            fault_code: s.fault_code,
            fault_name: fault_name(s.fault_code),
            axis_count: s.axis_count,
            last_sample_seq: s.last_sample_seq,
            cycles: s.cycles,
            stale_cycles: s.stale_cycles,
            rejected_frames: s.rejected_frames,
            lost_frames: s.lost_frames,
            overruns: s.overruns,
            skipped_periods: s.skipped_periods,
            deadline_misses: s.deadline_misses,
            state_changes: s.state_changes,
            safe_holds: s.safe_holds,
            rearms: s.rearms,
            compute_last_ns: s.compute_last_ns,
            compute_max_ns: s.compute_max_ns,
            wake_late_max_ns: s.wake_late_max_ns,
            rejections: s.rejections.to_vec(),
            recorder: s.recorder,
            recorder_name: RecorderState::from_u32(s.recorder)
                .map_or_else(|| format!("unknown({})", s.recorder), |r| r.name().into()),
            journal_dropped: s.journal_dropped,
            param_version: s.param_version,
            param_changes: s.param_changes,
            param_ramp_left: s.param_ramp_left,
            fault_axis: axis_of(s.fault_axis),
            axes: s.axes[..active(s.axis_count)]
                .iter()
                .map(StatusAxisMsg::from)
                .collect(),
        }
    }
}

impl From<&PlantFrame> for PlantMsg {
    fn from(p: &PlantFrame) -> Self {
        Self {
            seq: p.seq,
            t_sample_ns: p.t_sample_ns,
            axis_count: p.axis_count,
            axes: p.axes[..active(p.axis_count)]
                .iter()
                .map(|a: &PlantAxis| PlantAxisMsg {
                    y_true_m: Num(a.y_true_m),
                    u_applied_v: Num(a.u_applied_v),
                    latched: a.latched != 0,
                })
                .collect(),
        }
    }
}

// ------------------------------------------------------------------------------------------
// Schemas
// ------------------------------------------------------------------------------------------

/// A JSON number, with a description.
fn number(d: &str) -> Value {
    json!({ "type": "number", "description": d })
}

/// A measured value from outside: a number, or `"NaN"` / `"Infinity"` / `"-Infinity"`.
fn measured(d: &str) -> Value {
    json!({
        "type": ["number", "string"],
        "description": format!("{d}; a non-finite value is the string \"NaN\", \"Infinity\" or \"-Infinity\"")
    })
}

fn integer(d: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": d })
}

fn string(d: &str) -> Value {
    json!({ "type": "string", "description": d })
}

fn boolean(d: &str) -> Value {
    json!({ "type": "boolean", "description": d })
}

fn object(title: &str, d: &str, props: &[(&str, Value)]) -> Value {
    let mut p = serde_json::Map::new();
    for (k, v) in props {
        p.insert((*k).to_owned(), v.clone());
    }
    let required: Vec<&str> = props.iter().map(|(k, _)| *k).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": d,
        "type": "object",
        "properties": p,
        "required": required,
    })
}

fn array(items: Value, d: &str) -> Value {
    json!({ "type": "array", "items": items, "description": d })
}

fn sensor_schema() -> Value {
    let axis = object(
        "ehactl.SensorAxis",
        "one axis slot as measured",
        &[
            ("y_m", measured("measured piston position [m]")),
            ("p_l_pa", measured("measured load pressure P_L [Pa]")),
            ("v_e_v", measured("measured spool signal v_e [V]")),
            (
                "status",
                integer(
                    "status bits: 0 safe command latched, 1 simulated, 2 sensor fault, 3 end of run",
                ),
            ),
        ],
    );
    let mut s = object(
        "ehactl.Sensor",
        "the sensor frame the controller took",
        &[
            ("layout_version", integer("the frame's layout version")),
            ("axis_count", integer("axes the frame says it has")),
            ("seq", integer("sensor seq, +1 per sample")),
            (
                "t_sample_ns",
                integer("sample instant, CLOCK_MONOTONIC [ns]"),
            ),
            (
                "axes",
                array(
                    axis,
                    "the axis slots in use (axis_count; all 16 when the count is 0 or above 16)",
                ),
            ),
        ],
    );
    s.as_object_mut().map(|o| o.remove("$schema"));
    s
}

fn command_schema() -> Value {
    let mut s = object(
        "ehactl.Command",
        "the command frame that answered it",
        &[
            ("axis_count", integer("axes in use")),
            ("seq", integer("command seq")),
            ("sample_seq", integer("the answered sensor seq")),
            ("t_sample_ns", integer("its sample instant [ns]")),
            ("t_command_ns", integer("when the command was sent [ns]")),
            (
                "state",
                integer("controller state: 0 starting, 1 armed, 2 running, 3 safe hold, 4 stopped"),
            ),
            ("state_name", string("the state's name")),
            ("fault_code", integer("fault code (0 in running)")),
            ("fault_name", string("the fault's name")),
            ("fault_axis", axis_or_null("the axis that caused the fault")),
            (
                "u_v",
                array(
                    number("valve command [V]"),
                    "valve command per axis in use [V]",
                ),
            ),
        ],
    );
    s.as_object_mut().map(|o| o.remove("$schema"));
    s
}

fn cycle_schema() -> Value {
    let ev = |d: &str| boolean(d);
    let request = object(
        "ehactl.Request",
        "an operator request",
        &[
            ("layout_version", integer("the frame's layout version")),
            ("request", integer("1 re-arm, 2 stop")),
            ("request_name", string("rearm, stop or unknown")),
            ("request_id", integer("the sender's id")),
            ("t_request_ns", integer("send instant [ns]")),
        ],
    );
    let mut sensor = sensor_schema();
    sensor["type"] = json!(["object", "null"]);
    let mut command = command_schema();
    command["type"] = json!(["object", "null"]);
    object(
        "ehactl.Cycle",
        "what the controller's core was given in one step of its loop (one journal frame)",
        &[
            (
                "seq",
                integer("journal seq, +1 per frame; a gap is a lost frame"),
            ),
            (
                "cycles",
                integer("the controller's loop cycles after this step"),
            ),
            (
                "t_wake_ns",
                integer("wake-up of the step, CLOCK_MONOTONIC [ns]"),
            ),
            (
                "t_taken_ns",
                integer("when the sensor frame was taken (or the step ran) [ns]"),
            ),
            (
                "events",
                object(
                    "ehactl.CycleEvents",
                    "what reached the core, in this order: connected, requests, frame (then the overrun check) or stale cycle or input timeout",
                    &[
                        ("connected", ev("services opened: starting → armed")),
                        ("frame", ev("a sensor frame was taken and answered")),
                        ("stale", ev("a cycle without a new frame")),
                        ("overrun_checked", ev("the overrun check ran")),
                        (
                            "overran",
                            ev("the command went out after the next period began"),
                        ),
                        (
                            "input_timeout",
                            ev("lockstep: no frame for lockstep_timeout_s"),
                        ),
                        ("finished", ev("the controller's last journal frame")),
                        ("requests_overflow", ev("more requests than a frame holds")),
                        (
                            "params",
                            ev("a parameter change was handed to the core before the frame"),
                        ),
                    ],
                ),
            ),
            ("requests", array(request, "operator requests, in order")),
            ("sensor", sensor),
            ("command", command),
            (
                "param_version",
                integer(
                    "with events.params: the version of the change taken (its /ehactl/params record); 0 otherwise",
                ),
            ),
        ],
    )
}

fn telemetry_schema() -> Value {
    let units = [
        "reference position [m]",
        "reference velocity [m/s]",
        "estimated position [m]",
        "estimated velocity [m/s]",
        "estimated load pressure [Pa]",
        "estimated spool signal [V]",
        "estimated spool-signal rate [V/s]",
        "acceleration fed to the controller x̂₃ [m/s²]",
        "disturbance estimate φ̂₂ [m/s²]",
        "disturbance estimate φ̂₃ [Pa/s]",
        "disturbance estimate φ̂₅ [V/s²]",
        "observer gain M, y channel [m/s³]",
        "observer gain M, P_L channel [Pa/s²]",
        "observer gain M, v_e channel [V/s³]",
        "sliding variable S [m/s²]",
        "switching gain Q [m/s³]",
        "boundary layer φ [m/s²] (0 = sign)",
        "NDO disturbance estimate D̂ [m/s³]",
        "reference disturbance D_f [m/s³]",
        "low-passed spool-bias estimate [V]",
        "command sent [V]",
    ];
    let fields: Vec<(&str, Value)> = TELEMETRY_FIELDS
        .iter()
        .zip(units)
        .map(|(k, d)| (*k, number(d)))
        .collect();
    let mut axis = object("ehactl.TelemetryAxis", "one axis in use", &fields);
    axis.as_object_mut().map(|o| o.remove("$schema"));
    object(
        "ehactl.Telemetry",
        "one controller cycle whose pipelines ran",
        &[
            (
                "seq",
                integer("telemetry seq, +1 per frame; a gap is a lost frame"),
            ),
            ("sample_seq", integer("the sensor frame used")),
            ("t_sample_ns", integer("its sample instant [ns]")),
            ("t_wake_ns", integer("controller wake-up [ns]")),
            ("t_taken_ns", integer("sensor frame taken [ns]")),
            ("t_command_ns", integer("command sent [ns]")),
            ("axis_count", integer("axes in use")),
            (
                "param_version",
                integer(
                    "version of the parameter set this cycle was computed with (0: as started)",
                ),
            ),
            ("param_changes", integer("parameter changes taken so far")),
            ("axes", array(axis, "per axis in use")),
        ],
    )
}

fn status_schema() -> Value {
    let c = |d: &str| integer(d);
    let mut axis = object(
        "ehactl.StatusAxis",
        "one axis in use",
        &[
            (
                "err_abs_max_m",
                measured("largest |y_ref - y| since the previous status frame [m]"),
            ),
            ("u_v", measured("the axis's last command [V]")),
            (
                "refused",
                c("sensor frames refused for this axis's values so far"),
            ),
            ("faults", c("safe holds this axis caused so far")),
        ],
    );
    axis.as_object_mut().map(|o| o.remove("$schema"));
    object(
        "ehactl.Status",
        "the controller's state and counters",
        &[
            ("seq", c("status seq")),
            ("t_status_ns", c("publish instant [ns]")),
            ("state", c("controller state (wire value)")),
            ("state_name", string("the state's name")),
            ("fault_code", c("latched (or last) fault code")),
            ("fault_name", string("the fault's name")),
            ("axis_count", c("axes of the last accepted frame")),
            (
                "last_sample_seq",
                c("seq of the last accepted sensor frame"),
            ),
            ("cycles", c("loop cycles")),
            ("stale_cycles", c("cycles without a new frame")),
            ("rejected_frames", c("sensor frames refused")),
            ("lost_frames", c("sensor seq values never delivered")),
            (
                "overruns",
                c("cycles that ended after the next period began"),
            ),
            (
                "skipped_periods",
                c("periods skipped by the overrun policy"),
            ),
            (
                "deadline_misses",
                c("commands later than the deadline budget"),
            ),
            ("state_changes", c("state transitions")),
            ("safe_holds", c("entries into safe hold")),
            ("rearms", c("re-arms")),
            ("compute_last_ns", c("compute time of the last cycle [ns]")),
            ("compute_max_ns", c("largest compute time [ns]")),
            ("wake_late_max_ns", c("largest wake-up lateness [ns]")),
            (
                "rejections",
                array(
                    c("refusals"),
                    "refusals per class: layout, non_finite, out_of_range, duplicate, out_of_order, jump, time_backwards, frozen, flagged",
                ),
            ),
            (
                "recorder",
                c("0 none, 1 recording, 2 behind, 3 failed, 4 lost"),
            ),
            ("recorder_name", string("the recorder state's name")),
            (
                "journal_dropped",
                c("journal frames the recording may lack, as the controller saw it"),
            ),
            (
                "param_version",
                c("version of the active parameter set (0: as started)"),
            ),
            ("param_changes", c("parameter changes taken so far")),
            (
                "param_ramp_left",
                c("samples left in the ramp or reference blend of the last change"),
            ),
            ("fault_axis", axis_or_null("the axis that caused the fault")),
            ("axes", array(axis, "per axis in use")),
        ],
    )
}

/// A 0-based axis index, or `null` (no axis: the whole rig's fault, or none).
fn axis_or_null(d: &str) -> Value {
    json!({
        "type": ["integer", "null"],
        "minimum": 0,
        "description": format!("{d} (0-based); null when the fault concerns the whole rig or there is none"),
    })
}

fn plant_schema() -> Value {
    let mut axis = object(
        "ehactl.PlantAxis",
        "one axis in use",
        &[
            ("y_true_m", number("true position before sensor noise [m]")),
            ("u_applied_v", number("command applied over the period [V]")),
            (
                "latched",
                boolean("the plant's watchdog holds its safe command"),
            ),
        ],
    );
    axis.as_object_mut().map(|o| o.remove("$schema"));
    object(
        "ehactl.PlantTruth",
        "the simulated plant's truth for one period (a rig records none)",
        &[
            ("seq", integer("the sample's seq")),
            ("t_sample_ns", integer("the sample's instant [ns]")),
            ("axis_count", integer("axes in use")),
            ("axes", array(axis, "per axis in use")),
        ],
    )
}

fn event_schema() -> Value {
    let mut s = object(
        "ehactl.Event",
        "a state change, an operator request or a recorder note",
        &[
            ("t_ns", integer("when, CLOCK_MONOTONIC [ns]")),
            ("kind", string("state, request or recorder")),
            ("message", string("what happened")),
            ("state_name", string("state after it (state events)")),
            ("fault_name", string("fault (state events into safe hold)")),
        ],
    );
    s["required"] = json!(["t_ns", "kind", "message"]);
    s
}

fn params_schema() -> Value {
    let nullable = |mut v: Value| {
        v["type"] = json!([v["type"].clone(), "null"]);
        v
    };
    let mut change = object(
        "ehactl.ParamChangeEntry",
        "one changed key",
        &[
            ("key", string("the dotted key, e.g. controller.k_per_s")),
            (
                "axis",
                nullable(integer("the axis it changed alone; null: every axis")),
            ),
            (
                "old",
                string("the value before, as TOML text (absent: it was not set)"),
            ),
            ("new", string("the value after, as TOML text")),
        ],
    );
    change.as_object_mut().map(|o| o.remove("$schema"));
    object(
        "ehactl.ParamChange",
        "one parameter change as the controller took it; ehactl replay applies it again at the journal step whose param_version is its version",
        &[
            ("version", integer("the version the change made active")),
            (
                "source",
                string("request (a set on the parameter service) or schedule"),
            ),
            ("who", string("who asked, as the request said")),
            (
                "first_seq",
                nullable(integer(
                    "seq of the first sensor frame computed with it (null: none came)",
                )),
            ),
            (
                "t_request_ns",
                integer("the request's send instant, CLOCK_MONOTONIC (0: scheduled) [ns]"),
            ),
            (
                "t_first_ns",
                integer("when the first frame computed with it was taken (0: none) [ns]"),
            ),
            ("request_id", integer("the request's id (0: scheduled)")),
            ("changes", array(change, "what changed, in the order given")),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn journal() -> JournalFrame {
        let mut j = JournalFrame::zeroed();
        j.events = JOURNAL_FRAME | JOURNAL_OVERRUN_CHECKED;
        j.seq = 41;
        j.cycles = 42;
        j.t_wake_ns = 1_000;
        j.t_taken_ns = 1_500;
        j.request_count = 1;
        j.requests[0] = ControlFrame {
            layout_version: 2,
            request: 1,
            request_id: 7,
            t_request_ns: 900,
        };
        j.sensor.axis_count = 1;
        j.sensor.seq = 40;
        j.sensor.t_sample_ns = 800;
        j.sensor.axes[0] = SensorAxis {
            y_m: 0.1 + 0.2,
            p_l_pa: f64::NAN,
            v_e_v: -f64::INFINITY,
            status: 2,
            _reserved: 0,
        };
        j.sensor.axes[1].y_m = 1e-300;
        j.command.axis_count = 1;
        j.command.seq = 43;
        j.command.sample_seq = 40;
        j.command.controller_state = 2;
        j.command.axes[0].u_v = -1.234_567_890_123_456_7e-7;
        j
    }

    #[test]
    fn a_journal_frame_survives_json_bit_for_bit() {
        let j = journal();
        let text = serde_json::to_string(&CycleMsg::from(&j)).unwrap();
        let back: CycleMsg = serde_json::from_str(&text).unwrap();
        let k = back.to_frame();
        assert_eq!(k.events, j.events);
        assert_eq!(k.requests(), j.requests());
        assert_eq!(
            k.sensor.axes[0].y_m.to_bits(),
            j.sensor.axes[0].y_m.to_bits()
        );
        assert!(k.sensor.axes[0].p_l_pa.is_nan());
        assert_eq!(k.sensor.axes[0].v_e_v, f64::NEG_INFINITY);
        // Slot 1 is not in use (axis_count 1): the core never reads it, the message omits it.
        assert_eq!(k.sensor.axes[1].y_m, 0.0);
        assert_eq!(CycleMsg::from(&j).sensor.unwrap().axes.len(), 1);
        assert_eq!(
            k.command.axes[0].u_v.to_bits(),
            j.command.axes[0].u_v.to_bits()
        );
        assert_eq!((k.seq, k.cycles, k.sensor.seq), (41, 42, 40));
        assert!(text.contains("\"p_l_pa\":\"NaN\""), "{text}");
        assert!(text.contains("\"state_name\":\"running\""), "{text}");
    }

    fn param_log() -> ParamLog {
        let text = r#"{"version":3,"first_seq":120,"changes":[{"key":"controller.k_per_s","axis":null,"old":"10.0","new":"15"},{"key":"controller.eta_m_s3","axis":1,"old":"300.0","new":"350.0"}]}"#;
        let mut p = ParamLog::new(ParamSource::Request, 3, "ada@rig pid 7", text);
        p.first_seq = 120;
        p.t_request_ns = 5;
        p.t_first_ns = 9;
        p.request_id = 11;
        p
    }

    #[test]
    fn a_change_record_becomes_its_message_with_the_changes_parsed() {
        let m = ParamsMsg::from_log(&param_log()).unwrap();
        assert_eq!(
            (m.version, m.source.as_str(), m.who.as_str()),
            (3, "request", "ada@rig pid 7")
        );
        assert_eq!(
            (m.first_seq, m.t_request_ns, m.t_first_ns, m.request_id),
            (Some(120), 5, 9, 11)
        );
        assert_eq!(m.changes.len(), 2);
        assert_eq!(m.changes[0].key, "controller.k_per_s");
        assert_eq!(
            (m.changes[0].old.as_str(), m.changes[0].new.as_str()),
            ("10.0", "15")
        );
        assert_eq!(m.changes[1].axis, Some(1));
        let mut none = param_log();
        none.first_seq = NO_SAMPLE;
        assert_eq!(ParamsMsg::from_log(&none).unwrap().first_seq, None);
        let bad = ParamLog::new(ParamSource::Request, 4, "x", "not json");
        assert!(
            ParamsMsg::from_log(&bad)
                .unwrap_err()
                .to_string()
                .contains("version 4")
        );
    }

    /// A frame whose count no frame may have (refused as layout) keeps every slot it held.
    #[test]
    fn a_sensor_frame_with_a_count_out_of_range_keeps_every_slot() {
        let mut j = journal();
        for n in [0, MAX_AXES as u32 + 1] {
            j.sensor.axis_count = n;
            let m = CycleMsg::from(&j);
            assert_eq!(m.sensor.as_ref().unwrap().axes.len(), MAX_AXES);
            assert_eq!(
                m.to_frame().sensor.axes[1].y_m.to_bits(),
                1e-300f64.to_bits()
            );
        }
    }

    /// The fault axis of the command and the per-axis status survive JSON; no axis is null.
    #[test]
    fn the_fault_axis_and_the_status_axes_survive_json() {
        let mut j = journal();
        j.command.fault_axis = 5;
        let text = serde_json::to_string(&CycleMsg::from(&j)).unwrap();
        assert!(text.contains("\"fault_axis\":5"), "{text}");
        let k = serde_json::from_str::<CycleMsg>(&text).unwrap().to_frame();
        assert_eq!(k.command.fault_axis, 5);
        j.command.fault_axis = NO_AXIS;
        let text = serde_json::to_string(&CycleMsg::from(&j)).unwrap();
        assert!(text.contains("\"fault_axis\":null"), "{text}");
        let k = serde_json::from_str::<CycleMsg>(&text).unwrap().to_frame();
        assert_eq!(k.command.fault_axis, NO_AXIS);

        let mut s = StatusFrame::zeroed();
        s.axis_count = 3;
        s.fault_axis = 2;
        s.axes[2] = StatusAxis {
            err_abs_max_m: 0.25,
            u_v: f64::NAN,
            refused: 4,
            faults: 1,
        };
        let m = StatusMsg::from(&s);
        assert_eq!((m.fault_axis, m.axes.len()), (Some(2), 3));
        let v = serde_json::to_value(&m).unwrap();
        assert_eq!(v["axes"][2]["refused"], 4);
        assert_eq!(v["axes"][2]["u_v"], "NaN");
        let back: StatusMsg = serde_json::from_value(v).unwrap();
        assert_eq!(back.axes[2].err_abs_max_m.0, 0.25);
    }

    #[test]
    fn the_params_bit_and_version_of_a_journal_frame_survive_json() {
        let mut j = journal();
        j.events |= JOURNAL_PARAMS;
        j.param_version = 7;
        let m = CycleMsg::from(&j);
        assert!(m.events.params);
        let text = serde_json::to_string(&m).unwrap();
        let k = serde_json::from_str::<CycleMsg>(&text).unwrap().to_frame();
        assert_eq!((k.events, k.param_version), (j.events, 7));
        // A recording made before live parameters: no bit, version 0.
        let mut v: Value = serde_json::from_str(&text).unwrap();
        v.as_object_mut().unwrap().remove("param_version");
        v["events"].as_object_mut().unwrap().remove("params");
        let old: CycleMsg = serde_json::from_value(v).unwrap();
        assert_eq!((old.param_version, old.events.params), (0, false));
    }

    #[test]
    fn every_schema_names_every_field_its_messages_have() {
        let j = journal();
        let msgs = [
            (CYCLE, serde_json::to_value(CycleMsg::from(&j)).unwrap()),
            (
                TELEMETRY,
                serde_json::to_value(TelemetryMsg::from(&{
                    let mut t = TelemetryFrame::zeroed();
                    t.axis_count = 1;
                    t
                }))
                .unwrap(),
            ),
            (
                STATUS,
                serde_json::to_value(StatusMsg::from(&StatusFrame::zeroed())).unwrap(),
            ),
            (
                PLANT,
                serde_json::to_value(PlantMsg::from(&{
                    let mut p = PlantFrame::zeroed();
                    p.axis_count = 1;
                    p
                }))
                .unwrap(),
            ),
            (
                PARAMS,
                serde_json::to_value(ParamsMsg::from_log(&param_log()).unwrap()).unwrap(),
            ),
        ];
        for (i, m) in msgs {
            let schema = (CHANNELS[i].schema)();
            let props = schema["properties"].as_object().unwrap();
            for k in m.as_object().unwrap().keys() {
                assert!(props.contains_key(k), "{}: {k}", CHANNELS[i].topic);
            }
            for k in props.keys() {
                assert!(
                    m.get(k).is_some(),
                    "{}: {k} in the schema only",
                    CHANNELS[i].topic
                );
            }
        }
        assert_eq!(index("/ehactl/plant"), Some(PLANT));
        assert_eq!(index("/nope"), None);
    }
}
