"""What the slave station needs to know: its controller, its safe hold, its drive's scaling and, for
the emulated drive, the robot and the environment. Field names are those of a scenario file."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from hil.bilateral import check_controller
from hil.cli_errors import MAX_RATE_HZ
from hil.pd import PDGains
from hil.plant import Impedance
from hil.scaling import DriveScaling
from hil.wave import WaveParams
from slave_station.controller import SlaveControllerParams
from slave_station.env_estimator import EnvEstimatorParams
from slave_station.safe_hold import SafeHoldParams


def paper_robot() -> Impedance:
    """The paper's slave robot (Table I): 5 kg, 1.5 N s/m."""
    return Impedance(5.0, 1.5)


def paper_environment() -> Impedance:
    """The paper's environment (Table I): 1 kg, 10 N s/m, 50 N/m."""
    return Impedance(1.0, 10.0, 50.0)


def default_slave_drive() -> DriveScaling:
    """The slave robot's drive: 50 N rated force (0.05 N per mille), 1 um encoder."""
    return DriveScaling(rated_force_n=50.0)


def default_slave_pd() -> PDGains:
    """The baselines' slave PD (pp, pf, and the wave slave's local loop): 1000 N/m, 100 N s/m (about
    13 rad/s and critically damped on the 6 kg robot with the environment)."""
    return PDGains(1000.0, 100.0)


@dataclass(frozen=True)
class SlaveStationConfig:
    """controller: the bilateral scheme (hil.bilateral.CONTROLLERS) and each scheme's parameters: slave
    (paper), slave_pd (pp, pf, wave), wave (wave)."""

    OTHER_KEYS: ClassVar[frozenset[str]] = frozenset({  # scenario keys the slave station does not take
        "delay_ms", "duration_s", "warmup_s", "paper", "paper_step_s", "operator",
        "master_device", "hand", "master", "master_drive", "master_pd", "force_gain",
    })  # fmt: skip

    rate_hz: float = 1000.0
    controller: str = "paper"
    seed: int = 0
    slave_robot: Impedance = field(default_factory=paper_robot)
    environment: Impedance = field(default_factory=paper_environment)
    wall_m: float | None = None
    estimator: EnvEstimatorParams = field(default_factory=EnvEstimatorParams)
    slave: SlaveControllerParams = field(default_factory=SlaveControllerParams)
    slave_pd: PDGains = field(default_factory=default_slave_pd)
    wave: WaveParams = field(default_factory=WaveParams)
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
        check_controller(self.controller)
