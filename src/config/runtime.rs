//! `[ipc]`, `[safety]`, `[[safety.limits]]` and `[[faults]]`: the sections of the real-time
//! processes whose structs live in lower modules ([`IpcConfig`], [`SafetyConfig`],
//! [`FaultSpec`]), declared and validated here.

use super::Scoped;
use super::params::bounds::*;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use super::realtime::Mode;
use crate::faults::{FaultKind, FaultSpec, MAX_FAULTS};
use crate::ipc::services::{IpcConfig, IpcConfigError};
use crate::safety::SafetyConfig;
use crate::safety::validate::AxisLimits;
use crate::wire::MAX_AXES;

/// Largest telemetry buffer, in frames.
pub const MAX_TELEMETRY_BUFFER: u64 = 65_536;

/// `[ipc]`'s keys.
pub const IPC_PARAMS: &[Param] = &[
    p(
        "prefix",
        "",
        Val("\"ehactl\""),
        Any,
        "1 to 64 of `A–Z a–z 0–9 _ - .`, names joined by single `/`",
        false,
        "service names are `{prefix}/sensor`, `{prefix}/command`, `{prefix}/telemetry`, `{prefix}/status`, `{prefix}/control`, `{prefix}/sensor_ready`, `{prefix}/command_ready`, `{prefix}/journal`, `{prefix}/plant`, `{prefix}/record_ack`, `{prefix}/param`, `{prefix}/param_log`, `{prefix}/control_log` (design.md §3); `ehactl demo` adds a unique suffix per run",
    ),
    p(
        "root_path",
        "",
        Opt("none (iceoryx2's `/tmp/iceoryx2/`, or `config/iceoryx2.toml`'s)"),
        Any,
        "absolute path",
        false,
        "iceoryx2's `global.root-path`, for an isolated run; all peers must use the same",
    ),
    p(
        "telemetry_buffer",
        "frames",
        Val("256"),
        Ints(1, MAX_TELEMETRY_BUFFER),
        "",
        false,
        "the smallest queue of the telemetry, journal and plant services; a run uses the larger of this and `record.stall_s / run.sample_period_s`",
    ),
    p(
        "root_check",
        "",
        Val("\"refuse\""),
        Any,
        "`refuse`, `warn`",
        false,
        "an iceoryx2 root (or its `services/`, `nodes/` or a parent folder) owned by another user than the running one or root, or writable by group or others without the sticky bit: refuse to start, or print one warning and go on (docs/running-on-a-rig.md)",
    ),
];

