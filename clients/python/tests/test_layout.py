"""The ctypes mirrors against the layout the Rust build compiled (``ehactl wire-layout --json``):
every type's size, alignment and iceoryx2 type name, every field's name, order, offset, size
and kind, and the constants. Run with ``python3 -m unittest discover -s clients/python/tests``.
"""

from __future__ import annotations

import ctypes
import unittest

from rust_contract import contract

from ehactl_client import wire


def kind_of(t: type) -> str:
    """The Rust table's ``kind`` for a ctypes field type: ``f64``, ``u32``, ``T[n]``."""
    if issubclass(t, ctypes.Array):
        return f"{kind_of(t._type_)}[{t._length_}]"
    code = getattr(t, "_type_", "")
    bits = 8 * ctypes.sizeof(t)
    if code in ("f", "d"):
        return f"f{bits}"
    if code in ("B", "H", "I", "L", "Q"):
        return f"u{bits}"
    if code in ("b", "h", "i", "l", "q"):
        return f"i{bits}"
    return t.__name__


class LayoutMatchesRust(unittest.TestCase):
    def setUp(self) -> None:
        self.wire = contract()["wire"]

    def test_every_rust_type_has_a_mirror_and_no_more(self) -> None:
        rust = [t["name"] for t in self.wire["types"]]
        self.assertEqual(sorted(rust), sorted(wire.WIRE_TYPES))

    def test_sizes_alignments_and_type_names(self) -> None:
        for t in self.wire["types"]:
            cls = wire.WIRE_TYPES[t["name"]]
            with self.subTest(type=t["name"]):
                self.assertEqual(ctypes.sizeof(cls), t["size"])
                self.assertEqual(ctypes.alignment(cls), t["align"])
                self.assertEqual(cls.type_name(), t["type_name"])
                self.assertEqual(wire.PINNED_SIZES[t["name"]], t["size"])

    def test_fields_in_order_with_offsets_sizes_and_kinds(self) -> None:
        for t in self.wire["types"]:
            cls = wire.WIRE_TYPES[t["name"]]
            mirror = [
                (name, getattr(cls, name).offset, getattr(cls, name).size, kind_of(ftype))
                for name, ftype in cls._fields_
            ]
            rust = [(f["name"], f["offset"], f["size"], f["kind"]) for f in t["fields"]]
            with self.subTest(type=t["name"]):
                self.assertEqual(mirror, rust)

    def test_constants(self) -> None:
        self.assertEqual(wire.LAYOUT_VERSION, self.wire["layout_version"])
        self.assertEqual(wire.MAX_AXES, self.wire["max_axes"])
        for name, value in self.wire["status_bits"].items():
            with self.subTest(bit=name):
                self.assertEqual(getattr(wire, name), value)
        python_states = {s.wire_name: int(s) for s in wire.ControllerState}
        self.assertEqual(python_states, self.wire["controller_states"])
        self.assertEqual(wire.NO_SAMPLE, self.wire["no_sample"])
        self.assertEqual(wire.NO_AXIS, self.wire["no_axis"])
        python_faults = {c.name.lower(): int(c) for c in wire.FaultCode}
        self.assertEqual(python_faults, self.wire["fault_codes"])
        python_requests = {r.name.capitalize(): int(r) for r in wire.ControlRequest}
        self.assertEqual(python_requests, self.wire["control_requests"])
        self.assertEqual(
            {o.name.capitalize(): int(o) for o in wire.ParamOp}, self.wire["param_ops"]
        )
        self.assertEqual(
            {r.name.capitalize(): int(r) for r in wire.ParamReply}, self.wire["param_replies"]
        )
        self.assertEqual(
            {wire.ParamRefusal.describe(r): int(r) for r in wire.ParamRefusal},
            self.wire["param_refusals"],
        )
        self.assertEqual(
            {s.name.capitalize(): int(s) for s in wire.ParamSource}, self.wire["param_sources"]
        )
        for name, value in self.wire["journal_events"].items():
            with self.subTest(bit=name):
                self.assertEqual(getattr(wire, name), value)

    def test_iceoryx2_sees_the_same_type_names(self) -> None:
        try:
            import iceoryx2
        except ImportError:
            self.skipTest("iceoryx2 not installed (pip install iceoryx2==0.10.0)")
        for t in self.wire["types"]:
            cls = wire.WIRE_TYPES[t["name"]]
            self.assertEqual(iceoryx2.get_type_name(cls), t["type_name"])


