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
    # the same timing and quantisation: identical sample by sample
    for column in ("x_m", "f_h", "u_m", "x_s", "f_e", "u_s"):
        np.testing.assert_array_equal(direct.trace[column], via_can.trace[column])
    assert via_can.metrics["stable"]
    assert via_can.metrics == direct.metrics
