"""The parameter client's pure parts: values written as TOML text, the request text, and
the decoding of responses into an ``Answer``. Needs no iceoryx2 and no controller (the live
session is ``live_param_session.py``, run by ``tests/python_client.rs``)."""

from __future__ import annotations

import json
import unittest

import rust_contract  # noqa: F401  (puts the client on sys.path)

from ehactl_client import params, wire


def response(kind: wire.ParamReply, text: str, **fields: int) -> wire.ParamResponse:
    r = wire.ParamResponse()
    r.layout_version = wire.LAYOUT_VERSION
    r.kind = int(kind)
    r.first_seq = wire.NO_SAMPLE
    for k, v in fields.items():
        setattr(r, k, v)
    r.text_len = wire._put_text(r.text, text)
    return r


class Values(unittest.TestCase):
    def test_toml_text_of_python_values(self) -> None:
        self.assertEqual(params.toml_value(15), "15")
        self.assertEqual(params.toml_value(15.0), "15.0")
        self.assertEqual(params.toml_value(1e-5), "1e-05")
        self.assertEqual(params.toml_value(True), "true")
        self.assertEqual(params.toml_value([200.0, 300.0]), "[200.0, 300.0]")
        self.assertEqual(params.toml_value("septic"), '"septic"')
        with self.assertRaises(TypeError):
            params.toml_value({"a": 1})

    def test_assignments_one_per_line(self) -> None:
        text = params.assignments({"controller.k_per_s": 15.0, "1.controller.eta_m_s3": 350})
        self.assertEqual(text, "controller.k_per_s=15.0\n1.controller.eta_m_s3=350")
        with self.assertRaises(ValueError):
            params.assignments({"a=b": 1})


class Decoding(unittest.TestCase):
    def test_accepted(self) -> None:
        body = {"version": 1, "first_seq": 42, "changes": [{"key": "k", "axis": None, "old": "1", "new": "2"}]}
        a = params._answer(
            [response(wire.ParamReply.ACCEPTED, json.dumps(body), version=1, first_seq=42, t_first_ns=150)],
            t_request_ns=100,
        )
        self.assertTrue(a.accepted)
        self.assertEqual((a.version, a.first_seq, a.latency_ns, a.refusal), (1, 42, 50, "none"))
        self.assertEqual(a.changes[0]["new"], "2")

    def test_refused(self) -> None:
        body = {"refusal": "not_live", "reason": "`run.sample_period_s` may not change while running"}
        a = params._answer(
            [response(wire.ParamReply.REFUSED, json.dumps(body), refusal=int(wire.ParamRefusal.NOT_LIVE))],
            t_request_ns=0,
        )
        self.assertTrue(a.refused)
        self.assertEqual(a.refusal, "not_live")
        self.assertIn("may not change", a.reason)
        self.assertIsNone(a.first_seq)

    def test_entries_over_several_responses(self) -> None:
        e1 = json.dumps({"key": "controller.k_per_s", "live": True})
        e2 = json.dumps({"key": "controller.law", "live": False})
        a = params._answer(
            [
                response(wire.ParamReply.ENTRIES, e1 + "\n"),
                response(wire.ParamReply.ENTRIES, e2 + "\n", part=1),
                response(wire.ParamReply.DONE, json.dumps({"entries": 2, "version": 0}), part=2),
            ],
            t_request_ns=0,
        )
        self.assertEqual(a.kind, "done")
        self.assertEqual([e["key"] for e in a.entries], ["controller.k_per_s", "controller.law"])
        self.assertTrue(a.entry("controller.k_per_s")["live"])
        self.assertIsNone(a.entry("nope"))


if __name__ == "__main__":
    unittest.main()
