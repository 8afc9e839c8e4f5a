"""The slave controller of each bilateral scheme (`hil.bilateral.CONTROLLERS`), from a scenario or a
slave station config (the same field names)."""

from __future__ import annotations

from typing import Protocol

from hil.bilateral import check_controller
from hil.pd import PDGains
from hil.wave import WaveParams
from slave_station.controller import SlaveController, SlaveControllerParams
from slave_station.pd_tracking import PDTrackingSlave
from slave_station.wave_slave import WaveSlave


class SlaveSchemeConfig(Protocol):
    controller: str
    slave: SlaveControllerParams
    slave_pd: PDGains
    wave: WaveParams


SlaveLaw = SlaveController | PDTrackingSlave | WaveSlave


def make_slave_controller(config: SlaveSchemeConfig, dt_s: float) -> SlaveLaw:
    """The slave law of `config.controller`, stepped every dt_s (s)."""
    kind = check_controller(config.controller)
    if kind in ("pp", "pf"):
        return PDTrackingSlave(config.slave_pd)
    if kind == "wave":
        return WaveSlave(config.wave, config.slave_pd, dt_s)
    return SlaveController(config.slave)
