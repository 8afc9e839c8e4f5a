"""The slave side of a bilateral run, whatever carries its data: the scheme's slave law on the device's
feedback and the newest master sample, the force clamp of the device, the safe hold when the master's
data is missing or stale (`hil.runtime.safe_hold`), the online estimate of the environment
(`hil.control.env_estimator`, when enabled) and the cadence of its reports to the master (every
REPORT_EVERY periods).

The slave station and the offline engine both run this code: the station with Zenoh's newest sample
(fresh while younger than the watchdog), the engine with its modelled channel, in virtual time.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hil.control.env_estimator import EnvEstimator, EnvEstimatorParams
from hil.control.scheme import Command, ImpedanceModel, MasterSample, Scheme, SlaveInput
from hil.plant.robot_environment import paper_environment
from hil.runtime.clamp import clamp
from hil.runtime.safe_hold import SafeHold, SafeHoldParams

REPORT_EVERY = 10  # periods between environment estimate reports


class SlaveStep(NamedTuple):
    """One period's result: u_n the force to command (N: the law's, clamped, blended with the safe hold);
    u_law_n the clamped law's; command the law's; estimate the environment estimate now (None without an
    estimator); report the estimate to send the master now (None: none this period)."""

    u_n: float
    u_law_n: float
    command: Command
    estimate: ImpedanceModel | None
    report: ImpedanceModel | None


class SlaveRuntime:
    """The slave law of `scheme` with `params`, stepped on control periods of period_s (s).

    max_force_n (N): the device's force limit (inf: none). start_held: begin in the safe hold, as a
    station does before the master's first data; False: begin tracking (the offline engine, whose
    channel holds the master at rest from before t = 0).
    """

    def __init__(
        self,
        scheme: Scheme,
        params: object,
        period_s: float,
        safe_hold: SafeHoldParams,
        estimator: EnvEstimatorParams,
        max_force_n: float = math.inf,
        start_held: bool = True,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.scheme = scheme
        self.law = scheme.make_slave(params, period_s)
        self.period_s = period_s
        self.max_force_n = max_force_n
        self.hold = SafeHold(safe_hold, period_s, start_held=start_held)
        prior = scheme.environment_model(params) or paper_environment()
        self.estimator = EnvEstimator(estimator, prior) if estimator.enabled else None
        self._k_prev: int | None = None
        self._cycles = 0

    def step(self, k: int, x_s: float, dx_s: float, f_e: float, master: MasterSample, fresh: bool) -> SlaveStep:
        """Control period k (t = k period_s) with the sensed x_s (m), dx_s (m/s), f_e (N), the newest master
        sample and whether it is fresh (younger than the watchdog)."""
        dt = self.period_s if self._k_prev is None else (k - self._k_prev) * self.period_s
        self._k_prev = k
        cmd = self.law.step(SlaveInput(x_s, dx_s, f_e, dt, master))
        estimate = report = None
        if self.estimator is not None:
            estimate = self.estimator.step(x_s, dx_s, f_e, dt)
            if self._cycles % REPORT_EVERY == 0:
                report = estimate
        self._cycles += 1
        u_law = clamp(cmd.u_n, self.max_force_n)
        u = self.hold.torque(k * self.period_s, u_law, dx_s, fresh)
        return SlaveStep(u, u_law, cmd, estimate, report)
