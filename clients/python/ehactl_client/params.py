"""A running controller's parameters over its parameter service ``{prefix}/param``
(iceoryx2 request-response; ``docs/parameters.md``), as ``ehactl param list|get|set`` does.

* :func:`list` — every parameter (or those whose key starts with one of ``prefixes``) with
  unit, range, current value (TOML text), whether it may change while running, its ramp.
* :func:`get` — the current values of the named ``[axis.]key``\\ s.
* :func:`set` — one atomic change of every assignment, taken at a cycle boundary; the
  answer says the new version and the ``seq`` of the first sample computed with it, or why
  the controller refused (``malformed``, ``unknown_key``, ``out_of_range``, ``not_live``,
  ``cross_field``, ``state_forbids``).

Each call creates its own iceoryx2 node and client port; for many calls keep a
:class:`ParamClient`. The service is opened, never created: without a controller on the
prefix the call fails after ``open_timeout_s``. Needs ``pip install iceoryx2==0.10.0``.

The module's ``list``/``set`` shadow the builtins only as ``params.list`` / ``params.set``;
import the module, not the names.
"""

from __future__ import annotations

import builtins
import dataclasses
import getpass
import json
import math
import os
import socket
import time
from typing import Any, Dict, Iterable, List, Mapping, Optional

from . import services, wire


class ParamCallError(RuntimeError):
    """No answer: the request could not be sent, or none came within the timeout."""


@dataclasses.dataclass
class Answer:
    """The controller's answer to one request."""

    #: ``accepted``, ``refused`` or ``done`` (the end of a ``list``/``get``).
    kind: str
    #: The refusal class (``none`` unless refused).
    refusal: str
    #: The reason of a refusal.
    reason: Optional[str]
    #: The parameter set's version in force after the request.
    version: int
    #: ``set``: ``seq`` of the first sensor frame computed with the change (``None`` if no
    #: frame came within the controller's wait).
    first_seq: Optional[int]
    #: ``set``: when that frame was taken, ``CLOCK_MONOTONIC`` [ns] (0 if none).
    t_first_ns: int
    #: When the request was sent, ``CLOCK_MONOTONIC`` [ns].
    t_request_ns: int
    #: ``list``/``get``: one dict per parameter (``key``, ``unit``, ``range``, ``value``,
    #: ``live``, ``ramp_s``, ``doc``).
    entries: List[Dict[str, Any]]
    #: ``set``: the changes taken (``key``, ``axis``, ``old``, ``new``; values as TOML text).
    changes: List[Dict[str, Any]]
    #: The last response's text (JSON).
    text: str

    @property
    def accepted(self) -> bool:
        return self.kind == "accepted"

    @property
    def refused(self) -> bool:
        return self.kind == "refused"

    @property
    def latency_ns(self) -> Optional[int]:
        """Request sent -> first sample taken with the new set [ns] (``set``)."""
        if self.first_seq is None or self.t_first_ns == 0:
            return None
        return max(0, self.t_first_ns - self.t_request_ns)

    def entry(self, key: str) -> Optional[Dict[str, Any]]:
        """The entry of ``key``, or ``None``."""
        for e in self.entries:
            if e.get("key") == key:
                return e
        return None


