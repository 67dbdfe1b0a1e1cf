#!/usr/bin/env python3
"""Read MCAP files with the Python `mcap` package (an independent reader for the tests).

Usage: read_mcap.py [--counts] FILE...

Prints one JSON object per file, one per line:
  {"file": ..., "counts": {topic: n}, "messages": [{"topic", "schema", "sequence",
   "log_time", "publish_time", "data"}], "metadata": [{"name", "metadata"}],
   "attachments": [name], "footer": bool, "error": null or "what stopped the reading"}
"data" is the message decoded with json.loads (the channels' encoding is "json").
With --counts the messages are left out. The file is read from its start with the
package's stream reader (chunk CRCs checked), so a file that ends early yields every
record before the damage and the error. Exit status 2 if the mcap package is missing.
"""

import json
import sys

try:
    from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
except ImportError as e:  # pragma: no cover
    print(f"the python mcap package is missing: {e}", file=sys.stderr)
    sys.exit(2)


def read(path, with_messages):
    schemas = {}
    channels = {}
    counts = {}
    messages = []
    metadata = []
    attachments = []
    footer = False
    error = None
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r.name
                elif isinstance(r, Channel):
                    channels[r.id] = (r.topic, schemas.get(r.schema_id, ""))
                elif isinstance(r, Message):
                    topic, schema = channels[r.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
                    if with_messages:
                        messages.append(
                            {
                                "topic": topic,
                                "schema": schema,
                                "sequence": r.sequence,
                                "log_time": r.log_time,
                                "publish_time": r.publish_time,
                                "data": json.loads(r.data),
                            }
                        )
                elif isinstance(r, Metadata):
                    metadata.append({"name": r.name, "metadata": dict(r.metadata)})
                elif isinstance(r, Attachment):
                    attachments.append(r.name)
                elif isinstance(r, Footer):
                    footer = True
        except Exception as e:  # the damage: report it, keep what came before
            error = f"{type(e).__name__}: {e}"
    out = {
        "file": path,
        "counts": counts,
        "metadata": metadata,
        "attachments": attachments,
        "footer": footer,
        "error": error,
    }
    if with_messages:
        out["messages"] = messages
    return out


def main(argv):
    with_messages = True
    paths = []
    for a in argv:
        if a == "--counts":
            with_messages = False
        else:
            paths.append(a)
    for p in paths:
        print(json.dumps(read(p, with_messages)))


if __name__ == "__main__":
    main(sys.argv[1:])