/// `[safety]`'s keys (`limits` is [`LIMITS_PARAMS`]).
pub const SAFETY_PARAMS: &[Param] = &[
    p(
        "y_min_m",
        "m",
        Val("-0.25"),
        Within(-1e3, 1e3),
        "< y_max_m",
        false,
        "lowest plausible position; below it the frame is refused",
    ),
    p(
        "y_max_m",
        "m",
        Val("0.25"),
        Within(-1e3, 1e3),
        "> y_min_m",
        false,
        "highest plausible position",
    ),
    p(
        "p_l_max_pa",
        "Pa",
        Val("1.2e7"),
        PositiveAtMost(1e12),
        "",
        false,
        "largest plausible \\|P_L\\|",
    ),
    p(
        "v_e_max_v",
        "V",
        Val("12.0"),
        PositiveAtMost(1e3),
        "",
        false,
        "largest plausible \\|v_e\\|",
    ),
    p(
        "max_seq_jump",
        "frames",
        Val("100"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "a `seq` further ahead than this is refused as a jump (a count of samples: its time is this × `run.sample_period_s`, scale it with the rate)",
    ),
    p(
        "trip_after",
        "frames",
        Val("5"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "refusals in a row that trip SafeHold (`sensor_invalid`); a count of frames, so a quarter of the time at 4 kHz (scale it with the rate)",
    ),
    p(
        "frozen_after_frames",
        "frames",
        Val("100"),
        Ints(0, MAX_COUNT),
        "",
        false,
        "frames in a row with bit-identical values on every channel of an axis after which they are refused as frozen; 0 = off (raise it for a quantised sensor that can repeat at rest, and with the rate: a faster rate repeats more often)",
    ),
    p(
        "stale_after_cycles",
        "cycles",
        Val("20"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "cycles in a row without a new `seq` that trip SafeHold (`sensor_stale`; timer and triggered modes); the last command is held for this × `run.sample_period_s` in timer mode, this × the 1 ms event timeout in triggered mode while no event comes (scale it with the rate)",
    ),
    p(
        "overrun_trip_after",
        "cycles",
        Val("10"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "overruns in a row that trip SafeHold (`overruns`); a count of cycles (scale it with the rate)",
    ),
    p(
        "auto_rearm_after_s",
        "s",
        Val("0.0"),
        TIME_SPAN,
        "",
        false,
        "leave SafeHold by itself after this long (then Running again on the next valid frame); 0 = only `ehactl rearm`; never after `ehactl stop`",
    ),
    p(
        "rearm_blend_s",
        "s",
        Val("1.0"),
        TIME_SPAN,
        "",
        false,
        "a (re-)arm mid-run starts the reference at the measured position and blends into the programme over this long (septic, C³); 0 = keep the offset",
    ),
    p(
        "status_every_cycles",
        "cycles",
        Val("100"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "a status frame every this many cycles (also while no frames come: stale cycles, or in lockstep this many sample periods of the wall clock), and on every state change; 100 is 10 Hz at 1 kHz, 40 Hz at 4 kHz",
    ),
    p(
        "limits",
        "",
        Opt("one table of the values below"),
        Any,
        "1 to 16 tables",
        false,
        "`[[safety.limits]]`: per-axis limits; table i is axis i, the last applies to the axes beyond it",
    ),
];

/// `[[safety.limits]]`' keys.
pub const LIMITS_PARAMS: &[Param] = &[
    p(
        "y_min_m",
        "m",
        Val("-0.19"),
        Within(-1e3, 1e3),
        "< y_max_m",
        false,
        "lowest allowed measured position (`position_limit`)",
    ),
    p(
        "y_max_m",
        "m",
        Val("0.19"),
        Within(-1e3, 1e3),
        "> y_min_m",
        false,
        "highest allowed measured position",
    ),
    p(
        "p_l_abs_max_pa",
        "Pa",
        Val("9.5e6"),
        PositiveAtMost(1e12),
        "",
        false,
        "allowed measured \\|P_L\\| (`pressure_limit`)",
    ),
    p(
        "u_abs_max_v",
        "V",
        Val("10.0"),
        PositiveAtMost(1e3),
        "",
        false,
        "allowed \\|u\\| of a computed command; a non-finite one always trips (`command_limit`)",
    ),
];

/// `[[faults]]`' keys.
pub const FAULT_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "see below; `delay`, `stop`, `overrun` not in lockstep",
        false,
        "what it does",
    ),
    p(
        "at_s",
        "s",
        Req,
        TIME_SPAN,
        "",
        false,
        "first affected sample, in sample time",
    ),
    p(
        "frames",
        "samples",
        Val("1"),
        Ints(1, MAX_COUNT),
        "",
        false,
        "how many samples (cycles) it lasts; `stop` lasts to the end",
    ),
    p(
        "magnitude",
        "",
        Val("0.0"),
        Within(0.0, 1e9),
        "",
        false,
        "0 = the kind's default: `spike` [m] (1), `seq_back` / `seq_jump` [frames] (10 / 1000), `time_back` [ns] (1e6), `delay` / `overrun` [µs] (3000 / 1500)",
    ),
    p(
        "axis",
        "",
        Val("0"),
        Ints(0, MAX_AXES as u64 - 1),
        "",
        false,
        "the axis of a value fault",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "ipc",
        paths: &["ipc"],
        params: IPC_PARAMS,
        default: || to_value(&IpcConfig::default()),
    },
    Section {
        id: "safety",
        paths: &["safety"],
        params: SAFETY_PARAMS,
        default: || to_value(&SafetyConfig::default()),
    },
    Section {
        id: "safety.limits",
        paths: &["safety.limits"],
        params: LIMITS_PARAMS,
        default: || to_value(&AxisLimits::default()),
    },
    Section {
        id: "faults",
        paths: &["faults"],
        params: FAULT_PARAMS,
        default: || {
            to_value(&FaultSpec {
                kind: FaultKind::Nan,
                at_s: 0.0,
                frames: 1,
                magnitude: 0.0,
                axis: 0,
            })
        },
    },
];

/// `[ipc]` (keys relative to it).
pub fn validate_ipc(c: &IpcConfig, v: &mut Scoped<'_>) {
    check_section(v, IPC_PARAMS, c);
    // The prefix's and the root path's rules are the ones every port constructor applies
    // (`IpcConfig::validate`), reported under the key they concern; a zero telemetry buffer
    // is already out of the declared range.
    let Err(e) = c.validate() else { return };
    let key = match e {
        IpcConfigError::ZeroTelemetryBuffer => return,
        IpcConfigError::InvalidPrefix { .. } => "prefix",
        IpcConfigError::InvalidRootPath { .. } => "root_path",
    };
    v.check(key, false, e.to_string());
}

/// `[safety]` (keys relative to it).
pub fn validate_safety(sc: &SafetyConfig, v: &mut Scoped<'_>) {
    check_section(v, SAFETY_PARAMS, sc);
    if sc.y_min_m.is_finite() && sc.y_max_m.is_finite() {
        v.check(
            "y_max_m",
            sc.y_max_m > sc.y_min_m,
            format!("must be > y_min_m = {} (got {})", sc.y_min_m, sc.y_max_m),
        );
    }
    // Axes beyond the file's last table repeat it: check each distinct entry once.
    for (i, l) in sc.limits.iter().enumerate() {
        if i > 0 && sc.limits[i - 1] == *l {
            continue;
        }
        let mut v = v.scope(&format!("limits[{i}]"));
        check_section(&mut v, LIMITS_PARAMS, l);
        if l.y_min_m.is_finite() && l.y_max_m.is_finite() {
            v.check(
                "y_max_m",
                l.y_max_m > l.y_min_m,
                format!("must be > y_min_m = {} (got {})", l.y_min_m, l.y_max_m),
            );
        }
    }
}

/// `[[faults]]` (keys relative to the file), given the file's mode.
pub fn validate_faults(faults: &[FaultSpec], mode: Mode, v: &mut Scoped<'_>) {
    for (i, f) in faults.iter().enumerate() {
        let mut v = v.scope(&format!("faults[{i}]"));
        check_section(&mut v, FAULT_PARAMS, f);
        if mode == Mode::Lockstep {
            v.check(
                "kind",
                !f.kind.needs_clock(),
                format!(
                    "`{:?}` needs timer or triggered mode (realtime.mode = \"lockstep\" has no clock)",
                    f.kind
                ),
            );
        }
    }
    for controller_side in [false, true] {
        let n = faults
            .iter()
            .filter(|f| (f.kind == FaultKind::Overrun) == controller_side)
            .count();
        v.check(
            "faults",
            n <= MAX_FAULTS,
            format!(
                "at most {MAX_FAULTS} {} faults (got {n})",
                if controller_side {
                    "controller"
                } else {
                    "plant"
                }
            ),
        );
    }
}
