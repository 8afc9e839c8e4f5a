"""The offline engine reproduces the paper (idealised timing) and stays within targets when sampled."""

import random
import subprocess
import sys

import numpy as np
import pytest

from hil.config import with_overrides
from hil.plant.operator import make_profile
from teleop.engine import simulate
from teleop.scenario import Scenario
from teleop.simulate_cmd import PAPER_PRESET


def first_sample_floor_n(sc: Scenario, t: np.ndarray) -> float:
    """The rms e_f (N) of the first sample after each edge of the operator's force alone, over the metric
    window: at an edge of f* the handle's sensor jumps by df* M_d / (M_d + M_h) before any torque acts on
    either side, and the slave reads that f_h T later against an f_e its last torque has already set."""
    d = int(round(sc.delay_ms * 1e-3 / sc.control_period_s))
    f_star = np.array([make_profile(sc.operator).force_n(x) for x in t])
    jump = np.zeros_like(t)
    jump[d + 1:] = np.diff(f_star)[: t.size - d - 1] * sc.master_device.mass_kg / (
        sc.master_device.mass_kg + sc.hand.mass_kg)  # fmt: skip
    window = t >= sc.delay_ms * 1e-3 + sc.warmup_s
    return float(np.sqrt(np.mean(jump[window] ** 2)))


@pytest.mark.parametrize("delay_ms", [200.0, 1000.0])
def test_paper_timing_meets_the_targets_above_the_first_sample_floor(delay_ms):
    sc = with_overrides(Scenario(delay_ms=delay_ms), PAPER_PRESET)
    r = simulate(sc)
    m = r.metrics
    assert m["stable"] and m["timing"] == "paper"
    # the paper timing's targets, 0.07 mm and 0.008 N (docs/controllers.md, "The paper's timing": measured
    # 0.018 mm and 0.0068-0.0069 N)
    assert m["position_error_rms_m"] <= 0.07e-3
    floor = first_sample_floor_n(sc, r.trace["t"])
    assert 0.004 < floor < m["force_error_rms_n"] <= 0.008, floor


@pytest.fixture(scope="module")
def nominal():
    return {d: simulate(Scenario(delay_ms=d)) for d in (200.0, 1000.0)}


@pytest.mark.parametrize("delay_ms", [200.0, 1000.0])
def test_default_sampled_timing_meets_targets(nominal, delay_ms):
    m = nominal[delay_ms].metrics
    assert m["stable"] and m["timing"] == "sampled" and m["control_rate_hz"] == 1000.0
    # the default discrete laws (docs/controllers.md: 0.039 mm and 0.048-0.049 N at both delays)
    assert m["position_error_rms_m"] <= 0.2e-3
    assert m["force_error_rms_n"] <= 0.08
    # smooth control: the switching term does not flip from sample to sample
    assert m["master_chattering_rms_n"] < 0.1 and m["slave_chattering_rms_n"] < 0.5


def test_slave_sees_the_master_exactly_T_late(nominal):
    tr = nominal[200.0].trace
    d = 200
    np.testing.assert_array_equal(tr["x_m_delayed"][d:], tr["x_m"][:-d])
    assert np.all(tr["x_m_delayed"][:d] == 0.0)
    np.testing.assert_allclose(tr["e_p"], tr["x_m_delayed"] - tr["x_s"])


def test_master_sees_the_slave_exactly_T_late(nominal):
    tr = nominal[200.0].trace
    d = 200
    np.testing.assert_array_equal(tr["x_s_delayed"][d:], tr["x_s"][:-d])
    np.testing.assert_array_equal(tr["f_e_delayed"][d:], tr["f_e"][:-d])
    assert np.all(tr["x_s_delayed"][:d] == 0.0) and np.any(tr["x_s_delayed"] != 0.0)


def test_without_delay_the_master_sees_the_previous_periods_slave():
    """Within a period the master runs before the slave: the slave -> master line is at least one period."""
    tr = simulate(Scenario(delay_ms=0.0, duration_s=1.0)).trace
    np.testing.assert_array_equal(tr["x_m_delayed"], tr["x_m"])
    np.testing.assert_array_equal(tr["x_s_delayed"][1:], tr["x_s"][:-1])


def test_deterministic(nominal):
    again = simulate(Scenario(delay_ms=200.0))
    for k in ("x_s", "u_m", "f_e"):
        np.testing.assert_array_equal(again.trace[k], nominal[200.0].trace[k])


def test_uncertain_true_parameters_inside_the_papers_ranges(nominal):
    """20 seeded draws of M_m, B_m, B_s inside the paper's ranges: stable, errors within 3x nominal."""
    ref = nominal[200.0].metrics
    rng = random.Random(2024)
    for _ in range(20):
        sc = with_overrides(
            Scenario(delay_ms=200.0, duration_s=12.0),
            {
                "master_device.mass_kg": rng.uniform(0.1, 0.9),
                "master_device.damping_nspm": rng.uniform(0.1, 1.1),
                "slave_robot.damping_nspm": rng.uniform(1.0, 3.0),
            },
        )
        m = simulate(sc).metrics
        assert m["stable"], (sc.master_device, sc.slave_robot)
        assert m["position_error_rms_m"] <= 3 * ref["position_error_rms_m"]
        assert m["force_error_rms_n"] <= 3 * ref["force_error_rms_n"]


def test_sampled_fast_reaching_with_thin_boundary_layers_chatters(nominal):
    """The regression the defaults guard against: the plain sampled law (`law = "sampled"`) with eqs. (25)/(26),
    the paper's gains and thin boundary layers, sampled at 1 kHz with one period of actuation delay, chatters
    (bounded only by the drives' torque limits) and loses transparency. (The discrete law derives its layers
    from the period: `epsilon` is not one of its parameters.)"""
    ref = nominal[200.0].metrics
    m = simulate(
        with_overrides(
            Scenario(duration_s=6.0),
            {
                "controllers.paper.master.reaching.fast": True,
                "controllers.paper.slave.reaching.fast": True,
                "controllers.paper.master.reaching.epsilon": 0.05,
                "controllers.paper.slave.reaching.epsilon": 0.05,
                "controllers.paper.master.law": "sampled",
                "controllers.paper.slave.law": "sampled",
            },
        )
    ).metrics
    assert m["master_chattering_rms_n"] > 100 * ref["master_chattering_rms_n"]
    assert m["force_error_rms_n"] > 10 * ref["force_error_rms_n"]


def test_divergence_is_reported_not_raised():
    """Unsaturated idealised timing at a 20 ms step with the fast reaching law diverges: stable is false."""
    sc = with_overrides(Scenario(duration_s=6.0, paper_step_s=2e-2), PAPER_PRESET)
    result = simulate(sc)
    assert result.metrics["stable"] is False
    assert "diverged" in result.metrics["unstable_reason"]
    assert result.trace["t"].size < 300


def test_the_default_timing_imports_no_can_stack():
    """`teleop simulate` starts faster without python-can and the CiA 402 stack, which only through_can needs."""
    code = (
        "import sys, teleop.engine; print(sorted(m for m in sys.modules if m.split('.')[0] == 'can' or 'can402' in m))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60).stdout
    assert out.strip() == "[]"
