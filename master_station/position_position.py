"""Position-position master: a PD spring-damper pulls the device towards the delayed slave,
u_m = K_p (x_s(t-T) - x_m) + K_d (dx_s(t-T) - dx_m). The operator feels the slave's position error,
not the measured contact force."""

from __future__ import annotations

from hil.bilateral import SLAVE_AT_REST, BilateralCommand, SlaveSample
from hil.pd import PDGains


class PositionPositionMaster:
    """The master half of position-position PD control, with gains (N/m, N s/m)."""

    def __init__(self, gains: PDGains) -> None:
        self.gains = gains

    def step(
        self, x: float, v: float, f_h: float, dt_s: float | None = None, *, slave: SlaveSample = SLAVE_AT_REST
    ) -> BilateralCommand:
        """x (m), v (m/s), f_h (N, unused) and the delayed slave sample: the device force (N)."""
        return BilateralCommand(self.gains.force_n(slave.x_s, slave.dx_s, x, v), slave.x_s - x)
