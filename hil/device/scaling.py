"""Units of a servo drive's process data and their conversion to SI, and the rest of a drive's profile.

A CiA 402 drive speaks integers: position actual (0x6064) in encoder increments, velocity actual
(0x606C) in increments per second, target/actual torque (0x6071/0x6077) in per mille of the rated
torque (0x6076), and the force sensor as an input object (`ForceSensor`, the emulated drive's 0x2401 by
default) in counts of `force_resolution_n`. For a linear axis the "torque" is a force in N. The same
scaling is used by the emulated drive, the station's drive client and the offline engine, so that all
three quantise identically. A station's `[master_drive]` / `[slave_drive]` table is a `DriveScaling`: the
device it drives (a `teleop.devices` plugin), and for a CANopen drive its node id, force-sensor object and
monitoring too (docs/drives.md).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

I16_MAX = 32767
I32_MAX = 2**31 - 1
U16_MAX = 65535
DRIVE_HEARTBEAT_S = 0.1  # the drive's producer heartbeat (0x1017) by default
DRIVE_LOST_HEARTBEATS = 3  # by default, heartbeat periods without one before a station counts its drive lost
STATION_HEARTBEAT_S = 0.1  # the period of the station's own heartbeat, which the drive monitors (0x1016)
CLIENT_NODE_ID = 0x7F  # the station's own node id on the bus
# force-sensor object types: struct format, smallest and largest count
FORCE_TYPES = {
    "i8": ("b", -(2**7), 2**7 - 1), "i16": ("h", -(2**15), 2**15 - 1), "i32": ("i", -(2**31), 2**31 - 1),
    "u8": ("B", 0, 2**8 - 1), "u16": ("H", 0, 2**16 - 1), "u32": ("I", 0, 2**32 - 1),
}  # fmt: skip


@dataclass(frozen=True)
class ForceSensor:
    """The drive object that carries the force sensor, in counts of `DriveScaling.force_resolution_n`: index and
    subindex (a manufacturer or device-profile object, PDO-mappable), type (i8, i16, i32, u8, u16, u32).
    A count outside the type saturates (an unsigned input reads no force below 0 N)."""

    index: int = 0x2401
    subindex: int = 0
    type: str = "i32"

    def __post_init__(self) -> None:
        if not 0x2000 <= self.index <= 0x9FFF:
            raise ValueError(f"index: must be in 0x2000..0x9FFF (a manufacturer or profile object), got {self.index}")
        if not 0 <= self.subindex <= 254:
            raise ValueError(f"subindex: must be in 0..254, got {self.subindex}")
        if self.type not in FORCE_TYPES:
            raise ValueError(f"type: must be one of {', '.join(FORCE_TYPES)}, got {self.type!r}")

    @property
    def fmt(self) -> str:
        """The struct format character of the object (e.g. "h")."""
        return FORCE_TYPES[self.type][0]

    @functools.cached_property
    def count_range(self) -> tuple[int, int]:
        """The smallest and the largest count the object holds (read at every sample: computed once)."""
        return FORCE_TYPES[self.type][1], FORCE_TYPES[self.type][2]


@dataclass(frozen=True)
class DriveScaling:
    """A drive's profile: the resolution and limits of one axis's process data, and how to reach the drive.

    increments_per_m: encoder resolution (increments per m).
    rated_force_n: 0x6076 rated torque, i.e. the force (N) that 1000 per mille stands for.
    max_torque_permille: 0x6072 max torque, per mille of rated.
    force_resolution_n: one count of the force-sensor analog input (N).
    position_min_m, position_max_m: 0x607D software position limit (m); None: no limit on that side
    (both None: 0x607D = 0 / 0, off). max_velocity_mps: 0x6080 max motor speed (m/s); None: the drive's
    own. Past either limit the drive quick-stops with reaction quick_stop_option (0x605A, 0-8).
    force_sensor: the object carrying the force sensor.

    The rest of the profile. device: the `teleop.devices` plugin a station drives (`hil.device.registry`);
    options: that plugin's own table (`[<role>_drive.options]`; the CiA 402 device takes none). For a CiA 402
    drive: node_id (1..126; the station is node 127); heartbeat_s: the drive's heartbeat period (0x1017, s);
    heartbeat_loss_s: the station counts the drive lost after this long (s) without its heartbeat (and no
    answer to 10 SYNCs); station_heartbeat_timeout_s: the drive's consumer time for the station's heartbeat
    (0x1016, s), after which it faults; rpdo_deadline_s: the drive faults after this long (s) without a torque
    command (0x1400 sub5). The drive's times are whole ms, 1 ms to 65.535 s.
    """

    increments_per_m: float = 1e6
    rated_force_n: float = 10.0
    max_torque_permille: int = 3000
    force_resolution_n: float = 1e-3
    position_min_m: float | None = None
    position_max_m: float | None = None
    max_velocity_mps: float | None = None
    quick_stop_option: int = 6
    force_sensor: ForceSensor = field(default_factory=ForceSensor)
    device: str = "cia402"
    options: dict[str, Any] = field(default_factory=dict, hash=False)
    node_id: int = 1
    heartbeat_s: float = DRIVE_HEARTBEAT_S
    heartbeat_loss_s: float = DRIVE_LOST_HEARTBEATS * DRIVE_HEARTBEAT_S
    station_heartbeat_timeout_s: float = 0.35
    rpdo_deadline_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("increments_per_m", "rated_force_n", "force_resolution_n"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.max_torque_permille <= I16_MAX:
            raise ValueError(f"max_torque_permille must be in (0, {I16_MAX}], got {self.max_torque_permille}")
        low, high = self.position_min_m, self.position_max_m
        if low is not None and high is not None and not low < high:
            raise ValueError(f"position_min_m must be < position_max_m, got {low} and {high}")
        if self.max_velocity_mps is not None and not self.max_velocity_mps > 0:
            raise ValueError(f"max_velocity_mps must be > 0, got {self.max_velocity_mps}")
        reach = I32_MAX / self.increments_per_m  # the largest position (m) and speed (m/s) the drive's I32 hold
        for name in ("position_min_m", "position_max_m", "max_velocity_mps"):
            value = getattr(self, name)
            if value is not None and not abs(value) <= reach:
                raise ValueError(f"{name} must be within +-{reach:g} (the I32 range at increments_per_m), got {value}")
        if not 0 <= self.quick_stop_option <= 8:
            raise ValueError(f"quick_stop_option must be in 0..8, got {self.quick_stop_option}")
        if not 1 <= self.node_id < CLIENT_NODE_ID:
            raise ValueError(f"node_id: must be in 1..{CLIENT_NODE_ID - 1} ({CLIENT_NODE_ID} is the station), "
                             f"got {self.node_id}")  # fmt: skip
        for name in ("heartbeat_s", "station_heartbeat_timeout_s", "rpdo_deadline_s"):
            if not 1e-3 <= getattr(self, name) <= U16_MAX * 1e-3:
                raise ValueError(f"{name}: must be in [0.001, {U16_MAX * 1e-3:g}] s, got {getattr(self, name)}")
        if not self.heartbeat_loss_s > self.heartbeat_s:
            raise ValueError(f"heartbeat_loss_s: must be > heartbeat_s ({self.heartbeat_s:g} s), "
                             f"got {self.heartbeat_loss_s}")  # fmt: skip
        if not self.station_heartbeat_timeout_s > STATION_HEARTBEAT_S:
            raise ValueError(f"station_heartbeat_timeout_s: must be > the station's heartbeat period "
                             f"({STATION_HEARTBEAT_S:g} s), got {self.station_heartbeat_timeout_s}")  # fmt: skip

    def position_limit_counts(self) -> tuple[int, int]:
        """0x607D sub1, sub2 (increments): 0 / 0 when no limit is set, else the I32 range on an open side."""
        low, high = self.position_min_m, self.position_max_m
        if low is None and high is None:
            return 0, 0
        return (
            -I32_MAX - 1 if low is None else self.position_counts(low),
            I32_MAX if high is None else self.position_counts(high),
        )

    @property
    def max_force_n(self) -> float:
        """The largest force (N) the drive applies: 0x6072 max torque."""
        return self.max_torque_permille * self.rated_force_n / 1000.0

    # SI -> drive integers; the I32 saturation is written out, not called: every sample of the drive and the
    # engine takes both
    def position_counts(self, position_m: float) -> int:
        counts = round(position_m * self.increments_per_m)
        return -I32_MAX if counts < -I32_MAX else I32_MAX if counts > I32_MAX else counts

    def velocity_counts(self, velocity_mps: float) -> int:
        counts = round(velocity_mps * self.increments_per_m)
        return -I32_MAX if counts < -I32_MAX else I32_MAX if counts > I32_MAX else counts

    def force_counts(self, force_n: float) -> int:
        """The force sensor's count for force_n (N), saturated at the range of its object's type."""
        low, high = self.force_sensor.count_range
        counts = force_n / self.force_resolution_n
        return low if counts <= low else high if counts >= high else round(counts)

    def torque_permille(self, force_n: float) -> int:
        """Target torque (0x6071) for an actuator force, saturated at 0x6072 (before rounding, so that a huge
        finite force saturates too). A NaN force raises ValueError (DriveClient.send_torque sends 0 N)."""
        limit = self.max_torque_permille
        permille = force_n * 1000.0 / self.rated_force_n
        return round(-limit if permille < -limit else limit if permille > limit else permille)

    # drive integers -> SI
    def position_m(self, counts: int) -> float:
        return counts / self.increments_per_m

    def velocity_mps(self, counts: int) -> float:
        return counts / self.increments_per_m

    def force_n(self, counts: int) -> float:
        return counts * self.force_resolution_n

    def torque_n(self, permille: int) -> float:
        return permille * self.rated_force_n / 1000.0
