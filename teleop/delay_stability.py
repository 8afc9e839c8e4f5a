"""Linear analysis of the 1-DOF bilateral loop with delay: the critical delay of a baseline controller.

The plants are the worlds' coupled bodies (docs/architecture.md, "Plants"; hil/plant/device_hand.py,
hil/plant/robot_environment.py): the master device with the hand, A_m(s) = (M_m + M_h) s^2 + (B_m + B_h) s + K_h,
and the slave robot with the environment, A_s(s) = (M_s + M_e) s^2 + (B_s + B_e) s + K_e, the force
sensor reading f_e = Z_e(s) x_s with Z_e(s) = M_e s^2 + B_e s + K_e. With PD laws C(s) = K_d s + K_p
and the one-way delay T in each direction, the characteristic equation is 1 + L0(s) e^{-2 s T} = 0 with

    position-position:   L0 = -C_m C_s / ((A_m + C_m) (A_s + C_s))
    position-force:      L0 = k_f Z_e C_s / (A_m (A_s + C_s))

(the slave tracks x_m(t - T) with C_s; the pf master applies -k_f f_e(t - T)). A sampled loop adds
`extra_delay_s` to the round trip (each station holds its torque one period after sampling, plus the
zero-order hold's half period: about 3 periods in all).

If the loop is stable at T = 0, it stays stable until a root crosses the imaginary axis, at a frequency
w where |L0(jw)| = 1 and the phase of L0(jw) e^{-2jwT} is -180 deg: the critical one-way delay is the
smallest T = ((arg L0(jw) + pi) mod 2 pi) / (2 w) - extra/2 over those crossover frequencies. With
|L0(jw)| < 1 at every w the loop is stable at any delay (small-gain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from hil.control.pd import PDGains
from hil.plant.world import Impedance
from teleop.scenario import Scenario


@dataclass(frozen=True)
class Loop:
    """L0(s) = num(s) / den(s), coefficients in increasing powers of s."""

    num: np.ndarray
    den: np.ndarray

    def at(self, w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, dtype=float)
        return P.polyval(s, self.num) / P.polyval(s, self.den)

    def stable_without_delay(self) -> bool:
        """All roots of den + num (1 + L0 = 0 at T = 0) in the open left half plane."""
        return bool(np.all(np.roots(P.polyadd(self.den, self.num)[::-1]).real < 0))


@dataclass(frozen=True)
class CriticalDelay:
    """critical_delay_s: the one-way delay T (s) at which the loop loses stability (inf: never);
    crossover_rad_s: the frequency of the crossing (rad/s; nan if none); stable_at_zero: stable at T = 0."""

    critical_delay_s: float
    crossover_rad_s: float
    stable_at_zero: bool


def _impedance_poly(z: Impedance) -> np.ndarray:
    return np.array([z.stiffness_npm, z.damping_nspm, z.mass_kg])


def _pd_poly(g: PDGains) -> np.ndarray:
    return np.array([g.kp_npm, g.kd_nspm])


def _plants(device: Impedance, hand: Impedance, robot: Impedance, env: Impedance) -> tuple[np.ndarray, np.ndarray]:
    return P.polyadd(_impedance_poly(device), _impedance_poly(hand)), P.polyadd(
        _impedance_poly(robot), _impedance_poly(env)
    )


def position_force_loop(
    device: Impedance, hand: Impedance, robot: Impedance, env: Impedance, slave_pd: PDGains, force_gain: float
) -> Loop:
    """L0 of direct force reflection (pf)."""
    a_m, a_s = _plants(device, hand, robot, env)
    c_s = _pd_poly(slave_pd)
    num = force_gain * P.polymul(_impedance_poly(env), c_s)
    return Loop(num, P.polymul(a_m, P.polyadd(a_s, c_s)))


def position_position_loop(
    device: Impedance, hand: Impedance, robot: Impedance, env: Impedance, master_pd: PDGains, slave_pd: PDGains
) -> Loop:
    """L0 of position-position PD control (pp)."""
    a_m, a_s = _plants(device, hand, robot, env)
    c_m, c_s = _pd_poly(master_pd), _pd_poly(slave_pd)
    return Loop(-P.polymul(c_m, c_s), P.polymul(P.polyadd(a_m, c_m), P.polyadd(a_s, c_s)))


_CACHE: dict[tuple[bytes, bytes, float, float], CriticalDelay] = {}
_CACHE_SIZE = 256


def critical_delay(loop: Loop, extra_delay_s: float = 0.0, w_max_rad_s: float = 1e5) -> CriticalDelay:
    """The smallest one-way delay T >= 0 (s) at which 1 + L0(s) e^{-s (2T + extra_delay_s)} has a root on
    the imaginary axis; 0 if the loop is unstable without delay, inf if |L0| < 1 everywhere. Remembered
    for the last loops asked (a sweep over the delay asks for the same loop in every case)."""
    num, den = np.asarray(loop.num, dtype=float), np.asarray(loop.den, dtype=float)
    key = (num.tobytes(), den.tobytes(), float(extra_delay_s), float(w_max_rad_s))
    found = _CACHE.get(key)
    if found is None:
        found = _critical_delay(loop, extra_delay_s, w_max_rad_s)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.clear()
        _CACHE[key] = found
    return found


def _critical_delay(loop: Loop, extra_delay_s: float, w_max_rad_s: float) -> CriticalDelay:
    if not loop.stable_without_delay():
        return CriticalDelay(0.0, math.nan, False)
    w = np.logspace(-4, math.log10(w_max_rad_s), 20_001)
    excess = np.abs(loop.at(w)) - 1.0
    crossings = np.nonzero(np.sign(excess[:-1]) != np.sign(excess[1:]))[0]
    best = (math.inf, math.nan)
    for i in crossings:
        lo, hi = w[i], w[i + 1]
        f_lo = excess[i]
        for _ in range(60):  # bisection on |L0(jw)| = 1
            mid = 0.5 * (lo + hi)
            f_mid = abs(loop.at(np.array([mid]))[0]) - 1.0
            if (f_mid > 0) == (f_lo > 0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        wc = float(0.5 * (lo + hi))
        phase = float(np.angle(loop.at(np.array([wc]))[0]))
        round_trip = ((phase + math.pi) % (2 * math.pi)) / wc  # 2T + extra
        while round_trip < extra_delay_s:  # the sampling delay alone would already pass this crossing
            round_trip += 2 * math.pi / wc
        t = 0.5 * (round_trip - extra_delay_s)
        if t < best[0]:
            best = (t, wc)
    return CriticalDelay(best[0], best[1], True)


def sampling_delay_s(control_period_s: float) -> float:
    """Round-trip delay a sampled loop adds to 2T: per station one period of actuation delay plus half a
    period of zero-order hold."""
    return 3.0 * control_period_s


def scenario_loop(sc: Scenario) -> Loop | None:
    """L0 of a scenario's scheme with its plants and gains (None for the schemes this analysis does not
    cover: the paper's nonlinear laws, and wave variables, passive at any delay)."""
    plants = (sc.master_device, sc.hand, sc.slave_robot, sc.environment)
    p = sc.params
    if sc.controller == "pf":
        return position_force_loop(*plants, p.slave_pd, p.force_gain)
    if sc.controller == "pp":
        return position_position_loop(*plants, p.master_pd, p.slave_pd)
    return None


def linear_stability_metrics(sc: Scenario) -> dict[str, float | bool]:
    """For pp and pf: the predicted one-way critical delay (ms) of the sampled loop and whether the
    scenario's delay is below it (empty for the other schemes, and for the paper's timing)."""
    loop = scenario_loop(sc)
    if loop is None or sc.paper:
        return {}
    c = critical_delay(loop, sampling_delay_s(sc.control_period_s))
    stable = sc.delay_ms * 1e-3 < c.critical_delay_s
    return {"linear_critical_delay_ms": float(c.critical_delay_s * 1e3), "linear_stable": bool(stable)}
