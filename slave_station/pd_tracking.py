"""PD tracking slave (of position-position and position-force control): a spring-damper pulls the robot
towards the delayed master, u_s = K_p (x_m(t-T) - x_s) + K_d (dx_m(t-T) - dx_s)."""

from __future__ import annotations

from hil.bilateral import BilateralCommand
from hil.pd import PDGains


class PDTrackingSlave:
    """The slave half of pp and pf, with gains (N/m, N s/m)."""

    def __init__(self, gains: PDGains) -> None:
        self.gains = gains

    def step(
        self, x_s: float, v_s: float, f_e: float, x_m: float, v_m: float, f_h: float, *, wave: float = 0.0
    ) -> BilateralCommand:
        """Local x_s (m), v_s (m/s), f_e (unused) and the delayed master's x_m, v_m: the robot force (N)."""
        return BilateralCommand(self.gains.force_n(x_m, v_m, x_s, v_s), x_m - x_s)
