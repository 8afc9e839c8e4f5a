"""Batched laws: the built-in schemes' master and slave laws stepped on many cases at once (numpy arrays).

The offline engine's lockstep runner (`teleop.batch_engine`) steps N cases of one scheme together; each
law here takes one array of N values per input and returns one per output. Each reproduces its scalar
law (`hil.control.paper_master`, `paper_slave`, `position_position`, `force_reflection`, `pd_tracking`,
`wave_master`, `wave_slave`) operation for operation: the same float operations in the same order (numpy
evaluates `a * b + c` as Python does, without fused multiply-adds), constants that the scalar law computes
from its parameters alone computed once per case by the same expressions, and `np.power` with an array
exponent (its scalar-exponent fast paths, e.g. 0.5 -> sqrt, round differently from Python's `**`). So a
case's batched trace is the scalar engine's, bit for bit on this machine.

Only the laws' constant-period form is batched: every step takes the control period (no overruns, as in
the engine), and neither the paper's target adaptation nor a master target sent to the slave (`supports`
is False with adaptation on). The paper's laws come in both forms, `law = "discrete"` (the default) and `"sampled"`
(`hil.control.paper_discrete_master`, `paper_discrete_slave`); a scheme's `group(params)`
splits its cases into lockstep groups that share a form (the paper's: the master's and the slave's law),
and its make_master / make_slave pick the form of the group. With the constant period the discrete laws'
overrun handling (a step longer than the period widens the layer) never applies: their dt_s is the
period. A law that raises on a non-finite command (the paper's) returns it instead: the runner hands
every case whose trace goes non-finite to the scalar engine.

Schemes register a `BatchedScheme` under their name in `BATCHED` (`register`); `get(name)` is None for a
scheme without one (the runner then uses the scalar engine).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from hil.control.discrete_params import robust_contraction
from hil.control.sliding import ReachingLaw

Array = np.ndarray


class MasterArrays(NamedTuple):
    """The newest master samples as the slaves receive them: x_m (m), dx_m (m/s), f_h (N), wave (sqrt(W))."""

    x_m: Array
    dx_m: Array
    f_h: Array
    wave: Array


class SlaveArrays(NamedTuple):
    """The newest slave samples as the masters receive them: x_s (m), dx_s (m/s), f_e (N), wave (sqrt(W))."""

    x_s: Array
    dx_s: Array
    f_e: Array
    wave: Array


class BatchCommand(NamedTuple):
    """The laws' commands: u_n (N, before the clamp), s (the law's error variable), wave (sqrt(W))."""

    u_n: Array
    s: Array
    wave: Array


class BatchMasterLaw(Protocol):
    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        """One control period of every case's master."""


class BatchSlaveLaw(Protocol):
    def step(self, x_s: Array, dx_s: Array, f_e: Array, master: MasterArrays) -> BatchCommand:
        """One control period of every case's slave."""


def _true(_params: Any) -> bool:
    return True


def _one_group(_params: Any) -> Hashable:
    return None


@dataclass(frozen=True)
class BatchedScheme:
    """The batched laws of scheme `name`: make_master / make_slave(params of each case, period_s) -> a law
    stepped every period_s (s); supports(params): whether one case's parameters are batched (else the scalar
    engine runs it); waves: the laws send
    wave variables (False: their wave is always 0 and the runner does not carry it); group(params): the
    part of a case's parameters that all cases of one lockstep group share (the laws' form)."""

    name: str
    make_master: Callable[[Sequence[Any], float], BatchMasterLaw]
    make_slave: Callable[[Sequence[Any], float], BatchSlaveLaw]
    supports: Callable[[Any], bool] = _true
    waves: bool = False
    group: Callable[[Any], Hashable] = _one_group


BATCHED: dict[str, BatchedScheme] = {}


def register(batched: BatchedScheme) -> None:
    """Make `batched` the batched laws of its scheme."""
    BATCHED[batched.name] = batched


def get(name: str) -> BatchedScheme | None:
    """The batched laws of scheme `name`, or None."""
    return BATCHED.get(name)


def _arr(values: Sequence[float]) -> Array:
    return np.array(values, dtype=np.float64)


