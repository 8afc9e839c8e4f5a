"""The master's physical world: the haptic device (M_m, B_m) held by the operator's hand.

Device and hand move together (eq. 1 with eq. 38):
    (M_m + M_h) a + (B_m + B_h) v + K_h x = u_m + f_h*(t)
and the handle force sensor measures the hand's force on the device,
    f_h = f_h*(t) - (M_h a + B_h v + K_h x).
"""

from __future__ import annotations

from hil.plant import Impedance, MassSpringDamper, WorldSample
from master_station.operator import ForceProfile


class DeviceHandWorld:
    """Haptic device coupled to the operator's hand, driven by the exogenous force profile f_h*(t)."""

    def __init__(self, device: Impedance, hand: Impedance, operator: ForceProfile) -> None:
        self.device = device
        self.hand = hand
        self.operator = operator
        self._body = MassSpringDamper(
            device.mass_kg + hand.mass_kg,
            device.damping_nspm + hand.damping_nspm,
            device.stiffness_npm + hand.stiffness_npm,
        )
        self._time_s = 0.0
        self._actuator_n = 0.0

    @property
    def time_s(self) -> float:
        return self._time_s

    def advance(self, actuator_force_n: float, dt_s: float) -> None:
        """Advance dt_s (s); f_h* is taken at the step's midpoint and held over it."""
        self._actuator_n = actuator_force_n
        f_star = self.operator.force_n(self._time_s + 0.5 * dt_s)
        self._body.advance(actuator_force_n + f_star, dt_s)
        self._time_s += dt_s

    def sense(self) -> WorldSample:
        b = self._body
        f_star = self.operator.force_n(self._time_s)
        accel = b.acceleration(self._actuator_n + f_star)
        hand = self.hand
        f_h = f_star - (
            hand.mass_kg * accel + hand.damping_nspm * b.velocity_mps + hand.stiffness_npm * b.position_m
        )
        return WorldSample(self._time_s, b.position_m, b.velocity_mps, f_h)
