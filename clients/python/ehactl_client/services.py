"""The iceoryx2 services of one ehactl run, opened the way the Rust side opens them
(``src/ipc/services.rs``).

=========================  ==============  ==================================================
service                    payload / kind  QoS (requested identically by every peer)
=========================  ==============  ==================================================
``{prefix}/sensor``        SensorFrame     history 1, buffer 1, safe overflow, 1 publisher
``{prefix}/command``       CommandFrame    history 1, buffer 1, safe overflow, 1 publisher
``{prefix}/telemetry``     TelemetryFrame  history 0, buffer 256, safe overflow, 1 publisher
``{prefix}/sensor_ready``  event           notified by the plant/driver after each sensor frame
``{prefix}/command_ready`` event           reserved for the controller (lockstep peers poll)
``{prefix}/journal``       JournalFrame    as telemetry; what the controller's core was given
``{prefix}/plant``         PlantFrame      as telemetry; the simulated plant's truth
``{prefix}/record_ack``    RecorderAck     history 1, buffer 1, safe overflow, 1 publisher
``{prefix}/param``         request-        ParamRequest -> ParamResponse; 1 server, 8 clients,
                           response        2 requests in flight each, 32 responses buffered
``{prefix}/param_log``     ParamLog        history 8, buffer 64, safe overflow, 1 publisher
``{prefix}/control_log``   ControlNote     history 0, buffer 16, safe overflow, 4 publishers
=========================  ==============  ==================================================

Why every setting is spelled out: iceoryx2 refuses an open whose requested limits exceed the
existing service's (``DoesNotSupportRequested...``) or whose safe-overflow setting differs,
and the creator's settings win. A peer that left a limit at the library default (2
publishers, buffer 2) would either fail to open a service the controller created, or create
one the controller then fails to open. ``tests/test_services.py`` compares these constants
with what the Rust build prints (``ehactl wire-layout --json``).

The payload's iceoryx2 type name comes from the ctypes class's ``type_name()`` (the Python
binding's type-name mechanism); the user header is ``()`` (size 0, align 1) on both sides.

Every peer of a run must use the same service prefix and the same iceoryx2 root path, run
exactly iceoryx2 0.10.0, and run as the same user.
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib
import importlib.metadata
import time
from typing import Any, Callable, Optional, Type, TypeVar

from . import wire

#: The exact iceoryx2 version of the Rust side; the shared management segment's name carries
#: it, so mismatched peers cannot see each other.
ICEORYX2_VERSION = "0.10.0"
#: What to run when the package is missing or has the wrong version.
INSTALL_HINT = f"pip install iceoryx2=={ICEORYX2_VERSION}"

#: The Rust side's default service prefix (``ipc.prefix``).
DEFAULT_PREFIX = "ehactl"

SENSOR = "sensor"
COMMAND = "command"
TELEMETRY = "telemetry"
SENSOR_READY = "sensor_ready"
COMMAND_READY = "command_ready"
STATUS = "status"
CONTROL = "control"
JOURNAL = "journal"
PLANT = "plant"
RECORD_ACK = "record_ack"
PARAM = "param"
PARAM_LOG = "param_log"
CONTROL_LOG = "control_log"


class Iceoryx2Unavailable(ImportError):
    """The ``iceoryx2`` package is not importable, or is not exactly version 0.10.0."""


def require_iceoryx2() -> Any:
    """Import and return the ``iceoryx2`` module, checking its version.

    Raises :class:`Iceoryx2Unavailable` with the ``pip install`` line to run.
    """
    try:
        iox2 = importlib.import_module("iceoryx2")
    except ImportError as e:
        raise Iceoryx2Unavailable(
            f"the iceoryx2 Python package is not importable ({e}); install it with: {INSTALL_HINT}"
        ) from e
    try:
        version = importlib.metadata.version("iceoryx2")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    if version != ICEORYX2_VERSION:
        raise Iceoryx2Unavailable(
            f"iceoryx2 {version} is installed, but every peer of ehactl must run exactly "
            f"{ICEORYX2_VERSION}: {INSTALL_HINT}"
        )
    return iox2


def service_name(prefix: str, suffix: str) -> str:
    """``{prefix}/{suffix}``, checked like the Rust side checks ``ipc.prefix``."""
    if not prefix or prefix.startswith("/") or prefix.endswith("/"):
        raise ValueError(f"service prefix {prefix!r} must be non-empty and not start or end with '/'")
    return f"{prefix}/{suffix}"


@dataclasses.dataclass(frozen=True)
class PubSubQos:
    """Settings of a publish-subscribe service, named as in the iceoryx2 builders."""

    history_size: int
    subscriber_max_buffer_size: int
    enable_safe_overflow: bool
    max_publishers: int
    max_subscribers: int
    max_nodes: int
    publisher_max_loaned_samples: int


@dataclasses.dataclass(frozen=True)
class EventQos:
    """Limits of an event service."""

    max_notifiers: int
    max_listeners: int
    max_nodes: int


#: Sensor and command: the reader sees only the newest frame; a late reader gets the last one.
LATEST_VALUE = PubSubQos(
    history_size=1,
    subscriber_max_buffer_size=1,
    enable_safe_overflow=True,
    max_publishers=1,
    max_subscribers=8,
    max_nodes=20,
    publisher_max_loaned_samples=1,
)

#: The Rust side's default ``ipc.telemetry_buffer`` [frames].
DEFAULT_TELEMETRY_BUFFER = 256


def telemetry_qos(buffer: int = DEFAULT_TELEMETRY_BUFFER) -> PubSubQos:
    """Telemetry: a deep queue per recorder, no history, the oldest dropped when behind."""
    return dataclasses.replace(LATEST_VALUE, history_size=0, subscriber_max_buffer_size=buffer)


#: Status: latest value, like sensor and command.
STATUS_QOS = LATEST_VALUE

#: Control: up to 4 operator tools, a queue of 4 requests, no history.
CONTROL_QOS = PubSubQos(
    history_size=0,
    subscriber_max_buffer_size=4,
    enable_safe_overflow=True,
    max_publishers=4,
    max_subscribers=2,
    max_nodes=20,
    publisher_max_loaned_samples=1,
)

#: ``sensor_ready`` and ``command_ready``.
EVENT = EventQos(max_notifiers=2, max_listeners=8, max_nodes=20)


@dataclasses.dataclass(frozen=True)
class RequestResponseQos:
    """Limits of a request-response service, named as in the iceoryx2 builder."""

    max_servers: int
    max_clients: int
    max_nodes: int
    max_active_requests_per_client: int
    max_response_buffer_size: int


#: The parameter service: one server (the controller), up to 8 clients with 2 requests in
#: flight each, room for the 32 responses of a ``list``.
PARAM_QOS = RequestResponseQos(
    max_servers=1,
    max_clients=8,
    max_nodes=20,
    max_active_requests_per_client=2,
    max_response_buffer_size=32,
)

#: The parameter change log: one publisher, 64 changes queued per reader, the last 8 for a
#: reader that attaches late.
PARAM_LOG_QOS = PubSubQos(
    history_size=8,
    subscriber_max_buffer_size=64,
    enable_safe_overflow=True,
    max_publishers=1,
    max_subscribers=4,
    max_nodes=20,
    publisher_max_loaned_samples=1,
)

#: The control log: who sent each control request, up to 4 senders, 16 notes queued per
#: recorder, no history.
CONTROL_LOG_QOS = PubSubQos(
    history_size=0,
    subscriber_max_buffer_size=16,
    enable_safe_overflow=True,
    max_publishers=4,
    max_subscribers=4,
    max_nodes=20,
    publisher_max_loaned_samples=1,
)

#: Every service: suffix -> (kind, payload type, QoS). ``tests/test_services.py`` compares
#: this with the Rust build.
SERVICES = {
    SENSOR: ("publish_subscribe", wire.SensorFrame, LATEST_VALUE),
    COMMAND: ("publish_subscribe", wire.CommandFrame, LATEST_VALUE),
    TELEMETRY: ("publish_subscribe", wire.TelemetryFrame, telemetry_qos()),
    SENSOR_READY: ("event", None, EVENT),
    COMMAND_READY: ("event", None, EVENT),
    STATUS: ("publish_subscribe", wire.StatusFrame, STATUS_QOS),
    CONTROL: ("publish_subscribe", wire.ControlFrame, CONTROL_QOS),
    JOURNAL: ("publish_subscribe", wire.JournalFrame, telemetry_qos()),
    PLANT: ("publish_subscribe", wire.PlantFrame, telemetry_qos()),
    RECORD_ACK: ("publish_subscribe", wire.RecorderAck, LATEST_VALUE),
    PARAM: ("request_response", (wire.ParamRequest, wire.ParamResponse), PARAM_QOS),
    PARAM_LOG: ("publish_subscribe", wire.ParamLog, PARAM_LOG_QOS),
    CONTROL_LOG: ("publish_subscribe", wire.ControlNote, CONTROL_LOG_QOS),
}

T = TypeVar("T", bound=ctypes.Structure)


class Client:
    """One iceoryx2 node in an ehactl domain, and constructors for the run's ports.

    Keep the client and its ports in a function's locals (not module globals): objects
    alive at interpreter exit are not released, which leaves a dead node behind (harmless,
    the next node creation cleans it up, but noisy).

    ``open_only=True`` opens services instead of ``open_or_create``: the controller (or
    another peer) must have created them; each constructor retries the open until the
    service exists or ``open_timeout_s`` has passed. Use it to be sure you are talking to a
    running controller rather than creating an empty service of your own.
    """

    def __init__(
        self,
        prefix: str = DEFAULT_PREFIX,
        root_path: Optional[str] = None,
        node_name: str = "ehactl-python",
        open_only: bool = False,
        open_timeout_s: float = 10.0,
    ) -> None:
        self.iox2 = require_iceoryx2()
        iox2 = self.iox2
        for suffix in SERVICES:
            service_name(prefix, suffix)  # validates the prefix
        self.prefix = prefix
        self.open_only = open_only
        self.open_timeout_s = open_timeout_s
        # The global config is iceoryx2's own look-up (./config/iceoryx2.toml first, which the
        # repository ships with the 0.10 defaults, then the user's and the system's files).
        config = iox2.config.global_config()
        if root_path is not None:
            if not root_path.startswith("/"):
                raise ValueError(f"root path {root_path!r} must be absolute")
            if not root_path.endswith("/"):
                root_path += "/"
            config.global_cfg.root_path = iox2.Path.new(root_path)
        # ehactl's processes disable iceoryx2's signal handling; so does this client, so that
        # Python's own SIGINT handling (KeyboardInterrupt) keeps working.
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .config(config)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )

    # -- services -------------------------------------------------------------------------

    def _open(self, suffix: str, build: Callable[[], Any]) -> Any:
        """``open_or_create`` (or ``open`` with retries) of the builder ``build()`` returns."""
        if not self.open_only:
            return build().open_or_create()
        deadline = time.monotonic() + self.open_timeout_s
        while True:
            try:
                return build().open()
            except Exception as e:  # the binding's *OpenError types carry the reason in args
                reason = e.args[0] if e.args else ""
                if "DoesNotExist" not in str(reason) or time.monotonic() > deadline:
                    raise
            time.sleep(0.05)

    def pubsub_service(self, suffix: str, payload: Type[T], qos: PubSubQos) -> Any:
        """The publish-subscribe service ``{prefix}/{suffix}`` of ``payload`` with ``qos``."""
        iox2 = self.iox2
        name = iox2.ServiceName.new(service_name(self.prefix, suffix))

        def build() -> Any:
            return (
                self.node.service_builder(name)
                .publish_subscribe(payload)
                .history_size(qos.history_size)
                .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
                .enable_safe_overflow(qos.enable_safe_overflow)
                .max_publishers(qos.max_publishers)
                .max_subscribers(qos.max_subscribers)
                .max_nodes(qos.max_nodes)
            )

        return self._open(suffix, build)

    def event_service(self, suffix: str) -> Any:
        """The event service ``{prefix}/{suffix}`` with the limits of :data:`EVENT`."""
        iox2 = self.iox2
        name = iox2.ServiceName.new(service_name(self.prefix, suffix))

        def build() -> Any:
            return (
                self.node.service_builder(name)
                .event()
                .max_notifiers(EVENT.max_notifiers)
                .max_listeners(EVENT.max_listeners)
                .max_nodes(EVENT.max_nodes)
            )

        return self._open(suffix, build)

    def request_response_service(self, suffix: str, request: type, response: type, qos: RequestResponseQos) -> Any:
        """The request-response service ``{prefix}/{suffix}`` with ``qos``."""
        iox2 = self.iox2
        name = iox2.ServiceName.new(service_name(self.prefix, suffix))

        def build() -> Any:
            return (
                self.node.service_builder(name)
                .request_response(request, response)
                .max_servers(qos.max_servers)
                .max_clients(qos.max_clients)
                .max_nodes(qos.max_nodes)
                .max_active_requests_per_client(qos.max_active_requests_per_client)
                .max_response_buffer_size(qos.max_response_buffer_size)
            )

        return self._open(suffix, build)

    # -- ports ----------------------------------------------------------------------------

    def _publisher(self, suffix: str, payload: Type[T], qos: PubSubQos) -> Any:
        service = self.pubsub_service(suffix, payload, qos)
        return service.publisher_builder().max_loaned_samples(qos.publisher_max_loaned_samples).create()

    def _subscriber(self, suffix: str, payload: Type[T], qos: PubSubQos) -> Any:
        service = self.pubsub_service(suffix, payload, qos)
        return service.subscriber_builder().buffer_size(qos.subscriber_max_buffer_size).create()

    def sensor_publisher(self) -> Any:
        """The sensor publisher (plant/driver side). The service admits one publisher: a
        second driver, or a simulated plant on the same prefix, fails here."""
        return self._publisher(SENSOR, wire.SensorFrame, LATEST_VALUE)

    def sensor_subscriber(self) -> Any:
        """A sensor subscriber (to watch what the driver sends)."""
        return self._subscriber(SENSOR, wire.SensorFrame, LATEST_VALUE)

    def command_subscriber(self) -> Any:
        """A command subscriber (driver or monitor side)."""
        return self._subscriber(COMMAND, wire.CommandFrame, LATEST_VALUE)

    def telemetry_subscriber(self, buffer: int = DEFAULT_TELEMETRY_BUFFER) -> Any:
        """A telemetry subscriber. ``buffer`` must not exceed the controller's
        ``ipc.telemetry_buffer`` (256 by default)."""
        return self._subscriber(TELEMETRY, wire.TelemetryFrame, telemetry_qos(buffer))

    def status_subscriber(self) -> Any:
        """A status subscriber: the controller's state and counters (newest only)."""
        return self._subscriber(STATUS, wire.StatusFrame, STATUS_QOS)

    def control_publisher(self) -> Any:
        """A control publisher: send ``wire.ControlFrame`` requests (re-arm, stop)."""
        return self._publisher(CONTROL, wire.ControlFrame, CONTROL_QOS)

    def control_log_publisher(self) -> Any:
        """A control log publisher: one ``wire.ControlNote`` per request, before its first
        ``ControlFrame``, so a recording names who sent it."""
        return self._publisher(CONTROL_LOG, wire.ControlNote, CONTROL_LOG_QOS)

    def param_client(self) -> Any:
        """A client of the parameter service (see :mod:`ehactl_client.params`)."""
        service = self.request_response_service(PARAM, wire.ParamRequest, wire.ParamResponse, PARAM_QOS)
        return service.client_builder().create()

    def param_log_subscriber(self) -> Any:
        """A subscriber of the parameter change log (one ``wire.ParamLog`` per change taken)."""
        return self._subscriber(PARAM_LOG, wire.ParamLog, PARAM_LOG_QOS)

    def sensor_ready_notifier(self) -> Any:
        """The ``sensor_ready`` notifier: notify after each sensor frame (the controller's
        ``triggered`` mode wakes on it)."""
        return self.event_service(SENSOR_READY).notifier_builder().create()

    def command_ready_listener(self) -> Any:
        """A ``command_ready`` listener."""
        return self.event_service(COMMAND_READY).listener_builder().create()


# -- receiving -----------------------------------------------------------------------------


def _copy(sample: Any, payload: Type[T]) -> T:
    """Copy the payload out of shared memory and release the sample at once."""
    value = payload.from_buffer_copy(sample.payload().contents)
    sample.delete()
    return value


def receive_latest(subscriber: Any, payload: Type[T]) -> Optional[T]:
    """Drain the subscriber's queue; a copy of the newest frame, or ``None``. Bounded by the
    subscriber's buffer size, so it returns even against a fast publisher."""
    latest = None
    for _ in range(max(1, subscriber.buffer_size)):
        sample = subscriber.receive()
        if sample is None:
            break
        latest = _copy(sample, payload)
    return latest


def receive_each(subscriber: Any, payload: Type[T], handle: Callable[[T], None]) -> int:
    """Hand a copy of every queued frame, oldest first, to ``handle``; returns how many.
    Bounded by the subscriber's buffer size."""
    n = 0
    for _ in range(max(1, subscriber.buffer_size)):
        sample = subscriber.receive()
        if sample is None:
            break
        handle(_copy(sample, payload))
        n += 1
    return n
