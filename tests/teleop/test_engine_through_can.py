"""The closed loop through CAN: the paper's controllers driving the emulated CiA 402 drives through the
station's drive client (deterministic mode, inproc bus) give the offline engine's default-timing metrics."""

import numpy as np
import pytest

from teleop.engine import simulate
from teleop.scenario import Scenario


@pytest.mark.parametrize("delay_ms", [200.0, 1000.0])
def test_through_can_matches_the_direct_engine(delay_ms):
    sc = Scenario(delay_ms=delay_ms, duration_s=10.0)
    direct = simulate(sc)
    via_can = simulate(sc, through_can=True)
    # identical sample by sample until floating-point differences in the drive's logical clock grow
    np.testing.assert_array_equal(direct.trace["x_s"][:1000], via_can.trace["x_s"][:1000])
    d, c = direct.metrics, via_can.metrics
    assert c["stable"]
    assert c["position_error_rms_m"] == pytest.approx(d["position_error_rms_m"], rel=0.03)
    assert c["force_error_rms_n"] == pytest.approx(d["force_error_rms_n"], rel=0.03)
    assert c["master_control_effort_rms_n"] == pytest.approx(d["master_control_effort_rms_n"], rel=0.01)
    assert c["slave_control_effort_rms_n"] == pytest.approx(d["slave_control_effort_rms_n"], rel=0.01)
