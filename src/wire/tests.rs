use super::*;
use core::mem::{align_of, offset_of, size_of};

/// `(offset, size)` of each field, in declaration order; checks they tile the type.
fn assert_tiles<T>(fields: &[(&str, usize, usize)]) {
    let mut end = 0;
    for &(name, offset, size) in fields {
        assert_eq!(offset, end, "{name}: gap or overlap before it");
        end = offset + size;
    }
    assert_eq!(end, size_of::<T>(), "trailing padding");
    let sum: usize = fields.iter().map(|f| f.2).sum();
    assert_eq!(sum, size_of::<T>(), "sum of field sizes != size");
}

#[test]
fn sensor_layout_is_pinned() {
    assert_eq!((size_of::<SensorAxis>(), align_of::<SensorAxis>()), (32, 8));
    let axis = [
        ("y_m", offset_of!(SensorAxis, y_m), 8),
        ("p_l_pa", offset_of!(SensorAxis, p_l_pa), 8),
        ("v_e_v", offset_of!(SensorAxis, v_e_v), 8),
        ("status", offset_of!(SensorAxis, status), 4),
        ("_reserved", offset_of!(SensorAxis, _reserved), 4),
    ];
    assert_eq!(axis.map(|f| f.1), [0, 8, 16, 24, 28]);
    assert_tiles::<SensorAxis>(&axis);

    assert_eq!(
        (size_of::<SensorFrame>(), align_of::<SensorFrame>()),
        (536, 8)
    );
    let frame = [
        ("layout_version", offset_of!(SensorFrame, layout_version), 4),
        ("axis_count", offset_of!(SensorFrame, axis_count), 4),
        ("seq", offset_of!(SensorFrame, seq), 8),
        ("t_sample_ns", offset_of!(SensorFrame, t_sample_ns), 8),
        ("axes", offset_of!(SensorFrame, axes), 16 * 32),
    ];
    assert_eq!(frame.map(|f| f.1), [0, 4, 8, 16, 24]);
    assert_tiles::<SensorFrame>(&frame);
}

#[test]
fn command_layout_is_pinned() {
    assert_eq!(
        (size_of::<CommandAxis>(), align_of::<CommandAxis>()),
        (8, 8)
    );
    let axis = [("u_v", offset_of!(CommandAxis, u_v), 8)];
    assert_eq!(axis.map(|f| f.1), [0]);
    assert_tiles::<CommandAxis>(&axis);

    assert_eq!(
        (size_of::<CommandFrame>(), align_of::<CommandFrame>()),
        (184, 8)
    );
    let frame = [
        (
            "layout_version",
            offset_of!(CommandFrame, layout_version),
            4,
        ),
        ("axis_count", offset_of!(CommandFrame, axis_count), 4),
        ("seq", offset_of!(CommandFrame, seq), 8),
        ("sample_seq", offset_of!(CommandFrame, sample_seq), 8),
        ("t_sample_ns", offset_of!(CommandFrame, t_sample_ns), 8),
        ("t_command_ns", offset_of!(CommandFrame, t_command_ns), 8),
        (
            "controller_state",
            offset_of!(CommandFrame, controller_state),
            4,
        ),
        ("fault_code", offset_of!(CommandFrame, fault_code), 4),
        ("fault_axis", offset_of!(CommandFrame, fault_axis), 4),
        ("_reserved", offset_of!(CommandFrame, _reserved), 4),
        ("axes", offset_of!(CommandFrame, axes), 16 * 8),
    ];
    assert_eq!(
        frame.map(|f| f.1),
        [0, 4, 8, 16, 24, 32, 40, 44, 48, 52, 56]
    );
    assert_tiles::<CommandFrame>(&frame);
}

