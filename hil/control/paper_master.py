"""Sliding mode impedance controller of the master, eqs. (11)-(15), with eqs. (24) and (25).

The target is the environment's impedance (eq. 10): M_e a + B_e v + K_e x = f_h. The sliding
variable (eq. 13)
    s = v + (B_e/M_e) x + (K_e/M_e) int x dt - (1/M_e) int f_h dt
is zero exactly when the master obeys the target impedance. The integrals are trapezoidal over the
control period.

Unknown environment (Remark 5): with `adaptation.enabled` the target follows the slave's delayed
environment estimate (`hil.control.target_adaptation`: rate-limited, kept in a safe set), with the
offset f_0 of a wall: M a + B v + K x + f_0 = f_h, i.e. f_h - f_0 in place of f_h in eqs. (13)-(15).
The integrals then accumulate with the target of the moment, and at every change of the target a
constant is added to the bracket of eq. (13) so that s does not jump. Off, the law is the paper's.

Choice on eq. (15): the extracted text has 1/M_max in front of (B_max - B_min)/2; the Lyapunov bound
(eq. 31) needs |B_hat - B_m| / M_m <= (B_max - B_min) / (2 M_min), so 1/M_min is used (as in eq. 23).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from hil.control.discrete_params import DiscreteMasterParams, check_law
from hil.control.scheme import SLAVE_AT_REST, Command, ImpedanceModel, MasterInput, SlaveSample
from hil.control.sliding import Bounds, ReachingLaw
from hil.control.target_adaptation import Target, TargetAdaptationParams, TargetAdapter
from hil.plant.world import Impedance


@dataclass(frozen=True)
class MasterControllerParams:
    """mass_bounds (kg) and damping_bounds (N s/m) of the device; target impedance (the environment's);
    eta1 > 0 (m/s^2) the reaching margin; reaching: boundary layer and fast reaching law; adaptation: the
    target following the slave's environment estimate (off by default); law: "discrete" (the default: the
    design for the sampled loop, `hil.control.paper_discrete_master`, with `discrete`) or "sampled" (this
    module's, the paper's law as written)."""

    mass_bounds: Bounds = field(default_factory=lambda: Bounds(0.1, 0.9))
    damping_bounds: Bounds = field(default_factory=lambda: Bounds(0.1, 1.1))
    target: Impedance = field(default_factory=lambda: Impedance(1.0, 10.0, 50.0))
    eta1: float = 2.0
    reaching: ReachingLaw = field(default_factory=lambda: ReachingLaw(epsilon=1.0))
    adaptation: TargetAdaptationParams = field(default_factory=TargetAdaptationParams)
    law: str = "discrete"
    discrete: DiscreteMasterParams = field(default_factory=DiscreteMasterParams)

    def __post_init__(self) -> None:
        check_law("law", self.law)
        self.discrete.check("discrete")
        self.mass_bounds.check("mass_bounds", positive=True)
        self.damping_bounds.check("damping_bounds")
        if not self.eta1 > 0:
            raise ValueError(f"eta1: must be > 0, got {self.eta1}")
        self.reaching.check("reaching")


class MasterTerms(NamedTuple):
    """The terms of one step: u_m (N) = u0 + u1; s the sliding variable (m/s); k_c the gain K_cm (m/s^2)."""

    u_n: float
    u0_n: float
    u1_n: float
    s: float
    k_c: float


class MasterController:
    """Master law, stepped once per control period dt_s (s) with the sampled x (m), v (m/s), f_h (N)."""

    def __init__(self, params: MasterControllerParams, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.params = params
        self.dt_s = dt_s
        p = params
        self.m_hat = p.mass_bounds.geometric_mean
        self.b_hat = p.damping_bounds.mean
        self._r = p.mass_bounds.ratio_sqrt
        self._damping_spread = p.damping_bounds.half_width / p.mass_bounds.min  # of eq. (15), 1/s
        self.reset()

    def reset(self) -> None:
        """Forget the integrals of eq. (13) and go back to the configured target (start of a run)."""
        self._int_x = 0.0
        self._int_f = 0.0
        self._prev: tuple[float, float] | None = None
        p = self.params
        self._adapter = TargetAdapter(p.adaptation, p.target, self.dt_s) if p.adaptation.enabled else None
        self.target = p.target if self._adapter is None else self._adapter.target.impedance
        self.target_offset_n = 0.0
        self._shift = 0.0  # added to the bracket of eq. (13) when the target changes
        self._render()

    @property
    def target_model(self) -> ImpedanceModel | None:
        """The adapted target as sent to the slave (for its eq. 22), or None with adaptation off."""
        return None if self._adapter is None else self.rendered

    def _render(self) -> None:
        """`rendered`: the impedance the master renders, the target with its offset (set when they change)."""
        t = self.target
        self.rendered = ImpedanceModel(t.mass_kg, t.damping_nspm, t.stiffness_npm, self.target_offset_n)

    def _bracket(self, x: float) -> float:
        """B x + K int x dt - int (f_h - f_0) dt of eq. (13) (N s), with the target of the moment."""
        t = self.target
        j = t.damping_nspm * x + t.stiffness_npm * self._int_x - self._int_f
        if self._adapter is not None:
            j += self._shift
        return j

    def _retarget(self, x: float, target: Target) -> None:
        """Take a new target without a jump of s: the new bracket over the new mass equals the old one's."""
        if target.impedance == self.target and target.offset_n == self.target_offset_n:
            return
        before = self._bracket(x) / self.target.mass_kg
        self.target, self.target_offset_n = target.impedance, target.offset_n
        self._shift += before * self.target.mass_kg - self._bracket(x)
        self._render()

    def sliding_variable(self, x: float, v: float, f_h: float, dt_s: float | None = None) -> float:
        """Eq. (13) at this sample, advancing the integrals over dt_s (s) since the previous sample
        (default: the control period; a real-time station passes the time actually elapsed)."""
        if self._prev is not None:
            px, pf = self._prev
            h = 0.5 * (self.dt_s if dt_s is None else dt_s)
            self._int_x += h * (x + px)
            if self._adapter is None:
                self._int_f += h * (f_h + pf)
            else:
                self._int_f += h * (f_h + pf - 2.0 * self.target_offset_n)
        self._prev = (x, f_h)
        return v + self._bracket(x) / self.target.mass_kg

    def gain(self, x: float, v: float, f_h: float) -> float:
        """K_cm of eq. (15) (with 1/M_min, see the module docstring). With an offset target the spring term
        bounds the spring force |K x + f_0| (small near a wall) rather than |K x|."""
        p = self.params
        t = self.target
        r = self._r
        if self._adapter is None:
            spring = abs(t.stiffness_npm / t.mass_kg) * (r + 1.0) * abs(x)
        else:
            spring = abs(t.stiffness_npm * x + self.target_offset_n) / t.mass_kg * (r + 1.0)
        return r * (
            p.eta1
            + (r + 1.0) * abs(f_h) / t.mass_kg
            + (self._damping_spread + abs(t.damping_nspm / t.mass_kg) * (r + 1.0))
            * abs(v)
            + spring
        )

    def equivalent(self, x: float, v: float, f_h: float) -> float:
        """u_0m of eq. (14)."""
        t = self.target
        m = self.m_hat
        f0 = self.target_offset_n
        return (m / t.mass_kg - 1.0) * f_h - m * f0 / t.mass_kg + (self.b_hat - m * t.damping_nspm / t.mass_kg) * v - (
            m * t.stiffness_npm / t.mass_kg
        ) * x

    def step(self, inp: MasterInput) -> Command:
        """One control period (the law of `hil.control.scheme.MasterLaw`)."""
        c = self.terms(inp.x_m, inp.dx_m, inp.f_h, inp.dt_s, slave=inp.slave)
        rendered = self.rendered
        return Command(c.u_n, c.s, 0.0, rendered, None if self._adapter is None else rendered)

    def terms(
        self, x: float, v: float, f_h: float, dt_s: float | None = None, *, slave: SlaveSample = SLAVE_AT_REST
    ) -> MasterTerms:
        """One control period: sampled x (m), v (m/s), f_h (N); dt_s (s) elapsed since the last step.
        The law needs only local signals; with adaptation on, the slave sample's environment estimate
        (when it has one) moves the target."""
        s = self.sliding_variable(x, v, f_h, dt_s)
        if self._adapter is not None and slave.estimate is not None:
            self._retarget(x, self._adapter.update(slave.estimate, self.dt_s if dt_s is None else dt_s))
        k = self.gain(x, v, f_h)
        u0 = self.equivalent(x, v, f_h)
        u1 = -self.m_hat * k * self.params.reaching.term(s)
        u = u0 + u1
        if not math.isfinite(u):
            raise FloatingPointError(f"master control is not finite (x={x}, v={v}, f_h={f_h})")
        return MasterTerms(u, u0, u1, s, k)
