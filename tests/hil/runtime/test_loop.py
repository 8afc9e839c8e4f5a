"""Cycle runner logic (never asserts on timing precision) and the trace writer thread."""

from __future__ import annotations

import gc
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil.record.trace import TraceWriter, read_trace
from hil.runtime.loop import CycleLoop, TraceQueue, limit_malloc_arenas
from tests.scheduling import fifo_allowed
from tests.waiting import wait_for

STATS_KEYS = {"rate_hz", "period_error_p50_us", "period_error_p99_us", "overruns", "cpu_percent"}


def test_stats_keys_and_sanity() -> None:
    ks: list[int] = []
    loop = CycleLoop(lambda k, d: ks.append(k), rate_hz=500.0, duration_s=0.3)
    stats = loop.run()
    assert stats.keys() >= STATS_KEYS
    assert stats["cycles"] == len(ks) > 0
    assert ks == sorted(set(ks)) and ks[0] == 0
    assert 0 < stats["rate_hz"] < 10_000
    assert 0 <= stats["period_error_p50_us"] <= stats["period_error_p99_us"] <= stats["period_error_max_us"] + 1
    assert 0 <= stats["cpu_percent"] <= 100 * (os.cpu_count() or 1) + 5
    assert stats["overruns"] >= 0 and stats["cycles"] <= 0.3 * 500 + 1


def test_work_per_cycle_counts_the_cycle_and_not_the_wait() -> None:
    """Each cycle spins 400 us: its work is at least that; at 200 Hz the waits (5 ms) are not in it."""
    spans: list[int] = []

    def cycle(k: int, deadline_ns: int) -> None:
        t0 = time.monotonic_ns()
        while time.monotonic_ns() - t0 < 400_000:
            pass
        spans.append(time.monotonic_ns() - t0)

    stats = CycleLoop(cycle, rate_hz=200.0, duration_s=0.3).run()
    assert stats["cycles"] == len(spans) > 0
    # the work of a cycle contains its spin (1 us bins, floor); a wait counted in would make it >= 4600 us
    assert 400 <= stats["work_p50_us"] <= stats["work_p99_us"] <= stats["work_max_us"]
    assert stats["work_p50_us"] < min(spans) / 1000 + 4000


def test_deadlines_are_absolute_and_start_is_not_early() -> None:
    seen: list[tuple[int, int, int]] = []

    def cycle(k: int, deadline_ns: int) -> None:
        seen.append((k, deadline_ns, time.monotonic_ns()))

    CycleLoop(cycle, rate_hz=200.0, duration_s=0.2).run()
    k0, d0, _ = seen[0]
    for k, d, started in seen:
        assert d == d0 + (k - k0) * 5_000_000
        assert started >= d


def test_overruns_skip_missed_deadlines_without_burst() -> None:
    ks: list[int] = []

    def slow(k: int, deadline_ns: int) -> None:
        ks.append(k)
        if len(ks) % 2 == 0:
            time.sleep(0.0035)  # 3.5 periods at 1 kHz

    stats = CycleLoop(slow, rate_hz=1000.0, duration_s=0.4).run()
    slow_cycles = len(ks) // 2
    assert stats["overruns"] >= slow_cycles  # each slow cycle overruns (other stalls may add more)
    assert stats["skipped_deadlines"] >= 3 * slow_cycles  # ... and skips at least 3 deadlines
    assert stats["cycles"] + stats["skipped_deadlines"] <= 0.4 * 1000 + 1
    assert all(b > a for a, b in zip(ks, ks[1:], strict=False))
    assert any(b - a >= 4 for a, b in zip(ks, ks[1:], strict=False))  # deadlines were skipped, not replayed


def test_stop_from_another_thread() -> None:
    """Another thread stops the loop once it is cycling (run() collects the heap first, which in a big test
    process takes longer than any fixed wait would allow)."""
    cycling = threading.Event()
    loop = CycleLoop(lambda k, d: cycling.set(), rate_hz=1000.0)

    def stop_once_cycling() -> None:
        cycling.wait(30.0)  # then stop in any case: a loop that never cycled fails the assertion, not hangs
        loop.stop()

    stopper = threading.Thread(target=stop_once_cycling)
    stopper.start()
    stats = loop.run()
    stopper.join()
    assert cycling.is_set() and stats["cycles"] > 0


