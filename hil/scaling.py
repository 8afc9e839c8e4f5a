"""Units of a servo drive's process data and their conversion to SI.

A CiA 402 drive speaks integers: position actual (0x6064) in encoder increments, velocity actual
(0x606C) in increments per second, target/actual torque (0x6071/0x6077) in per mille of the rated
torque (0x6076), and here the force sensor as an analog input in counts of `force_resolution_n`.
For a linear axis the "torque" is a force in N. The same scaling is used by the emulated drive, the
station's drive client and the offline engine, so that all three quantise identically.
"""

from __future__ import annotations

from dataclasses import dataclass

I16_MAX = 32767
I32_MAX = 2**31 - 1


def _clamp(value: int, limit: int) -> int:
    return -limit if value < -limit else limit if value > limit else value


@dataclass(frozen=True)
class DriveScaling:
    """Resolution of one axis's process data.

    increments_per_m: encoder resolution (increments per m).
    rated_force_n: 0x6076 rated torque, i.e. the force (N) that 1000 per mille stands for.
    max_torque_permille: 0x6072 max torque, per mille of rated.
    force_resolution_n: one count of the force-sensor analog input (N).
    """

    increments_per_m: float = 1e6
    rated_force_n: float = 10.0
    max_torque_permille: int = 3000
    force_resolution_n: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("increments_per_m", "rated_force_n", "force_resolution_n"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.max_torque_permille <= I16_MAX:
            raise ValueError(f"max_torque_permille must be in (0, {I16_MAX}], got {self.max_torque_permille}")

    # SI -> drive integers
    def position_counts(self, position_m: float) -> int:
        return _clamp(round(position_m * self.increments_per_m), I32_MAX)

    def velocity_counts(self, velocity_mps: float) -> int:
        return _clamp(round(velocity_mps * self.increments_per_m), I32_MAX)

    def force_counts(self, force_n: float) -> int:
        return _clamp(round(force_n / self.force_resolution_n), I32_MAX)

    def torque_permille(self, force_n: float) -> int:
        """Target torque (0x6071) for an actuator force, saturated at 0x6072."""
        return _clamp(round(force_n * 1000.0 / self.rated_force_n), self.max_torque_permille)

    # drive integers -> SI
    def position_m(self, counts: int) -> float:
        return counts / self.increments_per_m

    def velocity_mps(self, counts: int) -> float:
        return counts / self.increments_per_m

    def force_n(self, counts: int) -> float:
        return counts * self.force_resolution_n

    def torque_n(self, permille: int) -> float:
        return permille * self.rated_force_n / 1000.0
