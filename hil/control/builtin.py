"""The four built-in schemes, registered under `teleop.controllers` like any plugin (pyproject.toml):

| name | master law | slave law |
|---|---|---|
| paper | sliding mode impedance control (eqs. 11-15) | nonsingular terminal sliding mode (eqs. 16-23) |
| pp | PD towards the delayed slave | PD towards the delayed master |
| pf | direct force reflection | PD towards the delayed master |
| wave | wave-variable port | wave decoding and a local PD loop |
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hil.control.force_reflection import ForceReflectionMaster
from hil.control.paper_discrete_master import DiscreteMasterController
from hil.control.paper_discrete_slave import DiscreteSlaveController
from hil.control.paper_master import MasterController, MasterControllerParams
from hil.control.paper_slave import SlaveController, SlaveControllerParams
from hil.control.pd import PDGains
from hil.control.pd_tracking import PDTrackingSlave
from hil.control.position_position import PositionPositionMaster
from hil.control.scheme import Scheme
from hil.control.wave import WaveParams
from hil.control.wave_master import WaveMaster
from hil.control.wave_slave import WaveSlave


def default_master_pd() -> PDGains:
    """The position-position master's PD: 1000 N/m, 100 N s/m."""
    return PDGains(1000.0, 100.0)


def default_slave_pd() -> PDGains:
    """The baselines' slave PD (pp, pf, and the wave slave's local loop): 1000 N/m, 100 N s/m (about
    13 rad/s and critically damped on the 6 kg robot with the environment)."""
    return PDGains(1000.0, 100.0)


@dataclass(frozen=True)
class PaperParams:
    """master: the sliding mode impedance controller's bounds, target, gain and reaching law; slave: the
    terminal sliding mode controller's."""

    master: MasterControllerParams = field(default_factory=MasterControllerParams)
    slave: SlaveControllerParams = field(default_factory=SlaveControllerParams)


@dataclass(frozen=True)
class PositionPositionParams:
    """master_pd, slave_pd: the PD gains (N/m, N s/m) of each side."""

    master_pd: PDGains = field(default_factory=default_master_pd)
    slave_pd: PDGains = field(default_factory=default_slave_pd)


@dataclass(frozen=True)
class ForceReflectionParams:
    """force_gain: k_f (dimensionless) on the reflected contact force; slave_pd: the slave's PD gains."""

    force_gain: float = 1.0
    slave_pd: PDGains = field(default_factory=default_slave_pd)

    def __post_init__(self) -> None:
        if not self.force_gain >= 0:
            raise ValueError(f"force_gain: must be >= 0, got {self.force_gain}")


@dataclass(frozen=True)
class WaveSchemeParams:
    """wave: wave impedance and drift correction; slave_pd: the slave's local PD loop."""

    wave: WaveParams = field(default_factory=WaveParams)
    slave_pd: PDGains = field(default_factory=default_slave_pd)


def paper_master(p: PaperParams, dt_s: float) -> MasterController:
    """The paper's master law of `p.master.law`, stepped every dt_s (s)."""
    law = DiscreteMasterController if p.master.law == "discrete" else MasterController
    return law(p.master, dt_s)


def paper_slave(p: PaperParams, dt_s: float) -> SlaveController:
    """The paper's slave law of `p.slave.law`, stepped every dt_s (s)."""
    if p.slave.law == "discrete":
        return DiscreteSlaveController(p.slave, dt_s)
    return SlaveController(p.slave)


PAPER = Scheme(
    name="paper",
    description="the paper's sliding mode impedance master and terminal sliding mode slave",
    params=PaperParams,
    make_master=paper_master,
    make_slave=paper_slave,
    environment_model=lambda p: p.master.target,
    adapts=lambda p: p.master.adaptation.enabled,
)
POSITION_POSITION = Scheme(
    name="pp",
    description="position-position: a PD towards the delayed peer on each side",
    params=PositionPositionParams,
    make_master=lambda p, dt: PositionPositionMaster(p.master_pd),
    make_slave=lambda p, dt: PDTrackingSlave(p.slave_pd),
)
FORCE_REFLECTION = Scheme(
    name="pf",
    description="position-force: direct reflection of the delayed contact force, PD tracking slave",
    params=ForceReflectionParams,
    make_master=lambda p, dt: ForceReflectionMaster(p.force_gain),
    make_slave=lambda p, dt: PDTrackingSlave(p.slave_pd),
)
WAVE = Scheme(
    name="wave",
    description="wave variables (Niemeyer-Slotine): passive at any constant delay",
    params=WaveSchemeParams,
    make_master=lambda p, dt: WaveMaster(p.wave),
    make_slave=lambda p, dt: WaveSlave(p.wave, p.slave_pd),
)
