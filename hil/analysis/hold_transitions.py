"""What the slave's safe hold adds to its torque moving in and out of the hold, from a slave trace.

The hold blends the controller's torque u_ctrl and its own, -damping v_s (`hil.runtime.safe_hold`); the
blend may move the torque at most `max_rate_n_per_s` through the gap between the two, while the two laws'
own changes pass. So the blend added at least |du| less those two changes to a cycle's change of torque:
more than the rate limit there is a step the hold made.
"""

from __future__ import annotations

import numpy as np


def blend_steps_per_ms(trace: dict[str, np.ndarray], damping_nspm: float) -> np.ndarray:
    """Per row after the first, the least the blend added to the change of `u_s` (N) per 1 ms of station time `t`
    (an overrun makes a longer cycle, and the ramp runs on time), given the trace's `u_ctrl` (the clamped
    controller's torque, N), `dx_s` (m/s) and the hold's damping (N s/m)."""
    own = np.abs(np.diff(trace["u_ctrl"])) + damping_nspm * np.abs(np.diff(trace["dx_s"]))
    return (np.abs(np.diff(trace["u_s"])) - own) / (np.diff(trace["t"]) * 1e3)
