"""The ideal rendering of the target impedance: what the master's x_m should be.

The master's law (eq. 10) renders the target impedance (M_e, B_e, K_e) to the operator; closed with the
hand (M_h, B_h, K_h) and the operator's exogenous force f_h*(t), the ideal device position obeys
(M_e + M_h) a + (B_e + B_h) v + (K_e + K_h) x = f_h*(t). A run's x_m off this response measures how well
the master renders the impedance, independently of the slave and the delay.
"""

from __future__ import annotations

import numpy as np

from hil.plant.operator import ForceProfile
from hil.plant.world import Impedance, MassSpringDamper

STEP_S = 1e-4


def ideal_master_position(hand: Impedance, target: Impedance, profile: ForceProfile, t: np.ndarray) -> np.ndarray:
    """x_m (m) of the target impedance closed with the hand under profile's force, at times t (s, ascending,
    from 0), integrated exactly on a STEP_S step with the force at each step's midpoint."""
    body = MassSpringDamper(hand.mass_kg + target.mass_kg, hand.damping_nspm + target.damping_nspm,
                            hand.stiffness_npm + target.stiffness_npm)  # fmt: skip
    n = int(round(float(t[-1]) / STEP_S)) + 1
    xs = np.zeros(n + 1)
    for i in range(n):
        body.advance(profile.force_n((i + 0.5) * STEP_S), STEP_S)
        xs[i + 1] = body.position_m
    return np.interp(t, np.arange(n + 1) * STEP_S, xs)
