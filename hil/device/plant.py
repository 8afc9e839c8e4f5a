"""Devices for the offline engine: a plant (`hil.plant.world.World`) behind a modelled drive, in virtual
time. Each `write` advances the plant by one control period.

`SampledPlant` is what a station's drive does (`hil.device.servo.ServoAxis`): at each period the sensors
are sampled (quantised, with the seeded force noise), the torque written in the previous period is
latched (one period of actuation delay, as CiA 402 CST latches at SYNC), and the plant advances with
the latched torque held. `IdealPlant` is the paper's idealisation: exact sensors, the force applied at
once, no limit.
"""

from __future__ import annotations

import math
from typing import Any

from hil.device.protocol import DeviceEvent, Feedback, Loss
from hil.device.scaling import DriveScaling
from hil.device.servo import ServoAxis
from hil.plant.world import World


class _PlantDevice:
    """What both plants do alike: nothing to configure or release, never lost, nothing to report."""

    def configure(self) -> None:
        pass

    def close(self) -> None:
        pass

    @property
    def lost(self) -> Loss | None:
        return None

    def events(self) -> list[DeviceEvent]:
        return []

    def summary(self) -> dict[str, Any]:
        return {}


class SampledPlant(_PlantDevice):
    """`world` behind a drive with `scaling`, stepped every period_s (s)."""

    def __init__(
        self, world: World, scaling: DriveScaling, period_s: float, force_noise_std_n: float = 0.0, seed: int = 0
    ) -> None:
        self.axis = ServoAxis(world, scaling, force_noise_std_n, seed=seed, max_substep_s=period_s)
        self.scaling = scaling
        self.period_s = period_s
        self.max_force_n = scaling.max_force_n
        self._pending = 0  # per mille, latched at the next read

    def enable(self) -> None:
        self.axis.torque_enabled = True

    def read(self) -> Feedback:
        raw = self.axis.sample()
        self.axis.latch(self._pending)
        sc = self.scaling
        return Feedback(
            sc.position_m(raw.position_counts), sc.velocity_mps(raw.velocity_counts), sc.force_n(raw.force_counts),
            sc.torque_n(raw.torque_permille),
        )  # fmt: skip

    def write(self, force_n: float) -> None:
        self._pending = self.scaling.torque_permille(force_n)
        self.axis.advance(self.period_s)

    def hold(self) -> None:
        """A period without a cycle (a missed deadline, so no SYNC): nothing sampled or latched, the plant
        advances with the latched torque held; the torque written last is latched at the next read."""
        self.axis.advance(self.period_s)

    def disable(self) -> None:
        self.axis.torque_enabled = False


class IdealPlant(_PlantDevice):
    """`world` with exact sensors and the force applied at once, stepped every period_s (s)."""

    max_force_n = math.inf

    def __init__(self, world: World, period_s: float) -> None:
        self.world = world
        self.period_s = period_s
        self._applied = 0.0

    def enable(self) -> None:
        pass

    def read(self) -> Feedback:
        s = self.world.sense()
        return Feedback(s.position_m, s.velocity_mps, s.force_n, self._applied)

    def write(self, force_n: float) -> None:
        self._applied = force_n
        self.world.advance(force_n, self.period_s)

    def hold(self) -> None:
        """A period without a cycle: the plant advances with the applied force held."""
        self.world.advance(self._applied, self.period_s)

    def disable(self) -> None:
        self._applied = 0.0

