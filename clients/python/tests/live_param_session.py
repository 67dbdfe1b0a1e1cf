"""One parameter session against a running controller, for ``tests/python_client.rs``:
list, get, set K, two refused sets, then the status and telemetry frames as Python reads
them. Prints one JSON object (the Rust test asserts on it); exits 1 on a failed step.

    python3 tests/live_param_session.py --prefix PREFIX [--timeout 60]

Not a unittest module (its name does not start with ``test_``): it needs a controller.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from ehactl_client import params, services, wire  # noqa: E402


def entry_json(e: dict | None) -> dict | None:
    return None if e is None else {k: e.get(k) for k in ("key", "unit", "range", "value", "live")}


def answer_json(a: params.Answer) -> dict:
    return {
        "kind": a.kind,
        "refusal": a.refusal,
        "reason": a.reason,
        "version": a.version,
        "first_seq": a.first_seq,
        "changes": a.changes,
    }


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--prefix", required=True)
    ap.add_argument("--timeout", type=float, default=60.0, help="hang guard [s]")
    a = ap.parse_args()
    until = time.monotonic() + a.timeout
    out: dict = {}

    client = services.Client(a.prefix, node_name="ehactl-py-param-session", open_only=True,
                             open_timeout_s=a.timeout)
    pc = params.ParamClient(a.prefix, client=client)
    status = client.status_subscriber()
    telemetry = client.telemetry_subscriber()

    listed = pc.list(["controller."])
    out["list"] = {
        "kind": listed.kind,
        "entries": len(listed.entries),
        "k": entry_json(listed.entry("controller.k_per_s")),
        "law": entry_json(listed.entry("controller.law")),
    }
    got = pc.get(["controller.k_per_s"])
    out["get"] = {"kind": got.kind, "k": entry_json(got.entry("controller.k_per_s"))}

    # The controller refuses a change while it is still starting (state_forbids): retry.
    while True:
        accepted = pc.set({"controller.k_per_s": 15.0})
        if accepted.refusal != "state_forbids" or time.monotonic() > until:
            break
        time.sleep(0.1)
    out["set"] = answer_json(accepted)
    out["out_of_range"] = answer_json(pc.set({"controller.k_per_s": -1.0}))
    out["not_live"] = answer_json(pc.set({"run.sample_period_s": 0.002}))
    out["get_after"] = entry_json(pc.get(["controller.k_per_s"]).entry("controller.k_per_s"))

    # The status frame: the newest one carries the version in force.
    seen = None
    while time.monotonic() < until:
        s = services.receive_latest(status, wire.StatusFrame)
        if s is not None:
            seen = s
            if s.param_version >= 1:
                break
        time.sleep(0.01)
    out["status"] = None if seen is None else {
        "param_version": seen.param_version,
        "param_changes": seen.param_changes,
        "param_ramp_left": seen.param_ramp_left,
        "state": wire.ControllerState.describe(seen.state),
    }

    # Telemetry: every frame computed from first_seq on carries version 1, every earlier one 0
    # (frames dropped from the queue before Python read them do not matter).
    first = accepted.first_seq if accepted.first_seq is not None else wire.NO_SAMPLE
    t = {"frames": 0, "with_v1": 0, "wrong": []}

    def look(f: wire.TelemetryFrame) -> None:
        t["frames"] += 1
        want = 1 if f.sample_seq >= first else 0
        if f.param_version == 1:
            t["with_v1"] += 1
        if f.param_version != want and len(t["wrong"]) < 5:
            t["wrong"].append([f.sample_seq, f.param_version, f.param_changes])

    while time.monotonic() < until and t["with_v1"] == 0:
        if services.receive_each(telemetry, wire.TelemetryFrame, look) == 0:
            time.sleep(0.01)
    out["telemetry"] = t
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
