"""Read an ``ehactl record`` recording (MCAP files, JSON messages) with the PyPI ``mcap``
package (``pip install mcap==1.6.0``; it reads the zstd chunks with ``zstandard``).

    from ehactl_client.recording import open_recording
    rec = open_recording("out/record")          # a folder of .mcap files, or one file
    for c in rec.cycles():                       # /ehactl/cycle, decoded dicts
        ...
    rec.metadata()["config.toml"]                # the run's effective config
    rec.summary()                                # the recorder's ehactl.summary, or None
    rec.damage                                   # None, or where a file stopped being readable

A folder is read as its ``*.mcap`` files in name order (the names sort by start time).
Every file is read from its start, record by record: a file that ends early (a recorder that
was killed, a full disk) yields every message of every whole chunk before the damage, and
``damage`` says which file, at which byte, and why. Non-finite numbers, written as the
strings ``"NaN"``, ``"Infinity"`` and ``"-Infinity"`` (JSON has no such numbers), come back
as floats (text fields such as ``message`` are left alone); every other number is exactly what was written (JSON floats round-trip bit for
bit). Pure Python, no iceoryx2 needed.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, Iterator, List, Optional, Union

try:
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
except ImportError as e:  # pragma: no cover - the message is the point
    raise ImportError(
        f"ehactl_client.recording needs the mcap package: pip install mcap==1.6.0 ({e})"
    ) from e

CYCLE = "/ehactl/cycle"
TELEMETRY = "/ehactl/telemetry"
STATUS = "/ehactl/status"
PLANT = "/ehactl/plant"
EVENTS = "/ehactl/events"
TOPICS = (CYCLE, TELEMETRY, STATUS, PLANT, EVENTS)

RUN_METADATA = "ehactl.run"
SUMMARY_METADATA = "ehactl.summary"
CONFIG_KEY = "config.toml"

_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}
# The fields that hold words, never numbers: their values are left as they are.
TEXT_FIELDS = frozenset(
    ("kind", "message", "state_name", "fault_name", "request_name", "recorder_name")
)


def _finite_back(v: Any) -> Any:
    """``"NaN"``/``"Infinity"``/``"-Infinity"`` → float, through lists and dicts (not in
    :data:`TEXT_FIELDS`)."""
    if isinstance(v, str):
        return _NON_FINITE.get(v, v)
    if isinstance(v, list):
        return [_finite_back(x) for x in v]
    if isinstance(v, dict):
        return {k: x if k in TEXT_FIELDS else _finite_back(x) for k, x in v.items()}
    return v


def decode(data: bytes) -> Dict[str, Any]:
    """One message's JSON, with the non-finite strings as floats."""
    return _finite_back(json.loads(data))


@dataclass
class RecordedMessage:
    """One message: its topic, MCAP log time (Unix epoch [ns]), sequence and decoded data."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: Dict[str, Any]


@dataclass
class Damage:
    """Where a file stopped being readable: ``offset`` is the byte after the last whole
    record (everything before it was read), ``size`` the file's size [B]."""

    path: str
    offset: int
    size: int
    error: str

    def __str__(self) -> str:
        return (
            f"{self.path}: readable up to byte {self.offset} of {self.size}: {self.error}"
        )


