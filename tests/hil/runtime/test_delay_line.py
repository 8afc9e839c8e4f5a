"""The offline engine's channel: a constant delay in periods, the at-rest history before t = 0, outages."""

import pytest

from hil.runtime.delay_line import DelayLine


def test_a_sample_arrives_delay_periods_later_and_the_rest_sample_before():
    line: DelayLine[str, str] = DelayLine(3, "rest")
    seen = []
    for k in range(6):
        line.send(k, f"s{k}")
        seen.append(line.receive(k))
    assert seen == [("rest", None, 0), ("rest", None, 0), ("rest", None, 0), ("s0", None, 0), ("s1", None, 0),
                    ("s2", None, 0)]  # fmt: skip


def test_zero_delay_delivers_in_the_same_period():
    line: DelayLine[int, str] = DelayLine(0, -1)
    line.send(0, 10)
    assert line.receive(0) == (10, None, 0)


def test_an_outage_loses_samples_and_reports_and_the_age_grows():
    line: DelayLine[int, str] = DelayLine(2, -1, outages=[(3, 6)])
    out = []
    for k in range(10):
        line.send(k, k, report=f"r{k}" if k % 2 == 0 else None)
        out.append(line.receive(k))
    assert [s for s, _, _ in out] == [-1, -1, 0, 1, 2, 2, 2, 2, 6, 7]
    assert [age for _, _, age in out] == [0, 0, 0, 0, 0, 1, 2, 3, 0, 0]
    assert [r for _, r, _ in out] == [None, None, "r0", "r0", "r2", "r2", "r2", "r2", "r6", "r6"]  # r4 lost
    assert line.lost == 3


def test_a_negative_delay_is_refused():
    with pytest.raises(ValueError, match="delay_periods"):
        DelayLine(-1, 0)


def test_it_holds_only_the_periods_still_to_arrive():
    """A long run keeps delay_periods + 1 periods, not its whole history: a period that has arrived and been
    passed is gone, and asking for it again is an error, not a wrong sample."""
    line: DelayLine[int, str] = DelayLine(2, -1)
    for k in range(10):
        line.send(k, k)
        assert line.receive(k)[0] == max(-1, k - 2)
    with pytest.raises(ValueError, match="period 5 is no longer held"):
        line.receive(7)
