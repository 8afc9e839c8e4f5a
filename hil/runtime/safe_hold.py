"""The slave's safe hold: what it commands when the master's data is missing or stale.

In safe hold the slave renders pure damping, u = -damping v_s (it neither pushes nor drifts away);
entering and leaving the hold the torque moves from one law to the other by a blend,
u = w u_controller + (1 - w) u_hold, so neither the watchdog nor the return of data makes a step in
torque. The weight w moves over `ramp_s`, and never faster than moves the torque by
`max_rate_n_per_s` through the gap between the two laws (bumpless transfer): after a long gap the
controller's demand is far from the hold's (the master moved on), and 1/100 of a 150 N difference per
cycle would be 1.5 N per cycle. The laws' own changes pass through the blend unlimited: a short stall
that trips the watchdog at a pulse edge must not hold back the controller's response to the edge (a
limit on the whole torque until it had caught up with the law clipped an 81 N demand to 21 N there, and
the slave lagged 9 mm).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SafeHoldParams:
    """damping_nspm (N s/m) rendered while holding; ramp_s (s) of the blend in and out of the hold;
    watchdog_s (s): a master state older than this counts as missing; max_rate_n_per_s (N/s): the
    largest rate at which the blend moves the torque from one law to the other (1 N per 1 ms cycle)."""

    damping_nspm: float = 20.0
    ramp_s: float = 0.1
    watchdog_s: float = 0.01
    max_rate_n_per_s: float = 1000.0

    def __post_init__(self) -> None:
        if self.damping_nspm < 0:
            raise ValueError(f"safe_hold.damping_nspm: must be >= 0, got {self.damping_nspm}")
        if not self.ramp_s > 0:
            raise ValueError(f"safe_hold.ramp_s: must be > 0, got {self.ramp_s}")
        if not self.watchdog_s > 0:
            raise ValueError(f"safe_hold.watchdog_s: must be > 0, got {self.watchdog_s}")
        if not self.max_rate_n_per_s > 0:
            raise ValueError(f"safe_hold.max_rate_n_per_s: must be > 0, got {self.max_rate_n_per_s}")


class SafeHold:
    """Blend between the controller's torque and the hold torque, called once per control period.

    The blend advances with station time, so a skipped period (an overrun) does not stretch the ramp.
    `blending` is True while the weight is moving. start_held: begin in the hold (a station, before the
    master's first data); False: begin tracking.
    """

    def __init__(self, params: SafeHoldParams, dt_s: float, start_held: bool = True) -> None:
        self.params = params
        self._dt_s = dt_s
        self._t_prev: float | None = None
        self.weight = 0.0 if start_held else 1.0  # 1: controller only, 0: hold only
        self.holding = start_held
        self.events = 0  # watchdog trips after data had flowed
        self._had_data = False

    @property
    def blending(self) -> bool:
        """Whether the weight is still moving towards the law switched to."""
        return self.weight != (0.0 if self.holding else 1.0)

    def torque(self, t_s: float, controller_n: float, velocity_mps: float, fresh: bool) -> float:
        """Torque to command (N) at station time t_s (s): the controller's when master data is fresh,
        else the hold's."""
        elapsed_s = self._dt_s if self._t_prev is None else max(0.0, t_s - self._t_prev)
        self._t_prev = t_s
        if fresh:
            self._had_data = True
            self.holding = False
        elif not self.holding:
            self.holding = True
            if self._had_data:
                self.events += 1
        hold = -self.params.damping_nspm * velocity_mps
        target = 0.0 if self.holding else 1.0
        w = self.weight
        if w != target:
            step = elapsed_s / self.params.ramp_s
            gap = abs(controller_n - hold)
            if gap * step > self.params.max_rate_n_per_s * elapsed_s:
                step = self.params.max_rate_n_per_s * elapsed_s / gap
            w = min(target, w + step) if w < target else max(target, w - step)
            self.weight = w
        return w * controller_n + (1.0 - w) * hold
