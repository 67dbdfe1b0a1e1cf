"""Python client for ehactl's iceoryx2 services.

* :mod:`ehactl_client.wire` — ctypes mirrors of the frames and the wire constants (no
  iceoryx2 needed).
* :mod:`ehactl_client.services` — service names, QoS, and a :class:`Client` that opens the
  ports the way the Rust processes do (needs ``pip install iceoryx2==0.10.0``).
* :mod:`ehactl_client.params` — a running controller's live parameters: ``list``, ``get``,
  ``set`` over the request-response service ``{prefix}/param`` (needs iceoryx2).
"""

from .wire import (
    LAYOUT_VERSION,
    MAX_AXES,
    NO_AXIS,
    STATUS_END_OF_RUN,
    STATUS_KNOWN_BITS,
    STATUS_SAFE_COMMAND_LATCHED,
    STATUS_SENSOR_FAULT,
    STATUS_SIMULATED,
    CommandAxis,
    CommandFrame,
    ControllerState,
    SensorAxis,
    SensorFrame,
    StatusAxis,
    StatusFrame,
    TelemetryAxis,
    TelemetryFrame,
    describe_status,
    is_well_formed,
    new_sensor_frame,
)

__all__ = [
    "LAYOUT_VERSION",
    "MAX_AXES",
    "NO_AXIS",
    "STATUS_END_OF_RUN",
    "STATUS_KNOWN_BITS",
    "STATUS_SAFE_COMMAND_LATCHED",
    "STATUS_SENSOR_FAULT",
    "STATUS_SIMULATED",
    "CommandAxis",
    "CommandFrame",
    "ControllerState",
    "SensorAxis",
    "SensorFrame",
    "StatusAxis",
    "StatusFrame",
    "TelemetryAxis",
    "TelemetryFrame",
    "describe_status",
    "is_well_formed",
    "new_sensor_frame",
]