#[test]
fn telemetry_layout_is_pinned() {
    assert_eq!(
        (size_of::<TelemetryAxis>(), align_of::<TelemetryAxis>()),
        (168, 8)
    );
    let axis = [
        ("ref_y_m", offset_of!(TelemetryAxis, ref_y_m), 8),
        ("ref_y_dot_m_s", offset_of!(TelemetryAxis, ref_y_dot_m_s), 8),
        ("y_hat_m", offset_of!(TelemetryAxis, y_hat_m), 8),
        ("y_dot_hat_m_s", offset_of!(TelemetryAxis, y_dot_hat_m_s), 8),
        ("p_l_hat_pa", offset_of!(TelemetryAxis, p_l_hat_pa), 8),
        ("v_e_hat_v", offset_of!(TelemetryAxis, v_e_hat_v), 8),
        (
            "v_e_dot_hat_v_s",
            offset_of!(TelemetryAxis, v_e_dot_hat_v_s),
            8,
        ),
        ("x3_hat_m_s2", offset_of!(TelemetryAxis, x3_hat_m_s2), 8),
        ("phi2_hat_m_s2", offset_of!(TelemetryAxis, phi2_hat_m_s2), 8),
        ("phi3_hat_pa_s", offset_of!(TelemetryAxis, phi3_hat_pa_s), 8),
        ("phi5_hat_v_s2", offset_of!(TelemetryAxis, phi5_hat_v_s2), 8),
        ("m_y", offset_of!(TelemetryAxis, m_y), 8),
        ("m_p_l", offset_of!(TelemetryAxis, m_p_l), 8),
        ("m_v_e", offset_of!(TelemetryAxis, m_v_e), 8),
        ("s_m_s2", offset_of!(TelemetryAxis, s_m_s2), 8),
        ("q_m_s3", offset_of!(TelemetryAxis, q_m_s3), 8),
        ("phi_bl_m_s2", offset_of!(TelemetryAxis, phi_bl_m_s2), 8),
        ("d_hat_m_s3", offset_of!(TelemetryAxis, d_hat_m_s3), 8),
        ("d_f_m_s3", offset_of!(TelemetryAxis, d_f_m_s3), 8),
        (
            "bias_filtered_v",
            offset_of!(TelemetryAxis, bias_filtered_v),
            8,
        ),
        ("u_v", offset_of!(TelemetryAxis, u_v), 8),
    ];
    let expected: Vec<usize> = (0..21).map(|i| 8 * i).collect();
    assert_eq!(axis.map(|f| f.1).to_vec(), expected);
    assert_tiles::<TelemetryAxis>(&axis);

    assert_eq!(
        (size_of::<TelemetryFrame>(), align_of::<TelemetryFrame>()),
        (2752, 8)
    );
    let frame = [
        (
            "layout_version",
            offset_of!(TelemetryFrame, layout_version),
            4,
        ),
        ("axis_count", offset_of!(TelemetryFrame, axis_count), 4),
        ("seq", offset_of!(TelemetryFrame, seq), 8),
        ("sample_seq", offset_of!(TelemetryFrame, sample_seq), 8),
        ("t_sample_ns", offset_of!(TelemetryFrame, t_sample_ns), 8),
        ("t_wake_ns", offset_of!(TelemetryFrame, t_wake_ns), 8),
        ("t_taken_ns", offset_of!(TelemetryFrame, t_taken_ns), 8),
        ("t_command_ns", offset_of!(TelemetryFrame, t_command_ns), 8),
        (
            "param_version",
            offset_of!(TelemetryFrame, param_version),
            4,
        ),
        (
            "param_changes",
            offset_of!(TelemetryFrame, param_changes),
            4,
        ),
        ("axes", offset_of!(TelemetryFrame, axes), 16 * 168),
    ];
    assert_eq!(
        frame.map(|f| f.1),
        [0, 4, 8, 16, 24, 32, 40, 48, 56, 60, 64]
    );
    assert_tiles::<TelemetryFrame>(&frame);
}

