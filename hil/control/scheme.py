"""A bilateral scheme: a master law, a slave law and the parameters they take.

Every law of every scheme has one input type and one command type:
    master law: step(MasterInput) -> Command      slave law: step(SlaveInput) -> Command
An input holds the side's own sensors (SI units), the time since its previous step and the newest
sample of the other side that has arrived over the channel (offline: a delay line; real time: the
newest message over Zenoh). Before anything has arrived a side sees the other at rest (all zeros).

`wave` carries the wave variable of a wave-variable scheme (forward u_m from the master, backward v_s
from the slave, in sqrt(W) = sqrt(N m/s)); it is 0 for the other schemes. A master that adapts its
target impedance puts it in `Command.report`: the runtime sends it to the slave (as the slave's
environment estimate goes to the master), and the slave's law finds the newest in `MasterSample.target`.

Schemes are registered under the entry-point group `teleop.controllers` (`hil.control.registry`),
the built-in ones too; a scheme is named on the wire by `scheme_id(name)`, never by a position.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol


class ImpedanceModel(NamedTuple):
    """f = M a + B v + K x + f_0: mass_kg (kg), damping_nspm (N s/m), stiffness_npm (N/m), offset_n f_0 (N;
    -K x_w for a spring engaged from x_w). The slave's environment estimate and the master's target."""

    mass_kg: float
    damping_nspm: float
    stiffness_npm: float
    offset_n: float = 0.0


class SlaveSample(NamedTuple):
    """The slave's state as the master receives it: x_s (m), dx_s (m/s), f_e (N), wave v_s (sqrt(W)), and
    the slave's newest environment estimate when it runs one (None otherwise)."""

    x_s: float = 0.0
    dx_s: float = 0.0
    f_e: float = 0.0
    wave: float = 0.0
    estimate: ImpedanceModel | None = None


class MasterSample(NamedTuple):
    """The master's state as the slave receives it: x_m (m), dx_m (m/s), f_h (N), wave u_m (sqrt(W)), and the
    newest target impedance the master reported (None: it reports none)."""

    x_m: float = 0.0
    dx_m: float = 0.0
    f_h: float = 0.0
    wave: float = 0.0
    target: ImpedanceModel | None = None


SLAVE_AT_REST = SlaveSample()
MASTER_AT_REST = MasterSample()


class MasterInput(NamedTuple):
    """What a master law sees each period: x_m (m), dx_m (m/s), f_h (N) sensed now, dt_s (s) since its
    previous step (longer than a period after an overrun), and the newest slave sample."""

    x_m: float
    dx_m: float
    f_h: float
    dt_s: float
    slave: SlaveSample = SLAVE_AT_REST


class SlaveInput(NamedTuple):
    """What a slave law sees each period: x_s (m), dx_s (m/s), f_e (N) sensed now, dt_s (s) since its
    previous step, and the newest master sample."""

    x_s: float
    dx_s: float
    f_e: float
    dt_s: float
    master: MasterSample = MASTER_AT_REST


class Command(NamedTuple):
    """What a law commands: u_n the actuator force (N); s its sliding or error variable (for the record);
    wave the wave variable to send (0 when the scheme has none); target the impedance the side renders
    (for the record; None when it renders none); report an impedance model for the peer (the master's
    adapted target; None: nothing to report)."""

    u_n: float
    s: float
    wave: float = 0.0
    target: ImpedanceModel | None = None
    report: ImpedanceModel | None = None


class MasterLaw(Protocol):
    def step(self, inp: MasterInput) -> Command:
        """One control period of the master."""


class SlaveLaw(Protocol):
    def step(self, inp: SlaveInput) -> Command:
        """One control period of the slave."""


def _none(_params: Any) -> None:
    return None


def _false(_params: Any) -> bool:
    return False


@dataclass(frozen=True)
class Scheme:
    """A bilateral scheme.

    name: what configurations and the command line call it; description: one line for `teleop controllers`;
    params: a frozen dataclass with a default for every field, read from the `[controllers.<name>]` table;
    make_master / make_slave(params, period_s): a new law, stepped every period_s (s);
    environment_model(params): the environment impedance (hil.plant.world.Impedance) the laws assume, or
    None (the reference of the unknown-environment metrics and the estimator's prior);
    adapts(params): whether the master adapts its target to the slave's estimate.
    """

    name: str
    description: str
    params: type
    make_master: Callable[[Any, float], MasterLaw]
    make_slave: Callable[[Any, float], SlaveLaw]
    environment_model: Callable[[Any], Any] = _none
    adapts: Callable[[Any], bool] = _false

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"scheme name must be letters, digits, - and _, got {self.name!r}")
        if not dataclasses.is_dataclass(self.params):
            raise TypeError(f"scheme {self.name!r}: params must be a dataclass, got {self.params!r}")

    @property
    def wire_id(self) -> int:
        return scheme_id(self.name)

    def parameters(self) -> list[tuple[str, Any]]:
        """The parameters as (dotted name, default), leaves only."""
        return list(_leaves(self.params(), ""))


def scheme_id(name: str) -> int:
    """The scheme's identifier on the wire: CRC-32 of its name (never 0: 0 means not given)."""
    return zlib.crc32(name.encode()) or 1


def _leaves(obj: Any, prefix: str):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, name + ".")
        else:
            yield name, value
