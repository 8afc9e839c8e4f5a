"""Plant models shared by the drive emulator and the offline engine.

A *world* is everything physical behind one servo drive: the device's mechanics and whatever it
touches (the operator's hand on the master, the environment on the slave). The drive applies an
actuator force u (N), the world advances in time, and the drive samples position (m), velocity
(m/s) and the force sensor (N).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol


class WorldSample(NamedTuple):
    """What the drive's sensors see at one instant (SI units)."""

    time_s: float
    position_m: float
    velocity_mps: float
    force_n: float


class World(Protocol):
    """The physics behind one drive axis."""

    @property
    def time_s(self) -> float: ...

    def advance(self, actuator_force_n: float, dt_s: float) -> None:
        """Advance by dt_s (s) with the actuator force held at actuator_force_n (N)."""

    def sense(self) -> WorldSample:
        """Sample the sensors now, with the actuator force of the last advance still applied."""


def _expm2(a: tuple[float, float, float, float], dt: float) -> tuple[float, ...]:
    """exp(A dt) and int_0^dt exp(A s) ds for a 2x2 A, by scaling and squaring a Taylor series.

    Returns (phi00, phi01, phi10, phi11, gam00, gam01, gam10, gam11).
    """
    a00, a01, a10, a11 = (v * dt for v in a)
    norm = max(abs(a00) + abs(a01), abs(a10) + abs(a11))
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    scale = 2.0**-squarings
    m = (a00 * scale, a01 * scale, a10 * scale, a11 * scale)
    h = dt * scale
    # phi = sum m^n / n!,  gam = h * sum m^n / (n+1)!
    phi = [1.0, 0.0, 0.0, 1.0]
    gam = [h, 0.0, 0.0, h]
    term = [1.0, 0.0, 0.0, 1.0]
    for n in range(1, 20):
        term = [
            (term[0] * m[0] + term[1] * m[2]) / n,
            (term[0] * m[1] + term[1] * m[3]) / n,
            (term[2] * m[0] + term[3] * m[2]) / n,
            (term[2] * m[1] + term[3] * m[3]) / n,
        ]
        phi = [p + t for p, t in zip(phi, term, strict=True)]
        gam = [g + h * t / (n + 1) for g, t in zip(gam, term, strict=True)]
    for _ in range(squarings):
        # gam(2h) = gam(h) + phi(h) gam(h);  phi(2h) = phi(h)^2
        gam = [
            gam[0] + phi[0] * gam[0] + phi[1] * gam[2],
            gam[1] + phi[0] * gam[1] + phi[1] * gam[3],
            gam[2] + phi[2] * gam[0] + phi[3] * gam[2],
            gam[3] + phi[2] * gam[1] + phi[3] * gam[3],
        ]
        phi = [
            phi[0] * phi[0] + phi[1] * phi[2],
            phi[0] * phi[1] + phi[1] * phi[3],
            phi[2] * phi[0] + phi[3] * phi[2],
            phi[2] * phi[1] + phi[3] * phi[3],
        ]
    return (*phi, *gam)


def _zoh_closed_form(k: float, c: float, dt: float) -> tuple[float, ...] | None:
    """exp(A dt) and int_0^dt exp(A s) ds e2 for A = [[0, 1], [-k, -c]], by Putzer's formula.

    Returns (phi00, phi01, phi10, phi11, gam0, gam1), or None when the two eigenvalues are too close
    for the formula to be accurate (then the series is used).
    """
    disc = cmath.sqrt(c * c - 4.0 * k)
    l1, l2 = 0.5 * (-c + disc), 0.5 * (-c - disc)
    d = l1 - l2
    if abs(d) * dt < 1e-4:
        return None
    e1, e2 = cmath.exp(l1 * dt), cmath.exp(l2 * dt)
    f0 = (l1 * e2 - l2 * e1) / d  # exp(A dt) = f0 I + f1 A
    f1 = (e1 - e2) / d

    def integral(lam: complex, e: complex) -> complex:  # int_0^dt exp(lam s) ds
        x = lam * dt
        if abs(x) < 1e-3:  # (e^x - 1) / lam without cancellation
            return dt * (1.0 + x / 2.0 + x * x / 6.0 + x * x * x / 24.0 + x * x * x * x / 120.0)
        return (e - 1.0) / lam

    i1, i2 = integral(l1, e1), integral(l2, e2)
    g0 = (l1 * i2 - l2 * i1) / d  # int exp(A s) ds = g0 I + g1 A
    g1 = (i1 - i2) / d
    phi = (f0, f1, -k * f1, f0 - c * f1)
    gam = (g1, g0 - c * g1)  # (g0 I + g1 A) (0, 1)
    return tuple(v.real for v in (*phi, *gam))


