"""A complete experiment: plants, operator, controllers, drives, delay and timing.

Everything a run depends on is here, so a scenario (with its seed) fully determines the result of
the offline engine. The true plant parameters (`master_device`, `slave_robot`, ...) are separate from
the controllers' bounds, so uncertainty is simulated by moving them inside (or outside) the bounds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from hil.cli_errors import MAX_DELAY_MS, MAX_RATE_HZ
from hil.config import to_mapping
from hil.control import registry
from hil.control.env_estimator import EnvEstimatorParams
from hil.control.params import MOVED_SCHEME_KEYS, SchemeParams
from hil.control.scheme import Scheme
from hil.device.scaling import DriveScaling
from hil.plant.device_hand import paper_device, paper_hand
from hil.plant.operator import make_profile
from hil.plant.robot_environment import paper_environment, paper_robot
from hil.plant.world import Impedance
from hil.runtime.safe_hold import SafeHoldParams
from master_station.config import default_master_drive
from slave_station.config import default_slave_drive
from teleop.draws import DrawRanges
from teleop.overruns import Overruns


@dataclass(frozen=True)
class Scenario:
    """One run. Times in s, delay in ms (one way, each direction), rate in Hz. wall_m (m): the environment is
    engaged only beyond this position (free motion before it); None: permanent contact (the paper).
    estimator: the slave's online identification of the environment (off by default). controller: the
    bilateral scheme of both stations (an installed `teleop.controllers` plugin); controllers: the
    schemes' parameters, a `[controllers.<name>]` table each (`hil.control.params`). draws: the ranges
    `teleop sweep --draws` draws the hand and the environment from (`teleop.draws`; not used by a run).
    overruns: the missed deadlines of a loaded host, which the engine draws for each side from the seed
    (`teleop.overruns`; none by default; the stations' own deadlines are real)."""

    MOVED_KEYS: ClassVar[dict[str, str]] = MOVED_SCHEME_KEYS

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
    controllers: SchemeParams = field(default_factory=SchemeParams)
    safe_hold: SafeHoldParams = field(default_factory=SafeHoldParams)
    master_drive: DriveScaling = field(default_factory=default_master_drive)
    slave_drive: DriveScaling = field(default_factory=default_slave_drive)
    force_noise_std_n: float = 0.0
    overruns: Overruns = field(default_factory=Overruns)
    draws: DrawRanges | None = None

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
        registry.get(self.controller)
        if self.overruns.fraction and self.paper:
            raise ValueError("overruns: not with paper (the paper's timing has no deadlines)")
        if not self.force_noise_std_n >= 0:
            raise ValueError(f"force_noise_std_n: must be >= 0, got {self.force_noise_std_n}")
        if self.wall_m is not None and not math.isfinite(self.wall_m):
            raise ValueError(f"wall_m: must be finite, got {self.wall_m}")
        make_profile(self.operator)

    @property
    def scheme(self) -> Scheme:
        """The scheme of `controller`."""
        return registry.get(self.controller)

    @property
    def params(self) -> object:
        """The parameters of the scheme of `controller` (its `[controllers.<name>]` table)."""
        return self.controllers.of(self.controller)

    def record(self) -> dict[str, Any]:
        """The scenario as written to a run's scenario.json: every key, with the whole table of the scheme
        in use even where it is the default (the canonical form, `hil.config.to_mapping`, drops those)."""
        data = to_mapping(self)
        data["controllers"].setdefault(self.controller, to_mapping(self.params))
        return data

    @property
    def studies_environment(self) -> bool:
        """The run is about an unknown environment (its metrics apply): the scheme's laws assume another
        environment than the true one, there is a wall, the slave estimates it or the master adapts."""
        nominal = self.scheme.environment_model(self.params)
        unknown = (nominal is not None and nominal != self.environment) or self.wall_m is not None
        return unknown or self.estimator.enabled or self.scheme.adapts(self.params)

    @property
    def control_period_s(self) -> float:
        return self.paper_step_s if self.paper else 1.0 / self.rate_hz

    def replace(self, **changes: Any) -> Scenario:
        return dataclasses.replace(self, **changes)