#[test]
fn zeroed_frames_carry_the_layout_version_only() {
    let s = SensorFrame::zeroed();
    assert_eq!(s.layout_version, LAYOUT_VERSION);
    assert_eq!((s.axis_count, s.seq, s.t_sample_ns), (0, 0, 0));
    assert!(s.axes.iter().all(|a| *a == SensorAxis::ZERO));
    assert!(!s.is_well_formed(), "zero axes is not a usable frame");

    let c = CommandFrame::zeroed();
    assert_eq!(c.layout_version, LAYOUT_VERSION);
    assert_eq!(c.state(), Some(ControllerState::Starting));
    assert_eq!((c.fault_code, c.fault_axis, c._reserved), (0, NO_AXIS, 0));

    let t = TelemetryFrame::zeroed();
    assert_eq!(t.layout_version, LAYOUT_VERSION);
    assert!(t.axes.iter().all(|a| *a == TelemetryAxis::ZERO));
}

#[test]
fn helpers() {
    let mut s = SensorFrame::zeroed();
    s.axis_count = 2;
    assert!(s.is_well_formed());
    assert_eq!(s.active_axes().len(), 2);
    s.axis_count = 99;
    assert!(!s.is_well_formed());
    assert_eq!(s.active_axes().len(), MAX_AXES, "clamped, never panics");
    s.axis_count = 1;
    s.layout_version = LAYOUT_VERSION + 1;
    assert!(!s.is_well_formed());

    let a = SensorAxis {
        status: STATUS_SAFE_COMMAND_LATCHED | STATUS_SIMULATED,
        ..SensorAxis::ZERO
    };
    assert!(a.has_status(STATUS_SIMULATED));
    assert!(a.has_status(STATUS_SAFE_COMMAND_LATCHED | STATUS_SIMULATED));
    assert!(!a.has_status(STATUS_SENSOR_FAULT));
    assert_eq!(STATUS_KNOWN_BITS, 0b1111);
}

#[test]
fn controller_state_round_trips() {
    for (v, s) in [
        (0, ControllerState::Starting),
        (1, ControllerState::Armed),
        (2, ControllerState::Running),
        (3, ControllerState::SafeHold),
        (4, ControllerState::Stopped),
    ] {
        assert_eq!(ControllerState::from_u32(v), Some(s));
        assert_eq!(s.as_u32(), v);
    }
    assert_eq!(ControllerState::from_u32(5), None);
    assert_eq!(ControllerState::from_u32(u32::MAX), None);
}

#[test]
fn status_and_control_layouts_are_pinned() {
    assert_eq!(
        (size_of::<StatusFrame>(), align_of::<StatusFrame>()),
        (640, 8)
    );
    macro_rules! f {
        ($t:ty, $($name:ident: $size:expr),*) => {
            [$((stringify!($name), offset_of!($t, $name), $size)),*]
        };
    }
    let st = f!(StatusFrame, layout_version: 4, state: 4, fault_code: 4, axis_count: 4,
        seq: 8, t_status_ns: 8, last_sample_seq: 8, cycles: 8, stale_cycles: 8,
        rejected_frames: 8, lost_frames: 8, overruns: 8, skipped_periods: 8,
        deadline_misses: 8, state_changes: 8, safe_holds: 8, rearms: 8,
        compute_last_ns: 8, compute_max_ns: 8, wake_late_max_ns: 8, rejections: 72,
        recorder: 4, param_version: 4, journal_dropped: 8, param_changes: 8, param_ramp_left: 8,
        fault_axis: 4, _reserved: 4, axes: 16 * 24);
    assert_eq!(
        st.map(|x| x.1),
        [
            0, 4, 8, 12, 16, 24, 32, 40, 48, 56, 64, 72, 80, 88, 96, 104, 112, 120, 128, 136, 144,
            216, 220, 224, 232, 240, 248, 252, 256
        ]
    );
    assert_tiles::<StatusFrame>(&st);
    assert_eq!((size_of::<StatusAxis>(), align_of::<StatusAxis>()), (24, 8));
    let sa = f!(StatusAxis, err_abs_max_m: 8, u_v: 8, refused: 4, faults: 4);
    assert_eq!(sa.map(|x| x.1), [0, 8, 16, 20]);
    assert_tiles::<StatusAxis>(&sa);
    let z = StatusFrame::zeroed();
    assert_eq!((z.layout_version, z.fault_axis), (LAYOUT_VERSION, NO_AXIS));
    assert!(z.axes.iter().all(|a| *a == StatusAxis::ZERO));
    assert_eq!(
        (size_of::<ControlFrame>(), align_of::<ControlFrame>()),
        (24, 8)
    );
    let c = f!(ControlFrame, layout_version: 4, request: 4, request_id: 8, t_request_ns: 8);
    assert_eq!(c.map(|x| x.1), [0, 4, 8, 16]);
    assert_tiles::<ControlFrame>(&c);
    assert_eq!(
        (size_of::<ControlNote>(), align_of::<ControlNote>()),
        (96, 8)
    );
    let n = f!(ControlNote, layout_version: 4, request: 4, request_id: 8, t_request_ns: 8,
        who_len: 4, _reserved: 4, who: 64);
    assert_eq!(n.map(|x| x.1), [0, 4, 8, 16, 24, 28, 32]);
    assert_tiles::<ControlNote>(&n);
}