def zoh_discretisation(mass_kg: float, damping_nspm: float, stiffness_npm: float, dt_s: float) -> tuple[float, ...]:
    """Exact zero-order-hold step of M a + B v + K x = F over dt_s (s): (p00, p01, p10, p11, b0, b1) with
    (x, v) <- ((p00 x + p01 v + b0 F), (p10 x + p11 v + b1 F))."""
    k, c, m = stiffness_npm / mass_kg, damping_nspm / mass_kg, mass_kg
    closed = _zoh_closed_form(k, c, dt_s)
    if closed is None:
        p00, p01, p10, p11, _g00, g01, _g10, g11 = _expm2((0.0, 1.0, -k, -c), dt_s)
        closed = (p00, p01, p10, p11, g01, g11)
    # input matrix is (0, 1/M)
    return (*closed[:4], closed[4] / m, closed[5] / m)


class MassSpringDamper:
    """M a + B v + K x = F with F held over each step; integrated exactly (zero-order hold).

    mass_kg > 0, damping_nspm >= 0 (N s/m), stiffness_npm >= 0 (N/m).
    """

    def __init__(
        self,
        mass_kg: float,
        damping_nspm: float,
        stiffness_npm: float = 0.0,
        position_m: float = 0.0,
        velocity_mps: float = 0.0,
    ) -> None:
        if not mass_kg > 0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        self.mass_kg = mass_kg
        self.damping_nspm = damping_nspm
        self.stiffness_npm = stiffness_npm
        self.position_m = position_m
        self.velocity_mps = velocity_mps
        self._cache: dict[float, tuple[float, ...]] = {}

    def acceleration(self, force_n: float) -> float:
        """Acceleration (m/s^2) under force_n now."""
        return (
            force_n - self.damping_nspm * self.velocity_mps - self.stiffness_npm * self.position_m
        ) / self.mass_kg

    def _discretisation(self, dt_s: float) -> tuple[float, ...]:
        d = self._cache.get(dt_s)
        if d is None:
            d = zoh_discretisation(self.mass_kg, self.damping_nspm, self.stiffness_npm, dt_s)
            if len(self._cache) > 64:  # real-time drives advance by ever-different steps
                self._cache.clear()
            self._cache[dt_s] = d
        return d

    def advance(self, force_n: float, dt_s: float) -> None:
        """Advance by dt_s (s) with force_n (N) held."""
        p00, p01, p10, p11, b0, b1 = self._discretisation(dt_s)
        x, v = self.position_m, self.velocity_mps
        self.position_m = p00 * x + p01 * v + b0 * force_n
        self.velocity_mps = p10 * x + p11 * v + b1 * force_n


class CoupledBody:
    """Two impedances moving as one body (a device held by a hand, a robot pressed on an environment):
    the base of a World. Subclasses say what external force acts (`external_force_n`) and what the
    force sensor reads (`sense`)."""

    def __init__(self, first: Impedance, second: Impedance) -> None:
        self.body = MassSpringDamper(
            first.mass_kg + second.mass_kg,
            first.damping_nspm + second.damping_nspm,
            first.stiffness_npm + second.stiffness_npm,
        )
        self._time_s = 0.0
        self.actuator_n = 0.0  # the actuator force of the last advance, still applied

    @property
    def time_s(self) -> float:
        return self._time_s

    def external_force_n(self, t_s: float) -> float:
        """External force (N) on the body at t_s (s), besides the actuator's."""
        return 0.0

    def advance(self, actuator_force_n: float, dt_s: float) -> None:
        """Advance dt_s (s); the external force is taken at the step's midpoint and held over it."""
        self.actuator_n = actuator_force_n
        self.body.advance(actuator_force_n + self.external_force_n(self._time_s + 0.5 * dt_s), dt_s)
        self._time_s += dt_s

    def acceleration(self) -> float:
        """The body's acceleration (m/s^2) now."""
        return self.body.acceleration(self.actuator_n + self.external_force_n(self._time_s))


@dataclass(frozen=True)
class Impedance:
    """A mass-damper-spring impedance: mass_kg (kg), damping_nspm (N s/m), stiffness_npm (N/m)."""

    mass_kg: float
    damping_nspm: float
    stiffness_npm: float = 0.0

    def __post_init__(self) -> None:
        if not self.mass_kg > 0:
            raise ValueError(f"mass_kg must be > 0, got {self.mass_kg}")
        if self.damping_nspm < 0:
            raise ValueError(f"damping_nspm must be >= 0, got {self.damping_nspm}")
        if self.stiffness_npm < 0:
            raise ValueError(f"stiffness_npm must be >= 0, got {self.stiffness_npm}")
