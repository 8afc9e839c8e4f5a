"""A complete experiment: plants, operator, controllers, drives, delay and timing.

Everything a run depends on is here, so a scenario (with its seed) fully determines the result of
the offline engine. The true plant parameters (`master_device`, `slave_robot`, ...) are separate from
the controllers' bounds, so uncertainty is simulated by moving them inside (or outside) the bounds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from hil.bilateral import check_controller
from hil.cli_errors import MAX_DELAY_MS, MAX_RATE_HZ
from hil.pd import PDGains
from hil.plant import Impedance
from hil.scaling import DriveScaling
from hil.wave import WaveParams
from master_station.config import default_master_drive, default_master_pd, paper_device, paper_hand
from master_station.controller import MasterControllerParams
from master_station.operator import make_profile
from slave_station.config import default_slave_drive, default_slave_pd, paper_environment, paper_robot
from slave_station.controller import SlaveControllerParams
from slave_station.env_estimator import EnvEstimatorParams
from slave_station.safe_hold import SafeHoldParams


@dataclass(frozen=True)
class Scenario:
    """One run. Times in s, delay in ms (one way, each direction), rate in Hz. wall_m (m): the environment is
    engaged only beyond this position (free motion before it); None: permanent contact (the paper).
    estimator: the slave's online identification of the environment (off by default). controller: the
    bilateral scheme of both stations (hil.bilateral.CONTROLLERS); master/slave are the paper's
    parameters, master_pd, slave_pd, force_gain and wave those of the baselines."""

    delay_ms: float = 200.0
    duration_s: float = 20.0
    warmup_s: float = 1.0
    rate_hz: float = 1000.0
    paper: bool = False
    paper_step_s: float = 1e-4
    seed: int = 0
    controller: str = "paper"
    operator: dict[str, Any] = field(default_factory=lambda: {"kind": "pulse"})
    master_device: Impedance = field(default_factory=paper_device)
    hand: Impedance = field(default_factory=paper_hand)
    slave_robot: Impedance = field(default_factory=paper_robot)
    environment: Impedance = field(default_factory=paper_environment)
    wall_m: float | None = None
    estimator: EnvEstimatorParams = field(default_factory=EnvEstimatorParams)
    master: MasterControllerParams = field(default_factory=MasterControllerParams)
    slave: SlaveControllerParams = field(default_factory=SlaveControllerParams)
    master_pd: PDGains = field(default_factory=default_master_pd)
    slave_pd: PDGains = field(default_factory=default_slave_pd)
    force_gain: float = 1.0
    wave: WaveParams = field(default_factory=WaveParams)
    safe_hold: SafeHoldParams = field(default_factory=SafeHoldParams)
    master_drive: DriveScaling = field(default_factory=default_master_drive)
    slave_drive: DriveScaling = field(default_factory=default_slave_drive)
    force_noise_std_n: float = 0.0

    def __post_init__(self) -> None:
        if not self.delay_ms >= 0:
            raise ValueError(f"delay_ms: must be >= 0, got {self.delay_ms}")
        if not self.delay_ms <= MAX_DELAY_MS:
            raise ValueError(f"delay_ms: must be <= {MAX_DELAY_MS:.0f}, got {self.delay_ms}")
        if not self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz: must be <= {MAX_RATE_HZ:g}, got {self.rate_hz}")
        for name in ("duration_s", "rate_hz", "paper_step_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not self.warmup_s >= 0:
            raise ValueError(f"warmup_s: must be >= 0, got {self.warmup_s}")
        if self.seed < 0:
            raise ValueError(f"seed: must be >= 0, got {self.seed}")
        check_controller(self.controller)
        if not self.force_gain >= 0:
            raise ValueError(f"force_gain: must be >= 0, got {self.force_gain}")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        if self.wall_m is not None and not math.isfinite(self.wall_m):
            raise ValueError(f"wall_m: must be finite, got {self.wall_m}")
        make_profile(self.operator)

    @property
    def control_period_s(self) -> float:
        return self.paper_step_s if self.paper else 1.0 / self.rate_hz

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)