/// A control note carries its frame's request, id and instant, and `who` cut at a character
/// boundary.
#[test]
fn a_control_note_names_its_request_and_who_sent_it() {
    let f = ControlFrame {
        layout_version: LAYOUT_VERSION,
        request: ControlRequest::Stop as u32,
        request_id: 77,
        t_request_ns: 5,
    };
    let n = ControlNote::new(&f, "ana@rig-a pid 12");
    assert_eq!(
        (n.layout_version, n.request, n.request_id, n.t_request_ns),
        (LAYOUT_VERSION, 2, 77, 5)
    );
    assert_eq!(n.who(), "ana@rig-a pid 12");
    let long = "é".repeat(40);
    let n = ControlNote::new(&f, &long);
    assert_eq!(n.who_len, 64);
    assert_eq!(n.who(), "é".repeat(32));
}

#[test]
fn fault_codes_and_requests_round_trip() {
    for (i, c) in FaultCode::ALL.iter().enumerate() {
        assert_eq!(FaultCode::from_u32(i as u32), Some(*c));
        assert_eq!(*c as u32, i as u32);
    }
    assert_eq!(FaultCode::from_u32(9), None);
    assert_eq!(ControlRequest::from_u32(1), Some(ControlRequest::Rearm));
    assert_eq!(ControlRequest::from_u32(2), Some(ControlRequest::Stop));
    assert_eq!(ControlRequest::from_u32(0), None);
}

#[test]
fn journal_plant_and_ack_layouts_are_pinned() {
    macro_rules! f {
        ($t:ty, $($name:ident: $size:expr),*) => {
            [$((stringify!($name), offset_of!($t, $name), $size)),*]
        };
    }
    assert_eq!(
        (size_of::<JournalFrame>(), align_of::<JournalFrame>()),
        (864, 8)
    );
    let j = f!(JournalFrame, layout_version: 4, events: 4, seq: 8, cycles: 8, t_wake_ns: 8,
        t_taken_ns: 8, request_count: 4, param_version: 4, requests: 96, sensor: 536, command: 184);
    assert_eq!(j.map(|x| x.1), [0, 4, 8, 16, 24, 32, 40, 44, 48, 144, 680]);
    assert_tiles::<JournalFrame>(&j);
    assert_eq!(
        (size_of::<PlantFrame>(), align_of::<PlantFrame>()),
        (408, 8)
    );
    let p = f!(PlantFrame, layout_version: 4, axis_count: 4, seq: 8, t_sample_ns: 8,
        axes: 16 * 24);
    assert_eq!(p.map(|x| x.1), [0, 4, 8, 16, 24]);
    assert_tiles::<PlantFrame>(&p);
    let a = f!(PlantAxis, y_true_m: 8, u_applied_v: 8, latched: 4, _reserved: 4);
    assert_eq!(a.map(|x| x.1), [0, 8, 16, 20]);
    assert_tiles::<PlantAxis>(&a);
    assert_eq!(
        (size_of::<RecorderAck>(), align_of::<RecorderAck>()),
        (48, 8)
    );
    let r = f!(RecorderAck, layout_version: 4, state: 4, seq: 8, queue_frames: 8, gaps: 8,
        ack_seq: 8, t_ack_ns: 8);
    assert_eq!(r.map(|x| x.1), [0, 4, 8, 16, 24, 32, 40]);
    assert_tiles::<RecorderAck>(&r);
    let z = JournalFrame::zeroed();
    assert_eq!(
        (z.layout_version, z.events, z.request_count),
        (LAYOUT_VERSION, 0, 0)
    );
    assert_eq!(
        z.sensor.layout_version, 0,
        "no frame taken: the sensor slot is all zero"
    );
    for v in 0..5 {
        assert_eq!(RecorderState::from_u32(v).map(|s| s as u32), Some(v));
    }
    assert_eq!(RecorderState::from_u32(5), None);
}

