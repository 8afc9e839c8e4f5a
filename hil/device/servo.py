"""The physical side of one servo-drive axis in cyclic synchronous torque (CST) mode.

At each SYNC the drive samples its sensors (the world as it is, with the torque of the last cycle
still applied), then latches the target torque received before the SYNC; between SYNCs the world
advances with that torque held. This module has no protocol in it: the emulated CANopen drive and
the offline engine both drive a `ServoAxis`, so they share timing and quantisation exactly.
"""

from __future__ import annotations

import random
from typing import NamedTuple

from hil.device.scaling import DriveScaling
from hil.plant.world import World


class RawFeedback(NamedTuple):
    """One SYNC's feedback in drive units (see `hil.device.scaling`)."""

    position_counts: int
    velocity_counts: int
    torque_permille: int
    force_counts: int


class ServoAxis:
    """A world behind a drive: quantised sensors, latched torque, seeded force-sensor noise.

    force_noise_std_n: standard deviation (N) of Gaussian noise added to the force sensor.
    max_substep_s: longest integration step (s) used between SYNCs.
    """

    def __init__(
        self,
        world: World,
        scaling: DriveScaling,
        force_noise_std_n: float = 0.0,
        seed: int = 0,
        max_substep_s: float = 1e-3,
    ) -> None:
        if force_noise_std_n < 0:
            raise ValueError(f"force_noise_std_n must be >= 0, got {force_noise_std_n}")
        if not max_substep_s > 0:
            raise ValueError(f"max_substep_s must be > 0, got {max_substep_s}")
        self.world = world
        self.scaling = scaling
        self.force_noise_std_n = force_noise_std_n
        self.max_substep_s = max_substep_s
        self._rng = random.Random(seed)
        self.torque_permille = 0  # latched, acting on the world
        self.torque_enabled = True

    @property
    def applied_force_n(self) -> float:
        return self.scaling.torque_n(self.torque_permille) if self.torque_enabled else 0.0

    def advance(self, elapsed_s: float) -> None:
        """Advance the world by elapsed_s (s) with the latched torque held, in equal substeps."""
        if elapsed_s <= 0:
            return
        force = self.applied_force_n
        if elapsed_s <= self.max_substep_s:  # one substep: every period of the offline engine
            self.world.advance(force, elapsed_s)
            return
        n = int(elapsed_s / self.max_substep_s + 0.999999)
        step = elapsed_s / n
        for _ in range(n):
            self.world.advance(force, step)

    def sample(self) -> RawFeedback:
        """Sample the sensors (quantised, with noise) as the drive does at SYNC."""
        s = self.world.sense()
        force = s.force_n
        if self.force_noise_std_n > 0:
            force += self._rng.gauss(0.0, self.force_noise_std_n)
        sc = self.scaling
        return RawFeedback(
            sc.position_counts(s.position_m), sc.velocity_counts(s.velocity_mps),
            self.torque_permille if self.torque_enabled else 0, sc.force_counts(force),
        )  # fmt: skip

    def latch(self, target_permille: int) -> None:
        """Latch a target torque (per mille of rated), saturated at the max torque."""
        limit = self.scaling.max_torque_permille
        t = int(target_permille)
        self.torque_permille = -limit if t < -limit else limit if t > limit else t
