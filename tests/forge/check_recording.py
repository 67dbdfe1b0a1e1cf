#!/usr/bin/env python3
"""Facts about an ehactl recording, read with the PyPI `mcap` package (==1.6.0) alone —
not with ehactl_client.recording — so the Rust tests compare against a reader nobody here
wrote.

Usage: check_recording.py REC [--expect JSON]

REC is a .mcap file or a folder of them (read in name order). Every message of every
channel is decoded with json.loads. Prints one JSON object:
  files: [{path, size, footer, error, readable_to}]   (error: what stopped the reading)
  complete: every file ended with its footer
  counts: {topic: messages}
  undecodable: messages json.loads refused (0 expected)
  malformed: decoded messages without the fields read below (0 expected)
  channels: {topic: {schema, schema_encoding, message_encoding}}
  seq: {topic: {first, last, n, gaps, restarts}}     (cycle, telemetry, plant: +1 per frame)
  cycles: /ehactl/cycle messages that were loop cycles (events.frame or events.stale)
  finished: a /ehactl/cycle message with events.finished is there
  u_v: repr() of axis 0's command of every /ehactl/cycle message with a command, in order
  u_v_sample_seq: the sensor seq each of those answered
  telemetry_first / telemetry_last: repr() of axis 0's ref_y_m, y_hat_m, u_v
  metadata: {name: [keys]}, run: ehactl.run (without config.toml/machine.json text),
  config_toml: bytes of the embedded config, summary: the last ehactl.summary or null
  events: [kind: message] of /ehactl/events
  params: ["v{version} @{first_seq} {who}: [axis.]key old -> new; ..."] of /ehactl/params
  param_versions: the telemetry's param_version at each change of it, [[sample_seq, version]]
With --expect JSON (an object of dotted fact paths → values, e.g. {"counts./ehactl/cycle":
5003, "seq./ehactl/plant.gaps": 0}) the facts that differ are listed in "mismatches" and the
exit status is 1. Exit status 2 if the mcap package is missing.
"""

import json
import os
import sys

try:
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
except ImportError as e:  # pragma: no cover
    print(f"the python mcap package is missing (pip install mcap==1.6.0): {e}", file=sys.stderr)
    sys.exit(2)

SEQ_TOPICS = ("/ehactl/cycle", "/ehactl/telemetry", "/ehactl/plant", "/ehactl/status")


def files_of(path):
    if os.path.isdir(path):
        return sorted(
            os.path.join(path, n) for n in os.listdir(path) if n.endswith(".mcap")
        )
    return [path]


def r(v):
    """repr of a float (non-finite values come as the strings "NaN", "Infinity", ...)."""
    return repr(float(v))


def facts(path):
    out = {
        "files": [],
        "counts": {},
        "undecodable": 0,
        "malformed": 0,
        "channels": {},
        "seq": {},
        "cycles": 0,
        "finished": False,
        "u_v": [],
        "u_v_sample_seq": [],
        "telemetry_first": None,
        "telemetry_last": None,
        "metadata": {},
        "run": None,
        "config_toml": 0,
        "summary": None,
        "events": [],
        "params": [],
        "param_versions": [],
    }
    last_seq = {}
    for p in files_of(path):
        schemas, channels = {}, {}
        info = {"path": p, "size": os.path.getsize(p), "footer": False, "error": None}
        good = 0
        with open(p, "rb") as f:
            try:
                for rec in StreamReader(f, validate_crcs=True).records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = (rec.name, rec.encoding)
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec.topic
                        name, enc = schemas.get(rec.schema_id, ("", ""))
                        out["channels"][rec.topic] = {
                            "schema": name,
                            "schema_encoding": enc,
                            "message_encoding": rec.message_encoding,
                        }
                    elif isinstance(rec, Message):
                        topic = channels[rec.channel_id]
                        out["counts"][topic] = out["counts"].get(topic, 0) + 1
                        try:
                            d = json.loads(rec.data)
                        except ValueError:
                            out["undecodable"] += 1
                            continue
                        try:
                            on_message(out, last_seq, topic, d)
                        except (KeyError, TypeError, IndexError, ValueError):
                            out["malformed"] += 1
                    elif isinstance(rec, Metadata):
                        m = dict(rec.metadata)
                        out["metadata"].setdefault(rec.name, sorted(m))
                        if rec.name == "ehactl.run" and out["run"] is None:
                            out["config_toml"] = len(m.get("config.toml", ""))
                            out["run"] = {
                                k: v
                                for k, v in m.items()
                                if k not in ("config.toml", "machine.json")
                            }
                        elif rec.name == "ehactl.summary":
                            out["summary"] = m
                    elif isinstance(rec, Footer):
                        info["footer"] = True
                    good = f.tell()
                    if info["footer"]:
                        break
            except Exception as e:  # the damage: keep what came before
                info["error"] = f"{type(e).__name__}: {e}"
        info["readable_to"] = good
        out["files"].append(info)
    out["complete"] = all(f["footer"] and f["error"] is None for f in out["files"])
    return out


def on_message(out, last_seq, topic, d):
    if topic in SEQ_TOPICS:
        s = d["seq"]
        st = out["seq"].setdefault(
            topic, {"first": s, "last": s, "n": 0, "gaps": 0, "restarts": 0}
        )
        prev = last_seq.get(topic)
        if prev is not None:
            if s > prev + 1 and topic != "/ehactl/status":
                st["gaps"] += s - prev - 1
            elif s <= prev:
                st["restarts"] += 1
        last_seq[topic] = s
        st["last"] = s
        st["n"] += 1
    if topic == "/ehactl/cycle":
        ev = d["events"]
        if ev["frame"] or ev["stale"]:
            out["cycles"] += 1
        if ev["finished"]:
            out["finished"] = True
        c = d.get("command")
        if c:
            out["u_v"].append(r(c["u_v"][0]))
            out["u_v_sample_seq"].append(c["sample_seq"])
    elif topic == "/ehactl/telemetry":
        a = d["axes"][0]
        t = {k: r(a[k]) for k in ("ref_y_m", "y_hat_m", "u_v")}
        t["seq"] = d["seq"]
        if out["telemetry_first"] is None:
            out["telemetry_first"] = t
        out["telemetry_last"] = t
        v = d.get("param_version", 0)
        pv = out["param_versions"]
        if (pv[-1][1] if pv else 0) != v:
            pv.append([d["sample_seq"], v])
    elif topic == "/ehactl/events":
        out["events"].append(f"{d['kind']}: {d['message']}")
    elif topic == "/ehactl/params":
        def name(c):
            return c["key"] if c["axis"] is None else f"{c['axis']}.{c['key']}"
        changes = "; ".join(f"{name(c)} {c['old']} -> {c['new']}" for c in d["changes"])
        out["params"].append(f"v{d['version']} @{d['first_seq']} {d['who']}: {changes}")


def lookup(obj, dotted):
    """`seq./ehactl/plant.gaps`: keys split on '.' (topics hold none)."""
    parts = dotted.split(".")
    for p in parts:
        if isinstance(obj, dict) and p in obj:
            obj = obj[p]
        else:
            return "<missing>"
    return obj


def main(argv):
    if not argv or argv[0].startswith("-"):
        print(__doc__, file=sys.stderr)
        return 64
    path, expect = argv[0], {}
    if len(argv) >= 3 and argv[1] == "--expect":
        expect = json.loads(argv[2])
    out = facts(path)
    out["mismatches"] = {
        k: {"want": v, "got": lookup(out, k)}
        for k, v in expect.items()
        if lookup(out, k) != v
    }
    print(json.dumps(out))
    return 1 if out["mismatches"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
