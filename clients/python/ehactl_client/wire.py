"""ctypes mirrors of ehactl's wire types (``src/wire.rs``).

Every frame is a ``ctypes.Structure`` with the Rust type's fields in the same order, the
same fixed-width types and the same iceoryx2 type name (``type_name()``, which the iceoryx2
Python binding uses instead of the class name). iceoryx2 0.10 only compares a service's
type name, size and alignment, never the field layout, so ``tests/test_layout.py`` checks
every size and offset against the table the Rust build prints (``ehactl wire-layout --json``).

Byte order is the host's (little-endian on x86-64 and AArch64 Linux). Times are
``CLOCK_MONOTONIC`` nanoseconds, which is what ``time.monotonic_ns()`` reads on Linux.

This module does not need the iceoryx2 package.
"""

from __future__ import annotations

import ctypes
import enum

#: Value of ``layout_version`` in every frame of this layout.
LAYOUT_VERSION = 4

#: Axis slots in every frame; ``axis_count`` says how many are used.
MAX_AXES = 16

#: Sensor status bit: the I/O side applies its safe command (command timeout), latched.
STATUS_SAFE_COMMAND_LATCHED = 1 << 0
#: Sensor status bit: the sample comes from a simulated plant, not a rig.
STATUS_SIMULATED = 1 << 1
#: Sensor status bit: the driver flags this axis's reading as invalid.
STATUS_SENSOR_FAULT = 1 << 2
#: Sensor status bit: the last sample of a finite run (the controller ends after answering it).
STATUS_END_OF_RUN = 1 << 3
#: Every status bit defined (layout versions 1 to 4); the others must be zero.
STATUS_KNOWN_BITS = (
    STATUS_SAFE_COMMAND_LATCHED | STATUS_SIMULATED | STATUS_SENSOR_FAULT | STATUS_END_OF_RUN
)


class ControllerState(enum.IntEnum):
    """``CommandFrame.controller_state`` (docs/design.md §4)."""

    STARTING = 0
    ARMED = 1
    RUNNING = 2
    SAFE_HOLD = 3
    STOPPED = 4

    @property
    def wire_name(self) -> str:
        """The name the Rust side uses (``Starting``, ``SafeHold``, ...)."""
        return "".join(part.capitalize() for part in self.name.split("_"))

    @classmethod
    def describe(cls, value: int) -> str:
        """The state's name, or ``unknown(<value>)`` for a value this layout does not define."""
        try:
            return cls(value).wire_name
        except ValueError:
            return f"unknown({value})"


def _type_name(rust_name: str) -> str:
    return f"ehactl.{rust_name}.v{LAYOUT_VERSION}"


