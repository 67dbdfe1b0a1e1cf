"""The recording reader (ehactl_client.recording), offline on files written here with the
`mcap` package's own writer (whole, cut in a chunk, split in two), and — when the Rust test
`tests/recording.rs` runs this module with ``EHACTL_TEST_RECORDING`` set — on a real
``ehactl record`` recording, against the controller's trace bit for bit. Needs
``pip install mcap==1.6.0`` (fails without it)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import unittest

import rust_contract  # noqa: F401  (puts the client on sys.path)

from mcap.writer import CompressionType, Writer

from ehactl_client import recording
from ehactl_client.recording import open_recording

TOPICS = {
    "/ehactl/cycle": "ehactl.Cycle",
    "/ehactl/telemetry": "ehactl.Telemetry",
    "/ehactl/status": "ehactl.Status",
    "/ehactl/plant": "ehactl.PlantTruth",
    "/ehactl/events": "ehactl.Event",
}

RUN = {
    "config.toml": "[run]\nduration_s = 1.0\n",
    "mode": "lockstep",
    "ehactl_version": "0.1.0",
    "sample_period_s": "0.001",
}
EXAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "examples")


def cycle(seq: int, u: object) -> dict:
    return {
        "seq": seq,
        "cycles": seq,
        "t_wake_ns": 1000 + seq,
        "t_taken_ns": 1000 + seq,
        "events": {"frame": True, "stale": False, "finished": False},
        "requests": [],
        "sensor": None,
        "command": {"sample_seq": seq, "u_v": [u]},
    }


def telemetry(seq: int, y: object) -> dict:
    return {
        "seq": seq,
        "sample_seq": seq,
        "t_sample_ns": 5000 + seq,
        "axis_count": 1,
        "axes": [{"ref_y_m": 0.05, "y_hat_m": y, "u_v": 0.25}],
    }


def write(path: str, n: int, summary: bool = True, chunk_size: int = 1 << 20) -> None:
    """A recording of ``n`` cycles as the recorder lays it out, by the mcap package's writer."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="", library="test_recording")
        ch = {}
        for topic, schema in TOPICS.items():
            sid = w.register_schema(schema, "jsonschema", b'{"type":"object"}')
            ch[topic] = w.register_channel(topic, "json", sid)
        w.add_metadata(recording.RUN_METADATA, RUN)
        for k in range(n):
            u = ["NaN", "Infinity", "-Infinity"][k % 3] if k < 3 else 1.0 / (k + 1)
            for topic, data in (
                ("/ehactl/cycle", cycle(k, u)),
                ("/ehactl/telemetry", telemetry(k, k * 1e-3)),
                ("/ehactl/plant", {"seq": k, "axes": [{"y_true_m": k * 1e-3}]}),
            ):
                t = 1_700_000_000_000_000_000 + k * 1_000_000
                w.add_message(ch[topic], t, json.dumps(data).encode(), t, k)
        w.add_message(
            ch["/ehactl/events"], 1, json.dumps({"kind": "recorder", "message": "NaN"}).encode(), 1
        )
        if summary:
            w.add_metadata(recording.SUMMARY_METADATA, {"gaps": "0", "cycles": str(n)})
        w.finish()


