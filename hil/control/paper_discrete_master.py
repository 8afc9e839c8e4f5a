"""The master's sliding mode impedance law (eqs. 11-15) designed for the sampled loop.

Same sliding variable (eq. 13), equivalent control (eq. 14) and gain K_cm (eq. 15) as
`hil.control.paper_master`; two changes for a loop sampled every dt with `delay_periods` of actuation
delay (`hil.control.discrete_params`):
- prediction: the reaching force already in flight moves s by dt u_1 / M_hat per period on the nominal
  plant, so the law acts on s^ = s + (dt / M_hat) sum(u_1 in flight), the s its torque will meet;
- discrete reaching law: u_1 = -M_hat sign(l) min(K_cm w(s^), |l| / dt), l = lambda s^ + mu sum(s^), with w
  the paper's bracket (1, or eq. 25's fast terms added) and the sum over the periods inside the layer.
  Outside the layer (about eps = K_cm dt / lambda) this is the paper's force, so the reaching condition of
  eq. (31) holds as in continuous time; inside it removes the fraction lambda of s^ per period, with
  lambda from the mass bounds so that every true mass inside them keeps the sampled loop stable, and the
  sum (mu = `integral` lambda) takes out the steady s the mass mismatch would leave in the layer. The
  layer replaces eq. (24): `reaching.epsilon` and `reaching.boundary_layer` are not used.
A step n periods long (after an overrun) divides the contraction per step by n, and the stretch n relaxes to 1
with the time constant `recovery_s` (`hil.control.discrete_params.Stretch`), as the slave's layer does.
"""

from __future__ import annotations

import math
from collections import deque

from hil.control.discrete_params import Stretch, robust_contraction
from hil.control.paper_master import MasterController, MasterControllerParams, MasterTerms
from hil.control.scheme import SLAVE_AT_REST, SlaveSample


class DiscreteMasterController(MasterController):
    """Master law for the sampled loop, stepped once per control period dt_s (s)."""

    def __init__(self, params: MasterControllerParams, dt_s: float) -> None:
        d = params.discrete
        self.contraction = d.contraction or robust_contraction(
            params.mass_bounds.ratio_sqrt, d.delay_periods, d.margin
        )
        self.integral = d.integral * self.contraction
        super().__init__(params, dt_s)

    def reset(self) -> None:
        """Forget the integrals and the torque in flight (start of a run)."""
        super().reset()
        self._in_flight: deque[float] = deque(maxlen=self.params.discrete.delay_periods)
        self._flying_n = 0.0
        self._sum_s = 0.0  # sum of s^ over the periods inside the layer (m/s)
        self._stretch = Stretch(self.dt_s, self.params.discrete.recovery_s)

    def predicted(self, s: float) -> float:
        """s^ (m/s): s once the reaching force in flight has acted on the nominal plant."""
        return s + self.dt_s * self._flying_n / self.m_hat

    def reaching_force(self, s_hat: float, k: float, n: float = 1.0) -> float:
        """u_1 (N) of the discrete reaching law on the predicted s^ (m/s) with gain K_cm = k (m/s^2), its layer
        widened for steps n periods long."""
        law = self.params.reaching
        bound = k * (1.0 + abs(law.term(s_hat) - law.switch(s_hat))) if law.fast else k
        linear = (self.contraction * s_hat + self.integral * (self._sum_s + s_hat)) / (n * self.dt_s)
        if abs(linear) < bound:  # inside the layer: integrate (outside, the integral is held)
            self._sum_s += s_hat
            return -self.m_hat * linear
        return -self.m_hat * math.copysign(bound, linear)

    def terms(
        self, x: float, v: float, f_h: float, dt_s: float | None = None, *, slave: SlaveSample = SLAVE_AT_REST
    ) -> MasterTerms:
        """One control period: sampled x (m), v (m/s), f_h (N); dt_s (s) elapsed since the last step."""
        s = self.sliding_variable(x, v, f_h, dt_s)
        if self._adapter is not None and slave.estimate is not None:
            self._retarget(x, self._adapter.update(slave.estimate, self.dt_s if dt_s is None else dt_s))
        k = self.gain(x, v, f_h)
        u0 = self.equivalent(x, v, f_h)
        s_hat = self.predicted(s)
        u1 = self.reaching_force(s_hat, k, self._stretch.update(dt_s))
        if self._in_flight.maxlen:
            if len(self._in_flight) == self._in_flight.maxlen:
                self._flying_n -= self._in_flight[0]
            self._in_flight.append(u1)
            self._flying_n += u1
        u = u0 + u1
        if not math.isfinite(u):
            raise FloatingPointError(f"master control is not finite (x={x}, v={v}, f_h={f_h})")
        return MasterTerms(u, u0, u1, s, k)
