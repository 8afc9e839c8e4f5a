"""Parameters of the discrete-time design of the paper's laws for the sampled loop (docs/controllers.md).

A station's loop samples the sensors at t_k and the torque it computes there acts over [t_k+1, t_k+2]
(CiA 402 CST latches at SYNC): `delay_periods` = 1 period of actuation delay, which the discrete laws
bridge by predicting the state with the torque already in flight. The paper's idealised timing (`--paper`)
has none (0). The boundary layers are derived from the control period and the bounds instead of being
fixed numbers, so the defaults follow the rate.

Master: inside the layer the reaching term removes the fraction `contraction` (lambda) of the predicted
sliding variable per period on the nominal plant. A true mass M in the bounds scales that by
rho = M_hat / M in [1/r, r] (r = sqrt(M_max / M_min)); with one period in flight the loop
    s_k+1 = s_k - rho lambda s^_k,   s^_k = s_k - lambda s^_k-1   (the prediction)
has the characteristic polynomial z^2 - (1 - lambda) z + lambda (rho - 1), inside the unit circle for all
rho <= r iff lambda < 1 / (r - 1); with no delay s_k+1 = (1 - rho lambda) s_k needs lambda < 2 / r.
`robust_contraction` takes `margin` of that limit (at most 1, deadbeat).

Slave: inside the layer the terminal sliding law is a nonlinear PD on the tracking error, with
position gain K_cs / eps (1/s^2) and velocity gain K_cs beta gamma |de|^(gamma-1) / eps (1/s). The layer
is the thinnest that keeps the first below (bandwidth / dt)^2 and the second below velocity_gain / dt.

Both: a step of n periods (an overrun) is treated as a period of n dt, and n relaxes back to 1 with the time
constant `recovery_s` (`Stretch`), so the layers stay wide through a burst of missed deadlines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

LAWS = ("discrete", "sampled")  # discrete: this design; sampled: the paper's law as written, stepped as is


def check_law(prefix: str, law: str) -> None:
    """Raise ValueError naming `prefix` unless law is one of LAWS."""
    if law not in LAWS:
        raise ValueError(f"{prefix}: must be one of {', '.join(LAWS)}, got {law!r}")


def check_recovery(prefix: str, recovery_s: float) -> None:
    """Raise ValueError naming `prefix` unless recovery_s >= 0."""
    if not recovery_s >= 0.0:
        raise ValueError(f"{prefix}.recovery_s: must be >= 0, got {recovery_s}")


class Stretch:
    """How many periods the loop's steps have lately spanned: n = step / period on a step longer than the
    period (an overrun), relaxing back to 1 with the time constant recovery_s (s) (0: only that step)."""

    def __init__(self, period_s: float, recovery_s: float) -> None:
        self.period_s, self.recovery_s = period_s, recovery_s
        self.n = 1.0

    def update(self, step_s: float | None) -> float:
        """n after a step of step_s (s; None: the period)."""
        h = self.period_s if step_s is None else step_s
        now = max(1.0, h / self.period_s)
        if self.n > 1.0 and self.recovery_s > 0.0:  # relaxing: each on-time step of the usual case skips this
            now = max(now, 1.0 + (self.n - 1.0) * math.exp(-h / self.recovery_s))
        self.n = now
        return now


def robust_contraction(mass_ratio_sqrt: float, delay_periods: int, margin: float) -> float:
    """lambda (per period) for a nominal mass sqrt(M_max M_min) and r = mass_ratio_sqrt = sqrt(M_max / M_min):
    margin times the largest value stable for every true mass in the bounds, at most 1."""
    r = mass_ratio_sqrt
    if delay_periods == 0:
        return min(1.0, margin * 2.0 / r)
    return 1.0 if r <= 1.0 else min(1.0, margin / (r - 1.0))


@dataclass(frozen=True)
class DiscreteMasterParams:
    """delay_periods: actuation delay (control periods) bridged by prediction (1: CST; 0: force at once);
    contraction: lambda in (0, 1], the fraction of the predicted s removed per period inside the layer
    (0: `robust_contraction` from the mass bounds); margin in (0, 1): of the stability limit, for 0;
    recovery_s (s): the time constant with which the stretch of an overrun relaxes (`Stretch`; 0: none)."""

    delay_periods: int = 1
    contraction: float = 0.0
    margin: float = 0.5
    integral: float = 0.1
    recovery_s: float = 0.02

    def check(self, prefix: str) -> None:
        if self.delay_periods not in (0, 1):
            raise ValueError(f"{prefix}.delay_periods: must be 0 or 1, got {self.delay_periods}")
        if not 0.0 <= self.contraction <= 1.0:
            raise ValueError(f"{prefix}.contraction: must be in [0, 1] (0: from the bounds), got {self.contraction}")
        if not 0.0 <= self.integral <= 1.0:
            raise ValueError(f"{prefix}.integral: must be in [0, 1], got {self.integral}")
        if not 0.0 < self.margin < 1.0:
            raise ValueError(f"{prefix}.margin: must be in (0, 1), got {self.margin}")
        check_recovery(prefix, self.recovery_s)


@dataclass(frozen=True)
class DiscreteSlaveParams:
    """delay_periods: actuation delay (control periods) bridged by prediction (1: CST; 0: force at once);
    bandwidth: omega dt, the largest position gain of the layer as (bandwidth / dt)^2 (1/s^2);
    velocity_gain: the largest velocity gain of the layer as velocity_gain / dt (1/s);
    acceleration_lead: periods (0-1) by which the delayed master's acceleration (eq. 22) is extrapolated
    from its last two samples, past the instant the law is evaluated at (0.5: the middle of the period over
    which the torque is held, the best measured in the sampled loop and in the paper's timing);
    recovery_s (s): the time constant with which the stretch of an overrun relaxes (`Stretch`; 0: none)."""

    delay_periods: int = 1
    bandwidth: float = 0.1
    velocity_gain: float = 0.1
    acceleration_lead: float = 0.5
    recovery_s: float = 0.02

    def check(self, prefix: str) -> None:
        if self.delay_periods not in (0, 1):
            raise ValueError(f"{prefix}.delay_periods: must be 0 or 1, got {self.delay_periods}")
        if not 0.0 < self.bandwidth <= 1.0:
            raise ValueError(f"{prefix}.bandwidth: must be in (0, 1], got {self.bandwidth}")
        if not 0.0 < self.velocity_gain <= 2.0:
            raise ValueError(f"{prefix}.velocity_gain: must be in (0, 2], got {self.velocity_gain}")
        if not 0.0 <= self.acceleration_lead <= 1.0:
            raise ValueError(f"{prefix}.acceleration_lead: must be in [0, 1], got {self.acceleration_lead}")
        check_recovery(prefix, self.recovery_s)
