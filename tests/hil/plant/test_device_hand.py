import pytest

from hil.plant.device_hand import DeviceHandWorld
from hil.plant.operator import StepProfile
from hil.plant.world import Impedance


def world(amplitude=10.0):
    return DeviceHandWorld(Impedance(0.1, 0.6), Impedance(1.0, 1.0, 3.0), StepProfile(amplitude))


def test_settles_where_the_hand_spring_balances_the_force():
    w = world()
    for _ in range(60_000):
        w.advance(0.0, 1e-3)
    s = w.sense()
    assert s.position_m == pytest.approx(10.0 / 3.0, rel=1e-6)
    # at rest the hand's spring carries all of f_h*, so the sensor reads ~0
    assert s.force_n == pytest.approx(0.0, abs=1e-5)


def test_force_sensor_is_eq38():
    w = world()
    w.advance(2.0, 0.01)
    s = w.sense()
    body_a = (2.0 + 10.0 - 1.6 * s.velocity_mps - 3.0 * s.position_m) / 1.1
    assert s.force_n == pytest.approx(10.0 - (1.0 * body_a + 1.0 * s.velocity_mps + 3.0 * s.position_m))
    # and the device obeys eq. (1): M_m a + B_m v = u + f_h
    assert 0.1 * body_a + 0.6 * s.velocity_mps == pytest.approx(2.0 + s.force_n)


def test_a_waiting_operator_pushes_only_once_started():
    w = DeviceHandWorld(Impedance(0.1, 0.6), Impedance(1.0, 1.0, 3.0), StepProfile(10.0, start_s=0.05),
                        operator_start_s=None)  # fmt: skip
    for _ in range(200):
        w.advance(0.0, 1e-3)
    assert w.sense().position_m == 0.0 and w.external_force_n(0.2) == 0.0
    w.start_operator()  # at world time 0.2 s: the profile's t = 0
    assert w.operator_start_s == pytest.approx(0.2)
    assert w.external_force_n(0.249) == 0.0 and w.external_force_n(0.251) == 10.0  # the step at profile t 0.05
    w.start_operator()  # once started, no effect
    assert w.operator_start_s == pytest.approx(0.2)
