"""The master side of a bilateral run, whatever carries its data: the scheme's master law on the
device's feedback and the newest slave sample, the force clamp of the device, and the cadence of the
impedance reports to the slave (the adapted target, every REPORT_EVERY periods).

The master station and the offline engine both run this code: the station with Zenoh's newest
sample and the drive's feedback, the engine with its modelled channel and device, in virtual time.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hil.control.scheme import Command, ImpedanceModel, MasterInput, Scheme, SlaveSample
from hil.runtime.clamp import clamp

REPORT_EVERY = 10  # periods between impedance reports (the target moves at a bounded rate)


class MasterStep(NamedTuple):
    """One period's result: u_n the force to command (N, clamped to the device's limit); command the
    law's; report the impedance to send the slave now (None: none this period)."""

    u_n: float
    command: Command
    report: ImpedanceModel | None


class MasterRuntime:
    """The master law of `scheme` with `params`, stepped on control periods of period_s (s).

    max_force_n (N): the device's force limit (inf: none); the command is clamped to it.
    """

    def __init__(self, scheme: Scheme, params: object, period_s: float, max_force_n: float = math.inf) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.scheme = scheme
        self.law = scheme.make_master(params, period_s)
        self.period_s = period_s
        self.max_force_n = max_force_n
        self._k_prev: int | None = None
        self._cycles = 0

    def step(self, k: int, x_m: float, dx_m: float, f_h: float, slave: SlaveSample) -> MasterStep:
        """Control period k (t = k period_s; k jumps after an overrun) with the sensed x_m (m), dx_m (m/s),
        f_h (N) and the newest slave sample."""
        dt = self.period_s if self._k_prev is None else (k - self._k_prev) * self.period_s
        self._k_prev = k
        cmd = self.law.step(MasterInput(x_m, dx_m, f_h, dt, slave))
        report = cmd.report if self._cycles % REPORT_EVERY == 0 else None
        self._cycles += 1
        u = clamp(cmd.u_n, self.max_force_n)
        return MasterStep(u, cmd, report)
