"""What the slave station needs to know: its controller, its safe hold, its drive's scaling and, for
the emulated drive, the robot and the environment. Field names are those of a scenario file."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hil.cli_errors import MAX_RATE_HZ
from hil.control import registry
from hil.control.env_estimator import EnvEstimatorParams
from hil.control.params import MOVED_SCHEME_KEYS, SchemeParams
from hil.device import registry as devices
from hil.device.scaling import DriveScaling
from hil.plant.robot_environment import paper_environment, paper_robot
from hil.plant.world import Impedance
from hil.runtime.safe_hold import SafeHoldParams


def default_slave_drive() -> DriveScaling:
    """The slave robot's drive: 50 N rated force (0.05 N per mille), 1 um encoder."""
    return DriveScaling(rated_force_n=50.0)



@dataclass(frozen=True)
class SlaveStationConfig:
    """controller: the bilateral scheme (an installed `teleop.controllers` plugin); controllers: the schemes'
    parameters, a `[controllers.<name>]` table each (both stations read the same tables)."""

    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset({  # scenario keys the slave station does not take
        "delay_ms", "duration_s", "warmup_s", "paper", "paper_step_s", "draws", "overruns", "operator",
        "master_device", "hand", "master_drive",
    })  # fmt: skip
    MOVED_KEYS: ClassVar[dict[str, str]] = MOVED_SCHEME_KEYS

    rate_hz: float = 1000.0
    controller: str = "paper"
    seed: int = 0
    slave_robot: Impedance = field(default_factory=paper_robot)
    environment: Impedance = field(default_factory=paper_environment)
    wall_m: float | None = None
    estimator: EnvEstimatorParams = field(default_factory=EnvEstimatorParams)
    controllers: SchemeParams = field(default_factory=SchemeParams)
    safe_hold: SafeHoldParams = field(default_factory=SafeHoldParams)
    slave_drive: DriveScaling = field(default_factory=default_slave_drive)
    force_noise_std_n: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz: must be in (0, {MAX_RATE_HZ:g}], got {self.rate_hz}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        registry.get(self.controller)
        devices.get(self.slave_drive.device, "slave_drive.device")
