#!/usr/bin/env python3
"""Watch a running ehactl controller: its state and latency figures, once per interval.

Reads the command service (controller state, fault code, sample age at the monitor) and the
telemetry service (every cycle: compute time, sample age, wake -> take, tracking error of
the estimate, lost frames by ``seq`` gaps). It never publishes, so it can attach to and
detach from a running rig at any time (the first receive after attaching maps the
controller's memory, once).

    python3 clients/python/examples/monitor.py --prefix rig-a
    python3 clients/python/examples/monitor.py --prefix rig-a --json --exit-on-stop

Each data source is a small class with ``poll()`` (drain its subscriber) and ``report()``
(figures since the last report); a new service, e.g. the controller's status service, is one
more class added to ``SOURCES``.

In ``--json`` mode every stdout line is one JSON object: ``{"monitor": "ready", ...}`` once
the ports are open, one report per interval, and ``{"monitor": "summary", ...}`` at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import signal
import sys
import time
from typing import Any, Optional

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from ehactl_client import services, wire  # noqa: E402


def figures_us(values_ns: list[int]) -> Optional[dict]:
    """p50 / p99 / max of nanosecond values, in µs; None when empty."""
    if not values_ns:
        return None
    v = sorted(values_ns)

    def pct(q: float) -> float:
        return v[min(len(v) - 1, max(0, math.ceil(q * len(v)) - 1))] / 1e3

    return {"p50": pct(0.50), "p99": pct(0.99), "max": v[-1] / 1e3, "count": len(v)}


class Source:
    """One subscription feeding the monitor."""

    name = "source"

    def poll(self, now_ns: int) -> None:
        """Drain the subscriber (bounded by its buffer)."""
        raise NotImplementedError

    def report(self) -> dict:
        """Figures since the last report (and reset them)."""
        raise NotImplementedError

    def totals(self) -> dict:
        """Figures over the whole watch."""
        return {}


class CommandSource(Source):
    """``{prefix}/command``: latest value, so the monitor sees a sample of the commands, not
    every one; state and fault code are those of the newest."""

    name = "command"

    def __init__(self, client: services.Client) -> None:
        self.sub = client.command_subscriber()
        self.state: Optional[str] = None
        self.fault_code = 0
        self.last_sample_seq: Optional[int] = None
        self.seen = 0
        self.age_ns: list[int] = []
        self.states_seen: dict[str, int] = {}
        self.stopped = False

    def poll(self, now_ns: int) -> None:
        c = services.receive_latest(self.sub, wire.CommandFrame)
        if c is None:
            return
        self.seen += 1
        self.state = wire.ControllerState.describe(c.controller_state)
        self.states_seen[self.state] = self.states_seen.get(self.state, 0) + 1
        self.fault_code = c.fault_code
        self.last_sample_seq = c.sample_seq
        # How old the command was when the monitor saw it (monitor's polling included).
        self.age_ns.append(now_ns - c.t_command_ns)
        if c.controller_state == wire.ControllerState.STOPPED:
            self.stopped = True

    def report(self) -> dict:
        r = {
            "state": self.state,
            "fault_code": self.fault_code,
            "seen": self.seen,
            "last_sample_seq": self.last_sample_seq,
            "age_at_monitor_us": figures_us(self.age_ns),
        }
        self.seen, self.age_ns = 0, []
        return r

    def totals(self) -> dict:
        return {"states_seen": self.states_seen, "stopped": self.stopped}


class TelemetrySource(Source):
    """``{prefix}/telemetry``: one frame per controller cycle, queued (buffer 256)."""

    name = "telemetry"

    def __init__(self, client: services.Client, buffer: int) -> None:
        self.sub = client.telemetry_subscriber(buffer)
        self.last_seq: Optional[int] = None
        self.frames = self.lost = 0
        self.total_frames = self.total_lost = 0
        self.compute_ns: list[int] = []
        self.sample_age_ns: list[int] = []
        self.wake_to_take_ns: list[int] = []
        self.sq_err = 0.0

    def _one(self, t: wire.TelemetryFrame) -> None:
        if self.last_seq is not None and t.seq > self.last_seq + 1:
            self.lost += t.seq - self.last_seq - 1
        self.last_seq = t.seq
        self.frames += 1
        self.compute_ns.append(t.t_command_ns - t.t_taken_ns)
        self.sample_age_ns.append(t.t_command_ns - t.t_sample_ns)
        self.wake_to_take_ns.append(t.t_taken_ns - t.t_wake_ns)
        a = t.axes[0]
        self.sq_err += (a.ref_y_m - a.y_hat_m) ** 2

    def poll(self, now_ns: int) -> None:
        services.receive_each(self.sub, wire.TelemetryFrame, self._one)

    def report(self) -> dict:
        r = {
            "frames": self.frames,
            "lost": self.lost,
            "compute_us": figures_us(self.compute_ns),
            "sample_age_us": figures_us(self.sample_age_ns),
            "wake_to_take_us": figures_us(self.wake_to_take_ns),
            "rms_ref_minus_estimate_m": math.sqrt(self.sq_err / self.frames) if self.frames else None,
        }
        self.total_frames += self.frames
        self.total_lost += self.lost
        self.frames = self.lost = 0
        self.compute_ns, self.sample_age_ns, self.wake_to_take_ns = [], [], []
        self.sq_err = 0.0
        return r

    def totals(self) -> dict:
        return {"frames": self.total_frames + self.frames, "lost": self.total_lost + self.lost}


class StatusSource(Source):
    """``{prefix}/status``: the controller's state machine and counters (latest value,
    published every ``safety.status_every_cycles`` cycles and on every state change)."""

    name = "status"

    def __init__(self, client: services.Client) -> None:
        self.sub = client.status_subscriber()
        self.newest: Optional[wire.StatusFrame] = None

    def poll(self, now_ns: int) -> None:
        s = services.receive_latest(self.sub, wire.StatusFrame)
        if s is not None:
            self.newest = s

    def report(self) -> dict:
        s = self.newest
        if s is None:
            return {}
        n = min(s.axis_count, wire.MAX_AXES)
        return {
            "state": wire.ControllerState.describe(s.state),
            "fault": wire.FaultCode.describe(s.fault_code),
            "fault_axis": None if s.fault_axis == wire.NO_AXIS else s.fault_axis,
            "axis_count": s.axis_count,
            "axes": [
                {
                    "err_abs_max_m": s.axes[i].err_abs_max_m,
                    "u_v": s.axes[i].u_v,
                    "refused": s.axes[i].refused,
                    "faults": s.axes[i].faults,
                }
                for i in range(n)
            ],
            "cycles": s.cycles,
            "stale_cycles": s.stale_cycles,
            "rejected_frames": s.rejected_frames,
            "rejections": dict(zip(wire.REJECTION_CLASSES, list(s.rejections))),
            "lost_frames": s.lost_frames,
            "overruns": s.overruns,
            "safe_holds": s.safe_holds,
            "rearms": s.rearms,
            "compute_max_us": s.compute_max_ns / 1e3,
        }

    def totals(self) -> dict:
        return self.report()


SOURCES = [
    lambda client, args: CommandSource(client),
    lambda client, args: StatusSource(client),
    lambda client, args: TelemetrySource(client, args.telemetry_buffer),
]


def us(f: Optional[dict]) -> str:
    return "-" if f is None else f"{f['p50']:.1f}/{f['p99']:.1f}/{f['max']:.1f}"


def human(t_s: float, r: dict) -> str:
    c, t = r.get("command", {}), r.get("telemetry", {})
    e = t.get("rms_ref_minus_estimate_m")
    return (
        f"t={t_s:6.1f}s  {c.get('state') or 'no command yet':<10} fault {c.get('fault_code', 0)}  "
        f"sample {c.get('last_sample_seq')}  | telemetry {t.get('frames', 0)} frames, {t.get('lost', 0)} lost; "
        f"p50/p99/max µs: compute {us(t.get('compute_us'))}, sample age {us(t.get('sample_age_us'))}, "
        f"wake->take {us(t.get('wake_to_take_us'))}"
        + (f"  | rms(ref - y_hat) {e * 1e6:.1f} µm" if e is not None else "")
        + (
            f"  | status: fault {st['fault']}"
            + (f" (axis {st['fault_axis']})" if st.get("fault_axis") is not None else "")
            + f", safe holds {st['safe_holds']}, re-arms {st['rearms']}, "
            f"stale {st['stale_cycles']}, rejected {st['rejected_frames']}, lost {st['lost_frames']}"
            + "".join(
                f"\n    axis {i:2d}: err_max {a['err_abs_max_m'] * 1e3:.3f} mm, u {a['u_v']:+.3f} V, "
                f"refused {a['refused']}, faults {a['faults']}"
                + ("  <- faulted" if i == st.get("fault_axis") else "")
                for i, a in enumerate(st.get("axes", []))
            )
            if (st := r.get("status"))
            else ""
        )
    )


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default=services.DEFAULT_PREFIX, help="iceoryx2 service prefix of the run")
    ap.add_argument("--root-path", default=None, help="iceoryx2 root path, if the run sets ipc.root_path")
    ap.add_argument("--interval", type=float, default=1.0, help="seconds between reports")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")
    ap.add_argument("--exit-on-stop", action="store_true", help="exit once the controller publishes state Stopped")
    ap.add_argument("--telemetry-buffer", type=int, default=services.DEFAULT_TELEMETRY_BUFFER, help="at most the controller's ipc.telemetry_buffer")
    ap.add_argument("--poll-ms", type=float, default=1.0, help="sleep between polls [ms]")
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    args = ap.parse_args(argv)

    stop = {"requested": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(requested=True))

    def emit(obj: dict, text: str) -> None:
        print(json.dumps(obj) if args.json else text, flush=True)

    try:
        client = services.Client(args.prefix, args.root_path, node_name="ehactl-python-monitor")
        sources: list[Any] = [make(client, args) for make in SOURCES]
    except services.Iceoryx2Unavailable as e:
        print(f"monitor: {e}", file=sys.stderr)
        return 1
    emit(
        {"monitor": "ready", "prefix": args.prefix, "sources": [s.name for s in sources]},
        f"monitor: ready, watching {args.prefix!r} ({', '.join(s.name for s in sources)})",
    )
    start = time.monotonic()
    next_report = start + args.interval
    try:
        while not stop["requested"]:
            now_ns = time.monotonic_ns()
            for s in sources:
                s.poll(now_ns)
            now = time.monotonic()
            stopped = args.exit_on_stop and any(getattr(s, "stopped", False) for s in sources)
            done = stopped or (args.duration > 0 and now - start >= args.duration)
            if now >= next_report or done:
                r = {s.name: s.report() for s in sources}
                emit({"monitor": "report", "t_s": now - start, **r}, human(now - start, r))
                next_report = now + args.interval
            if done:
                break
            time.sleep(args.poll_ms / 1e3)
    except KeyboardInterrupt:
        pass
    totals = {s.name: s.totals() for s in sources}
    emit({"monitor": "summary", **totals}, f"monitor: {json.dumps(totals)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
