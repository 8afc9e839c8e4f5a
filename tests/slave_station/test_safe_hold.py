import pytest

from slave_station.safe_hold import SafeHold, SafeHoldParams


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


@pytest.mark.parametrize(("kw", "name"), [({"ramp_s": 0}, "ramp_s"), ({"watchdog_s": -1}, "watchdog_s")])
def test_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        SafeHoldParams(**kw)
