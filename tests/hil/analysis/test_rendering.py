"""The ideal rendering of the target impedance against the closed form of a step response."""

import numpy as np

from hil.analysis.rendering import ideal_master_position
from hil.plant.operator import StepProfile
from hil.plant.world import Impedance


def test_step_response_equals_the_closed_form():
    hand, target, force = Impedance(1.0, 1.0, 3.0), Impedance(1.0, 1.0, 5.0), 10.0
    m, b, k = 2.0, 2.0, 8.0  # the sum: omega_n 2 rad/s, zeta 0.25
    t = np.linspace(0.0, 5.0, 51)
    wn, zeta = np.sqrt(k / m), b / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta**2)
    exact = force / k * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))
    x = ideal_master_position(hand, target, StepProfile(amplitude_n=force), t)
    assert np.max(np.abs(x - exact)) < 1e-9
    assert abs(x[-1] - exact[-1]) < 1e-9 and x[10] > 0.5 * force / k  # not trivially zero
