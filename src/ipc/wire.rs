//! The wire types as iceoryx2 carries them: the pure frame definitions of [`crate::wire`]
//! (re-exported here, so `ipc::wire::SensorFrame` and `wire::SensorFrame` are one type), their
//! iceoryx2 type names (`ZeroCopySend`), and the layout table that `ehactl wire-layout` prints
//! for third-party mirrors, taken from the compiled types and from what iceoryx2 records.

pub use crate::wire::*;

use crate::wire::param::{PARAM_REQUEST_TEXT, PARAM_TEXT};

use iceoryx2::prelude::ZeroCopySend;

/// `ZeroCopySend` for a wire type, with its [`WireType::TYPE_NAME`].
macro_rules! zero_copy_send {
    ($($t:ty),* $(,)?) => {$(
        // SAFETY: the type is `#[repr(C)]`, made only of fixed-width integers, `f64` and arrays
        // of other wire types (no pointers, no references, no implicit padding: checked at
        // compile time in `crate::wire`), so its bytes mean the same in every process that
        // maps them; the type name carries the layout version, so a peer with another layout
        // fails to open the service.
        #[allow(unsafe_code)]
        unsafe impl ZeroCopySend for $t {
            unsafe fn type_name() -> &'static str {
                <$t as WireType>::TYPE_NAME
            }
        }
    )*};
}

zero_copy_send!(
    SensorAxis,
    SensorFrame,
    CommandAxis,
    CommandFrame,
    TelemetryAxis,
    TelemetryFrame,
    StatusAxis,
    StatusFrame,
    ControlFrame,
    ControlNote,
    JournalFrame,
    PlantAxis,
    PlantFrame,
    RecorderAck,
    ParamRequest,
    ParamResponse,
    ParamLog,
);

/// One field of a wire type as the compiler laid it out ([`layout_table`]).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    /// The field's name.
    pub name: &'static str,
    /// Offset from the start of the type \[bytes\] (`core::mem::offset_of!`).
    pub offset: usize,
    /// Size \[bytes\].
    pub size: usize,
    /// `f64`, `u32`, `u64`, or `<Type>[<n>]` for an array of another wire type.
    pub kind: String,
}

impl FieldLayout {
    /// `probe` only exists so the compiler checks that the field has type `F`.
    fn new<T, F>(name: &'static str, offset: usize, _probe: fn(&T) -> &F, kind: String) -> Self {
        Self {
            name,
            offset,
            size: core::mem::size_of::<F>(),
            kind,
        }
    }
}

/// One wire type as the compiler laid it out ([`layout_table`]).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct TypeLayout {
    /// The Rust type's name (also the name of its Python `ctypes` mirror).
    pub name: &'static str,
    /// The iceoryx2 type name, as iceoryx2 itself records it for a service.
    pub type_name: String,
    /// `size_of` \[bytes\].
    pub size: usize,
    /// `align_of` \[bytes\].
    pub align: usize,
    /// Every field, in declaration order.
    pub fields: Vec<FieldLayout>,
}

/// The whole wire contract as this build compiled it: what `ehactl wire-layout --json` prints,
/// so that a third-party mirror (the Python client's layout test) is checked against the real
/// layout rather than against a copy of the tables above.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct WireLayout {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// [`MAX_AXES`].
    pub max_axes: usize,
    /// The `STATUS_*` constants by name (`STATUS_KNOWN_BITS` included).
    pub status_bits: std::collections::BTreeMap<&'static str, u32>,
    /// [`NO_SAMPLE`].
    pub no_sample: u64,
    /// [`NO_AXIS`].
    pub no_axis: u32,
    /// The [`ControllerState`] wire values by name.
    pub controller_states: std::collections::BTreeMap<&'static str, u32>,
    /// The [`FaultCode`] wire values by name.
    pub fault_codes: std::collections::BTreeMap<&'static str, u32>,
    /// The [`ControlRequest`] wire values by name.
    pub control_requests: std::collections::BTreeMap<&'static str, u32>,
    /// The [`ParamOp`] wire values by name.
    pub param_ops: std::collections::BTreeMap<&'static str, u32>,
    /// The [`ParamReply`] wire values by name.
    pub param_replies: std::collections::BTreeMap<&'static str, u32>,
    /// The [`ParamRefusal`] wire values by [`ParamRefusal::name`].
    pub param_refusals: std::collections::BTreeMap<&'static str, u32>,
    /// The [`ParamSource`] wire values by name.
    pub param_sources: std::collections::BTreeMap<&'static str, u32>,
    /// The `JOURNAL_*` event bits by name.
    pub journal_events: std::collections::BTreeMap<&'static str, u32>,
    /// Every wire type, axis types before the frames that hold them.
    pub types: Vec<TypeLayout>,
}

