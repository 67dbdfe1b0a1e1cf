//! `[reference]` and `[references.<name>]`: the keys of each `kind` of
//! [`ReferenceConfig`], declared and validated here, so a bad number is refused when the file
//! is loaded rather than when the reference is built.

use std::path::Path;

use super::Scoped;
use super::params::bounds::*;
use super::params::{Dflt::*, Param, Range::*, Section, check_section, p, to_value};
use crate::control::reference::{Profile, ReferenceConfig, ReferenceError, Segment};

/// Where a reference table may appear.
const PATHS: &[&str] = &[
    "reference",
    "references.*",
    "reference.parts",
    "references.*.parts",
];

/// `kind = "hold"`.
pub const HOLD_PARAMS: &[Param] = &[
    p("kind", "", Req, Any, "`hold`", false, "a constant"),
    p("y_m", "m", Req, Within(-1e3, 1e3), "", true, "the position"),
];

/// `kind = "point_to_point"`.
pub const POINT_TO_POINT_PARAMS: &[Param] = &[
    p("kind", "", Req, Any, "`point_to_point`", false, "one move"),
    p(
        "from_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        false,
        "position before the move",
    ),
    p(
        "to_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        false,
        "position after the move",
    ),
    p(
        "start_s",
        "s",
        Req,
        TIME_POINT,
        "",
        false,
        "when the move starts",
    ),
    p(
        "duration_s",
        "s",
        Req,
        RUN_TIME,
        "",
        false,
        "how long it takes",
    ),
    p(
        "profile",
        "",
        Val("\"septic\""),
        Any,
        "`septic` (C³), `quintic` (jerk steps at its ends)",
        false,
        "the shape of the move",
    ),
];

/// `kind = "sine"`.
pub const SINE_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`sine`",
        false,
        "a sine from `start_s`, its amplitude faded in with a C³ blend",
    ),
    p(
        "offset_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        true,
        "centre position",
    ),
    p(
        "amplitude_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        true,
        "amplitude `A` (the sign flips the phase)",
    ),
    p(
        "frequency_hz",
        "Hz",
        Req,
        Within(0.0, 1e5),
        "",
        true,
        "frequency `f`",
    ),
    p(
        "start_s",
        "s",
        Req,
        TIME_POINT,
        "",
        false,
        "when the oscillation starts (phase 0)",
    ),
    p(
        "fade_in_s",
        "s",
        Val("0.0"),
        TIME_SPAN,
        "",
        false,
        "length of the C³ amplitude fade-in; 0: the velocity steps by `2πfA` at `start_s`",
    ),
];

/// `kind = "segments"`.
pub const SEGMENTS_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`segments`",
        false,
        "moves one after another, each followed by a hold",
    ),
    p(
        "start_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        false,
        "position before the first move",
    ),
    p(
        "start_s",
        "s",
        Val("0.0"),
        TIME_POINT,
        "",
        false,
        "when the first move starts",
    ),
    p(
        "segments",
        "",
        Req,
        Any,
        "tables as below",
        false,
        "the moves, in order (may be empty: a constant `start_m`)",
    ),
];

/// One of `segments`.
pub const SEGMENT_PARAMS: &[Param] = &[
    p(
        "to_m",
        "m",
        Req,
        Within(-1e3, 1e3),
        "",
        false,
        "where the move ends",
    ),
    p(
        "duration_s",
        "s",
        Req,
        RUN_TIME,
        "",
        false,
        "how long the move takes",
    ),
    p(
        "hold_s",
        "s",
        Val("0.0"),
        TIME_SPAN,
        "",
        false,
        "how long to stand still at `to_m` before the next move",
    ),
    p(
        "profile",
        "",
        Val("\"septic\""),
        Any,
        "`septic`, `quintic`",
        false,
        "the move's shape",
    ),
];

/// `kind = "sum"`.
pub const SUM_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`sum`",
        false,
        "the sum of references",
    ),
    p(
        "parts",
        "",
        Req,
        Any,
        "tables as `[reference]`",
        false,
        "the summands (empty: zero)",
    ),
];

/// `kind = "table"`.
pub const TABLE_PARAMS: &[Param] = &[
    p(
        "kind",
        "",
        Req,
        Any,
        "`table`",
        false,
        "a CSV file: `t_s,y_m` and optionally `y_dot_m_s,y_ddot_m_s2,y_dddot_m_s3`; missing derivatives by finite differences; linear interpolation",
    ),
    p(
        "path",
        "",
        Req,
        Any,
        "a readable table, relative to the config file",
        false,
        "the file",
    ),
];

