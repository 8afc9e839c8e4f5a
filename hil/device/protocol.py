"""The device protocol: what a side's runtime needs of the thing it drives, in SI units.

    configure()   set the device up (a drive: its objects over SDO); may raise DeviceError
    enable()      power the actuator (a drive: CiA 402 operation enabled)
    read()        this period's feedback (a drive: SYNC, then the period's TPDOs)
    write(u_n)    the actuator force (N) for the next period
    disable()     zero force, actuator off (idempotent)
    close()       release the bus or the plant (idempotent)

and, for a station's health checks: `max_force_n` (N; inf: none), `lost` (a `Loss` once the device
stopped answering, else a false value), `events()` (`DeviceEvent`s since the last call: faults, limits) and
`summary()` (sections for the station's summary file: a drive's `drive` counters, and `emulated_drive` when
it hosts an emulated one).

Implementations: `hil.device.cia402.Cia402Device` (any CiA 402 drive over python-can) and
`hil.device.plant.SampledPlant` / `IdealPlant` (the offline engine's plant behind a drive, or
idealised). Third-party devices register a factory under the entry-point group `teleop.devices`
(`hil.device.registry`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol


class DeviceError(Exception):
    """The device could not be configured or enabled; the message says why in one line."""


class DeviceOpenError(Exception):
    """The device cannot be opened as configured (no such bus, a bad value in its table); the message names
    the option or the key in one line (a station exits with code 2)."""


@dataclass(frozen=True, slots=True)
class DeviceEvent:
    """Something the device reports: what (e.g. "drive fault"), then detail, which a station logs after the
    time: "<what> at t = <t> s<detail>" (so detail starts with its own separator)."""

    what: str
    detail: str = ""


@dataclass(frozen=True, slots=True)
class Loss:
    """Why the device counts as lost (reason, e.g. "no heartbeat from node 1"), silent_s (s) since its last
    sign of life."""

    reason: str
    silent_s: float


class Feedback(NamedTuple):
    """One period's feedback: position_m (m), velocity_mps (m/s), force_n (N, the force sensor), torque_n
    (N, the force the actuator applied), statusword (a drive's 0x6041; 0 otherwise), complete (False when
    part of it did not arrive in time: the missing values are the last ones)."""

    position_m: float
    velocity_mps: float
    force_n: float
    torque_n: float = 0.0
    statusword: int = 0
    complete: bool = True


class Device(Protocol):
    max_force_n: float

    def configure(self) -> None: ...

    def enable(self) -> None: ...

    def read(self) -> Feedback: ...

    def write(self, force_n: float) -> None: ...

    def disable(self) -> None: ...

    def close(self) -> None: ...

    @property
    def lost(self) -> Loss | None: ...

    def events(self) -> list[DeviceEvent]: ...

    def summary(self) -> dict[str, Any]: ...