macro_rules! field {
    ($t:ty, $name:ident, [$elem:ident; $n:expr]) => {
        FieldLayout::new::<$t, [$elem; $n]>(
            stringify!($name),
            core::mem::offset_of!($t, $name),
            |v: &$t| &v.$name,
            format!("{}[{}]", stringify!($elem), $n),
        )
    };
    ($t:ty, $name:ident, $kind:ident) => {
        FieldLayout::new::<$t, $kind>(
            stringify!($name),
            core::mem::offset_of!($t, $name),
            |v: &$t| &v.$name,
            stringify!($kind).to_owned(),
        )
    };
}

fn type_layout<T: ZeroCopySend>(name: &'static str, fields: Vec<FieldLayout>) -> TypeLayout {
    use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
    let detail = TypeDetail::new::<T>(TypeVariant::FixedSize);
    TypeLayout {
        name,
        type_name: detail.type_name().to_string(),
        size: detail.size(),
        align: detail.alignment(),
        fields,
    }
}

/// Sizes, alignments, field offsets and iceoryx2 type names of every wire type, and the
/// constants a peer needs, taken from the compiled types (`offset_of!`, `size_of`, and the
/// type details iceoryx2 records for a service).
pub fn layout_table() -> WireLayout {
    use ControllerState as S;
    let status_bits = [
        ("STATUS_SAFE_COMMAND_LATCHED", STATUS_SAFE_COMMAND_LATCHED),
        ("STATUS_SIMULATED", STATUS_SIMULATED),
        ("STATUS_SENSOR_FAULT", STATUS_SENSOR_FAULT),
        ("STATUS_END_OF_RUN", STATUS_END_OF_RUN),
        ("STATUS_KNOWN_BITS", STATUS_KNOWN_BITS),
    ];
    let states = [
        ("Starting", S::Starting),
        ("Armed", S::Armed),
        ("Running", S::Running),
        ("SafeHold", S::SafeHold),
        ("Stopped", S::Stopped),
    ];
    let types = vec![
        type_layout::<SensorAxis>(
            "SensorAxis",
            vec![
                field!(SensorAxis, y_m, f64),
                field!(SensorAxis, p_l_pa, f64),
                field!(SensorAxis, v_e_v, f64),
                field!(SensorAxis, status, u32),
                field!(SensorAxis, _reserved, u32),
            ],
        ),
        type_layout::<SensorFrame>(
            "SensorFrame",
            vec![
                field!(SensorFrame, layout_version, u32),
                field!(SensorFrame, axis_count, u32),
                field!(SensorFrame, seq, u64),
                field!(SensorFrame, t_sample_ns, u64),
                field!(SensorFrame, axes, [SensorAxis; MAX_AXES]),
            ],
        ),
        type_layout::<CommandAxis>("CommandAxis", vec![field!(CommandAxis, u_v, f64)]),
        type_layout::<CommandFrame>(
            "CommandFrame",
            vec![
                field!(CommandFrame, layout_version, u32),
                field!(CommandFrame, axis_count, u32),
                field!(CommandFrame, seq, u64),
                field!(CommandFrame, sample_seq, u64),
                field!(CommandFrame, t_sample_ns, u64),
                field!(CommandFrame, t_command_ns, u64),
                field!(CommandFrame, controller_state, u32),
                field!(CommandFrame, fault_code, u32),
                field!(CommandFrame, fault_axis, u32),
                field!(CommandFrame, _reserved, u32),
                field!(CommandFrame, axes, [CommandAxis; MAX_AXES]),
            ],
        ),
        type_layout::<TelemetryAxis>(
            "TelemetryAxis",
            vec![
                field!(TelemetryAxis, ref_y_m, f64),
                field!(TelemetryAxis, ref_y_dot_m_s, f64),
                field!(TelemetryAxis, y_hat_m, f64),
                field!(TelemetryAxis, y_dot_hat_m_s, f64),
                field!(TelemetryAxis, p_l_hat_pa, f64),
                field!(TelemetryAxis, v_e_hat_v, f64),
                field!(TelemetryAxis, v_e_dot_hat_v_s, f64),
                field!(TelemetryAxis, x3_hat_m_s2, f64),
                field!(TelemetryAxis, phi2_hat_m_s2, f64),
                field!(TelemetryAxis, phi3_hat_pa_s, f64),
                field!(TelemetryAxis, phi5_hat_v_s2, f64),
                field!(TelemetryAxis, m_y, f64),
                field!(TelemetryAxis, m_p_l, f64),
                field!(TelemetryAxis, m_v_e, f64),
                field!(TelemetryAxis, s_m_s2, f64),
                field!(TelemetryAxis, q_m_s3, f64),
                field!(TelemetryAxis, phi_bl_m_s2, f64),
                field!(TelemetryAxis, d_hat_m_s3, f64),
                field!(TelemetryAxis, d_f_m_s3, f64),
                field!(TelemetryAxis, bias_filtered_v, f64),
                field!(TelemetryAxis, u_v, f64),
            ],
        ),
        type_layout::<TelemetryFrame>(
            "TelemetryFrame",
            vec![
                field!(TelemetryFrame, layout_version, u32),
                field!(TelemetryFrame, axis_count, u32),
                field!(TelemetryFrame, seq, u64),
                field!(TelemetryFrame, sample_seq, u64),
                field!(TelemetryFrame, t_sample_ns, u64),
                field!(TelemetryFrame, t_wake_ns, u64),
                field!(TelemetryFrame, t_taken_ns, u64),
                field!(TelemetryFrame, t_command_ns, u64),
                field!(TelemetryFrame, param_version, u32),
                field!(TelemetryFrame, param_changes, u32),
                field!(TelemetryFrame, axes, [TelemetryAxis; MAX_AXES]),
            ],
        ),
        type_layout::<StatusAxis>(
            "StatusAxis",
            vec![
                field!(StatusAxis, err_abs_max_m, f64),
                field!(StatusAxis, u_v, f64),
                field!(StatusAxis, refused, u32),
                field!(StatusAxis, faults, u32),
            ],
        ),
        type_layout::<StatusFrame>(
            "StatusFrame",
            vec![
                field!(StatusFrame, layout_version, u32),
                field!(StatusFrame, state, u32),
                field!(StatusFrame, fault_code, u32),
                field!(StatusFrame, axis_count, u32),
                field!(StatusFrame, seq, u64),
                field!(StatusFrame, t_status_ns, u64),
                field!(StatusFrame, last_sample_seq, u64),
                field!(StatusFrame, cycles, u64),
                field!(StatusFrame, stale_cycles, u64),
                field!(StatusFrame, rejected_frames, u64),
                field!(StatusFrame, lost_frames, u64),
                field!(StatusFrame, overruns, u64),
                field!(StatusFrame, skipped_periods, u64),
                field!(StatusFrame, deadline_misses, u64),
                field!(StatusFrame, state_changes, u64),
                field!(StatusFrame, safe_holds, u64),
                field!(StatusFrame, rearms, u64),
                field!(StatusFrame, compute_last_ns, u64),
                field!(StatusFrame, compute_max_ns, u64),
                field!(StatusFrame, wake_late_max_ns, u64),
                field!(StatusFrame, rejections, [u64; 9]),
                field!(StatusFrame, recorder, u32),
                field!(StatusFrame, param_version, u32),
                field!(StatusFrame, journal_dropped, u64),
                field!(StatusFrame, param_changes, u64),
                field!(StatusFrame, param_ramp_left, u64),
                field!(StatusFrame, fault_axis, u32),
                field!(StatusFrame, _reserved, u32),
                field!(StatusFrame, axes, [StatusAxis; MAX_AXES]),
            ],
        ),
        type_layout::<ControlFrame>(
            "ControlFrame",
            vec![
                field!(ControlFrame, layout_version, u32),
                field!(ControlFrame, request, u32),
                field!(ControlFrame, request_id, u64),
                field!(ControlFrame, t_request_ns, u64),
            ],
        ),
        type_layout::<ControlNote>(
            "ControlNote",
            vec![
                field!(ControlNote, layout_version, u32),
                field!(ControlNote, request, u32),
                field!(ControlNote, request_id, u64),
                field!(ControlNote, t_request_ns, u64),
                field!(ControlNote, who_len, u32),
                field!(ControlNote, _reserved, u32),
                field!(ControlNote, who, [u8; PARAM_WHO]),
            ],
        ),
        type_layout::<JournalFrame>(
            "JournalFrame",
            vec![
                field!(JournalFrame, layout_version, u32),
                field!(JournalFrame, events, u32),
                field!(JournalFrame, seq, u64),
                field!(JournalFrame, cycles, u64),
                field!(JournalFrame, t_wake_ns, u64),
                field!(JournalFrame, t_taken_ns, u64),
                field!(JournalFrame, request_count, u32),
                field!(JournalFrame, param_version, u32),
                field!(JournalFrame, requests, [ControlFrame; JOURNAL_REQUESTS]),
                field!(JournalFrame, sensor, SensorFrame),
                field!(JournalFrame, command, CommandFrame),
            ],
        ),
        type_layout::<PlantAxis>(
            "PlantAxis",
            vec![
                field!(PlantAxis, y_true_m, f64),
                field!(PlantAxis, u_applied_v, f64),
                field!(PlantAxis, latched, u32),
                field!(PlantAxis, _reserved, u32),
            ],
        ),
        type_layout::<PlantFrame>(
            "PlantFrame",
            vec![
                field!(PlantFrame, layout_version, u32),
                field!(PlantFrame, axis_count, u32),
                field!(PlantFrame, seq, u64),
                field!(PlantFrame, t_sample_ns, u64),
                field!(PlantFrame, axes, [PlantAxis; MAX_AXES]),
            ],
        ),
        type_layout::<RecorderAck>(
            "RecorderAck",
            vec![
                field!(RecorderAck, layout_version, u32),
                field!(RecorderAck, state, u32),
                field!(RecorderAck, seq, u64),
                field!(RecorderAck, queue_frames, u64),
                field!(RecorderAck, gaps, u64),
                field!(RecorderAck, ack_seq, u64),
                field!(RecorderAck, t_ack_ns, u64),
            ],
        ),
        type_layout::<ParamRequest>(
            "ParamRequest",
            vec![
                field!(ParamRequest, layout_version, u32),
                field!(ParamRequest, op, u32),
                field!(ParamRequest, request_id, u64),
                field!(ParamRequest, t_request_ns, u64),
                field!(ParamRequest, who_len, u32),
                field!(ParamRequest, text_len, u32),
                field!(ParamRequest, who, [u8; PARAM_WHO]),
                field!(ParamRequest, text, [u8; PARAM_REQUEST_TEXT]),
            ],
        ),
        type_layout::<ParamResponse>(
            "ParamResponse",
            vec![
                field!(ParamResponse, layout_version, u32),
                field!(ParamResponse, kind, u32),
                field!(ParamResponse, request_id, u64),
                field!(ParamResponse, refusal, u32),
                field!(ParamResponse, version, u32),
                field!(ParamResponse, first_seq, u64),
                field!(ParamResponse, t_first_ns, u64),
                field!(ParamResponse, part, u32),
                field!(ParamResponse, text_len, u32),
                field!(ParamResponse, text, [u8; PARAM_TEXT]),
            ],
        ),
        type_layout::<ParamLog>(
            "ParamLog",
            vec![
                field!(ParamLog, layout_version, u32),
                field!(ParamLog, source, u32),
                field!(ParamLog, version, u32),
                field!(ParamLog, who_len, u32),
                field!(ParamLog, first_seq, u64),
                field!(ParamLog, t_request_ns, u64),
                field!(ParamLog, t_first_ns, u64),
                field!(ParamLog, request_id, u64),
                field!(ParamLog, who, [u8; PARAM_WHO]),
                field!(ParamLog, text_len, u32),
                field!(ParamLog, _reserved, u32),
                field!(ParamLog, text, [u8; PARAM_TEXT]),
            ],
        ),
    ];
    WireLayout {
        layout_version: LAYOUT_VERSION,
        max_axes: MAX_AXES,
        no_sample: NO_SAMPLE,
        no_axis: NO_AXIS,
        status_bits: status_bits.into_iter().collect(),
        controller_states: states.into_iter().map(|(n, s)| (n, s.as_u32())).collect(),
        fault_codes: FaultCode::ALL
            .iter()
            .map(|c| (c.name(), *c as u32))
            .collect(),
        control_requests: [
            ("Rearm", ControlRequest::Rearm),
            ("Stop", ControlRequest::Stop),
        ]
        .into_iter()
        .map(|(n, r)| (n, r as u32))
        .collect(),
        param_ops: [
            ("List", ParamOp::List),
            ("Get", ParamOp::Get),
            ("Set", ParamOp::Set),
        ]
        .into_iter()
        .map(|(n, o)| (n, o as u32))
        .collect(),
        param_replies: [
            ("Entries", ParamReply::Entries),
            ("Accepted", ParamReply::Accepted),
            ("Refused", ParamReply::Refused),
            ("Done", ParamReply::Done),
        ]
        .into_iter()
        .map(|(n, r)| (n, r as u32))
        .collect(),
        param_refusals: ParamRefusal::ALL
            .iter()
            .map(|r| (r.name(), *r as u32))
            .collect(),
        param_sources: [
            ("Request", ParamSource::Request),
            ("Schedule", ParamSource::Schedule),
        ]
        .into_iter()
        .map(|(n, s)| (n, s as u32))
        .collect(),
        journal_events: [
            ("JOURNAL_CONNECTED", JOURNAL_CONNECTED),
            ("JOURNAL_FRAME", JOURNAL_FRAME),
            ("JOURNAL_STALE", JOURNAL_STALE),
            ("JOURNAL_OVERRUN_CHECKED", JOURNAL_OVERRUN_CHECKED),
            ("JOURNAL_OVERRAN", JOURNAL_OVERRAN),
            ("JOURNAL_INPUT_TIMEOUT", JOURNAL_INPUT_TIMEOUT),
            ("JOURNAL_FINISHED", JOURNAL_FINISHED),
            ("JOURNAL_REQUESTS_OVERFLOW", JOURNAL_REQUESTS_OVERFLOW),
            ("JOURNAL_PARAMS", JOURNAL_PARAMS),
        ]
        .into_iter()
        .collect(),
        types,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_table_is_the_compiled_layout() {
        let t = layout_table();
        assert_eq!((t.layout_version, t.max_axes), (LAYOUT_VERSION, MAX_AXES));
        let names: Vec<&str> = t.types.iter().map(|ty| ty.name).collect();
        assert_eq!(
            names,
            [
                "SensorAxis",
                "SensorFrame",
                "CommandAxis",
                "CommandFrame",
                "TelemetryAxis",
                "TelemetryFrame",
                "StatusAxis",
                "StatusFrame",
                "ControlFrame",
                "ControlNote",
                "JournalFrame",
                "PlantAxis",
                "PlantFrame",
                "RecorderAck",
                "ParamRequest",
                "ParamResponse",
                "ParamLog"
            ]
        );
        let sizes: Vec<(usize, usize)> = t.types.iter().map(|ty| (ty.size, ty.align)).collect();
        assert_eq!(
            sizes,
            [
                (32, 8),
                (536, 8),
                (8, 8),
                (184, 8),
                (168, 8),
                (2752, 8),
                (24, 8),
                (640, 8),
                (24, 8),
                (96, 8),
                (864, 8),
                (24, 8),
                (408, 8),
                (48, 8),
                (2144, 8),
                (4144, 8),
                (4216, 8)
            ]
        );
        for ty in &t.types {
            assert_eq!(
                ty.type_name,
                format!("ehactl.{}.v{LAYOUT_VERSION}", ty.name)
            );
            // The fields tile the type: no gap, no overlap, no trailing padding.
            let mut end = 0;
            for f in &ty.fields {
                assert_eq!(f.offset, end, "{}.{}", ty.name, f.name);
                end += f.size;
            }
            assert_eq!(end, ty.size, "{}", ty.name);
        }
        let axes = &t.types[1].fields[4];
        assert_eq!(
            (axes.name, axes.offset, axes.size, axes.kind.as_str()),
            ("axes", 24, 512, "SensorAxis[16]")
        );
        assert_eq!(t.status_bits["STATUS_END_OF_RUN"], STATUS_END_OF_RUN);
        assert_eq!(t.status_bits["STATUS_KNOWN_BITS"], STATUS_KNOWN_BITS);
        assert_eq!(t.controller_states["SafeHold"], 3);
        assert_eq!(t.controller_states.len(), 5);
    }

    #[test]
    fn iceoryx2_records_the_wire_type_names() {
        for t in layout_table().types {
            assert_eq!(
                t.type_name,
                format!("ehactl.{}.v{}", t.name, LAYOUT_VERSION)
            );
        }
    }
}