class Helpers(unittest.TestCase):
    def test_bytes_land_at_the_documented_offsets(self) -> None:
        f = wire.new_sensor_frame(2)
        f.seq = 0x0102030405060708
        f.axes[1].status = wire.STATUS_END_OF_RUN
        raw = bytes(f)
        self.assertEqual(int.from_bytes(raw[0:4], "little"), wire.LAYOUT_VERSION)
        self.assertEqual(int.from_bytes(raw[4:8], "little"), 2)
        self.assertEqual(int.from_bytes(raw[8:16], "little"), 0x0102030405060708)
        self.assertEqual(int.from_bytes(raw[24 + 32 + 24 : 24 + 32 + 28], "little"), 8)
        self.assertTrue(wire.is_well_formed(f))

    def test_sixteen_axes_and_the_fault_axis_land_at_the_documented_offsets(self) -> None:
        self.assertEqual((wire.LAYOUT_VERSION, wire.MAX_AXES), (4, 16))
        f = wire.new_sensor_frame(16)
        f.axes[15].y_m = -0.125
        raw = bytes(f)
        self.assertEqual(len(raw), 536)
        self.assertEqual(raw[24 + 32 * 15 : 24 + 32 * 15 + 8], bytes(ctypes.c_double(-0.125)))
        c = wire.CommandFrame()
        c.fault_axis = 5
        c.axes[15].u_v = 2.5
        raw = bytes(c)
        self.assertEqual(int.from_bytes(raw[48:52], "little"), 5)
        self.assertEqual(raw[56 + 8 * 15 : 184], bytes(ctypes.c_double(2.5)))
        s = wire.StatusFrame()
        s.fault_axis = 3
        s.axes[3].faults = 1
        s.axes[15].refused = 9
        raw = bytes(s)
        self.assertEqual(len(raw), 640)
        self.assertEqual(int.from_bytes(raw[248:252], "little"), 3)
        self.assertEqual(int.from_bytes(raw[256 + 24 * 3 + 20 : 256 + 24 * 3 + 24], "little"), 1)
        self.assertEqual(int.from_bytes(raw[256 + 24 * 15 + 16 : 256 + 24 * 15 + 20], "little"), 9)

    def test_the_status_print_shows_every_axis_and_the_faulted_one(self) -> None:
        s = wire.StatusFrame()
        s.layout_version = wire.LAYOUT_VERSION
        s.state = int(wire.ControllerState.SAFE_HOLD)
        s.fault_code = int(wire.FaultCode.POSITION_LIMIT)
        s.fault_axis = 2
        s.axis_count = 3
        s.axes[2].err_abs_max_m = 0.0015
        s.axes[2].faults = 1
        s.axes[1].refused = 4
        text = wire.describe_status(s)
        lines = text.splitlines()
        self.assertIn("state SafeHold", lines[0])
        self.assertIn("fault position_limit (axis 2)", lines[0])
        self.assertEqual(len(lines), 2 + 3, text)
        self.assertTrue(lines[4].startswith("   2") and lines[4].endswith("<- faulted"), text)
        self.assertIn("1.5000", lines[4])
        self.assertNotIn("faulted", lines[3])
        s.fault_axis = wire.NO_AXIS
        self.assertIn("(-)", wire.describe_status(s).splitlines()[0])
        self.assertNotIn("faulted", wire.describe_status(s))

    def test_axis_count_is_checked(self) -> None:
        with self.assertRaises(ValueError):
            wire.new_sensor_frame(0)
        with self.assertRaises(ValueError):
            wire.new_sensor_frame(wire.MAX_AXES + 1)
        f = wire.CommandFrame()
        self.assertFalse(wire.is_well_formed(f), "layout_version 0")

    def test_param_text_round_trips_and_is_cut_at_a_character_boundary(self) -> None:
        r = wire.ParamRequest.new(wire.ParamOp.SET, 7, 9, "me", "controller.k_per_s=15")
        self.assertEqual(r.text_str(), "controller.k_per_s=15")
        self.assertEqual(r.who_str(), "me")
        raw = bytes(r)
        self.assertEqual(int.from_bytes(raw[0:4], "little"), wire.LAYOUT_VERSION)
        self.assertEqual(int.from_bytes(raw[4:8], "little"), 3)
        self.assertEqual(raw[96 : 96 + r.text_len], b"controller.k_per_s=15")
        # 63 ASCII bytes then a 3-byte character: only the ASCII part fits in 64 bytes.
        r = wire.ParamRequest.new(wire.ParamOp.GET, 1, 0, "a" * 63 + "\u20ac", "")
        self.assertEqual(r.who_len, 63)
        self.assertEqual(r.who_str(), "a" * 63)

    def test_state_names(self) -> None:
        self.assertEqual(wire.ControllerState.describe(3), "SafeHold")
        self.assertEqual(wire.ControllerState.describe(77), "unknown(77)")


if __name__ == "__main__":
    unittest.main()
