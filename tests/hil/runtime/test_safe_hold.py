import pytest

from hil.runtime.safe_hold import SafeHold, SafeHoldParams


def test_starts_held_ramps_in_and_out_without_steps():
    h = SafeHold(SafeHoldParams(damping_nspm=10.0, ramp_s=0.01), dt_s=1e-3)
    assert h.torque(0.0, 5.0, 0.1, fresh=False) == pytest.approx(-1.0)
    out = [h.torque(1e-3 * (k + 1), 5.0, 0.1, fresh=True) for k in range(12)]
    steps = [abs(b - a) for a, b in zip([-1.0, *out], out, strict=False)]
    assert max(steps) == pytest.approx(0.6)  # (5 - (-1)) / 10 per period
    assert out[-1] == pytest.approx(5.0) and not h.holding
    back = [h.torque(0.013 + 1e-3 * k, 5.0, 0.1, fresh=False) for k in range(12)]
    assert back[-1] == pytest.approx(-1.0) and h.holding and h.events == 1


def test_the_initial_wait_is_not_a_watchdog_event():
    h = SafeHold(SafeHoldParams(), dt_s=1e-3)
    for k in range(5):
        h.torque(k * 1e-3, 1.0, 0.0, fresh=False)
    assert h.events == 0


def test_a_skipped_period_does_not_stretch_the_ramp():
    h = SafeHold(SafeHoldParams(ramp_s=0.01), dt_s=1e-3)
    h.torque(0.0, 1.0, 0.0, fresh=True)
    h.torque(0.005, 1.0, 0.0, fresh=True)  # five periods later
    assert h.weight == pytest.approx(0.6)


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"ramp_s": 0}, "ramp_s"), ({"watchdog_s": -1}, "watchdog_s"), ({"max_rate_n_per_s": 0}, "max_rate")],
)
def test_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        SafeHoldParams(**kw)


def test_the_blend_moves_the_torque_at_most_at_the_rate_limit():
    """After a long gap the controller demands far more than the hold: the blend moves 1 N per ms."""
    h = SafeHold(SafeHoldParams(ramp_s=0.1, max_rate_n_per_s=1000.0), dt_s=1e-3)
    out = [h.torque(1e-3 * k, 150.0, 0.0, fresh=True) for k in range(300)]
    steps = [abs(b - a) for a, b in zip(out, out[1:], strict=False)]
    assert max(steps) <= 1.0 + 1e-9
    assert out[-1] == 150.0 and h.weight == 1.0 and not h.blending
    assert out.index(150.0) == pytest.approx(150, abs=1)  # 150 ms, not the 100 ms ramp
    # blended in: the controller's own changes pass unlimited
    assert h.torque(0.300, 100.0, 0.0, fresh=True) == 100.0
    # into the hold: 1 N per ms again, down to the damping torque
    back = [h.torque(0.301 + 1e-3 * k, 100.0, 0.0, fresh=False) for k in range(200)]
    assert max(abs(b - a) for a, b in zip([100.0, *back], back, strict=False)) <= 1.0 + 1e-9
    assert back[-1] == 0.0 and h.holding and not h.blending


def test_the_laws_own_changes_pass_through_the_blend():
    """A short stall trips the watchdog at a pulse edge: while the weight comes back, the controller's rising
    demand reaches the drive weighted, not clipped to the blend's rate."""
    h = SafeHold(SafeHoldParams(ramp_s=0.1, max_rate_n_per_s=1000.0), dt_s=1e-3, start_held=False)
    h.torque(0.0, 0.0, 0.0, fresh=True)
    h.torque(1e-3, 0.0, 0.0, fresh=False)  # the watchdog trips once
    w = h.weight
    assert w == pytest.approx(0.99) and h.holding
    demand = [20.0 * k for k in range(1, 6)]  # the law's response to the edge: 20 N per ms
    out = [h.torque(1e-3 * (k + 2), u, 0.0, fresh=True) for k, u in enumerate(demand)]
    weights_moved = [o / u for o, u in zip(out, demand, strict=True)]
    assert all(0.99 <= x <= 1.0 for x in weights_moved)  # the demand itself, scaled by w alone
    assert out[-1] > 0.99 * demand[-1]
