import pytest

from slave_station.safe_hold import SafeHold, SafeHoldParams


def test_starts_held_ramps_in_and_out_without_steps():
    h = SafeHold(SafeHoldParams(damping_nspm=10.0, ramp_s=0.01), dt_s=1e-3)
    assert h.torque(5.0, 0.1, fresh=False) == pytest.approx(-1.0)
    out = [h.torque(5.0, 0.1, fresh=True) for _ in range(12)]
    steps = [abs(b - a) for a, b in zip([-1.0, *out], out, strict=False)]
    assert max(steps) == pytest.approx(0.6)  # (5 - (-1)) / 10 per period
    assert out[-1] == pytest.approx(5.0) and not h.holding
    back = [h.torque(5.0, 0.1, fresh=False) for _ in range(12)]
    assert back[-1] == pytest.approx(-1.0) and h.holding and h.events == 1


def test_the_initial_wait_is_not_a_watchdog_event():
    h = SafeHold(SafeHoldParams(), dt_s=1e-3)
    for _ in range(5):
        h.torque(1.0, 0.0, fresh=False)
    assert h.events == 0


@pytest.mark.parametrize(("kw", "name"), [({"ramp_s": 0}, "ramp_s"), ({"watchdog_s": -1}, "watchdog_s")])
def test_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        SafeHoldParams(**kw)
