import numpy as np
import pytest

from hil.analysis.hold_transitions import blend_steps_per_ms
from hil.runtime.safe_hold import SafeHold, SafeHoldParams


def test_the_blends_share_of_the_torque_change_is_the_rate_limit_while_it_acts():
    """Out of the hold after a gap: the trace's steps less the laws' own changes are the blend's 1 N per ms while
    the weight moves (exactly with steady laws), at most that with both laws moving, none once it has arrived."""
    params = SafeHoldParams(ramp_s=0.1, max_rate_n_per_s=1000.0)
    h = SafeHold(params, dt_s=1e-3)
    t = np.arange(400) * 1e-3
    u_ctrl = np.where(t < 0.05, 150.0, 150.0 + 5.0 * np.sin(20.0 * t))
    dx_s = np.where(t < 0.05, 0.0, 0.01 * np.cos(30.0 * t))
    u_s = np.array([h.torque(tk, u, v, fresh=True) for tk, u, v in zip(t, u_ctrl, dx_s, strict=True)])
    steps = blend_steps_per_ms({"t": t, "u_s": u_s, "u_ctrl": u_ctrl, "dx_s": dx_s}, params.damping_nspm)
    assert steps.max() <= 1.0 + 1e-9
    assert steps[10] == pytest.approx(1.0, rel=1e-9)  # blending with steady laws: the limit, exactly
    assert np.all(steps[-100:] <= 1e-9)  # blended in: the controller's own changes only
