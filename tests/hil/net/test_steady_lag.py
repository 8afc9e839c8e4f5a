"""SteadyLag: the peer's state of a fixed lag, read from the states an inbox keeps."""

from __future__ import annotations

import random
from collections import deque

import pytest

from hil.net import wire
from hil.net.link import RECENT, Received
from hil.net.steady_lag import SteadyLag, default_margin
from hil.net.wire import MasterState

PERIOD = 1e-3


def received(j: int, boot: int = 7) -> Received:
    """The master's state of its period j, as an inbox keeps it."""
    payload = wire.encode(MasterState(j * PERIOD, 0.0, 0.0, 0.0, 0.0, 0.0), boot_id=boot, seq=j + 1, send_time_ns=j)
    return Received(wire.decode(payload, wire.MSG_MASTER_STATE), j, j)


def run(reader: SteadyLag, arrivals: dict[int, int], periods: range) -> dict[int, int]:
    """Feed the reader, period by period, the states that arrived by then (arrivals: state j -> the reading
    period it is first there in); return the master period of the state it picked in each period k."""
    recent: deque[Received] = deque(maxlen=RECENT)
    by_period: dict[int, list[int]] = {}
    for j, k in arrivals.items():
        by_period.setdefault(k, []).append(j)
    picked = {}
    for k in periods:
        for j in sorted(by_period.get(k, [])):
            if not recent or j > round(recent[-1].msg.t_s / PERIOD):  # an inbox drops states older than its newest
                recent.append(received(j))
        if recent:
            picked[k] = round(reader.pick(k, recent[-1], list(recent)).msg.t_s / PERIOD)
    return picked


def test_a_jittered_stream_is_read_at_one_fixed_lag() -> None:
    """States of period j reach the reader in period j + 3, or j + 4 one time in three: read as they come, one
    period in three repeats the state before; at the 0.95 quantile (no margin) every read is of period k - 4."""
    rng = random.Random(1)
    arrivals = {j: j + 3 + (rng.random() < 1 / 3) for j in range(3000)}
    newest = SteadyLag(PERIOD, quantile=0.0)
    steady = SteadyLag(PERIOD, quantile=0.95, window=500, margin=0)
    as_they_come = run(newest, arrivals, range(3, 3000))
    picked = run(steady, arrivals, range(3, 3000))
    assert sum(as_they_come[k] == as_they_come[k - 1] for k in range(5, 3000)) > 500  # the same state read twice
    assert steady.lag_periods == 4 and newest.lag_periods is None
    assert all(picked[k] == k - 4 for k in range(600, 3000))  # from the window on
    reads = len(picked)
    assert steady.stats()["older_than_newest_fraction"] == pytest.approx(2 / 3 * (reads - 500) / reads, abs=0.03)


def test_a_state_never_sent_is_replaced_by_the_one_before() -> None:
    arrivals = {j: j + 2 for j in range(200) if j != 150}  # the master skipped its period 150 (an overrun)
    reader = SteadyLag(PERIOD, quantile=0.5, window=10, margin=0)
    picked = run(reader, arrivals, range(2, 200))
    assert reader.lag_periods == 2
    assert picked[152] == 149 and picked[153] == 151  # 150 never came


def test_a_new_peer_incarnation_fixes_its_own_lag() -> None:
    reader = SteadyLag(PERIOD, quantile=0.5, window=5, margin=0)
    for k in range(10, 20):
        reader.pick(k, received(k - 3), [received(k - 3)])
    assert reader.lag_periods == 3
    restarted = received(0, boot=8)  # the peer restarted: its periods count from 0 again
    assert reader.pick(20, restarted, [received(16), restarted]) is restarted
    assert reader.lag_periods is None  # until its own window is full


def test_the_margin_keeps_the_lag_when_the_arrivals_drift_past_a_period_boundary() -> None:
    """States come in period j + 3 over the window, then in j + 4 from state 1500 on (the sender's work grew
    by the little that moved its arrivals past the start of a reading period): without a margin the reads go
    one period late from there on; with the default margin of one period every read after the window is of
    period k - 4."""
    arrivals = {j: j + 3 + (j >= 1500) for j in range(3000)}
    bare = SteadyLag(PERIOD, quantile=0.95, window=500, margin=0)
    kept = SteadyLag(PERIOD, quantile=0.95, window=500)
    bare_picked = run(bare, arrivals, range(3, 3000))
    kept_picked = run(kept, arrivals, range(3, 3000))
    assert bare.lag_periods == 3 and kept.lag_periods == 4
    assert all(bare_picked[k] == k - 4 for k in range(1505, 3000))  # a period later than over the window
    assert all(bare_picked[k] == k - 3 for k in range(600, 1500))
    assert all(kept_picked[k] == k - 4 for k in range(600, 3000))
    assert kept.stats()["margin_periods"] == 1


def test_bad_arguments() -> None:
    for kwargs in ({"period_s": 0.0}, {"quantile": 1.0}, {"quantile": -0.1}, {"window": 0}, {"margin": -1}):
        with pytest.raises(ValueError):
            SteadyLag(**{"period_s": PERIOD, **kwargs})


def test_the_default_margin_is_a_millisecond_of_periods() -> None:
    assert [SteadyLag(1.0 / rate).margin for rate in (250.0, 500.0, 1000.0, 2000.0, 4000.0)] == [1, 1, 1, 2, 4]
    assert default_margin(1.0 / 3000.0) == 3 and SteadyLag(1e-3, margin=0).margin == 0
