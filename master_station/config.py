"""What the master station needs to know: its controller, its drive's scaling and, for the emulated
drive, the device, the operator's hand and the operator's force profile.

The field names are those of a scenario file (`teleop.scenario.Scenario`), so the same TOML file
configures `teleop simulate`, `teleop demo` and the station; a station takes its own keys from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from hil.bilateral import check_controller
from hil.cli_errors import MAX_RATE_HZ
from hil.pd import PDGains
from hil.plant import Impedance
from hil.scaling import DriveScaling
from hil.wave import WaveParams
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


def default_master_pd() -> PDGains:
    """The position-position master's PD: 100 N/m, 10 N s/m (a tenth of the slave's: the device with the
    hand is 1.1 kg against the slave's 6 kg)."""
    return PDGains(1000.0, 100.0)


@dataclass(frozen=True)
class MasterStationConfig:
    """controller: the bilateral scheme (hil.bilateral.CONTROLLERS) and each scheme's parameters: master
    (paper), master_pd (pp), force_gain (pf, dimensionless), wave (wave)."""

    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset({  # scenario keys the master station does not take
        "delay_ms", "duration_s", "warmup_s", "paper", "paper_step_s",
        "slave_robot", "environment", "slave", "safe_hold", "slave_drive", "wall_m", "estimator", "slave_pd",
    })  # fmt: skip

    rate_hz: float = 1000.0
    controller: str = "paper"
    seed: int = 0
    operator: dict[str, Any] = field(default_factory=lambda: {"kind": "pulse"})
    master_device: Impedance = field(default_factory=paper_device)
    hand: Impedance = field(default_factory=paper_hand)
    master: MasterControllerParams = field(default_factory=MasterControllerParams)
    master_pd: PDGains = field(default_factory=default_master_pd)
    force_gain: float = 1.0
    wave: WaveParams = field(default_factory=WaveParams)
    master_drive: DriveScaling = field(default_factory=default_master_drive)
    force_noise_std_n: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz: must be in (0, {MAX_RATE_HZ:g}], got {self.rate_hz}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        check_controller(self.controller)
        if not self.force_gain >= 0:
            raise ValueError(f"force_gain: must be >= 0, got {self.force_gain}")
        make_profile(self.operator)