def toml_value(value: Any) -> str:
    """A Python value as the TOML text of an assignment's right-hand side."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, (builtins.list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) as a TOML value")


def assignments(values: Mapping[str, Any]) -> str:
    """``{"controller.k_per_s": 15.0}`` as the request text: one ``key=value`` per line."""
    lines = []
    for key, value in values.items():
        if not key or "=" in key or "\n" in key:
            raise ValueError(f"bad parameter key {key!r}")
        lines.append(f"{key}={toml_value(value)}")
    return "\n".join(lines)


def who() -> str:
    """Who this process is, as recorded with a change: ``user@host pid N (python)``."""
    try:
        user = getpass.getuser()
    except Exception:  # no user name in the environment or the password database
        user = "?"
    return f"{user}@{socket.gethostname()} pid {os.getpid()} (python)"


class ParamClient:
    """A client port of one controller's parameter service, for several calls."""

    def __init__(
        self,
        prefix: str = services.DEFAULT_PREFIX,
        root_path: Optional[str] = None,
        open_timeout_s: float = 10.0,
        client: Optional[services.Client] = None,
    ) -> None:
        self.client = client or services.Client(
            prefix,
            root_path=root_path,
            node_name="ehactl-python-param",
            open_only=True,
            open_timeout_s=open_timeout_s,
        )
        self.port = self.client.param_client()
        self._next = 0

    def call(self, op: wire.ParamOp, text: str, timeout_s: float = 6.0) -> Answer:
        """Send one request and collect its responses to the last one (``ACCEPTED``,
        ``REFUSED`` or ``DONE``). A ``set`` is answered only once the loop took it and
        computed its first sample with it (the controller waits up to 2 s for each), so keep
        ``timeout_s`` above 4 s."""
        t_request_ns = time.monotonic_ns()
        self._next += 1
        request_id = (t_request_ns ^ (os.getpid() << 40) ^ self._next) & ((1 << 64) - 1)
        req = wire.ParamRequest.new(op, request_id, t_request_ns, who(), text)
        try:
            pending = self.port.send_copy(req)
        except Exception as e:  # the binding's SendError
            raise ParamCallError(f"sending the request: {e}") from e
        responses: List[wire.ParamResponse] = []
        deadline = time.monotonic() + timeout_s
        try:
            while True:
                sample = pending.receive()
                if sample is None:
                    if time.monotonic() > deadline:
                        raise ParamCallError(
                            f"no answer within {timeout_s} s (is a controller running on "
                            f"{self.client.prefix!r}?)"
                        )
                    time.sleep(0.0002)
                    continue
                r = wire.ParamResponse.from_buffer_copy(sample.payload().contents)
                sample.delete()
                if r.request_id != request_id:
                    continue
                responses.append(r)
                if r.kind != wire.ParamReply.ENTRIES:
                    break
        finally:
            pending.delete()
        return _answer(responses, t_request_ns)

    def list(self, prefixes: Iterable[str] = ()) -> Answer:
        return self.call(wire.ParamOp.LIST, "\n".join(prefixes))

    def get(self, keys: Iterable[str]) -> Answer:
        return self.call(wire.ParamOp.GET, "\n".join(keys))

    def set(self, values: Mapping[str, Any]) -> Answer:
        return self.call(wire.ParamOp.SET, assignments(values))


def _answer(responses: List[wire.ParamResponse], t_request_ns: int) -> Answer:
    last = responses[-1]
    try:
        kind = wire.ParamReply(last.kind).name.lower()
    except ValueError:
        kind = f"unknown({last.kind})"
    text = last.text_str()
    try:
        parsed = json.loads(text) if text else {}
    except ValueError:
        parsed = {}
    entries: List[Dict[str, Any]] = []
    for r in responses:
        if r.kind == wire.ParamReply.ENTRIES:
            for line in r.text_str().splitlines():
                if line.strip():
                    entries.append(json.loads(line))
    return Answer(
        kind=kind,
        refusal=wire.ParamRefusal.describe(last.refusal),
        reason=parsed.get("reason") if isinstance(parsed, dict) else None,
        version=last.version,
        first_seq=None if last.first_seq == wire.NO_SAMPLE else last.first_seq,
        t_first_ns=last.t_first_ns,
        t_request_ns=t_request_ns,
        entries=entries,
        changes=(parsed.get("changes") or []) if isinstance(parsed, dict) else [],
        text=text,
    )


def list(prefix: str, prefixes: Iterable[str] = (), root_path: Optional[str] = None, timeout_s: float = 6.0) -> Answer:  # noqa: A001
    """Every parameter of the controller on ``prefix`` (or those starting with ``prefixes``)."""
    return ParamClient(prefix, root_path).call(wire.ParamOp.LIST, "\n".join(prefixes), timeout_s)


def get(prefix: str, keys: Iterable[str], root_path: Optional[str] = None, timeout_s: float = 6.0) -> Answer:
    """The current values of ``keys`` (``[axis.]key``)."""
    return ParamClient(prefix, root_path).call(wire.ParamOp.GET, "\n".join(keys), timeout_s)


def set(prefix: str, values: Mapping[str, Any], root_path: Optional[str] = None, timeout_s: float = 6.0) -> Answer:  # noqa: A001
    """One atomic change of ``values`` (``{"controller.k_per_s": 15.0, ...}``)."""
    return ParamClient(prefix, root_path).call(wire.ParamOp.SET, assignments(values), timeout_s)