def test_stop_from_signal_handler() -> None:
    loop = CycleLoop(lambda k, d: None, rate_hz=100.0)
    old = signal.signal(signal.SIGUSR1, lambda *_: loop.stop())
    try:
        threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGUSR1)).start()
        t0 = time.monotonic()
        loop.run()
        assert time.monotonic() - t0 < 5.0
    finally:
        signal.signal(signal.SIGUSR1, old)


def test_duration_is_honoured_loosely() -> None:
    t0 = time.monotonic()
    stats = CycleLoop(lambda k, d: None, rate_hz=1000.0, duration_s=0.5).run()
    assert 0.4 < time.monotonic() - t0 < 3.0
    assert 0.4 < stats["duration_s"] < 3.0
    assert stats["cycles"] <= 501


def test_cycle_exception_propagates_and_restores_switch_interval() -> None:
    import sys

    before = sys.getswitchinterval()

    calls: list[int] = []

    def boom(k: int, d: int) -> None:
        calls.append(k)
        if len(calls) == 4:  # the fourth cycle, whatever its k (k jumps over the deadlines an overrun skips)
            raise RuntimeError("boom")

    loop = CycleLoop(boom, rate_hz=1000.0, duration_s=5.0)
    with pytest.raises(RuntimeError):
        loop.run()
    assert loop.stats()["cycles"] == 4
    assert sys.getswitchinterval() == before


def test_the_heap_is_frozen_while_the_loop_runs_and_unfrozen_after() -> None:
    """Objects made before run() sit in the permanent generation during the cycles (the collections the cycles
    trigger do not scan them), also when a cycle raises; a caller's own frozen objects stay frozen after."""
    assert gc.get_freeze_count() == 0  # nothing in this process froze the heap
    setup = [[] for _ in range(1000)]  # tracked containers made before the loop
    seen: list[int] = []

    def cycle(k: int, d: int) -> None:
        seen.append(gc.get_freeze_count())
        if len(seen) == 3:
            raise RuntimeError("third cycle")

    with pytest.raises(RuntimeError):
        CycleLoop(cycle, rate_hz=1000.0, duration_s=5.0).run()
    assert len(seen) == 3 and min(seen) >= len(setup) and gc.get_freeze_count() == 0
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        CycleLoop(lambda k, d: None, rate_hz=1000.0, duration_s=0.005).run()
        assert gc.get_freeze_count() >= frozen
    finally:
        gc.unfreeze()


def _in_thread(fn):  # the scheduling of pytest's own thread stays as it is, whatever fn does to its thread
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