class SensorAxis(ctypes.Structure):
    """One axis of a sensor frame (32 bytes)."""

    _fields_ = [
        ("y_m", ctypes.c_double),  # piston position [m]
        ("p_l_pa", ctypes.c_double),  # load pressure P_L [Pa]
        ("v_e_v", ctypes.c_double),  # spool signal v_e [V]
        ("status", ctypes.c_uint32),  # STATUS_* bits
        ("_reserved", ctypes.c_uint32),  # explicit padding, zero
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("SensorAxis")


class SensorFrame(ctypes.Structure):
    """One sample of every axis, plant/driver -> controller (service ``{prefix}/sensor``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("axis_count", ctypes.c_uint32),  # axes in use, 1..=MAX_AXES
        ("seq", ctypes.c_uint64),  # +1 per frame
        ("t_sample_ns", ctypes.c_uint64),  # sample instant, CLOCK_MONOTONIC [ns]
        ("axes", SensorAxis * MAX_AXES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("SensorFrame")


class CommandAxis(ctypes.Structure):
    """One axis of a command frame (8 bytes)."""

    _fields_ = [("u_v", ctypes.c_double)]  # valve command [V], saturated

    @staticmethod
    def type_name() -> str:
        return _type_name("CommandAxis")


class CommandFrame(ctypes.Structure):
    """The controller's answer to one sensor frame (service ``{prefix}/command``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("axis_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("sample_seq", ctypes.c_uint64),  # seq of the sensor frame this answers
        ("t_sample_ns", ctypes.c_uint64),  # that frame's t_sample_ns [ns]
        ("t_command_ns", ctypes.c_uint64),  # publish instant [ns]
        ("controller_state", ctypes.c_uint32),  # ControllerState
        ("fault_code", ctypes.c_uint32),  # 0 = none, else the SafeHold reason
        ("fault_axis", ctypes.c_uint32),  # the axis that caused it (0-based), NO_AXIS = none
        ("_reserved", ctypes.c_uint32),  # explicit padding, zero
        ("axes", CommandAxis * MAX_AXES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("CommandFrame")


#: The 21 f64 fields of a telemetry axis, in wire order (offset = 8 x index).
TELEMETRY_AXIS_FIELDS = (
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
)


class TelemetryAxis(ctypes.Structure):
    """One axis of a telemetry frame: estimates, gains, controller internals (168 bytes).

    Units are in the field names; see the table in ``src/wire.rs``.
    """

    _fields_ = [(name, ctypes.c_double) for name in TELEMETRY_AXIS_FIELDS]

    @staticmethod
    def type_name() -> str:
        return _type_name("TelemetryAxis")


class TelemetryFrame(ctypes.Structure):
    """One controller cycle for recorders (service ``{prefix}/telemetry``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("axis_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),  # +1 per frame; gaps are lost frames
        ("sample_seq", ctypes.c_uint64),
        ("t_sample_ns", ctypes.c_uint64),
        ("t_wake_ns", ctypes.c_uint64),  # controller wake-up [ns]
        ("t_taken_ns", ctypes.c_uint64),  # sensor frame taken from the service [ns]
        ("t_command_ns", ctypes.c_uint64),  # command published [ns]
        ("param_version", ctypes.c_uint32),  # parameter set in force for this cycle (0 = start)
        ("param_changes", ctypes.c_uint32),  # parameter changes taken so far
        ("axes", TelemetryAxis * MAX_AXES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("TelemetryFrame")


#: ``CommandFrame.sample_seq`` of a command that answers no sample (arming, stopping).
NO_SAMPLE = (1 << 64) - 1

#: ``CommandFrame.fault_axis`` / ``StatusFrame.fault_axis`` when no single axis caused the fault
#: (stale input, overruns, an operator stop) or there is none.
NO_AXIS = (1 << 32) - 1


class FaultCode(enum.IntEnum):
    """Why the controller is in (or last entered) SafeHold: ``fault_code`` on the wire."""

    NONE = 0
    SENSOR_STALE = 1
    SENSOR_INVALID = 2
    POSITION_LIMIT = 3
    PRESSURE_LIMIT = 4
    COMMAND_LIMIT = 5
    OBSERVER_DIVERGED = 6
    OVERRUNS = 7
    OPERATOR_STOP = 8

    @classmethod
    def describe(cls, value: int) -> str:
        try:
            return cls(value).name.lower()
        except ValueError:
            return f"unknown({value})"


class ControlRequest(enum.IntEnum):
    """Operator requests on the control service."""

    REARM = 1
    STOP = 2


#: The order of ``StatusFrame.rejections``.
REJECTION_CLASSES = (
    "layout",
    "non_finite",
    "out_of_range",
    "duplicate",
    "out_of_order",
    "jump",
    "time_backwards",
    "frozen",
    "flagged",
)


class StatusAxis(ctypes.Structure):
    """One axis of a status frame (24 bytes): what it did since the previous status frame and
    what it caused so far."""

    _fields_ = [
        ("err_abs_max_m", ctypes.c_double),  # largest |y_ref - y| since the last status [m]
        ("u_v", ctypes.c_double),  # the axis's last command [V]
        ("refused", ctypes.c_uint32),  # frames refused for this axis's values so far
        ("faults", ctypes.c_uint32),  # SafeHolds this axis caused so far
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("StatusAxis")


class StatusFrame(ctypes.Structure):
    """The controller's state and counters (service ``{prefix}/status``, latest value)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("state", ctypes.c_uint32),  # ControllerState
        ("fault_code", ctypes.c_uint32),  # FaultCode
        ("axis_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("t_status_ns", ctypes.c_uint64),
        ("last_sample_seq", ctypes.c_uint64),
        ("cycles", ctypes.c_uint64),
        ("stale_cycles", ctypes.c_uint64),
        ("rejected_frames", ctypes.c_uint64),
        ("lost_frames", ctypes.c_uint64),
        ("overruns", ctypes.c_uint64),
        ("skipped_periods", ctypes.c_uint64),
        ("deadline_misses", ctypes.c_uint64),
        ("state_changes", ctypes.c_uint64),
        ("safe_holds", ctypes.c_uint64),
        ("rearms", ctypes.c_uint64),
        ("compute_last_ns", ctypes.c_uint64),
        ("compute_max_ns", ctypes.c_uint64),
        ("wake_late_max_ns", ctypes.c_uint64),
        ("rejections", ctypes.c_uint64 * 9),  # REJECTION_CLASSES
        ("recorder", ctypes.c_uint32),  # RECORDER_STATES
        ("param_version", ctypes.c_uint32),  # parameter set in force (0 = the start-up one)
        ("journal_dropped", ctypes.c_uint64),
        ("param_changes", ctypes.c_uint64),  # parameter changes taken so far
        ("param_ramp_left", ctypes.c_uint64),  # samples the bumpless ramp still blends
        ("fault_axis", ctypes.c_uint32),  # the axis that caused fault_code, NO_AXIS = none
        ("_reserved", ctypes.c_uint32),  # explicit padding, zero
        ("axes", StatusAxis * MAX_AXES),  # per axis; the first axis_count are meaningful
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("StatusFrame")


class ControlFrame(ctypes.Structure):
    """An operator request to the controller (service ``{prefix}/control``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("request", ctypes.c_uint32),  # ControlRequest
        ("request_id", ctypes.c_uint64),  # repeats of one id are acted on once
        ("t_request_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("ControlFrame")


#: ``StatusFrame.recorder`` values: what the controller knows of the recorder.
RECORDER_STATES = ("none", "recording", "behind", "failed", "lost")

#: ``JournalFrame.events`` bits.
JOURNAL_CONNECTED = 1 << 0
JOURNAL_FRAME = 1 << 1
JOURNAL_STALE = 1 << 2
JOURNAL_OVERRUN_CHECKED = 1 << 3
JOURNAL_OVERRAN = 1 << 4
JOURNAL_INPUT_TIMEOUT = 1 << 5
JOURNAL_FINISHED = 1 << 6
JOURNAL_REQUESTS_OVERFLOW = 1 << 7
#: A live parameter change was handed to the core at this step's cycle boundary (before its
#: frame); ``JournalFrame.param_version`` is its version.
JOURNAL_PARAMS = 1 << 8


class JournalFrame(ctypes.Structure):
    """What the controller's core was given in one step (service ``{prefix}/journal``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("events", ctypes.c_uint32),  # JOURNAL_* bits
        ("seq", ctypes.c_uint64),
        ("cycles", ctypes.c_uint64),
        ("t_wake_ns", ctypes.c_uint64),
        ("t_taken_ns", ctypes.c_uint64),
        ("request_count", ctypes.c_uint32),
        ("param_version", ctypes.c_uint32),  # the parameter set in force after this step
        ("requests", ControlFrame * 4),
        ("sensor", SensorFrame),
        ("command", CommandFrame),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("JournalFrame")


class PlantAxis(ctypes.Structure):
    """One axis of the simulated plant's truth."""

    _fields_ = [
        ("y_true_m", ctypes.c_double),
        ("u_applied_v", ctypes.c_double),
        ("latched", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("PlantAxis")


class PlantFrame(ctypes.Structure):
    """The simulated plant's truth per period (service ``{prefix}/plant``)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("axis_count", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("t_sample_ns", ctypes.c_uint64),
        ("axes", PlantAxis * MAX_AXES),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("PlantFrame")


class RecorderAck(ctypes.Structure):
    """The recorder's acknowledgement (service ``{prefix}/record_ack``, latest value)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("state", ctypes.c_uint32),  # RECORDER_STATES index
        ("seq", ctypes.c_uint64),
        ("queue_frames", ctypes.c_uint64),
        ("gaps", ctypes.c_uint64),
        ("ack_seq", ctypes.c_uint64),
        ("t_ack_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("RecorderAck")


#: Bytes of a ``ParamRequest``'s text.
PARAM_REQUEST_TEXT = 2048
#: Bytes of a ``ParamResponse``'s or a ``ParamLog``'s text.
PARAM_TEXT = 4096
#: Bytes of the requester's name.
PARAM_WHO = 64


class ParamOp(enum.IntEnum):
    """``ParamRequest.op``."""

    LIST = 1
    GET = 2
    SET = 3


class ParamReply(enum.IntEnum):
    """``ParamResponse.kind``: ``ENTRIES`` (more follow), then ``DONE``; or one ``ACCEPTED``
    or ``REFUSED``."""

    ENTRIES = 1
    ACCEPTED = 2
    REFUSED = 3
    DONE = 4


class ParamRefusal(enum.IntEnum):
    """``ParamResponse.refusal``: why a request was refused."""

    NONE = 0
    MALFORMED = 1
    UNKNOWN_KEY = 2
    OUT_OF_RANGE = 3
    NOT_LIVE = 4
    CROSS_FIELD = 5
    STATE_FORBIDS = 6

    @classmethod
    def describe(cls, value: int) -> str:
        """The class's name as the Rust side prints it (``out_of_range``), or ``unknown(<v>)``."""
        try:
            return cls(value).name.lower()
        except ValueError:
            return f"unknown({value})"


class ParamSource(enum.IntEnum):
    """``ParamLog.source``."""

    REQUEST = 1
    SCHEDULE = 2


def _put_text(buf: ctypes.Array, text: str) -> int:
    """Write ``text`` as UTF-8 into the byte array ``buf`` (cut at a character boundary if
    too long); returns the length written."""
    data = text.encode("utf-8")
    n = min(len(data), len(buf))
    while n > 0 and n < len(data) and (data[n] & 0xC0) == 0x80:
        n -= 1
    ctypes.memset(ctypes.addressof(buf), 0, len(buf))
    ctypes.memmove(ctypes.addressof(buf), data, n)
    return n


def _text(buf: ctypes.Array, length: int) -> str:
    """``buf[:length]`` as UTF-8 (invalid bytes replaced); a too-long length is cut."""
    return bytes(buf)[: min(length, len(buf))].decode("utf-8", errors="replace")


class ParamRequest(ctypes.Structure):
    """A request to the parameter service (``{prefix}/param``, request-response)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("op", ctypes.c_uint32),  # ParamOp
        ("request_id", ctypes.c_uint64),  # echoed in every response
        ("t_request_ns", ctypes.c_uint64),  # send instant, CLOCK_MONOTONIC [ns]
        ("who_len", ctypes.c_uint32),
        ("text_len", ctypes.c_uint32),
        ("who", ctypes.c_uint8 * PARAM_WHO),  # who asks (recorded with the change)
        ("text", ctypes.c_uint8 * PARAM_REQUEST_TEXT),  # [axis.]key=value (set) or key lines
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("ParamRequest")

    @classmethod
    def new(cls, op: ParamOp, request_id: int, t_request_ns: int, who: str, text: str) -> "ParamRequest":
        r = cls()
        r.layout_version = LAYOUT_VERSION
        r.op = int(op)
        r.request_id = request_id
        r.t_request_ns = t_request_ns
        r.who_len = _put_text(r.who, who)
        r.text_len = _put_text(r.text, text)
        return r

    def text_str(self) -> str:
        return _text(self.text, self.text_len)

    def who_str(self) -> str:
        return _text(self.who, self.who_len)


class ParamResponse(ctypes.Structure):
    """A response of the parameter service, controller -> client."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),  # ParamReply
        ("request_id", ctypes.c_uint64),  # the request's request_id
        ("refusal", ctypes.c_uint32),  # ParamRefusal (0 unless REFUSED)
        ("version", ctypes.c_uint32),  # the active parameter set's version after the request
        ("first_seq", ctypes.c_uint64),  # ACCEPTED: seq of the first sample computed with it
        ("t_first_ns", ctypes.c_uint64),  # ACCEPTED: when that sample was taken [ns]
        ("part", ctypes.c_uint32),  # +1 per response of one request, from 0
        ("text_len", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * PARAM_TEXT),  # JSON
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("ParamResponse")

    def text_str(self) -> str:
        return _text(self.text, self.text_len)


class ParamLog(ctypes.Structure):
    """One parameter change as taken (service ``{prefix}/param_log``, controller -> recorders)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("source", ctypes.c_uint32),  # ParamSource
        ("version", ctypes.c_uint32),  # the version the change made active
        ("who_len", ctypes.c_uint32),
        ("first_seq", ctypes.c_uint64),  # seq of the first sample computed with it
        ("t_request_ns", ctypes.c_uint64),  # the request's send instant (0: scheduled) [ns]
        ("t_first_ns", ctypes.c_uint64),  # when that first sample was taken (0: none) [ns]
        ("request_id", ctypes.c_uint64),  # the request's id (0: scheduled)
        ("who", ctypes.c_uint8 * PARAM_WHO),
        ("text_len", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("text", ctypes.c_uint8 * PARAM_TEXT),  # JSON {"version","first_seq","changes":[...]}
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("ParamLog")

    def text_str(self) -> str:
        return _text(self.text, self.text_len)

    def who_str(self) -> str:
        return _text(self.who, self.who_len)


class ControlNote(ctypes.Structure):
    """Who sent a control request (service ``{prefix}/control_log``, senders -> recorders):
    publish one before the request's first ``ControlFrame``, with its ``request_id``."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("request", ctypes.c_uint32),  # ControlRequest
        ("request_id", ctypes.c_uint64),  # the request's id
        ("t_request_ns", ctypes.c_uint64),
        ("who_len", ctypes.c_uint32),
        ("_reserved", ctypes.c_uint32),
        ("who", ctypes.c_uint8 * PARAM_WHO),  # user@host pid N
    ]

    @staticmethod
    def type_name() -> str:
        return _type_name("ControlNote")

    def who_str(self) -> str:
        return _text(self.who, self.who_len)


#: Every mirrored wire type, by its Rust name.
WIRE_TYPES = {
    cls.__name__: cls
    for cls in (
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
    )
}

#: Sizes pinned in ``src/wire.rs``; checked at import so a broken mirror never reaches
#: shared memory (the layout test compares every offset against the Rust build as well).
PINNED_SIZES = {
    "SensorAxis": 32,
    "SensorFrame": 536,
    "CommandAxis": 8,
    "CommandFrame": 184,
    "TelemetryAxis": 168,
    "TelemetryFrame": 2752,
    "StatusAxis": 24,
    "StatusFrame": 640,
    "ControlFrame": 24,
    "ControlNote": 96,
    "JournalFrame": 864,
    "PlantAxis": 24,
    "PlantFrame": 408,
    "RecorderAck": 48,
    "ParamRequest": 2144,
    "ParamResponse": 4144,
    "ParamLog": 4216,
}

for _name, _size in PINNED_SIZES.items():
    _cls = WIRE_TYPES[_name]
    if ctypes.sizeof(_cls) != _size or ctypes.alignment(_cls) != 8:
        raise ImportError(
            f"ehactl_client.wire: {_name} is {ctypes.sizeof(_cls)} bytes, align "
            f"{ctypes.alignment(_cls)}; the wire contract says {_size}, align 8 "
            "(unsupported platform?)"
        )
del _name, _size, _cls


def new_sensor_frame(axis_count: int = 1) -> SensorFrame:
    """A zeroed sensor frame of this layout version with ``axis_count`` axes in use."""
    if not 1 <= axis_count <= MAX_AXES:
        raise ValueError(f"axis_count must be in 1..={MAX_AXES}, got {axis_count}")
    f = SensorFrame()
    f.layout_version = LAYOUT_VERSION
    f.axis_count = axis_count
    return f


def is_well_formed(frame: SensorFrame | CommandFrame | TelemetryFrame) -> bool:
    """True for a frame of this layout version with 1..=MAX_AXES axes (as the Rust side checks)."""
    return frame.layout_version == LAYOUT_VERSION and 1 <= frame.axis_count <= MAX_AXES


def fault_axis_str(fault_axis: int) -> str:
    """``axis N`` for a faulted axis, ``-`` for ``NO_AXIS`` (no single axis, or no fault)."""
    return "-" if fault_axis == NO_AXIS else f"axis {fault_axis}"


def describe_status(status: StatusFrame) -> str:
    """A status frame as text: the state, the fault and the axis that caused it, then one
    line per axis in use (largest tracking error since the previous status frame, last
    command, frames refused for its values, SafeHolds it caused; the faulted axis marked)."""
    n = min(status.axis_count, MAX_AXES)
    lines = [
        f"state {ControllerState.describe(status.state)}  "
        f"fault {FaultCode.describe(status.fault_code)} ({fault_axis_str(status.fault_axis)})  "
        f"axes {status.axis_count}  cycles {status.cycles}  rejected {status.rejected_frames}  "
        f"lost {status.lost_frames}",
        "axis  err_abs_max [mm]     u [V]  refused  faults",
    ]
    for i in range(n):
        a = status.axes[i]
        mark = "  <- faulted" if i == status.fault_axis else ""
        lines.append(
            f"{i:4d}  {a.err_abs_max_m * 1e3:16.4f}  {a.u_v:8.3f}  {a.refused:7d}  {a.faults:6d}{mark}"
        )
    return "\n".join(lines)
