"""What the master station needs to know: its controller, its drive's scaling and, for the emulated
drive, the device, the operator's hand and the operator's force profile.

The field names are those of a scenario file (`teleop.scenario.Scenario`), so the same TOML file
configures `teleop simulate`, `teleop demo` and the station; a station takes its own keys from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hil.plant import Impedance
from hil.scaling import DriveScaling
from master_station.controller import MasterControllerParams
from master_station.operator import make_profile


def paper_device() -> Impedance:
    """The paper's master device (Table I): 0.1 kg, 0.6 N s/m."""
    return Impedance(0.1, 0.6)


def paper_hand() -> Impedance:
    """The paper's operator hand (Table I): 1 kg, 1 N s/m, 3 N/m."""
    return Impedance(1.0, 1.0, 3.0)


def default_master_drive() -> DriveScaling:
    """A haptic device's drive: 10 N rated force (0.01 N per mille), 1 um encoder."""
    return DriveScaling(rated_force_n=10.0)


@dataclass(frozen=True)
class MasterStationConfig:
    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset({  # scenario keys the master station does not take
        "delay_ms", "duration_s", "warmup_s", "paper", "paper_step_s",
        "slave_robot", "environment", "slave", "safe_hold", "slave_drive", "wall_m", "estimator",
    })  # fmt: skip
    rate_hz: float = 1000.0
    seed: int = 0
    operator: dict[str, Any] = field(default_factory=lambda: {"kind": "pulse"})
    master_device: Impedance = field(default_factory=paper_device)
    hand: Impedance = field(default_factory=paper_hand)
    master: MasterControllerParams = field(default_factory=MasterControllerParams)
    master_drive: DriveScaling = field(default_factory=default_master_drive)
    force_noise_std_n: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz: must be > 0, got {self.rate_hz}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        make_profile(self.operator)
