"""Position-force master (direct force reflection): the device renders the delayed contact force,
u_m = -k_f f_e(t-T); the slave tracks the master's position. Under delay the loop is stable only up
to a critical delay (`teleop.delay_stability`)."""

from __future__ import annotations

from hil.bilateral import SLAVE_AT_REST, BilateralCommand, SlaveSample


class ForceReflectionMaster:
    """The master half of position-force control; force_gain k_f (dimensionless) scales f_e."""

    def __init__(self, force_gain: float) -> None:
        if not force_gain >= 0:
            raise ValueError(f"force_gain: must be >= 0, got {force_gain}")
        self.force_gain = force_gain

    def step(
        self, x: float, v: float, f_h: float, dt_s: float | None = None, *, slave: SlaveSample = SLAVE_AT_REST
    ) -> BilateralCommand:
        """x (m), v, f_h (unused) and the delayed slave sample: the device force (N)."""
        return BilateralCommand(-self.force_gain * slave.f_e, slave.x_s - x)
