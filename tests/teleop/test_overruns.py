"""The engine's model of a loaded host's missed deadlines: the schedule has the figures it is given, and
the engine's sides skip their cycles as a station's loop does after an overrun."""

import numpy as np
import pytest

from teleop.engine import simulate
from teleop.overruns import Overruns
from teleop.scenario import Scenario


def stalls(runs: list[bool]) -> tuple[int, list[int]]:
    """The cycles run and the lengths of the runs of skipped periods."""
    lengths, cur = [], 0
    for r in runs:
        if r:
            if cur:
                lengths.append(cur)
            cur = 0
        else:
            cur += 1
    return sum(runs), lengths


def test_the_schedule_has_the_given_fraction_and_stall_length():
    o, steps = Overruns(fraction=0.3, skipped_mean=2.5), 200_000
    runs = o.schedule(steps, seed=7, side=0)
    cycles, lengths = stalls(runs)
    # an overrun per cycle with probability f: binomial, 5 sigma
    assert len(lengths) / cycles == pytest.approx(0.3, abs=5 * np.sqrt(0.3 * 0.7 / cycles))
    assert np.mean(lengths) == pytest.approx(2.5, rel=0.03)  # geometric, sd 1.9: 60,000 stalls, 5 sigma 1.5 %
    assert (steps - cycles) / steps == pytest.approx(o.skipped_fraction(), abs=0.01)
    assert runs[0]


def test_the_schedule_is_the_seeds_and_each_sides_own():
    o = Overruns(0.2, 1.5)
    assert o.schedule(1000, 3, 0) == o.schedule(1000, 3, 0)
    assert o.schedule(1000, 3, 0) != o.schedule(1000, 3, 1) != o.schedule(1000, 4, 1)
    assert Overruns().schedule(50, 0, 0) == [True] * 50


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"fraction": 0.95}, "overruns.fraction: must be in [0, 0.9]"), ({"skipped_mean": 0.5}, "overruns.skipped_mean")],
)
def test_bad_figures_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        Overruns(**kwargs)


def test_not_with_the_papers_timing_nor_through_can():
    with pytest.raises(ValueError, match="overruns: not with paper"):
        Scenario(paper=True, overruns=Overruns(0.1))
    with pytest.raises(ValueError, match="overruns: not through CAN"):
        simulate(Scenario(duration_s=0.1, overruns=Overruns(0.1)), through_can=True)


def test_a_side_that_skips_holds_its_values_and_its_peer_keeps_the_newest_sample():
    sc = Scenario(delay_ms=10.0, duration_s=2.0, overruns=Overruns(0.3, 2.0))
    tr = simulate(sc).trace
    steps = len(tr["t"])
    runs_m, runs_s = (np.array(sc.overruns.schedule(steps, sc.seed, side)) for side in (0, 1))
    moving = np.abs(np.diff(tr["x_m"])) > 0
    # the master's trace changes only in periods it runs (it moves: the pulse pushes it)
    assert moving.sum() > steps / 2 and not moving[~runs_m[1:]].any()
    assert not (np.diff(tr["x_s"]) != 0)[~runs_s[1:]].any()
    # the slave's view of the master: what the master sent 10 periods before, or older when it skipped then
    sent_at = np.maximum.accumulate(np.where(runs_m, np.arange(steps), 0))
    k = np.arange(20, steps)
    k = k[runs_s[k]]
    assert np.array_equal(tr["x_m_delayed"][k], tr["x_m"][sent_at[k - 10]])


def test_a_runs_measured_overruns_are_its_heavier_stations():
    master = {"overrun_fraction": 0.05, "overruns": 50, "skipped_deadlines": 80}
    slave = {"overrun_fraction": 0.08, "overruns": 80, "skipped_deadlines": 96}
    assert Overruns.measured([master, slave]) == Overruns(0.08, 1.6)
    quiet = {"overrun_fraction": 0.0, "overruns": 0, "skipped_deadlines": 0}
    assert Overruns.measured([quiet, quiet]) == Overruns()
    assert Overruns.measured([{"overrun_fraction": 0.95, "overruns": 10, "skipped_deadlines": 10}]).fraction == 0.9
