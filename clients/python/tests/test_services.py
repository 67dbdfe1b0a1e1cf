"""The client's service names and QoS against what the Rust build requests
(``ehactl wire-layout --json``): a difference would make one side's open fail.
Needs no iceoryx2."""

from __future__ import annotations

import dataclasses
import unittest

from rust_contract import contract

from ehactl_client import services


class ServicesMatchRust(unittest.TestCase):
    def setUp(self) -> None:
        self.rust = contract()["services"]

    def test_same_services_kinds_payloads_and_qos(self) -> None:
        rust = {s["suffix"]: s for s in self.rust["services"]}
        self.assertEqual(sorted(rust), sorted(services.SERVICES))
        for suffix, (kind, payload, qos) in services.SERVICES.items():
            with self.subTest(service=suffix):
                self.assertEqual(rust[suffix]["kind"], kind)
                if isinstance(payload, tuple):
                    name = "/".join(t.__name__ for t in payload)
                else:
                    name = payload.__name__ if payload else ""
                self.assertEqual(rust[suffix]["payload"], name)
                self.assertEqual(rust[suffix]["qos"], dataclasses.asdict(qos))

    def test_defaults(self) -> None:
        self.assertEqual(self.rust["default_prefix"], services.DEFAULT_PREFIX)
        # What the iceoryx2 Python binding records for a service without a user header.
        self.assertEqual(self.rust["user_header"], {"type_name": "()", "size": 0, "align": 1})
        rust = {s["suffix"]: s for s in self.rust["services"]}
        self.assertEqual(
            rust["telemetry"]["qos"]["subscriber_max_buffer_size"],
            services.DEFAULT_TELEMETRY_BUFFER,
        )

    def test_service_names(self) -> None:
        self.assertEqual(services.service_name("rig-a", services.SENSOR), "rig-a/sensor")
        for bad in ("", "/x", "x/"):
            with self.assertRaises(ValueError):
                services.service_name(bad, services.SENSOR)


if __name__ == "__main__":
    unittest.main()
