"""Where the sampled loop's error comes from: actuation delay, boundary layers, quantisation (issue 15).

Runs the offline engine in-process on the paper's pulse with the plain sampled law (`law = "sampled"`) or
the discrete design, on the default drives and on an exact device with or without the period of actuation
delay and with or without the drives' quantisation, and prints JSON lines: rms e_p (mm), rms e_f (N) and the
master's x_m off the ideal closed loop of the target impedance with the hand (mm, rms, after T + warmup).
Run: .venv/bin/python bench/error_sources.py [--delay-ms 200] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import teleop.engine as engine
from hil.analysis.rendering import ideal_master_position
from hil.config import with_overrides
from hil.device.plant import _PlantDevice
from hil.device.protocol import Feedback
from hil.plant.operator import make_profile
from hil.plant.world import World
from teleop.scenario import Scenario

SAMPLED = {"controllers.paper.master.law": "sampled", "controllers.paper.slave.law": "sampled"}


class ExactDevice(_PlantDevice):
    """A world with exact (or quantised: 1 um, 1 um/s, 1 mN; torque_step_n) sensors and delay_periods (0 or 1)
    of actuation delay, stepped every period_s (s)."""

    max_force_n = math.inf

    def __init__(self, world: World, period_s: float, delay_periods: int, torque_step_n: float | None) -> None:
        self.world, self.period_s, self.delay, self.step = world, period_s, delay_periods, torque_step_n
        self._pending = self._applied = 0.0

    def enable(self) -> None:
        pass

    def disable(self) -> None:
        pass

    def read(self) -> Feedback:
        s = self.world.sense()
        x, v, f = s.position_m, s.velocity_mps, s.force_n
        if self.step:
            x, v, f = round(x * 1e6) / 1e6, round(v * 1e6) / 1e6, round(f * 1e3) / 1e3
        if self.delay:
            self._applied = self._pending
        return Feedback(x, v, f, self._applied)

    def write(self, force_n: float) -> None:
        if self.step:
            force_n = round(force_n / self.step) * self.step
        if self.delay:
            self._pending = force_n
        else:
            self._applied = force_n
        self.world.advance(self._applied, self.period_s)


def run(sc: Scenario, label: str, device: tuple[int, bool] | None) -> dict:
    """One case: device None for the scenario's own, else (delay_periods, quantised) on an exact device."""
    original = engine._devices
    if device is not None:
        delay, quantised = device

        def devices(sc_, dt, through_can, closers):
            m, s = engine._worlds(sc_)
            return (ExactDevice(m, dt, delay, 0.01 if quantised else None),
                    ExactDevice(s, dt, delay, 0.05 if quantised else None))  # fmt: skip

        engine._devices = devices
    try:
        r = engine.simulate(sc)
    finally:
        engine._devices = original
    t = r.trace["t"]
    w = t >= sc.delay_ms * 1e-3 + sc.warmup_s
    dev = r.trace["x_m"] - ideal_master_position(sc.hand, sc.params.master.target, make_profile(sc.operator), t)
    m = r.metrics
    return {
        "case": label, "stable": m["stable"], "e_p_rms_mm": round(m["position_error_rms_m"] * 1e3, 4),
        "e_f_rms_n": round(m["force_error_rms_n"], 4),
        "x_m_off_ideal_rms_mm": round(float(np.sqrt(np.mean(dev[w] ** 2))) * 1e3, 4) if w.any() else None,
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--delay-ms", type=float, default=200.0)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args()
    base = with_overrides(Scenario(delay_ms=args.delay_ms, duration_s=args.duration), SAMPLED)
    thin = {"controllers.paper.master.reaching.epsilon": 0.1, "controllers.paper.slave.reaching.epsilon": 0.02}
    cases = [
        (base, "sampled law, default drives (quantised, 1 period of actuation delay)", None),
        (base.replace(rate_hz=2000.0), "sampled law, default drives, 2 kHz", None),
        (base, "sampled law, exact sensors, 1 period of delay", (1, False)),
        (base, "sampled law, exact sensors, no delay", (0, False)),
        (base, "sampled law, quantised, no delay", (0, True)),
        (with_overrides(base, {"controllers.paper.master.reaching.epsilon": 0.1}),
         "sampled law, exact, no delay, master eps 0.1 m/s", (0, False)),
        (with_overrides(base, {"controllers.paper.slave.reaching.epsilon": 0.02}),
         "sampled law, exact, no delay, slave eps 0.02 m", (0, False)),
        (with_overrides(base, thin), "sampled law, exact, no delay, both layers thin", (0, False)),
        (with_overrides(base, thin), "sampled law, exact, 1 period of delay, both layers thin", (1, False)),
        (Scenario(delay_ms=args.delay_ms, duration_s=args.duration), "discrete law, default drives", None),
    ]  # fmt: skip
    for sc, label, device in cases:
        print(json.dumps(run(sc, label, device)), flush=True)


if __name__ == "__main__":
    main()
