"""The master controller of each bilateral scheme (`hil.bilateral.CONTROLLERS`), from a scenario or a
master station config (the same field names)."""

from __future__ import annotations

from typing import Protocol

from hil.bilateral import check_controller
from hil.pd import PDGains
from hil.wave import WaveParams
from master_station.controller import MasterController, MasterControllerParams
from master_station.force_reflection import ForceReflectionMaster
from master_station.position_position import PositionPositionMaster
from master_station.wave_master import WaveMaster


class MasterSchemeConfig(Protocol):
    controller: str
    master: MasterControllerParams
    master_pd: PDGains
    force_gain: float
    wave: WaveParams


MasterLaw = MasterController | PositionPositionMaster | ForceReflectionMaster | WaveMaster


def make_master_controller(config: MasterSchemeConfig, dt_s: float) -> MasterLaw:
    """The master law of `config.controller`, stepped every dt_s (s)."""
    kind = check_controller(config.controller)
    if kind == "pp":
        return PositionPositionMaster(config.master_pd)
    if kind == "pf":
        return ForceReflectionMaster(config.force_gain)
    if kind == "wave":
        return WaveMaster(config.wave)
    return MasterController(config.master, dt_s)
