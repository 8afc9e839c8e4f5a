"""The master's physical world: the haptic device (M_m, B_m) held by the operator's hand.

Device and hand move together (eq. 1 with eq. 38):
    (M_m + M_h) a + (B_m + B_h) v + K_h x = u_m + f_h*(t)
and the handle force sensor measures the hand's force on the device,
    f_h = f_h*(t) - (M_h a + B_h v + K_h x).
"""

from __future__ import annotations

from hil.plant.operator import ForceProfile
from hil.plant.world import CoupledBody, Impedance, WorldSample


class DeviceHandWorld(CoupledBody):
    """Haptic device coupled to the operator's hand, driven by the exogenous force profile f_h*(t).

    operator_start_s (s, world time): when the profile's t = 0 is; None: the operator waits (no force) until
    `start_operator` (a master station's emulated operator starts once the loop is closed)."""

    def __init__(
        self, device: Impedance, hand: Impedance, operator: ForceProfile, operator_start_s: float | None = 0.0
    ) -> None:
        super().__init__(device, hand)
        self.device = device
        self.hand = hand
        self.operator = operator
        self.operator_start_s = operator_start_s

    def external_force_n(self, t_s: float) -> float:
        start = self.operator_start_s
        return 0.0 if start is None else self.operator.force_n(t_s - start)

    def start_operator(self) -> None:
        """Start the waiting operator's profile now (world time); no effect once started."""
        if self.operator_start_s is None:
            self.operator_start_s = self._time_s

    def sense(self) -> WorldSample:
        b, hand, t = self.body, self.hand, self._time_s
        f_star = self.external_force_n(t)  # once: the acceleration below is CoupledBody.acceleration with it
        a = b.acceleration(self.actuator_n + f_star)
        f_h = f_star - (hand.mass_kg * a + hand.damping_nspm * b.velocity_mps + hand.stiffness_npm * b.position_m)
        return WorldSample(t, b.position_m, b.velocity_mps, f_h)


def paper_device() -> Impedance:
    """The paper's master device (Table I): 0.1 kg, 0.6 N s/m."""
    return Impedance(0.1, 0.6)


def paper_hand() -> Impedance:
    """The paper's operator hand (Table I): 1 kg, 1 N s/m, 3 N/m."""
    return Impedance(1.0, 1.0, 3.0)
