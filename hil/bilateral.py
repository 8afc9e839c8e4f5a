"""What each side of a bilateral controller receives from the other side, T late.

The slave's controller gets the master's state (x_m, dx_m, f_h) and the master's controller gets the
slave's state (x_s, dx_s, f_e), each as the newest one that has arrived over the channel (offline: a
delay line of round(T / dt) periods; real time: the newest message over Zenoh). `wave` carries the
wave variable of the wave-variable scheme (forward u_m from the master, backward v_s from the slave,
in sqrt(W) = sqrt(N m/s)); it is 0 for the other schemes. Before anything has arrived, a side sees
the other side at rest (all zeros).

Controller interface (every master and slave controller implements it):
    master.step(x_m, dx_m, f_h, dt_s=None, *, slave: SlaveSample = SLAVE_AT_REST) -> command
    slave.step(x_s, dx_s, f_e, x_m, dx_m, f_h, *, wave: float = 0.0) -> command
where the slave's (x_m, dx_m, f_h, wave) are the delayed master sample's fields, and a command has
`u_n` (actuator force, N), `s` (the controller's sliding or error variable, for the record) and `wave`
(the wave variable to send, 0 when the scheme has none).
"""

from __future__ import annotations

from dataclasses import dataclass

CONTROLLERS = ("paper", "pp", "pf", "wave")
"""The bilateral schemes: the paper's (sliding mode impedance master, terminal sliding mode slave),
position-position PD, position-force (direct force reflection), wave variables (Niemeyer-Slotine)."""


def check_controller(name: str, field: str = "controller") -> str:
    """`name` if it is one of CONTROLLERS, else ValueError naming `field`."""
    if name not in CONTROLLERS:
        raise ValueError(f"{field}: must be one of {', '.join(CONTROLLERS)}, got {name!r}")
    return name


@dataclass(frozen=True, slots=True)
class BilateralCommand:
    """What a baseline controller commands: u_n (N), s its position error (m), wave the wave variable to
    send (sqrt(W); 0 when the scheme has none)."""

    u_n: float
    s: float
    wave: float = 0.0


@dataclass(frozen=True, slots=True)
class ImpedanceModel:
    """f = M a + B v + K x + f_0: mass_kg (kg), damping_nspm (N s/m), stiffness_npm (N/m), offset_n f_0 (N;
    -K x_w for a spring engaged from x_w). The slave's environment estimate and the master's target."""

    mass_kg: float
    damping_nspm: float
    stiffness_npm: float
    offset_n: float = 0.0


@dataclass(frozen=True, slots=True)
class SlaveSample:
    """The slave's state as the master receives it: x_s (m), dx_s (m/s), f_e (N), wave v_s (sqrt(W)), and
    the slave's environment estimate when it runs one (None otherwise)."""

    x_s: float = 0.0
    dx_s: float = 0.0
    f_e: float = 0.0
    wave: float = 0.0
    estimate: ImpedanceModel | None = None


@dataclass(frozen=True, slots=True)
class MasterSample:
    """The master's state as the slave receives it: x_m (m), dx_m (m/s), f_h (N), wave u_m (sqrt(W)), and the
    target impedance the master renders when it adapts it (None: the configured one)."""

    x_m: float = 0.0
    dx_m: float = 0.0
    f_h: float = 0.0
    wave: float = 0.0
    target: ImpedanceModel | None = None


SLAVE_AT_REST = SlaveSample()
MASTER_AT_REST = MasterSample()
