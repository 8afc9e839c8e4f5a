"""The slave's discrete law: the paper's terms on the predicted state, the boundary layer from the period."""

import pytest

from hil.control.discrete_params import DiscreteSlaveParams
from hil.control.paper_discrete_slave import DiscreteSlaveController
from hil.control.paper_slave import SlaveController, SlaveControllerParams
from hil.control.sliding import ReachingLaw

DT = 1e-3


def controller(**discrete) -> DiscreteSlaveController:
    return DiscreteSlaveController(SlaveControllerParams(discrete=DiscreteSlaveParams(**discrete)), DT)


def test_without_prediction_the_terms_are_the_papers():
    c = controller(delay_periods=0, acceleration_lead=0.0)
    sampled = SlaveController(SlaveControllerParams(reaching=ReachingLaw(epsilon=1e-9)))
    args = (0.01, 0.02, 3.0, 0.05, 0.1, 4.0)  # x_s, v_s, f_e, x_m, v_m, f_h: s far outside the layer
    a, b = c.terms(*args), sampled.terms(*args)
    assert (a.s, a.e, a.de, a.k_c, a.u0_n, a.u1_n) == pytest.approx((b.s, b.e, b.de, b.k_c, b.u0_n, b.u1_n))


def test_boundary_layer_from_the_period():
    c = controller(bandwidth=0.1, velocity_gain=0.1)
    p = c.params  # beta 10, gamma 1.5
    assert c.boundary_layer(2.0, 0.0) == pytest.approx(2.0 * DT * DT / 0.01)
    de = 1e-2
    assert c.boundary_layer(2.0, de) == pytest.approx(2.0 * p.beta * p.gamma * DT / 0.1 * de**0.5)
    t = c.terms(0.0, 0.0, 0.0, 1e-6, 0.0, 0.0)  # e = 1 um, at rest: inside the layer
    assert t.u1_n == pytest.approx(c.m_hat * t.k_c * t.s / c.boundary_layer(t.k_c, t.de))


def test_prediction_moves_both_sides_by_a_period():
    c = controller(acceleration_lead=0.0)
    # master at 0.1 m/s with zero target acceleration (f_h = B_e v + K_e x); slave at rest, nothing in flight
    x_m, v_m = 0.0, 0.1
    t = c.terms(0.0, 0.0, 0.0, x_m, v_m, 10.0 * v_m)
    assert t.e == pytest.approx(v_m * DT) and t.de == pytest.approx(v_m)
    u = t.u_n
    t2 = c.terms(0.0, 0.0, 0.0, x_m, v_m, 10.0 * v_m)  # the slave has not moved: u in flight accelerates it
    a_s = u / c.m_hat
    assert t2.de == pytest.approx(v_m - a_s * DT)


def test_the_acceleration_is_extrapolated_from_its_last_two_samples():
    c = controller(delay_periods=0, acceleration_lead=1.0)  # a whole period ahead
    c.terms(0.0, 0.0, 0.0, 0.0, 0.0, 1.0)  # a_m = 1 m/s^2 (target mass 1 kg)
    lead = c.terms(0.0, 0.0, 0.0, 0.0, 0.0, 2.0)  # a_m = 2: extrapolated to 3
    plain = controller(delay_periods=0, acceleration_lead=0.0).terms(0.0, 0.0, 0.0, 0.0, 0.0, 2.0)
    assert lead.u0_n - plain.u0_n == pytest.approx(c.m_hat * 1.0)


def test_the_layer_widens_with_an_overrun():
    c = controller()
    assert c.boundary_layer(2.0, 0.0, 3.0) == pytest.approx(9 * c.boundary_layer(2.0, 0.0))
    args = (0.0, 0.0, 0.0, 1e-4, 0.0, 0.0)  # inside the layer: u1 = M_hat K s / eps
    on_time = controller().terms(*args)
    late = c.terms(*args, dt_s=3 * DT)  # a step of 3 periods: the layer of n = 3
    assert late.u1_n == pytest.approx(c.m_hat * late.k_c * late.s / c.boundary_layer(late.k_c, late.de, 3.0))
    assert abs(late.u1_n) < abs(on_time.u1_n) / 2.9
