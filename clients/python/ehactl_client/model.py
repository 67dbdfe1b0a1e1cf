"""A small plant model for Python drivers and tests: the electro-hydraulic actuator of the
simulated P1 rig reduced to its nominal physics.

States ``[y, y_dot, P_L, v_e, v_e_dot]``; input ``u`` [V], held over each period:

* valve:   ``v_e'' = -w^2 v_e - 2 zeta w v_e' + w^2 k_e u``        (second order, 152 rad/s)
* flow:    ``Q = k_q v_e sqrt(P_s - sign(v_e) P_L)``                 (critically lapped orifice)
* chamber: ``P_L' = (2 beta / V_0) (Q - A y' - C_L P_L)``
* piston:  ``m y'' = A P_L - b y' - k_load y - c_load y'``            (with the isolator load)
* end stops at ``±stroke``: the piston stops there.

Parameters are ``config/rig.toml``'s actuator and load. Left out on purpose: friction, the
valve dead zone, the spool bias and sensor noise — so this is the model the controller's
observer assumes, and the loop is stable on it without retuning. Fixed-step RK4 with
sub-steps (0.1 ms by default). Pure Python, no dependencies.
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class EhaParams:
    """Physical parameters (``config/rig.toml`` ``[plant.actuator]`` and ``[plant.load]``)."""

    mass_kg: float = 440.0
    piston_area_m2: float = 0.01
    chamber_volume_m3: float = 0.004
    bulk_modulus_pa: float = 1e9
    kq_m3_per_s_v_sqrt_pa: float = 6e-7
    ke_v_per_v: float = 0.49
    valve_omega_rad_s: float = 152.0
    valve_zeta: float = 0.92
    supply_pressure_pa: float = 1e7
    viscous_n_s_per_m: float = 3000.0
    leakage_m3_per_s_pa: float = 1e-10
    load_stiffness_n_per_m: float = 2e5
    load_damping_n_s_per_m: float = 5e3
    stroke_m: float = 0.2


class SimpleEha:
    """The reduced actuator, advanced one sample period at a time."""

    def __init__(self, params: EhaParams = EhaParams(), period_s: float = 1e-3, substep_s: float = 1e-4):
        if period_s <= 0 or substep_s <= 0:
            raise ValueError("period_s and substep_s must be positive")
        self.p = params
        self.substeps = max(1, round(period_s / substep_s))
        self.h = period_s / self.substeps
        self.x = [0.0, 0.0, 0.0, 0.0, 0.0]
        p = params
        self._c_h = 2.0 * p.bulk_modulus_pa / p.chamber_volume_m3
        self._w2 = p.valve_omega_rad_s**2
        self._2zw = 2.0 * p.valve_zeta * p.valve_omega_rad_s
        self._damping = p.viscous_n_s_per_m + p.load_damping_n_s_per_m

    @property
    def y_m(self) -> float:
        return self.x[0]

    @property
    def p_l_pa(self) -> float:
        return self.x[2]

    @property
    def v_e_v(self) -> float:
        return self.x[3]

    def _rhs(self, x: list[float], u_v: float) -> list[float]:
        p = self.p
        y, yd, pl, ve, ved = x
        sign = 1.0 if ve > 0 else (-1.0 if ve < 0 else 0.0)
        flow = p.kq_m3_per_s_v_sqrt_pa * ve * math.sqrt(max(p.supply_pressure_pa - sign * pl, 0.0))
        return [
            yd,
            (p.piston_area_m2 * pl - self._damping * yd - p.load_stiffness_n_per_m * y) / p.mass_kg,
            self._c_h * (flow - p.piston_area_m2 * yd - p.leakage_m3_per_s_pa * pl),
            ved,
            -self._w2 * ve - self._2zw * ved + self._w2 * p.ke_v_per_v * u_v,
        ]

    def step(self, u_v: float) -> None:
        """Advance one period with ``u_v`` held constant."""
        h = self.h
        x = self.x
        stroke = self.p.stroke_m
        for _ in range(self.substeps):
            k1 = self._rhs(x, u_v)
            k2 = self._rhs([a + 0.5 * h * b for a, b in zip(x, k1)], u_v)
            k3 = self._rhs([a + 0.5 * h * b for a, b in zip(x, k2)], u_v)
            k4 = self._rhs([a + h * b for a, b in zip(x, k3)], u_v)
            x = [a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
            if x[0] > stroke:
                x[0], x[1] = stroke, min(x[1], 0.0)
            elif x[0] < -stroke:
                x[0], x[1] = -stroke, max(x[1], 0.0)
        self.x = x
