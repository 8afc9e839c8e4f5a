"""Delay model: seeded statistics, loss/duplication rates, outages, changes, schedules."""

from __future__ import annotations

import io
import json
import math
import time

import numpy as np
import pytest

from hil.cli_errors import UsageError
from netem.model import Link, LinkParams, NetemModel, ScheduleRunner, load_schedule, parse_change

N = 20_000


def _draws_ms(params: LinkParams, seed: int = 1, reliable: bool = False) -> np.ndarray:
    link = Link(params, seed=seed)
    out = [t for _ in range(N) for t in link.plan(0, reliable)]
    return np.array(out, dtype=np.float64) / 1e6


def test_constant_delay_is_exact() -> None:
    d = _draws_ms(LinkParams(delay_ms=200.0))
    assert np.all(d == 200.0)


@pytest.mark.parametrize("distribution", ["uniform", "normal", "pareto"])
def test_jitter_has_mean_t_and_requested_spread(distribution: str) -> None:
    d = _draws_ms(LinkParams(delay_ms=100.0, jitter_ms=5.0, distribution=distribution))
    assert abs(d.mean() - 100.0) < 0.15
    assert abs(d.std() - 5.0) < 0.35
    if distribution == "uniform":
        assert d.min() >= 100 - 5 * math.sqrt(3) - 1e-6 and d.max() <= 100 + 5 * math.sqrt(3) + 1e-6
    if distribution == "pareto":  # heavy upper tail, bounded below
        assert d.min() >= 100 - 5 * 1.7321 - 1e-3
        assert np.percentile(d, 99.9) - 100 > 100 - np.percentile(d, 0.1)


def test_jitter_never_makes_negative_delay() -> None:
    assert _draws_ms(LinkParams(delay_ms=1.0, jitter_ms=5.0)).min() >= 0.0


def test_same_seed_same_draws_other_seed_differs() -> None:
    p = LinkParams(delay_ms=10.0, jitter_ms=1.0, loss_pct=5.0)
    a, b, c = (_draws_ms(p, seed=s)[:500] for s in (7, 7, 8))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_loss_and_duplication_rates() -> None:
    link = Link(LinkParams(delay_ms=5.0, loss_pct=10.0, duplicate_pct=20.0), seed=3)
    outs = [len(link.plan(0, reliable=False)) for _ in range(N)]
    lost = outs.count(0) / N
    dup = outs.count(2) / (N - outs.count(0))
    assert abs(lost - 0.10) < 0.01 and abs(dup - 0.20) < 0.012
    assert link.counts["lost"] == outs.count(0) and link.counts["duplicated"] == outs.count(2)


def test_reliable_ignores_loss_and_duplication() -> None:
    link = Link(LinkParams(delay_ms=5.0, loss_pct=50.0, duplicate_pct=50.0), seed=3)
    assert all(len(link.plan(0, reliable=True)) == 1 for _ in range(2000))


def test_outage_holds_reliable_until_end_and_drops_unreliable() -> None:
    link = Link(LinkParams(delay_ms=10.0))
    link.outage(1_000_000_000, 500_000_000)
    assert link.plan(900_000_000, True) == [910_000_000]  # before the outage
    assert link.plan(1_200_000_000, True) == [1_510_000_000]  # held: released at end + T
    assert link.plan(1_200_000_000, False) == []  # datagram sent while down: lost
    assert link.plan(1_500_000_000, False) == [1_510_000_000]  # link back up
    assert link.counts["outage_held"] == 1 and link.counts["outage_dropped"] == 1


@pytest.mark.parametrize(
    "kwargs",
    [{"delay_ms": -5}, {"delay_ms": float("nan")}, {"delay_ms": "abc"}, {"jitter_ms": -1},
     {"loss_pct": 101}, {"duplicate_pct": -0.1}, {"distribution": "cauchy"}, {"delay_ms": True}],
)
def test_bad_params_are_usage_errors(kwargs: dict) -> None:
    with pytest.raises(UsageError):
        LinkParams(**kwargs)


def test_parse_change_rejects_unknown_keys_and_bad_outage() -> None:
    with pytest.raises(UsageError, match="unknown"):
        parse_change({"delay": 5})
    with pytest.raises(UsageError, match="outage_s"):
        parse_change({"outage_s": -1})


def test_apply_changes_one_direction_and_logs_with_time() -> None:
    log = io.StringIO()
    model = NetemModel(LinkParams(delay_ms=200.0), log=log)
    before = time.time_ns()
    record = model.apply({"delay_ms": 300.0, "direction": "up"}, source="test")
    assert model.links["up"].params.delay_ms == 300.0 and model.links["down"].params.delay_ms == 200.0
    assert record["directions"] == ["up"] and record["time_ns"] >= before
    assert record["time_utc"].endswith("Z") and "test set up" in log.getvalue()
    assert model.changes == [record]
    assert model.links["up"].plan(0, True) == [300_000_000]  # takes effect for the next packet


def test_apply_rejects_unknown_direction() -> None:
    with pytest.raises(UsageError, match="direction"):
        NetemModel(LinkParams(), log=None).apply({"delay_ms": 1, "direction": "sideways"})


def test_schedule_file_loads_sorted(tmp_path) -> None:
    path = tmp_path / "s.json"
    path.write_text(json.dumps([{"at_s": 2, "delay_ms": 500}, {"at_s": 1, "outage_s": 0.5, "direction": "up"}]))
    entries = load_schedule(path)
    assert [e.at_s for e in entries] == [1.0, 2.0] and entries[1].change == {"delay_ms": 500}


@pytest.mark.parametrize(
    "text, match",
    [(None, "cannot read"), ("{nope", "not valid JSON"), ('{"at_s": 1}', "list"), ('[{"delay_ms": 1}]', "at_s"),
     ('[{"at_s": -1}]', "at_s"), ('[{"at_s": 1, "delay_ms": -5}]', "entry 0")],
)
def test_bad_schedule_is_one_usage_error(tmp_path, text, match) -> None:
    path = tmp_path / "s.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(UsageError, match=match):
        load_schedule(path)


def test_schedule_runner_applies_entries_in_time() -> None:
    model = NetemModel(LinkParams(delay_ms=10.0), log=None)
    runner = ScheduleRunner(model, [e for e in _entries()])
    runner.start()
    deadline = time.monotonic() + 20
    while len(model.changes) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    runner.stop()
    assert [c["source"] for c in model.changes] == ["schedule@0.01s", "schedule@0.02s"]
    assert model.links["up"].params.delay_ms == 30.0


def _entries():
    from netem.model import ScheduleEntry

    return [ScheduleEntry(0.01, {"delay_ms": 20.0}), ScheduleEntry(0.02, {"delay_ms": 30.0})]
