#!/usr/bin/env python3
"""A minimal ehactl driver: plays the plant end of the loop over iceoryx2 against the real
controller, in lockstep.

For each sample k it publishes a SensorFrame (seq k, the model's y, P_L, v_e), notifies
``sensor_ready``, then waits for the CommandFrame whose ``sample_seq`` is k (up to
``--timeout`` seconds) and applies its valve command to a small plant model
(:mod:`ehactl_client.model`) for one period. A missed answer applies the safe command
(0 V) and flags ``STATUS_SAFE_COMMAND_LATCHED`` until the controller answers again; after
``--max-missed`` misses in a row the driver gives up. The last sample carries
``STATUS_END_OF_RUN`` so the controller ends cleanly after answering it.

Start the controller with the same prefix, e.g.::

    ehactl controller --mode lockstep --prefix rig-a
    python3 clients/python/examples/driver.py --prefix rig-a --frames 3000

Human progress goes to stderr; stdout gets ``driver: ready ...`` once the ports are open,
and the last line of stdout is the run's summary as one JSON object.
Exit status: 0 when every frame was answered, 1 otherwise, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import signal
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from ehactl_client import services, wire  # noqa: E402
from ehactl_client.model import SimpleEha  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--prefix", default=services.DEFAULT_PREFIX, help="iceoryx2 service prefix (the controller's --prefix)")
    ap.add_argument("--root-path", default=None, help="iceoryx2 root path, if the controller's ipc.root_path is set")
    ap.add_argument("--frames", type=int, default=3000, help="samples to publish (default 3000 = 3 s of rig time)")
    ap.add_argument("--period-ms", type=float, default=1.0, help="sample period of the model; must equal the controller's run.sample_period_s")
    ap.add_argument("--timeout", type=float, default=2.0, help="how long to wait for each command [s]")
    ap.add_argument("--connect-timeout", type=float, default=20.0, help="how long to wait for the first command [s]")
    ap.add_argument("--max-missed", type=int, default=3, help="give up after this many unanswered frames in a row")
    ap.add_argument("--safe-command", type=float, default=0.0, help="valve command applied when no answer came [V]")
    ap.add_argument("--wait-for-controller", action="store_true", help="only open services the controller has created (retrying until --connect-timeout)")
    ap.add_argument("--no-end-of-run", action="store_true", help="do not flag the last frame STATUS_END_OF_RUN (the controller keeps waiting)")
    ap.add_argument("--no-telemetry", action="store_true", help="do not read telemetry (no tracking error in the summary)")
    a = ap.parse_args(argv)
    if a.frames < 1 or a.period_ms <= 0 or a.timeout <= 0 or a.max_missed < 1:
        ap.error("--frames, --period-ms, --timeout and --max-missed must be positive")
    return a


class Stop:
    """Set by SIGTERM; SIGINT raises KeyboardInterrupt as usual."""

    def __init__(self) -> None:
        self.requested = False
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, *_: object) -> None:
        self.requested = True


def percentile(sorted_values: list[int], q: float) -> int:
    if not sorted_values:
        return 0
    i = min(len(sorted_values) - 1, max(0, math.ceil(q * len(sorted_values)) - 1))
    return sorted_values[i]


def wait_for_command(commands, sensor, k: int, deadline_ns: int, stop: Stop):
    """Poll for the command answering sample ``k`` until ``deadline_ns``.

    Returns ``(command or None, stale)``: ``stale`` counts commands that answered an
    earlier sample. The controller does not notify ``command_ready`` in lockstep, so this
    polls; every 64 polls it checks the clock, lets the publisher deliver its history to a
    subscriber that attached late (iceoryx2 has no background thread), and yields the CPU.
    """
    stale = 0
    polls = 0
    while True:
        cmd = services.receive_latest(commands, wire.CommandFrame)
        if cmd is not None:
            if cmd.sample_seq == k and wire.is_well_formed(cmd):
                return cmd, stale
            # The controller's last frame (Stopped, answering no sample) can overwrite the
            # answer in the latest-value buffer: it is an answer too (apply the safe command).
            if cmd.controller_state == wire.ControllerState.STOPPED and wire.is_well_formed(cmd):
                return cmd, stale
            stale += 1
        polls += 1
        if polls % 64 == 0:
            if time.monotonic_ns() > deadline_ns or stop.requested:
                return None, stale
            sensor.update_connections()
            time.sleep(0)


def run(a: argparse.Namespace, stop: Stop) -> dict:
    client = services.Client(
        a.prefix,
        a.root_path,
        node_name="ehactl-python-driver",
        open_only=a.wait_for_controller,
        open_timeout_s=a.connect_timeout,
    )
    sensor = client.sensor_publisher()
    ready = client.sensor_ready_notifier()
    commands = client.command_subscriber()
    telemetry = None if a.no_telemetry else client.telemetry_subscriber()
    print(f"driver: ready (prefix {a.prefix!r}, {a.frames} frames)", flush=True)

    model = SimpleEha(period_s=a.period_ms * 1e-3)
    frame = wire.new_sensor_frame(1)
    y_of_seq: dict[int, float] = {}
    sq_err, n_err = 0.0, 0
    telemetry_frames, telemetry_lost, last_tel_seq = 0, 0, None
    states: dict[str, int] = {}
    round_trip_ns: list[int] = []
    answered = missed = stale = 0
    missed_in_a_row = 0
    latched = False
    u_v = a.safe_command
    y_max = 0.0
    published = 0
    interrupted = False
    gave_up = False
    started = time.monotonic()

    def on_telemetry(t: wire.TelemetryFrame) -> None:
        nonlocal telemetry_frames, telemetry_lost, last_tel_seq, sq_err, n_err
        telemetry_frames += 1
        if last_tel_seq is not None and t.seq > last_tel_seq + 1:
            telemetry_lost += t.seq - last_tel_seq - 1
        last_tel_seq = t.seq
        y = y_of_seq.pop(t.sample_seq, None)
        if y is not None:
            sq_err += (t.axes[0].ref_y_m - y) ** 2
            n_err += 1

    try:
        for k in range(a.frames):
            if stop.requested:
                break
            status = wire.STATUS_SIMULATED
            if latched:
                status |= wire.STATUS_SAFE_COMMAND_LATCHED
            if k + 1 == a.frames and not a.no_end_of_run:
                status |= wire.STATUS_END_OF_RUN
            ax = frame.axes[0]
            ax.y_m, ax.p_l_pa, ax.v_e_v, ax.status = model.y_m, model.p_l_pa, model.v_e_v, status
            frame.seq = k
            t_publish = time.monotonic_ns()
            frame.t_sample_ns = t_publish
            sensor.send_copy(frame)
            ready.notify()
            published += 1
            if telemetry is not None:
                y_of_seq[k] = model.y_m
            y_max = max(y_max, abs(model.y_m))

            timeout = a.connect_timeout if answered == 0 else a.timeout
            cmd, s = wait_for_command(commands, sensor, k, t_publish + int(timeout * 1e9), stop)
            stale += s
            if cmd is not None:
                round_trip_ns.append(time.monotonic_ns() - t_publish)
                answered += 1
                missed_in_a_row = 0
                name = wire.ControllerState.describe(cmd.controller_state)
                states[name] = states.get(name, 0) + 1
                u = cmd.axes[0].u_v
                # Only a Running controller's finite command drives the valve.
                fresh = cmd.controller_state == wire.ControllerState.RUNNING and math.isfinite(u)
                u_v = u if fresh else a.safe_command
                latched = not fresh
            elif not stop.requested:
                missed += 1
                missed_in_a_row += 1
                u_v, latched = a.safe_command, True
                print(f"driver: no command for frame {k} within {timeout} s", file=sys.stderr)
                if missed_in_a_row >= a.max_missed:
                    gave_up = True
                    print(f"driver: {missed_in_a_row} frames in a row unanswered, giving up", file=sys.stderr)
                    break
            if telemetry is not None:
                services.receive_each(telemetry, wire.TelemetryFrame, on_telemetry)
            model.step(u_v)
            if (k + 1) % 1000 == 0:
                print(f"driver: {k + 1} frames, y = {model.y_m * 1e3:.2f} mm", file=sys.stderr)
    except KeyboardInterrupt:
        interrupted = True

    if telemetry is not None:
        # The telemetry of the last frames follows their commands; take what has arrived.
        services.receive_each(telemetry, wire.TelemetryFrame, on_telemetry)
    rt = sorted(round_trip_ns)
    return {
        "prefix": a.prefix,
        "frames": published,
        "answered": answered,
        "missed": missed,
        "stale_commands": stale,
        "all_answered": published == a.frames and answered == published,
        "gave_up": gave_up,
        "interrupted": interrupted or stop.requested,
        "controller_states": states,
        "y_final_m": model.y_m,
        "y_max_abs_m": y_max,
        "telemetry_frames": telemetry_frames,
        "telemetry_lost": telemetry_lost,
        "rms_tracking_error_m": math.sqrt(sq_err / n_err) if n_err else None,
        "round_trip_us": {
            "p50": percentile(rt, 0.50) / 1e3,
            "p99": percentile(rt, 0.99) / 1e3,
            "max": (rt[-1] if rt else 0) / 1e3,
        },
        "wall_s": time.monotonic() - started,
    }


def main(argv: list[str]) -> int:
    a = parse_args(argv)
    stop = Stop()
    try:
        summary = run(a, stop)
    except services.Iceoryx2Unavailable as e:
        print(f"driver: {e}", file=sys.stderr)
        return 1
    print(
        f"driver: {summary['answered']}/{summary['frames']} frames answered, "
        f"{summary['missed']} missed, y = {summary['y_final_m'] * 1e3:.2f} mm",
        file=sys.stderr,
    )
    print(json.dumps(summary), flush=True)
    return 0 if summary["all_answered"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
