"""The slave's nonsingular terminal sliding mode law (eqs. 16-23) designed for the sampled loop.

Same surface (eq. 18), equivalent control and gain K_cs (eqs. 22, 23) as `hil.control.paper_slave`;
two changes for a loop sampled every dt with `delay_periods` of actuation delay
(`hil.control.discrete_params`):
- prediction: the law is evaluated at the instant its torque starts to act, delay_periods dt ahead: the
  delayed master sample moved on with its acceleration estimate (eq. 22), the slave's own state with the
  torque in flight on the nominal plant, M_hat a = u - f_e - B_hat v; the master's acceleration is
  extrapolated from its last two samples by acceleration_lead (half a period: to the middle of the
  period over which the torque is held);
- boundary layer from the sampling period: inside the layer the law is a nonlinear PD on the tracking
  error, ddot e = -(K_cs / eps) (e + beta |de|^gamma sign(de)) - ..., whose position gain K_cs / eps and
  velocity gain K_cs beta gamma |de|^(gamma-1) / eps a sampled loop tolerates only up to about
  (bandwidth / dt)^2 and velocity_gain / dt. The layer is the thinnest that keeps both:
      eps = K_cs max(dt^2 / bandwidth^2, beta gamma |de|^(gamma-1) dt / velocity_gain).
  Outside it the force is the paper's (the reaching condition holds as in continuous time). The layer
  replaces eq. (24): `reaching.epsilon` and `reaching.boundary_layer` are not used.
A step n periods long (after an overrun) stretches the layer as a period n dt would (n^2 and n), and it
stays stretched, relaxing to 1 with the time constant `recovery_s` (`hil.control.discrete_params.Stretch`):
a loaded host's stalls come in bursts, and a layer thin again right after one was measured to let the slave
fall into a limit cycle.
"""

from __future__ import annotations

import math
from collections import deque

from hil.control.discrete_params import Stretch
from hil.control.paper_slave import SlaveController, SlaveControllerParams, SlaveTerms
from hil.control.scheme import Command, ImpedanceModel, SlaveInput


class DiscreteSlaveController(SlaveController):
    """Slave law for the sampled loop, stepped once per control period dt_s (s)."""

    def __init__(self, params: SlaveControllerParams, dt_s: float) -> None:
        if not dt_s > 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        super().__init__(params)
        self.dt_s = dt_s
        d = params.discrete
        self._lead_s = d.delay_periods * dt_s
        self._eps_position = dt_s * dt_s / (d.bandwidth * d.bandwidth)
        self._eps_velocity = params.beta * params.gamma * dt_s / d.velocity_gain
        self._in_flight: deque[float] = deque(maxlen=d.delay_periods)
        self._a_m_prev: float | None = None
        self._acc_lead = d.acceleration_lead
        self._stretch = Stretch(dt_s, d.recovery_s)

    def step(self, inp: SlaveInput) -> Command:
        """One control period (the law of `hil.control.scheme.SlaveLaw`)."""
        m = inp.master
        c = self.terms(inp.x_s, inp.dx_s, inp.f_e, m.x_m, m.dx_m, m.f_h, master_target=m.target, dt_s=inp.dt_s)
        return Command(c.u_n, c.s)

    def boundary_layer(self, k: float, de: float, n: float = 1.0) -> float:
        """eps (m) for the gain K_cs = k (m/s^2) and the error rate de (m/s), widened for steps n periods long."""
        p = self.params
        return k * max(n * n * self._eps_position, n * self._eps_velocity * abs(de) ** (p.gamma - 1.0))

    def terms(
        self, x_s: float, v_s: float, f_e: float, x_m: float, v_m: float, f_h: float, *,
        master_target: ImpedanceModel | None = None, dt_s: float | None = None,
    ) -> SlaveTerms:
        """One control period: local x_s (m), v_s (m/s), f_e (N), the delayed master's x_m, v_m, f_h; dt_s (s) the
        time since the previous step (None: the period)."""
        p = self.params
        a_m = self.master_acceleration(x_m, v_m, f_h, master_target)
        h = self._lead_s
        a_now = a_m
        if self._a_m_prev is not None:
            a_m = a_m + self._acc_lead * (a_m - self._a_m_prev)
        self._a_m_prev = a_now
        if h > 0.0:
            u_flight = self._in_flight[-1] if self._in_flight else 0.0
            a_s = (u_flight - f_e - self.b_hat * v_s) / self.m_hat
            x_m, v_m = x_m + h * (v_m + 0.5 * h * a_m), v_m + h * a_m
            x_s, v_s = x_s + h * (v_s + 0.5 * h * a_s), v_s + h * a_s
        e = x_m - x_s
        de = v_m - v_s
        s = self.sliding_variable(e, de)
        u0 = self.m_hat * (self._c * math.copysign(abs(de) ** (2.0 - p.gamma), de) + a_m) + self.b_hat * v_s + f_e
        k = self.gain(a_m, v_s, de)
        eps = self.boundary_layer(k, de, self._stretch.update(dt_s))
        w = s / eps
        w = 1.0 if w >= 1.0 else -1.0 if w <= -1.0 else w
        if p.reaching.fast:
            w += p.reaching.term(s) - p.reaching.switch(s)
        u1 = self.m_hat * k * w
        u = u0 + u1
        if not math.isfinite(u):
            raise FloatingPointError(f"slave control is not finite (e={e}, de={de})")
        self._in_flight.append(u)
        return SlaveTerms(u, u0, u1, s, e, de, k)
