"""The master's discrete reaching law: the paper's force outside the layer, the layer from the period and the
bounds, the prediction over the torque in flight, and the sliding variable it drives to zero on a plant."""

import dataclasses

import pytest

from hil.control.discrete_params import DiscreteMasterParams
from hil.control.paper_discrete_master import DiscreteMasterController
from hil.control.paper_master import MasterController, MasterControllerParams
from hil.control.sliding import ReachingLaw

DT = 1e-3


def controller(**discrete) -> DiscreteMasterController:
    return DiscreteMasterController(MasterControllerParams(discrete=DiscreteMasterParams(**discrete)), DT)


def test_outside_the_layer_the_force_is_the_papers():
    c = controller()
    sampled = MasterController(MasterControllerParams(reaching=ReachingLaw(epsilon=1e-9)), DT)
    a, b = c.terms(0.1, 0.2, 5.0), sampled.terms(0.1, 0.2, 5.0)  # s = 1.2 m/s: far outside the layer
    assert a.s == pytest.approx(b.s) and a.k_c == pytest.approx(b.k_c) and a.u0_n == pytest.approx(b.u0_n)
    assert a.u1_n == pytest.approx(-c.m_hat * a.k_c) == pytest.approx(b.u1_n)


def test_inside_the_layer_a_fraction_of_s_per_period():
    c = controller(delay_periods=0, integral=0.0)
    assert c.contraction == pytest.approx(0.5 * 2 / 3)  # margin of 2 / r, r = 3
    t = c.terms(0.0, 1e-3, 0.0)  # s = 1 mm/s; K = r eta1 = 6 m/s^2: eps = K dt / lambda = 18 mm/s
    assert t.s == pytest.approx(1e-3)
    assert t.u1_n == pytest.approx(-c.m_hat * c.contraction * 1e-3 / DT)


def test_the_prediction_adds_the_reaching_force_in_flight():
    c = controller(integral=0.0)
    first = c.terms(0.0, 1e-3, 0.0)
    second = c.terms(0.0, 1e-3, 0.0, DT)
    s_hat = second.s + DT * first.u1_n / c.m_hat  # what s will be once the first force has acted
    assert second.u1_n == pytest.approx(-c.m_hat * c.contraction * s_hat / DT)
    c.reset()
    assert c.terms(0.0, 1e-3, 0.0).u1_n == pytest.approx(first.u1_n)


def test_the_integral_inside_the_layer():
    c = controller(delay_periods=0, integral=0.5)
    mu = 0.5 * c.contraction
    c.terms(0.0, 1e-3, 0.0)
    t = c.terms(0.0, 1e-3, 0.0, DT)
    assert t.u1_n == pytest.approx(-c.m_hat * (c.contraction * t.s + mu * 2 * t.s) / DT)


@pytest.mark.parametrize("mass_kg", [0.1, 0.3, 0.9])
def test_s_goes_to_zero_on_a_free_device_with_a_period_of_actuation_delay(mass_kg):
    """M a + B v = u + f_h with f_h = 0, the torque of period k acting over the next one: s decays from an
    initial velocity for the lightest, nominal and heaviest device in the bounds."""
    p = MasterControllerParams()
    c = DiscreteMasterController(dataclasses.replace(p, target=dataclasses.replace(p.target)), DT)
    x, v, pending, s = 0.0, 0.01, 0.0, []
    for _ in range(400):
        t = c.terms(x, v, 0.0, DT)
        s.append(abs(t.s))
        applied, pending = pending, t.u_n
        a = (applied - 0.6 * v) / mass_kg
        x, v = x + DT * v + 0.5 * DT * DT * a, v + DT * a
    assert s[-1] < 1e-3 * s[0] and max(s[200:]) < 1e-2 * s[0]


def test_an_overrun_lowers_the_gain_inside_the_layer():
    c, late = controller(delay_periods=0, integral=0.0), controller(delay_periods=0, integral=0.0)
    assert late.reaching_force(1e-3, 6.0, 4.0) == pytest.approx(c.reaching_force(1e-3, 6.0) / 4)