class BatchReaching:
    """`hil.control.sliding.ReachingLaw.term` of each case."""

    def __init__(self, laws: Sequence[ReachingLaw]) -> None:
        self.epsilon = _arr([r.epsilon for r in laws])
        self.boundary = np.array([r.boundary_layer for r in laws], dtype=bool)
        self.all_boundary = bool(self.boundary.all())
        self.fast = np.array([r.fast for r in laws], dtype=bool)
        self.any_fast = bool(self.fast.any())
        self.k1 = _arr([r.k1 for r in laws])
        self.k2 = _arr([r.k2 for r in laws])
        self.rho = _arr([r.rho for r in laws])  # an array exponent: np.power's exact path

    def switch(self, s: Array) -> Array:
        """`ReachingLaw.switch`: sat(s / epsilon), or sign(s) without the boundary layer."""
        v = s / self.epsilon
        w = np.minimum(np.maximum(v, -1.0), 1.0)  # sat(v), NaN passing as in the scalar law
        if not self.all_boundary:
            sign = np.where(s > 0, 1.0, np.where(s < 0, -1.0, 0.0))
            w = np.where(self.boundary, w, sign)
        return w

    def fast_terms(self, s: Array) -> Array:
        """k1 |s|^rho sign(s) + k2 s of eq. (25) (for every case: `fast` says where it is added)."""
        return np.copysign(self.k1 * np.power(np.abs(s), self.rho), s) + self.k2 * s

    def term(self, s: Array) -> Array:
        w = self.switch(s)
        if self.any_fast:
            w = np.where(self.fast, w + self.fast_terms(s), w)
        return w

    def term_minus_switch(self, s: Array) -> Array:
        """`term(s) - switch(s)` as the scalar discrete laws evaluate it: (w + fast terms) - w (not the fast
        terms themselves: the sum rounds); only meaningful where `fast`."""
        w = self.switch(s)
        return (w + self.fast_terms(s)) - w


class PaperMasterBatch:
    """`hil.control.paper_master.MasterController` (adaptation off) of each case."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        ps = [p.master for p in params]
        self.h = 0.5 * period_s
        self.M = _arr([p.target.mass_kg for p in ps])
        self.B = _arr([p.target.damping_nspm for p in ps])
        self.K = _arr([p.target.stiffness_npm for p in ps])
        m_hat = [p.mass_bounds.geometric_mean for p in ps]
        b_hat = [p.damping_bounds.mean for p in ps]
        r = [p.mass_bounds.ratio_sqrt for p in ps]
        t = [p.target for p in ps]
        self.r = _arr(r)
        self.r1 = _arr([ri + 1.0 for ri in r])
        self.eta1 = _arr([p.eta1 for p in ps])
        # the parenthesised constants of gain() and equivalent(), as the scalar law evaluates them
        self.c_v = _arr([
            p.damping_bounds.half_width / p.mass_bounds.min + abs(ti.damping_nspm / ti.mass_kg) * (ri + 1.0)
            for p, ti, ri in zip(ps, t, r, strict=True)
        ])  # fmt: skip
        self.c_spring = _arr([abs(ti.stiffness_npm / ti.mass_kg) * (ri + 1.0) for ti, ri in zip(t, r, strict=True)])
        self.e_f = _arr([m / ti.mass_kg - 1.0 for m, ti in zip(m_hat, t, strict=True)])
        self.e_v = _arr([bh - m * ti.damping_nspm / ti.mass_kg for m, bh, ti in zip(m_hat, b_hat, t, strict=True)])
        self.e_x = _arr([m * ti.stiffness_npm / ti.mass_kg for m, ti in zip(m_hat, t, strict=True)])
        self.neg_m = _arr([-m for m in m_hat])
        self.reaching = BatchReaching([p.reaching for p in ps])
        n = len(ps)
        self.int_x = np.zeros(n)
        self.int_f = np.zeros(n)
        self._zero = np.zeros(n)  # no wave
        self._prev: tuple[Array, Array] | None = None

    def terms(self, x: Array, v: Array, f_h: Array) -> tuple[Array, Array, Array]:
        """s (eq. 13, advancing the integrals), K_cm (eq. 15) and u_0m (eq. 14) of this period."""
        if self._prev is not None:
            px, pf = self._prev
            self.int_x = self.int_x + self.h * (x + px)
            self.int_f = self.int_f + self.h * (f_h + pf)
        self._prev = (x, f_h)
        s = v + (self.B * x + self.K * self.int_x - self.int_f) / self.M
        r = self.r
        spring = self.c_spring * np.abs(x)
        k = r * (self.eta1 + self.r1 * np.abs(f_h) / self.M + self.c_v * np.abs(v) + spring)
        # the scalar law subtracts m f_0 / M here, +0.0 without an adapter: x - 0.0 is x exactly (also -0.0, NaN)
        u0 = self.e_f * f_h + self.e_v * v - self.e_x * x
        return s, k, u0

    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        s, k, u0 = self.terms(x_m, dx_m, f_h)
        u1 = self.neg_m * k * self.reaching.term(s)
        return BatchCommand(u0 + u1, s, self._zero)


class PaperDiscreteMasterBatch(PaperMasterBatch):
    """`hil.control.paper_discrete_master.DiscreteMasterController` (adaptation off) of each case, stepped with
    dt_s the period: the prediction by the reaching force in flight (delay_periods 0 or 1, per case) and the
    discrete reaching law with its sum inside the layer."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        super().__init__(params, period_s)
        ps = [p.master for p in params]
        contraction = [
            p.discrete.contraction or robust_contraction(p.mass_bounds.ratio_sqrt, p.discrete.delay_periods,
                                                         p.discrete.margin)
            for p in ps
        ]  # fmt: skip
        self.dt = period_s
        self.m_hat = _arr([p.mass_bounds.geometric_mean for p in ps])
        self.contraction = _arr(contraction)
        self.integral = _arr([p.discrete.integral * c for p, c in zip(ps, contraction, strict=True)])
        self.delayed = np.array([p.discrete.delay_periods > 0 for p in ps], dtype=bool)
        self.any_delayed = bool(self.delayed.any())
        n = len(ps)
        self.flying = np.zeros(n)  # the reaching force in flight (N), as the scalar law sums it
        self.last = np.zeros(n)  # the newest u_1 in flight (N)
        self.sum_s = np.zeros(n)  # sum of s^ inside the layer (m/s)
        self._started = False

    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        s, k, u0 = self.terms(x_m, dx_m, f_h)
        s_hat = s + self.dt * self.flying / self.m_hat
        law = self.reaching
        bound = np.where(law.fast, k * (1.0 + np.abs(law.term_minus_switch(s_hat))), k) if law.any_fast else k
        linear = (self.contraction * s_hat + self.integral * (self.sum_s + s_hat)) / self.dt
        inside = np.abs(linear) < bound  # inside the layer: integrate (outside, and for NaN, held)
        self.sum_s = np.where(inside, self.sum_s + s_hat, self.sum_s)
        u1 = np.where(inside, self.neg_m * linear, self.neg_m * np.copysign(bound, linear))
        if self.any_delayed:  # the deque of one: minus the force leaving it (from the second step), plus u_1
            flying = (self.flying - self.last if self._started else self.flying) + u1
            self.flying = np.where(self.delayed, flying, self.flying)
            self.last = u1
        self._started = True
        return BatchCommand(u0 + u1, s, self._zero)