/// The sections of this module.
pub const SECTIONS: &[Section] = &[
    Section {
        id: "reference.hold",
        paths: PATHS,
        params: HOLD_PARAMS,
        default: || to_value(&ReferenceConfig::Hold { y_m: 0.0 }),
    },
    Section {
        id: "reference.point_to_point",
        paths: PATHS,
        params: POINT_TO_POINT_PARAMS,
        default: || {
            to_value(&ReferenceConfig::PointToPoint {
                from_m: 0.0,
                to_m: 0.0,
                start_s: 0.0,
                duration_s: 1.0,
                profile: Profile::default(),
            })
        },
    },
    Section {
        id: "reference.sine",
        paths: PATHS,
        params: SINE_PARAMS,
        default: || {
            to_value(&ReferenceConfig::Sine {
                offset_m: 0.0,
                amplitude_m: 0.0,
                frequency_hz: 0.0,
                start_s: 0.0,
                fade_in_s: 0.0,
            })
        },
    },
    Section {
        id: "reference.segments",
        paths: PATHS,
        params: SEGMENTS_PARAMS,
        default: || {
            to_value(&ReferenceConfig::Segments {
                start_m: 0.0,
                start_s: 0.0,
                segments: vec![],
            })
        },
    },
    Section {
        id: "reference.segment",
        paths: &[
            "reference.segments",
            "references.*.segments",
            "reference.parts.segments",
            "references.*.parts.segments",
        ],
        params: SEGMENT_PARAMS,
        default: || {
            to_value(&Segment {
                to_m: 0.0,
                duration_s: 1.0,
                hold_s: 0.0,
                profile: Profile::default(),
            })
        },
    },
    Section {
        id: "reference.sum",
        paths: PATHS,
        params: SUM_PARAMS,
        default: || to_value(&ReferenceConfig::Sum { parts: vec![] }),
    },
    Section {
        id: "reference.table",
        paths: PATHS,
        params: TABLE_PARAMS,
        default: || {
            to_value(&ReferenceConfig::Table {
                path: "ref.csv".into(),
            })
        },
    },
];

/// The declared ranges of a reference and its parts (keys relative to its table).
pub fn validate_reference(r: &ReferenceConfig, v: &mut Scoped<'_>) {
    match r {
        ReferenceConfig::Hold { .. } => check_section(v, HOLD_PARAMS, r),
        ReferenceConfig::PointToPoint { .. } => check_section(v, POINT_TO_POINT_PARAMS, r),
        ReferenceConfig::Sine { .. } => check_section(v, SINE_PARAMS, r),
        ReferenceConfig::Segments { segments, .. } => {
            check_section(v, SEGMENTS_PARAMS, r);
            for (i, s) in segments.iter().enumerate() {
                check_section(&mut v.scope(&format!("segments[{i}]")), SEGMENT_PARAMS, s);
            }
        }
        ReferenceConfig::Sum { parts } => {
            for (i, part) in parts.iter().enumerate() {
                validate_reference(part, &mut v.scope(&format!("parts[{i}]")));
            }
        }
        ReferenceConfig::Table { path } => {
            v.check("path", !path.is_empty(), "must name a file");
        }
    }
}

/// Every `kind = "table"` of the reference can be read and parsed (paths relative to
/// `base_dir`, the config file's folder); errors under the table's `path` key.
pub fn validate_reference_files(r: &ReferenceConfig, base_dir: &Path, v: &mut Scoped<'_>) {
    match r {
        ReferenceConfig::Sum { parts } => {
            for (i, part) in parts.iter().enumerate() {
                validate_reference_files(part, base_dir, &mut v.scope(&format!("parts[{i}]")));
            }
        }
        ReferenceConfig::Table { path } if !path.is_empty() => {
            if let Err(e) = r.build(base_dir) {
                let message = match e {
                    ReferenceError::Invalid { message, .. } => message,
                    e => e.to_string(),
                };
                v.check("path", false, message);
            }
        }
        // The run builds every reference before its loop ([`ReferenceConfig::build`]):
        // whatever that refuses is refused here, under its key.
        other => {
            if let Err(ReferenceError::Invalid { key, message }) = other.build(base_dir) {
                v.check(&key, false, message);
            }
        }
    }
}