#[test]
fn layout_4_has_16_axis_slots_and_every_type_name_says_v4() {
    assert_eq!((LAYOUT_VERSION, MAX_AXES, NO_AXIS), (4, 16, u32::MAX));
    let names = [
        SensorAxis::TYPE_NAME,
        SensorFrame::TYPE_NAME,
        CommandAxis::TYPE_NAME,
        CommandFrame::TYPE_NAME,
        TelemetryAxis::TYPE_NAME,
        TelemetryFrame::TYPE_NAME,
        StatusAxis::TYPE_NAME,
        StatusFrame::TYPE_NAME,
        ControlFrame::TYPE_NAME,
        ControlNote::TYPE_NAME,
        JournalFrame::TYPE_NAME,
        PlantAxis::TYPE_NAME,
        PlantFrame::TYPE_NAME,
        RecorderAck::TYPE_NAME,
        ParamRequest::TYPE_NAME,
        ParamResponse::TYPE_NAME,
        ParamLog::TYPE_NAME,
    ];
    let suffix = format!(".v{LAYOUT_VERSION}");
    for n in names {
        assert!(n.starts_with("ehactl.") && n.ends_with(&suffix), "{n}");
    }
}

#[test]
fn copy_active_from_copies_the_header_and_active_slots_and_clears_only_stale_ones() {
    let axis = |y_m: f64| SensorAxis {
        y_m,
        ..SensorAxis::ZERO
    };
    let mut src = SensorFrame::zeroed();
    src.axis_count = 2;
    src.seq = 9;
    src.t_sample_ns = 7;
    src.axes[0] = axis(0.1);
    src.axes[1] = axis(0.2);
    src.axes[3] = axis(0.4); // beyond axis_count: not copied
    let mut dst = SensorFrame::zeroed();
    dst.axes[2] = axis(9.0); // a slot an earlier frame used
    dst.axes[6] = axis(6.0); // outside `used`: left as it is
    let used = dst.copy_active_from(&src, 3);
    assert_eq!(used, 2);
    assert_eq!((dst.axis_count, dst.seq, dst.t_sample_ns), (2, 9, 7));
    assert_eq!(&dst.axes[..2], &src.axes[..2]);
    assert_eq!(dst.axes[2], SensorAxis::ZERO);
    assert_eq!(dst.axes[3], SensorAxis::ZERO);
    assert_eq!(dst.axes[6], axis(6.0));
    // A count of 0 or beyond MAX_AXES (a forged frame) copies every slot.
    for count in [0, 17, 1000] {
        src.axis_count = count;
        let mut dst = SensorFrame::zeroed();
        assert_eq!(dst.copy_active_from(&src, 0), MAX_AXES);
        assert_eq!(dst.axes, src.axes);
    }
}