class PaperSlaveBatch:
    """`hil.control.paper_slave.SlaveController` of each case (the configured target: no adapted one sent)."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        ps = [p.slave for p in params]
        m_hat = [p.mass_bounds.geometric_mean for p in ps]
        r = [p.mass_bounds.ratio_sqrt for p in ps]
        c = [1.0 / (p.beta * p.gamma) for p in ps]
        self.m_hat = _arr(m_hat)
        self.b_hat = _arr([p.damping_bounds.mean for p in ps])
        self.r = _arr(r)
        self.r1 = _arr([ri + 1.0 for ri in r])
        self.c = _arr(c)
        self.c_r1 = _arr([ci * (ri + 1.0) for ci, ri in zip(c, r, strict=True)])
        self.beta = _arr([p.beta for p in ps])
        self.gamma = _arr([p.gamma for p in ps])
        self.gamma2 = _arr([2.0 - p.gamma for p in ps])
        self.eta2 = _arr([p.eta2 for p in ps])
        self.c_vs = _arr([p.damping_bounds.half_width / p.mass_bounds.min for p in ps])
        self.M = _arr([p.target.mass_kg for p in ps])
        self.B = _arr([p.target.damping_nspm for p in ps])
        self.K = _arr([p.target.stiffness_npm for p in ps])
        self.reaching = BatchReaching([p.reaching for p in ps])
        self._zero = np.zeros(len(ps))  # no wave

    def step(self, x_s: Array, dx_s: Array, f_e: Array, master: MasterArrays) -> BatchCommand:
        x_m, v_m, f_h = master.x_m, master.dx_m, master.f_h
        e = x_m - x_s
        de = v_m - dx_s
        ade = np.abs(de)
        s = e + self.beta * np.copysign(np.power(ade, self.gamma), de)
        a_m = (f_h - self.B * v_m - self.K * x_m) / self.M
        p2 = np.power(ade, self.gamma2)
        u0 = self.m_hat * (self.c * np.copysign(p2, de) + a_m) + self.b_hat * dx_s + f_e
        k = self.r * (self.eta2 + self.r1 * np.abs(a_m) + self.c_vs * np.abs(dx_s)) + self.c_r1 * p2
        u1 = self.m_hat * k * self.reaching.term(s)
        return BatchCommand(u0 + u1, s, self._zero)


class PaperDiscreteSlaveBatch(PaperSlaveBatch):
    """`hil.control.paper_discrete_slave.DiscreteSlaveController` of each case (the configured target), stepped
    with dt_s the period: the master's acceleration led from its last two samples, the prediction over
    delay_periods (0 or 1, per case) with the law's own previous command in flight, and the layer from the
    period."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        super().__init__(params, period_s)
        ps = [p.slave for p in params]
        ds = [p.discrete for p in ps]
        self.lead_s = _arr([d.delay_periods * period_s for d in ds])
        self.delayed = np.array([d.delay_periods * period_s > 0.0 for d in ds], dtype=bool)
        self.any_delayed = bool(self.delayed.any())
        self.eps_position = _arr([period_s * period_s / (d.bandwidth * d.bandwidth) for d in ds])
        self.eps_velocity = _arr([p.beta * p.gamma * period_s / d.velocity_gain for p, d in zip(ps, ds, strict=True)])
        self.gamma1 = _arr([p.gamma - 1.0 for p in ps])  # an array exponent: np.power's exact path
        self.acc_lead = _arr([d.acceleration_lead for d in ds])
        n = len(ps)
        self.u_flight = np.zeros(n)  # the previous command (N), in flight; 0 before the first
        self.a_m_prev = np.zeros(n)
        self._started = False

    def step(self, x_s: Array, dx_s: Array, f_e: Array, master: MasterArrays) -> BatchCommand:
        x_m, v_m, f_h = master.x_m, master.dx_m, master.f_h
        v_s = dx_s
        a_m = (f_h - self.B * v_m - self.K * x_m) / self.M
        a_now = a_m
        if self._started:
            a_m = a_m + self.acc_lead * (a_m - self.a_m_prev)
        self.a_m_prev = a_now
        self._started = True
        if self.any_delayed:
            h = self.lead_s
            a_s = (self.u_flight - f_e - self.b_hat * v_s) / self.m_hat
            d = self.delayed
            x_m, v_m = np.where(d, x_m + h * (v_m + 0.5 * h * a_m), x_m), np.where(d, v_m + h * a_m, v_m)
            x_s, v_s = np.where(d, x_s + h * (v_s + 0.5 * h * a_s), x_s), np.where(d, v_s + h * a_s, v_s)
        e = x_m - x_s
        de = v_m - v_s
        ade = np.abs(de)
        s = e + self.beta * np.copysign(np.power(ade, self.gamma), de)
        p2 = np.power(ade, self.gamma2)
        u0 = self.m_hat * (self.c * np.copysign(p2, de) + a_m) + self.b_hat * v_s + f_e
        k = self.r * (self.eta2 + self.r1 * np.abs(a_m) + self.c_vs * np.abs(v_s)) + self.c_r1 * p2
        velocity = self.eps_velocity * np.power(ade, self.gamma1)
        eps = k * np.where(velocity > self.eps_position, velocity, self.eps_position)  # Python's max(a, b)
        w = np.minimum(np.maximum(s / eps, -1.0), 1.0)  # NaN passing as in the scalar law
        law = self.reaching
        if law.any_fast:
            w = np.where(law.fast, w + law.term_minus_switch(s), w)
        u = u0 + self.m_hat * k * w
        self.u_flight = u
        return BatchCommand(u, s, self._zero)