@pytest.mark.skipif(not fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
def test_fifo_priority_holds_during_the_cycles_and_is_restored_after() -> None:
    def run() -> tuple[str, set[int], int]:
        seen: set[int] = set()
        loop = CycleLoop(lambda k, d: seen.add(os.sched_getscheduler(0)), rate_hz=500.0, duration_s=0.05,
                         fifo_priority=7)  # fmt: skip
        loop.run()
        return loop.sched, seen, os.sched_getscheduler(0)

    sched, during, after = _in_thread(run)
    assert sched.startswith("SCHED_FIFO 7") and during == {os.SCHED_FIFO}
    assert after == os.SCHED_OTHER


@pytest.mark.skipif(not fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE")
@pytest.mark.parametrize("raise_helpers", [True, False])
def test_the_other_threads_run_one_priority_lower_during_the_cycles_when_asked(raise_helpers: bool) -> None:
    release = threading.Event()
    helper = threading.Thread(target=release.wait, name="helper")
    helper.start()
    tid = helper.native_id

    def run() -> tuple[str, int, set[tuple[int, int]]]:
        seen: set[tuple[int, int]] = set()

        def cycle(k: int, d: int) -> None:
            seen.add((os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority))

        loop = CycleLoop(cycle, rate_hz=500.0, duration_s=0.05, fifo_priority=7, raise_helpers=raise_helpers)
        loop.run()
        return loop.sched, loop.helpers_raised, seen

    try:
        sched, raised, during = _in_thread(run)
        after = os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
    finally:
        release.set()
        helper.join()
    assert after == (os.SCHED_OTHER, 0)
    if raise_helpers:  # the helper, and pytest's own thread waiting for the loop's
        assert during == {(os.SCHED_FIFO, 6)} and raised >= 2
        assert sched == f"SCHED_FIFO 7, {raised} other threads SCHED_FIFO 6"
    else:
        assert during == {(os.SCHED_OTHER, 0)} and raised == 0 and sched == "SCHED_FIFO 7"


@pytest.mark.skipif(fifo_allowed(), reason="SCHED_FIFO is allowed here: nothing is refused")
def test_a_refused_fifo_priority_runs_with_normal_scheduling_and_says_why() -> None:
    def run() -> tuple[str, dict[str, float]]:
        loop = CycleLoop(lambda k, d: None, rate_hz=500.0, duration_s=0.05, fifo_priority=7)
        return loop.sched, loop.run()

    sched, stats = _in_thread(run)
    assert sched.startswith("SCHED_OTHER (SCHED_FIFO refused:") and stats["cycles"] > 0


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        CycleLoop(lambda k, d: None, rate_hz=0.0)
    with pytest.raises(ValueError):
        CycleLoop(lambda k, d: None, duration_s=-1.0)


def test_trace_queue_drains_and_close_flushes(tmp_path: Path) -> None:
    path = tmp_path / "t.arrows"
    q = TraceQueue(TraceWriter(path, ["k", "x"], flush_every_s=0.1), maxlen=10_000)
    for k in range(3000):
        assert q.put((float(k), 2.0 * k))
    deadline = time.monotonic() + 5.0
    while q.writer.rows_written < 3000 and time.monotonic() < deadline:
        time.sleep(0.02)  # the writer thread alone brings rows to disk
    assert q.writer.rows_written == 3000
    assert len(read_trace(path)["k"]) == 3000
    q.put((3000.0, 6000.0))
    q.close()
    data = read_trace(path)
    assert list(data["k"]) == [float(k) for k in range(3001)]
    assert q.dropped == 0


def test_trace_queue_wraps_its_ring_in_order(tmp_path: Path) -> None:
    path = tmp_path / "t.arrows"
    q = TraceQueue(TraceWriter(path, ["k", "x"], flush_every_s=0.05), maxlen=64, poll_s=0.002)
    for k in range(1000):  # 15 times round the ring, rows taken out in one block or two
        wait_for(lambda: q.queued < q.maxlen, 5.0, "room in the ring (the writer thread takes rows out)")
        assert q.put((float(k), -0.5 * k))
    q.close()
    data = read_trace(path)
    assert data["k"].tolist() == [float(k) for k in range(1000)]
    assert data["x"].tolist() == [-0.5 * k for k in range(1000)]
    assert q.dropped == 0


def test_a_bad_row_stops_the_trace_not_the_control_thread(tmp_path: Path) -> None:
    q = TraceQueue(TraceWriter(tmp_path / "t.arrows", ["k", "x"]), maxlen=16)
    assert q.put((0.0, 1.0))
    assert not q.put((1.0, 2.0, 3.0))  # three values for two columns
    assert not q.put((2.0, 4.0))  # the trace stops at the bad row
    assert q.dropped == 2
    with pytest.raises(ValueError, match="trace row 1: .*"):
        q.close()
    assert read_trace(tmp_path / "t.arrows")["k"].tolist() == [0.0]


def test_trace_queue_counts_drops_when_full(tmp_path: Path) -> None:
    writer = TraceWriter(tmp_path / "t.arrows", ["k"])
    gate = threading.Event()
    original = writer.append_rows

    def stalled_append(rows: np.ndarray) -> None:
        gate.wait(5.0)  # a stalled disk
        original(rows)

    writer.append_rows = stalled_append  # type: ignore[method-assign]
    q = TraceQueue(writer, maxlen=5, poll_s=0.005)
    results = [q.put((float(k),)) for k in range(50)]
    assert q.dropped == results.count(False) >= 40
    gate.set()
    q.close()
    assert len(read_trace(tmp_path / "t.arrows")["k"]) == results.count(True)


def test_malloc_arenas_can_be_capped_on_glibc():
    if not os.path.exists("/lib/x86_64-linux-gnu/libc.so.6") and not os.path.exists("/usr/lib/libc.so.6"):
        pytest.skip("not a glibc system")
    assert limit_malloc_arenas(2) is True
