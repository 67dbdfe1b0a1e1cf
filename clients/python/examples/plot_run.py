#!/usr/bin/env python3
"""Plot a recorded run: position (the plant's truth, when recorded), reference, estimate and
valve command of axis 0 against time.

    python3 clients/python/examples/plot_run.py out/record --out plot.png

REC is a recording folder (``ehactl record --out``) or one ``.mcap`` file. With matplotlib
installed it writes ``--out`` (default ``plot.png``); without it, or with ``--csv``, it prints
CSV to stdout instead: ``t_s,y_m,ref_y_m,y_hat_m,u_v`` (``t_s`` the run's time: sample seq ×
``sample_period_s`` from the recording's metadata; ``y_m`` empty when the recording has no
plant truth for that sample). Needs ``pip install mcap==1.6.0``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from ehactl_client.recording import open_recording  # noqa: E402


def rows(path: str, axis: int = 0):
    """``(t_s, y_m or None, ref_y_m, y_hat_m, u_v)`` per telemetry message, and the damage."""
    rec = open_recording(path)
    truth = {}
    for p in rec.plant():
        if axis < len(p["axes"]):
            truth[p["seq"]] = p["axes"][axis]["y_true_m"]
    # Run time: sample seq × period (a lockstep run is faster than the wall clock, so its
    # time stamps would squeeze it); the time stamps only if the period is not recorded.
    period = float(rec.metadata().get("sample_period_s", "nan"))
    out, t0 = [], None
    for t in rec.telemetry():
        if axis >= len(t["axes"]):
            continue
        a = t["axes"][axis]
        t0 = t["t_sample_ns"] if t0 is None else t0
        out.append(
            (
                t["sample_seq"] * period
                if math.isfinite(period)
                else (t["t_sample_ns"] - t0) * 1e-9,
                truth.get(t["sample_seq"]),
                a["ref_y_m"],
                a["y_hat_m"],
                a["u_v"],
            )
        )
    return out, rec.damage


def write_csv(data, f) -> None:
    w = csv.writer(f)
    w.writerow(["t_s", "y_m", "ref_y_m", "y_hat_m", "u_v"])
    for t, y, r, yh, u in data:
        w.writerow([repr(t), "" if y is None else repr(y), repr(r), repr(yh), repr(u)])


def plot(data, out: str, title: str) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    t = [d[0] for d in data]
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(10, 6))
    if any(d[1] is not None for d in data):
        truth = [math.nan if d[1] is None else d[1] for d in data]
        ax1.plot(t, truth, label="y (plant truth) [m]")
    ax1.plot(t, [d[2] for d in data], label="reference [m]")
    ax1.plot(t, [d[3] for d in data], "--", label="estimate ŷ [m]")
    ax1.set_ylabel("position [m]")
    ax1.legend()
    ax1.set_title(title)
    ax2.plot(t, [d[4] for d in data], label="command u [V]")
    ax2.set_ylabel("valve command [V]")
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(out)
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rec", help="recording folder or .mcap file")
    ap.add_argument("--out", default="plot.png", help="image to write (with matplotlib)")
    ap.add_argument("--axis", type=int, default=0)
    ap.add_argument("--csv", action="store_true", help="CSV to stdout even with matplotlib")
    a = ap.parse_args(argv)
    data, damage = rows(a.rec, a.axis)
    if damage is not None:
        print(f"plot_run: {damage} (plotting what was readable)", file=sys.stderr)
    if not data:
        print("plot_run: no telemetry in the recording", file=sys.stderr)
        return 1
    if not a.csv and plot(data, a.out, os.path.basename(os.path.normpath(a.rec))):
        print(f"plot_run: {len(data)} samples → {a.out}", file=sys.stderr)
        return 0
    if not a.csv:
        print("plot_run: matplotlib is not installed; CSV to stdout", file=sys.stderr)
    try:
        write_csv(data, sys.stdout)
    except BrokenPipeError:  # `| head`
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
