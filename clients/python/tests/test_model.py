"""The driver's plant model, offline (no iceoryx2): it moves with the command, stays inside
the validator's ranges (src/safety/validate.rs defaults) and rests at rest."""

from __future__ import annotations

import math
import unittest

import rust_contract  # noqa: F401  (puts the client on sys.path)

from ehactl_client.model import EhaParams, SimpleEha

Y_MAX_M, P_L_MAX_PA, V_E_MAX_V = 0.25, 1.2e7, 12.0


class Model(unittest.TestCase):
    def test_zero_command_stays_at_rest(self) -> None:
        m = SimpleEha()
        for _ in range(100):
            m.step(0.0)
        self.assertEqual(m.x, [0.0] * 5)

    def test_moves_with_the_command_and_stays_in_range(self) -> None:
        for u in (10.0, -10.0):
            m = SimpleEha()
            for _ in range(2000):
                m.step(u)
                self.assertTrue(all(math.isfinite(v) for v in m.x))
                self.assertLessEqual(abs(m.y_m), EhaParams().stroke_m)
                self.assertLess(abs(m.y_m), Y_MAX_M)
                self.assertLess(abs(m.p_l_pa), P_L_MAX_PA)
                self.assertLess(abs(m.v_e_v), V_E_MAX_V)
            self.assertEqual(math.copysign(1.0, m.y_m), math.copysign(1.0, u))
            self.assertEqual(abs(m.y_m), EhaParams().stroke_m, "held at the end stop")

    def test_substeps_divide_the_period(self) -> None:
        m = SimpleEha(period_s=1e-3, substep_s=1e-4)
        self.assertEqual(m.substeps, 10)
        with self.assertRaises(ValueError):
            SimpleEha(period_s=0.0)


if __name__ == "__main__":
    unittest.main()