@dataclass
class Recording:
    """The files of one recording. Each method reads the files again from their start
    (nothing is held in memory beyond what it returns)."""

    paths: List[str]
    damage: Optional[Damage] = None
    _scanned: bool = field(default=False, repr=False)

    # -- the one pass every method uses ------------------------------------------------

    def _records(self, decode_messages: bool = True) -> Iterator[tuple]:
        """``("message", RecordedMessage)`` and ``("metadata", name, dict)`` in file order;
        stops at the first damage of each file and notes it (the first one) in ``damage``."""
        first_damage = None
        for path in self.paths:
            channels: Dict[int, str] = {}
            with open(path, "rb") as f:
                good = 0
                try:
                    for r in StreamReader(f, validate_crcs=True).records:
                        if isinstance(r, Schema):
                            pass
                        elif isinstance(r, Channel):
                            channels[r.id] = r.topic
                        elif isinstance(r, Message) and decode_messages:
                            yield (
                                "message",
                                RecordedMessage(
                                    topic=channels.get(r.channel_id, f"#{r.channel_id}"),
                                    log_time_ns=r.log_time,
                                    publish_time_ns=r.publish_time,
                                    sequence=r.sequence,
                                    data=decode(r.data),
                                ),
                            )
                        elif isinstance(r, Metadata):
                            yield ("metadata", r.name, dict(r.metadata))
                        good = f.tell()
                        if isinstance(r, Footer):
                            break
                except Exception as e:  # the damage: keep what came before, say where
                    if first_damage is None:
                        first_damage = Damage(
                            path=path,
                            offset=good,
                            size=os.path.getsize(path),
                            error=f"{type(e).__name__}: {e}" if str(e) else type(e).__name__,
                        )
        self.damage = first_damage
        self._scanned = True

    # -- messages ----------------------------------------------------------------------

    def messages(self, topic: Optional[str] = None) -> Iterator[RecordedMessage]:
        """Every message (of ``topic``, if given), in file order."""
        for r in self._records():
            if r[0] == "message" and (topic is None or r[1].topic == topic):
                yield r[1]

    def cycles(self) -> Iterator[Dict[str, Any]]:
        """``/ehactl/cycle``: one dict per journal frame (``seq``, ``cycles``, ``events``,
        ``sensor``, ``command`` with ``u_v`` [V], …)."""
        return (m.data for m in self.messages(CYCLE))

    def telemetry(self) -> Iterator[Dict[str, Any]]:
        """``/ehactl/telemetry``: one dict per cycle whose pipelines ran (``axes`` with
        ``ref_y_m``, ``y_hat_m``, ``u_v``, …)."""
        return (m.data for m in self.messages(TELEMETRY))

    def status(self) -> Iterator[Dict[str, Any]]:
        """``/ehactl/status``."""
        return (m.data for m in self.messages(STATUS))

    def plant(self) -> Iterator[Dict[str, Any]]:
        """``/ehactl/plant``: the simulated plant's truth (``axes`` with ``y_true_m``)."""
        return (m.data for m in self.messages(PLANT))

    def events(self) -> Iterator[Dict[str, Any]]:
        """``/ehactl/events``: state changes, requests, recorder notes."""
        return (m.data for m in self.messages(EVENTS))

    def counts(self) -> Dict[str, int]:
        """Messages per topic."""
        n: Dict[str, int] = {}
        for m in self.messages():
            n[m.topic] = n.get(m.topic, 0) + 1
        return n

    # -- metadata ----------------------------------------------------------------------

    def _metadata(self, name: str) -> Optional[Dict[str, str]]:
        """The first record called ``name`` (the last one for the summary)."""
        found = None
        for r in self._records(decode_messages=False):
            if r[0] == "metadata" and r[1] == name:
                if found is None or name == SUMMARY_METADATA:
                    found = r[2]
        return found

    def metadata(self) -> Dict[str, str]:
        """The run's facts (``ehactl.run`` of the first file): ``config.toml`` (the effective
        config, TOML text), ``machine.json``, ``ehactl_version``, ``iceoryx2_version``,
        ``layout_version``, ``mode``, ``sample_period_s``, ``prefix``, ``clock_offset_ns``
        (``CLOCK_REALTIME − CLOCK_MONOTONIC``: ``t_*_ns`` + it = log time). Empty if no file
        got that far."""
        return self._metadata(RUN_METADATA) or {}

    def summary(self) -> Optional[Dict[str, str]]:
        """The recorder's ``ehactl.summary`` (``gaps``, ``journal_gaps``, ``telemetry_gaps``,
        ``plant_gaps``, ``cycles``, ``ended``; values are text), written when the last file
        was finished; ``None`` if it is not there (a recorder that was killed)."""
        return self._metadata(SUMMARY_METADATA)

    @property
    def complete(self) -> bool:
        """Every file read to its footer (reads the files once if nothing has yet)."""
        if not self._scanned:
            for _ in self._records(decode_messages=False):
                pass
        return self.damage is None


def recording_files(path: Union[str, os.PathLike]) -> List[str]:
    """The files of a recording: ``path`` itself, or the ``*.mcap`` files of a folder in
    name order."""
    p = os.fspath(path)
    if os.path.isdir(p):
        files = sorted(
            os.path.join(p, n)
            for n in os.listdir(p)
            if n.endswith(".mcap") and os.path.isfile(os.path.join(p, n))
        )
        if not files:
            raise FileNotFoundError(f"{p}: no .mcap files")
        return files
    if not os.path.isfile(p):
        raise FileNotFoundError(p)
    return [p]


def open_recording(path: Union[str, os.PathLike]) -> Recording:
    """A recording: one ``.mcap`` file, or a folder of them (``ehactl record --out``)."""
    return Recording(paths=recording_files(path))


def command_u_v(cycle: Dict[str, Any], axis: int = 0) -> Optional[float]:
    """The valve command [V] of ``axis`` in a ``/ehactl/cycle`` message, or ``None`` if that
    step answered no frame."""
    cmd = cycle.get("command")
    if not cmd or axis >= len(cmd["u_v"]):
        return None
    return cmd["u_v"][axis]