class PDGainsBatch:
    """`hil.control.pd.PDGains.force_n` of each case."""

    def __init__(self, gains: Sequence[Any]) -> None:
        self.kp = _arr([g.kp_npm for g in gains])
        self.kd = _arr([g.kd_nspm for g in gains])

    def force_n(self, x_d: Array, v_d: Array, x: Array, v: Array) -> Array:
        return self.kp * (x_d - x) + self.kd * (v_d - v)


class PositionPositionMasterBatch:
    """`hil.control.position_position.PositionPositionMaster` of each case."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        self.gains = PDGainsBatch([p.master_pd for p in params])
        self._zero = np.zeros(len(params))  # no wave

    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        u = self.gains.force_n(slave.x_s, slave.dx_s, x_m, dx_m)
        return BatchCommand(u, slave.x_s - x_m, self._zero)


class PDTrackingSlaveBatch:
    """`hil.control.pd_tracking.PDTrackingSlave` of each case (pp and pf)."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        self.gains = PDGainsBatch([p.slave_pd for p in params])
        self._zero = np.zeros(len(params))  # no wave

    def step(self, x_s: Array, dx_s: Array, f_e: Array, master: MasterArrays) -> BatchCommand:
        u = self.gains.force_n(master.x_m, master.dx_m, x_s, dx_s)
        return BatchCommand(u, master.x_m - x_s, self._zero)


