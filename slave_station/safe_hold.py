"""The slave's safe hold: what it commands when the master's data is missing or stale.

In safe hold the slave renders pure damping, u = -damping v_s (it neither pushes nor drifts away);
entering and leaving the hold the torque moves from one law to the other by a linear blend over
`ramp_s`, so neither the watchdog nor the return of data makes a step in torque.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SafeHoldParams:
    """damping_nspm (N s/m) rendered while holding; ramp_s (s) of the blend in and out of the hold;
    watchdog_s (s): a master state older than this counts as missing."""

    damping_nspm: float = 20.0
    ramp_s: float = 0.1
    watchdog_s: float = 0.01

    def __post_init__(self) -> None:
        if self.damping_nspm < 0:
            raise ValueError(f"safe_hold.damping_nspm: must be >= 0, got {self.damping_nspm}")
        if not self.ramp_s > 0:
            raise ValueError(f"safe_hold.ramp_s: must be > 0, got {self.ramp_s}")
        if not self.watchdog_s > 0:
            raise ValueError(f"safe_hold.watchdog_s: must be > 0, got {self.watchdog_s}")


class SafeHold:
    """Blend between the controller's torque and the hold torque, called once per control period.

    The blend advances with station time, so a skipped period (an overrun) does not stretch the ramp.
    """

    def __init__(self, params: SafeHoldParams, dt_s: float) -> None:
        self.params = params
        self._dt_s = dt_s
        self._t_prev: float | None = None
        self.weight = 0.0  # 1: controller only, 0: hold only; starts held (no master data yet)
        self.holding = True
        self.events = 0  # watchdog trips after data had flowed
        self._had_data = False

    def torque(self, t_s: float, controller_n: float, velocity_mps: float, fresh: bool) -> float:
        """Torque to command (N) at station time t_s (s): the controller's when master data is fresh,
        else the hold's."""
        step = (self._dt_s if self._t_prev is None else max(0.0, t_s - self._t_prev)) / self.params.ramp_s
        self._t_prev = t_s
        if fresh:
            self._had_data = True
            if self.holding:
                self.holding = False
        elif not self.holding:
            self.holding = True
            if self._had_data:
                self.events += 1
        target = 0.0 if self.holding else 1.0
        w = self.weight
        if w < target:
            w = min(target, w + step)
        elif w > target:
            w = max(target, w - step)
        self.weight = w
        hold = -self.params.damping_nspm * velocity_mps
        return w * controller_n + (1.0 - w) * hold
