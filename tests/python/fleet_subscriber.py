#!/usr/bin/env python3
"""A third party's view of one rig: subscribe with Zenoh's Python package (eclipse-zenoh,
the version of the Rust side's zenoh crate) to the keys docs/fleet.md documents, decode the
JSON payloads, and print one JSON object: the newest status, the newest telemetry and how many
of each came. Exit 0 when --count of each came within --timeout-s, 1 otherwise.

    pip install eclipse-zenoh==1.10.2
    python3 tests/python/fleet_subscriber.py --connect tcp/10.0.0.5:7447 \
        --user viewer --password change-me-viewer --rig rig-a
"""

import argparse
import importlib.metadata
import json
import sys
import threading

import zenoh


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", default=[], help="a gateway's endpoint")
    ap.add_argument("--user")
    ap.add_argument("--password")
    ap.add_argument("--rig", default="*", help="the rig's name (default: every rig)")
    ap.add_argument("--count", type=int, default=3)
    ap.add_argument("--timeout-s", type=float, default=10.0)
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if a.connect:
        conf.insert_json5("connect/endpoints", json.dumps(a.connect))
    if a.user:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(a.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(a.password or ""))

    got = {"status": [], "telemetry": []}
    lock = threading.Lock()
    done = threading.Event()

    def on(kind):
        def cb(sample):
            msg = json.loads(sample.payload.to_bytes())
            with lock:
                got[kind].append(msg)
                if all(len(v) >= a.count for v in got.values()):
                    done.set()
        return cb

    with zenoh.open(conf) as session:
        subs = [
            session.declare_subscriber(f"lab/ehactl/{a.rig}/status", on("status")),
            session.declare_subscriber(f"lab/ehactl/{a.rig}/telemetry", on("telemetry")),
        ]
        done.wait(a.timeout_s)
        # Also ask for the current status, as a late subscriber would.
        replies = [r.ok for r in session.get(f"lab/ehactl/{a.rig}/status") if r.ok is not None]
        queried = [json.loads(r.payload.to_bytes()) for r in replies]
        for s in subs:
            s.undeclare()
    with lock:
        out = {
            "zenoh_version": importlib.metadata.version("eclipse-zenoh"),
            "status_count": len(got["status"]),
            "telemetry_count": len(got["telemetry"]),
            "status": got["status"][-1] if got["status"] else None,
            "telemetry": got["telemetry"][-1] if got["telemetry"] else None,
            "queried": queried,
        }
    print(json.dumps(out))
    ok = out["status_count"] >= a.count and out["telemetry_count"] >= a.count
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