class ForceReflectionMasterBatch:
    """`hil.control.force_reflection.ForceReflectionMaster` of each case."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        self.neg_gain = _arr([-p.force_gain for p in params])
        self._zero = np.zeros(len(params))  # no wave

    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        u = self.neg_gain * slave.f_e
        return BatchCommand(u, slave.x_s - x_m, self._zero)


class WaveMasterBatch:
    """`hil.control.wave_master.WaveMaster` of each case (`hil.control.wave.master_port`)."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        self.b = _arr([p.wave.impedance_nspm for p in params])
        self.root = _arr([math.sqrt(2.0 * p.wave.impedance_nspm) for p in params])

    def step(self, x_m: Array, dx_m: Array, f_h: Array, slave: SlaveArrays) -> BatchCommand:
        w_in = slave.wave
        force = self.b * dx_m - self.root * w_in
        wave = self.root * dx_m - w_in
        return BatchCommand(-force, slave.x_s - x_m, wave)


class WaveSlaveBatch:
    """`hil.control.wave_slave.WaveSlave` of each case (`hil.control.wave.corrected_wave`, `slave_backward`)."""

    def __init__(self, params: Sequence[Any], period_s: float) -> None:
        b = [p.wave.impedance_nspm for p in params]
        gains = [p.slave_pd for p in params]
        self.dt = period_s
        self.gains = PDGainsBatch(gains)
        self.drift = np.array([p.wave.drift_gain_per_s != 0.0 for p in params], dtype=bool)
        self.any_drift = bool(self.drift.any())
        self.c_drift = _arr([math.sqrt(0.5 * bi) * p.wave.drift_gain_per_s for bi, p in zip(b, params, strict=True)])
        self.root = _arr([math.sqrt(2.0 * bi) for bi in b])
        self.back = _arr([math.sqrt(2.0 / bi) for bi in b])
        self.den = _arr([bi + g.kd_nspm + g.kp_npm * period_s for bi, g in zip(b, gains, strict=True)])
        self.x_d = np.zeros(len(b))

    def step(self, x_s: Array, dx_s: Array, f_e: Array, master: MasterArrays) -> BatchCommand:
        g = self.gains
        u_in = master.wave
        err = master.x_m - x_s
        if self.any_drift:
            limit = np.abs(u_in)
            corrected = u_in + self.c_drift * err
            clipped = np.where(corrected < -limit, -limit, np.where(corrected > limit, limit, corrected))
            u_in = np.where(self.drift, clipped, u_in)
        v_d = (self.root * u_in + g.kd * dx_s - g.kp * (self.x_d - x_s)) / self.den
        self.x_d = self.x_d + self.dt * v_d
        force = g.force_n(self.x_d, v_d, x_s, dx_s)
        return BatchCommand(force, err, u_in - self.back * force)


def _paper_supported(params: Any) -> bool:
    """The paper's laws (discrete or sampled) without target adaptation."""
    return not params.master.adaptation.enabled


def _paper_laws(params: Any) -> Hashable:
    """The form of the paper's master and slave laws: all cases of one lockstep group share it."""
    return (params.master.law, params.slave.law)


def _one_law(params: Sequence[Any], side: str) -> str:
    laws = {getattr(p, side).law for p in params}
    if len(laws) != 1:
        raise ValueError(f"batched paper {side}s: one law per group, got {sorted(laws)}")
    return laws.pop()


def paper_master_batch(params: Sequence[Any], period_s: float) -> BatchMasterLaw:
    """The batched master law of the group's form (`law`)."""
    law = PaperDiscreteMasterBatch if _one_law(params, "master") == "discrete" else PaperMasterBatch
    return law(params, period_s)


def paper_slave_batch(params: Sequence[Any], period_s: float) -> BatchSlaveLaw:
    """The batched slave law of the group's form (`law`)."""
    law = PaperDiscreteSlaveBatch if _one_law(params, "slave") == "discrete" else PaperSlaveBatch
    return law(params, period_s)


register(BatchedScheme("paper", paper_master_batch, paper_slave_batch, _paper_supported, group=_paper_laws))
register(BatchedScheme("pp", PositionPositionMasterBatch, PDTrackingSlaveBatch))
register(BatchedScheme("pf", ForceReflectionMasterBatch, PDTrackingSlaveBatch))
register(BatchedScheme("wave", WaveMasterBatch, WaveSlaveBatch, waves=True))
