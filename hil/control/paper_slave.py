"""Nonsingular terminal sliding mode controller of the slave, eqs. (16)-(23), with (24) and (26).

The slave tracks the delayed master: e = x_m(t-T) - x_s (eq. 17), on the surface
s = e + beta |de|^gamma sign(de) (eq. 18). Without an acceleration sensor (eq. 22) the delayed master
acceleration is taken from the target impedance the master enforces:
    a_m(t-T) = (f_h(t-T) - B_e v_m(t-T) - K_e x_m(t-T)) / M_e,
and the same estimate is used in K_cs (eq. 23). A master that adapts its target to an unknown
environment sends the target with its state; the slave then uses that (delayed, like the state, and
with its offset f_0) in place of the configured one. |de|^(1-gamma) de is computed as
sign(de) |de|^(2-gamma), which is finite at de = 0 for 1 < gamma < 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from hil.control.discrete_params import DiscreteSlaveParams, check_law
from hil.control.scheme import Command, ImpedanceModel, SlaveInput
from hil.control.sliding import Bounds, ReachingLaw
from hil.plant.world import Impedance


@dataclass(frozen=True)
class SlaveControllerParams:
    """mass_bounds (kg), damping_bounds (N s/m) of the robot; target: the impedance the master renders
    (used for the acceleration estimate of eq. 22); beta > 0, 1 < gamma < 2; eta2 > 0; reaching law; law:
    "discrete" (the default: the design for the sampled loop, `hil.control.paper_discrete_slave`, with
    `discrete`) or "sampled" (this module's, the paper's law as written)."""

    mass_bounds: Bounds = field(default_factory=lambda: Bounds(5.0, 5.0))
    damping_bounds: Bounds = field(default_factory=lambda: Bounds(1.0, 3.0))
    target: Impedance = field(default_factory=lambda: Impedance(1.0, 10.0, 50.0))
    beta: float = 10.0
    gamma: float = 1.5
    eta2: float = 2.0
    reaching: ReachingLaw = field(default_factory=lambda: ReachingLaw(epsilon=0.2))
    law: str = "discrete"
    discrete: DiscreteSlaveParams = field(default_factory=DiscreteSlaveParams)

    def __post_init__(self) -> None:
        check_law("law", self.law)
        self.discrete.check("discrete")
        self.mass_bounds.check("mass_bounds", positive=True)
        self.damping_bounds.check("damping_bounds")
        if not self.beta > 0:
            raise ValueError(f"beta: must be > 0, got {self.beta}")
        if not 1.0 < self.gamma < 2.0:
            raise ValueError(f"gamma: must be in (1, 2), got {self.gamma}")
        if not self.eta2 > 0:
            raise ValueError(f"eta2: must be > 0, got {self.eta2}")
        self.reaching.check("reaching")


class SlaveTerms(NamedTuple):
    """The terms of one step: u_s (N) = u0 + u1; s the sliding variable (m); e, de the tracking error (m, m/s);
    k_c = K_cs."""

    u_n: float
    u0_n: float
    u1_n: float
    s: float
    e: float
    de: float
    k_c: float


class SlaveController:
    """Slave law: local x_s (m), v_s (m/s), f_e (N) and the delayed master x_m, v_m, f_h."""

    def __init__(self, params: SlaveControllerParams) -> None:
        self.params = params
        self.m_hat = params.mass_bounds.geometric_mean
        self.b_hat = params.damping_bounds.mean
        self._r = params.mass_bounds.ratio_sqrt
        self._c = 1.0 / (params.beta * params.gamma)
        self._damping_spread = params.damping_bounds.half_width / params.mass_bounds.min  # of eq. (23), 1/s

    def sliding_variable(self, e: float, de: float) -> float:
        """Eq. (18)."""
        p = self.params
        return e + p.beta * math.copysign(abs(de) ** p.gamma, de)

    def master_acceleration(self, x_m: float, v_m: float, f_h: float, target: ImpedanceModel | None = None) -> float:
        """The delayed master's acceleration (m/s^2) from its target impedance (eq. 22): the configured one,
        or the adapted `target` the master rendered then (with its offset), when it sends one."""
        if target is not None and target.mass_kg > 0:
            return (
                f_h - target.offset_n - target.damping_nspm * v_m - target.stiffness_npm * x_m
            ) / target.mass_kg
        t = self.params.target
        return (f_h - t.damping_nspm * v_m - t.stiffness_npm * x_m) / t.mass_kg

    def gain(self, a_m: float, v_s: float, de: float) -> float:
        """K_cs of eq. (23)."""
        p = self.params
        r = self._r
        return r * (
            p.eta2 + (r + 1.0) * abs(a_m) + self._damping_spread * abs(v_s)
        ) + self._c * (r + 1.0) * abs(de) ** (2.0 - p.gamma)

    def step(self, inp: SlaveInput) -> Command:
        """One control period (the law of `hil.control.scheme.SlaveLaw`)."""
        m = inp.master
        c = self.terms(inp.x_s, inp.dx_s, inp.f_e, m.x_m, m.dx_m, m.f_h, master_target=m.target)
        return Command(c.u_n, c.s)

    def terms(
        self, x_s: float, v_s: float, f_e: float, x_m: float, v_m: float, f_h: float, *,
        master_target: ImpedanceModel | None = None,
    ) -> SlaveTerms:
        """One control period: local x_s (m), v_s (m/s), f_e (N), the delayed master's x_m, v_m, f_h (the
        master's wave is not used)."""
        p = self.params
        e = x_m - x_s
        de = v_m - v_s
        s = self.sliding_variable(e, de)
        a_m = self.master_acceleration(x_m, v_m, f_h, master_target)
        u0 = self.m_hat * (self._c * math.copysign(abs(de) ** (2.0 - p.gamma), de) + a_m) + self.b_hat * v_s + f_e
        k = self.gain(a_m, v_s, de)
        u1 = self.m_hat * k * p.reaching.term(s)
        u = u0 + u1
        if not math.isfinite(u):
            raise FloatingPointError(f"slave control is not finite (e={e}, de={de})")
        return SlaveTerms(u, u0, u1, s, e, de, k)
