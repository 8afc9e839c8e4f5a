import pytest

from hil.plant import Impedance
from slave_station.world import RobotEnvironmentWorld


def test_contact_force_is_environment_reaction_and_eq2_holds():
    w = RobotEnvironmentWorld(Impedance(5.0, 1.5), Impedance(1.0, 10.0, 50.0))
    w.advance(10.0, 0.05)
    s = w.sense()
    a = (10.0 - 11.5 * s.velocity_mps - 50.0 * s.position_m) / 6.0
    assert s.force_n == pytest.approx(1.0 * a + 10.0 * s.velocity_mps + 50.0 * s.position_m)
    assert 5.0 * a + 1.5 * s.velocity_mps == pytest.approx(10.0 - s.force_n)


def test_steady_state_force_equals_actuator_force():
    w = RobotEnvironmentWorld(Impedance(5.0, 1.5), Impedance(1.0, 10.0, 50.0))
    for _ in range(600):
        w.advance(10.0, 0.05)
    s = w.sense()
    assert s.position_m == pytest.approx(0.2, rel=1e-6)
    assert s.force_n == pytest.approx(10.0, rel=1e-6)
