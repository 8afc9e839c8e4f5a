"""What the master station needs to know: its controller, its drive's scaling and, for the emulated
drive, the device, the operator's hand and the operator's force profile.

The field names are those of a scenario file (`teleop.scenario.Scenario`), so the same TOML file
configures `teleop simulate`, `teleop demo` and the station; a station takes its own keys from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hil.cli_errors import MAX_RATE_HZ
from hil.control import registry
from hil.control.params import MOVED_SCHEME_KEYS, SchemeParams
from hil.device import registry as devices
from hil.device.scaling import DriveScaling
from hil.plant.device_hand import paper_device, paper_hand
from hil.plant.operator import make_profile
from hil.plant.world import Impedance
from hil.runtime.safe_hold import SafeHoldParams


def default_master_drive() -> DriveScaling:
    """A haptic device's drive: 10 N rated force (0.01 N per mille), 1 um encoder."""
    return DriveScaling(rated_force_n=10.0)


@dataclass(frozen=True)
class MasterStationConfig:
    """controller: the bilateral scheme (an installed `teleop.controllers` plugin); controllers: the schemes'
    parameters, a `[controllers.<name>]` table each (both stations read the same tables)."""

    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset({  # scenario keys the master station does not take
        "delay_ms", "duration_s", "warmup_s", "paper", "paper_step_s", "draws", "overruns",
        "slave_robot", "environment", "slave_drive", "wall_m", "estimator",
    })  # fmt: skip
    MOVED_KEYS: ClassVar[dict[str, str]] = MOVED_SCHEME_KEYS

    rate_hz: float = 1000.0
    controller: str = "paper"
    seed: int = 0
    operator: dict[str, Any] = field(default_factory=lambda: {"kind": "pulse"})
    master_device: Impedance = field(default_factory=paper_device)
    hand: Impedance = field(default_factory=paper_hand)
    controllers: SchemeParams = field(default_factory=SchemeParams)
    master_drive: DriveScaling = field(default_factory=default_master_drive)
    force_noise_std_n: float = 0.0
    safe_hold: SafeHoldParams = field(default_factory=SafeHoldParams)  # the slave's: its ramp_s delays the operator

    def __post_init__(self) -> None:
        if not 0 < self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz: must be in (0, {MAX_RATE_HZ:g}], got {self.rate_hz}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        registry.get(self.controller)
        devices.get(self.master_drive.device, "master_drive.device")
        make_profile(self.operator)