class Offline(unittest.TestCase):
    def setUp(self) -> None:
        self.tmp = tempfile.TemporaryDirectory()
        self.dir = self.tmp.name

    def tearDown(self) -> None:
        self.tmp.cleanup()

    def test_a_whole_file_reads_with_its_metadata_and_non_finite_numbers(self) -> None:
        p = os.path.join(self.dir, "rec-0000.mcap")
        write(p, 50)
        rec = open_recording(p)
        self.assertEqual(
            rec.counts(),
            {"/ehactl/cycle": 50, "/ehactl/telemetry": 50, "/ehactl/plant": 50, "/ehactl/events": 1},
        )
        self.assertTrue(rec.complete)
        self.assertIsNone(rec.damage)
        u = [recording.command_u_v(c) for c in rec.cycles()]
        self.assertTrue(math.isnan(u[0]))
        self.assertEqual(u[1:3], [math.inf, -math.inf])
        self.assertEqual(u[3:], [1.0 / (k + 1) for k in range(3, 50)], "bit for bit")
        self.assertEqual([t["axes"][0]["y_hat_m"] for t in rec.telemetry()][-1], 49e-3)
        self.assertEqual(rec.metadata(), RUN)
        self.assertEqual(rec.summary(), {"gaps": "0", "cycles": "50"})
        first = next(rec.messages("/ehactl/cycle"))
        self.assertEqual(first.log_time_ns, 1_700_000_000_000_000_000)
        self.assertEqual(first.sequence, 0)
        # Text fields keep their words, even these.
        self.assertEqual(next(rec.events())["message"], "NaN")

    def test_a_cut_file_yields_the_whole_chunks_and_says_where_it_stopped(self) -> None:
        p = os.path.join(self.dir, "rec-0000.mcap")
        write(p, 400, summary=False, chunk_size=4096)
        whole = open_recording(p).counts()["/ehactl/cycle"]
        with open(p, "rb") as f:
            data = f.read()
        cut = os.path.join(self.dir, "cut.mcap")
        with open(cut, "wb") as f:
            f.write(data[: len(data) * 2 // 3])
        rec = open_recording(cut)
        cycles = list(rec.cycles())
        self.assertGreater(len(cycles), 0)
        self.assertLess(len(cycles), whole)
        self.assertEqual([c["seq"] for c in cycles], list(range(len(cycles))), "no holes")
        self.assertFalse(rec.complete)
        self.assertIsNotNone(rec.damage)
        self.assertEqual(rec.damage.path, cut)
        self.assertLessEqual(rec.damage.offset, rec.damage.size)
        self.assertEqual(rec.damage.size, len(data) * 2 // 3)
        self.assertIn("readable up to byte", str(rec.damage))
        self.assertIsNone(rec.summary())
        self.assertEqual(rec.metadata(), RUN)

    def test_a_folder_reads_its_files_in_name_order(self) -> None:
        write(os.path.join(self.dir, "rec-20260101T000001.000Z-0001.mcap"), 7)
        write(os.path.join(self.dir, "rec-20260101T000000.000Z-0000.mcap"), 5, summary=False)
        with open(os.path.join(self.dir, "record_summary.json"), "w") as f:
            f.write("{}")
        rec = open_recording(self.dir)
        self.assertEqual([os.path.basename(p)[-9:] for p in rec.paths], ["0000.mcap", "0001.mcap"])
        self.assertEqual([c["seq"] for c in rec.cycles()], list(range(5)) + list(range(7)))
        self.assertEqual(rec.summary(), {"gaps": "0", "cycles": "7"})
        with self.assertRaises(FileNotFoundError):
            open_recording(os.path.join(self.dir, "nothing-here"))


class PlotRun(unittest.TestCase):
    def test_csv_has_the_run_time_the_truth_and_the_reference(self) -> None:
        with tempfile.TemporaryDirectory() as d:
            p = os.path.join(d, "rec-0000.mcap")
            write(p, 20)
            out = subprocess.run(
                [sys.executable, os.path.join(EXAMPLES, "plot_run.py"), p, "--csv"],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
        rows = list(csv.DictReader(io.StringIO(out)))
        self.assertEqual(len(rows), 20)
        self.assertEqual([float(r["t_s"]) for r in rows], [k * 0.001 for k in range(20)])
        self.assertEqual([float(r["y_m"]) for r in rows], [k * 1e-3 for k in range(20)])
        self.assertEqual({r["ref_y_m"] for r in rows}, {"0.05"})


class RealRecording(unittest.TestCase):
    """Only defined when ``tests/recording.rs`` names a recording (see the end of this file):
    without one there is nothing to run, and nothing is reported as skipped."""

    def test_counts_and_commands_match_the_run(self) -> None:
        rec = open_recording(os.environ["EHACTL_TEST_RECORDING"])
        self.assertTrue(rec.complete, rec.damage)
        self.assertEqual(rec.counts(), json.loads(os.environ["EHACTL_TEST_COUNTS"]))
        with open(os.environ["EHACTL_TEST_TRACE"], newline="") as f:
            trace = [(int(r["seq"]), float(r["u_v"])) for r in csv.DictReader(f)]
        got = [
            (c["command"]["sample_seq"], recording.command_u_v(c))
            for c in rec.cycles()
            if c["command"]
        ]
        self.assertEqual(len(got), len(trace))
        for (s, u), (ts, tu) in zip(got, trace):
            self.assertEqual((s, repr(u)), (ts, repr(tu)))
        meta = rec.metadata()
        self.assertIn("[run]", meta[recording.CONFIG_KEY])
        self.assertEqual(meta["mode"], "lockstep")
        self.assertEqual(rec.summary()["gaps"], "0")
        last = list(rec.telemetry())[-1]["axes"][0]
        self.assertTrue(all(isinstance(v, float) for k, v in last.items()), last)


if not os.environ.get("EHACTL_TEST_RECORDING"):
    del RealRecording


if __name__ == "__main__":
    unittest.main()
