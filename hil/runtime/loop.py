"""The real-time cycle runner: a cycle function called on absolute deadlines of CLOCK_MONOTONIC.

Deadline k is `start_ns + k * period_ns`. The runner sleeps until `spin_us` before the deadline
(time.sleep is clock_nanosleep on Linux; the thread's timer slack is set to 1 ns) and spins the
rest. Period error = actual cycle start - deadline; work = cycle end - cycle start (the control
thread's time per cycle, the wait excluded). A cycle that ends after the next deadline is
an overrun: the runner counts it and skips to the first deadline still in the future (it does not
run the missed cycles in a burst); the skipped deadlines are counted too.

When the loop starts, the heap is collected and frozen (`gc.freeze`), and it is unfrozen when the loop
ends: the collections that allocations trigger in the cycles then never scan the objects of the set-up
(measured in a 2 kHz station: a generation-1 collection took 0.6-1.3 ms before, 60-80 us frozen).

`TraceQueue` hands cycle records to a writer thread, so the control thread never does file I/O.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from hil.runtime.scheduling import helper_priority, raise_other_threads, restore_threads, try_sched_fifo

PR_SET_TIMERSLACK = 29
M_ARENA_MAX = -8  # glibc mallopt parameter
_HIST_BINS = 100_001  # period-error histogram: 1 us bins up to 100 ms, last bin = overflow
_MAX_SLEEP_S = 0.02  # sleep in chunks at most this long, so stop() is seen quickly

CycleFn = Callable[[int, int], object]


class TraceSink(Protocol):
    """Where a TraceQueue writes: `hil.record.trace.TraceWriter`, or a TeeSink of one and a RerunSink."""

    columns: list[str]

    def append_rows(self, rows: np.ndarray) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...


def set_timer_slack_ns(slack_ns: int = 1) -> bool:
    """Set the calling thread's timer slack (prctl PR_SET_TIMERSLACK); False if not possible."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def limit_malloc_arenas(count: int = 2) -> bool:
    """Cap glibc's malloc arenas (mallopt M_ARENA_MAX); False where not possible (not glibc).

    By default glibc adds an arena (up to 8 per core) whenever a thread finds the others locked, and
    an arena keeps the memory it has touched: a station's Zenoh, writer and drive threads on a loaded
    machine then grow its resident memory in steps (measured: +10 MB in one minute of a 30-minute
    soak with multi-second stalls). Call it before the threads start.
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.mallopt(M_ARENA_MAX, count) == 1
    except (OSError, AttributeError):
        return False


class CycleLoop:
    """Run `cycle(k, deadline_ns)` at `rate_hz` on absolute deadlines until stop() or `duration_s`.

    k is the deadline index (station time = k / rate_hz s); it jumps after an overrun. During a
    cycle, `late_ns` holds its period error. stop() only sets a flag: it is safe from a signal
    handler or another thread. `switch_interval_s` lowers the interpreter's GIL switch interval
    while running (process-wide; restored after), so other Python threads cannot hold the GIL for
    the default 5 ms when the control thread wakes; None leaves it alone. `fifo_priority` asks for
    SCHED_FIFO for the calling thread while it runs (falls back silently; see `realtime` and `sched`; the thread's
    scheduling is restored after): the processes sharing the cores then no longer preempt the cycle. With it,
    the process's other threads run in SCHED_FIFO one priority lower while the loop runs
    (`hil.runtime.scheduling.raise_other_threads`; `helpers_raised` counts them), so that none of them is
    preempted while it holds the GIL the cycle waits for; `raise_helpers=False` leaves them alone.
    """

    def __init__(
        self,
        cycle: CycleFn,
        rate_hz: float = 1000.0,
        *,
        duration_s: float | None = None,
        spin_us: float = 100.0,
        fifo_priority: int | None = None,
        switch_interval_s: float | None = 1e-4,
        raise_helpers: bool = True,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        if duration_s is not None and not duration_s >= 0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        self.cycle = cycle
        self.rate_hz = rate_hz
        self.period_ns = round(1e9 / rate_hz)
        self.duration_s = duration_s
        self.spin_ns = int(spin_us * 1000)
        self.fifo_priority = fifo_priority
        self.switch_interval_s = switch_interval_s
        self.raise_helpers = raise_helpers
        self.sched = "not started"
        self.helpers_raised = 0  # other threads of the process run in SCHED_FIFO one priority lower
        self.realtime = False  # whether run() got SCHED_FIFO
        self.late_ns = 0
        self._stop = False
        self._reset_stats()

    def stop(self) -> None:
        """Ask the loop to end after the current cycle (signal-handler and thread safe)."""
        self._stop = True

    def _reset_stats(self) -> None:
        self._hist = [0] * _HIST_BINS
        self._work_hist = [0] * _HIST_BINS
        self._max_err_ns = 0
        self._max_work_ns = 0
        self.cycles = 0
        self.overruns = 0
        self.skipped = 0
        self._wall_s = 0.0
        self._thread_cpu_s = 0.0
        self._process_cpu_s = 0.0

    def run(self) -> dict[str, float]:
        """Run in the calling thread until stopped; return `stats()`. Exceptions of the cycle propagate."""
        self._reset_stats()
        set_timer_slack_ns(1)
        old_sched = os.sched_getscheduler(0), os.sched_getparam(0)
        self.realtime, self.sched = (
            (False, "SCHED_OTHER") if self.fifo_priority is None else try_sched_fifo(self.fifo_priority)
        )
        helpers = []
        if self.realtime and self.raise_helpers and self.fifo_priority is not None:
            helpers_at = helper_priority(self.fifo_priority)
            helpers = raise_other_threads(helpers_at)
            self.helpers_raised = len(helpers)
            if helpers:
                self.sched += f", {len(helpers)} other threads SCHED_FIFO {helpers_at}"
        old_switch = sys.getswitchinterval()
        if self.switch_interval_s is not None:
            sys.setswitchinterval(self.switch_interval_s)
        frozen_before = gc.get_freeze_count()
        gc.collect()
        gc.freeze()
        period, spin, hist, work_hist, top = self.period_ns, self.spin_ns, self._hist, self._work_hist, _HIST_BINS - 1
        cycle, now = self.cycle, time.monotonic_ns
        thread_cpu0, process_cpu0 = time.thread_time(), time.process_time()
        start = now() + period
        end_ns = None if self.duration_s is None else start + int(self.duration_s * 1e9)
        n_deadlines = math.inf if end_ns is None else -(-(end_ns - start) // period)  # deadlines before end_ns
        deadline, k = start, 0
        try:
            while not self._stop and (end_ns is None or deadline < end_ns):
                self._wait_until(deadline, spin)
                if self._stop:
                    break
                t = now()
                err = t - deadline
                self.late_ns = err
                hist[min(err // 1000, top)] += 1
                if err > self._max_err_ns:
                    self._max_err_ns = err
                self.cycles += 1
                cycle(k, deadline)
                done = now()
                work = done - t
                work_hist[min(work // 1000, top)] += 1
                if work > self._max_work_ns:
                    self._max_work_ns = work
                k += 1
                deadline += period
                if done > deadline:
                    self.overruns += 1
                    nk = (done - start) // period + 1
                    self.skipped += min(nk, n_deadlines) - k
                    k, deadline = nk, start + nk * period
        finally:
            self._wall_s = max(now() - start, 1) / 1e9
            self._thread_cpu_s = time.thread_time() - thread_cpu0
            self._process_cpu_s = time.process_time() - process_cpu0
            sys.setswitchinterval(old_switch)
            if not frozen_before:  # the caller's own frozen objects stay frozen
                gc.unfreeze()
            restore_threads(helpers)
            if self.realtime:
                os.sched_setscheduler(0, *old_sched)
        return self.stats()

    def _wait_until(self, deadline: int, spin: int) -> None:
        now = time.monotonic_ns
        while not self._stop:
            left = deadline - spin - now()
            if left <= 0:
                break
            time.sleep(min(left / 1e9, _MAX_SLEEP_S))
        while now() < deadline:
            pass

    def _percentile_us(self, q: float, hist: list[int] | None = None) -> float:
        n = self.cycles
        if n == 0:
            return 0.0
        rank = max(1, math.ceil(q * n))
        seen = 0
        for b, c in enumerate(self._hist if hist is None else hist):
            seen += c
            if seen >= rank:
                return float(b)
        return float(_HIST_BINS - 1)

    def stats(self) -> dict[str, float]:
        """{rate_hz, period_error_p50_us, period_error_p99_us, overruns, cpu_percent} plus extras.

        work_*_us: the control thread's time per cycle, from its start to the end of its work (the wait
        excluded). Percentiles have 1 us resolution (floor). cpu_percent is the control thread's CPU time
        over wall time; process_cpu_percent counts all threads (can exceed 100 on several cores).
        """
        wall = self._wall_s
        return {
            "rate_hz": self.cycles / wall if wall else 0.0,
            "period_error_p50_us": self._percentile_us(0.50),
            "period_error_p99_us": self._percentile_us(0.99),
            "overruns": self.overruns,
            "cpu_percent": 100.0 * self._thread_cpu_s / wall if wall else 0.0,
            "cycles": self.cycles,
            "skipped_deadlines": self.skipped,
            "overrun_fraction": self.overruns / self.cycles if self.cycles else 0.0,
            "period_error_max_us": self._max_err_ns / 1000,
            "work_p50_us": self._percentile_us(0.50, self._work_hist),
            "work_p99_us": self._percentile_us(0.99, self._work_hist),
            "work_max_us": self._max_work_ns / 1000,
            "process_cpu_percent": 100.0 * self._process_cpu_s / wall if wall else 0.0,
            "duration_s": wall,
        }


class TraceQueue:
    """Rows from the control thread to a trace sink (a TraceWriter, or a TeeSink of one) on a writer thread.

    The rows go into a ring of `maxlen` rows of float64 that put() fills in place: put() never blocks
    and costs the control thread one conversion of its row (a few us); a row that finds the ring full
    is counted in `dropped`, and so is every row after one that is not a row of numbers of the trace's
    width (close() raises that error, as it does the writer's). The writer thread wakes every `poll_s`,
    copies what is queued out of the ring in at most two blocks (short C calls, so it never holds the GIL
    for long) and hands them to the sink, and flushes the sink when idle: the rows on disk lag by at most
    about the sink's flush interval plus `poll_s`. close() drains, flushes and closes the sink.
    """

    def __init__(self, writer: TraceSink, maxlen: int = 2000, poll_s: float = 0.02) -> None:
        self.writer = writer
        self.maxlen = maxlen
        self.poll_s = poll_s
        self.dropped = 0
        self.error: BaseException | None = None
        self._ring = np.zeros((maxlen, len(writer.columns)))
        self._put = 0  # rows put so far (the control thread alone writes it)
        self._taken = 0  # rows the writer thread has copied out (it alone writes it)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._drain_loop, name="trace-writer", daemon=True)
        self._thread.start()

    def put(self, row: Sequence[float]) -> bool:
        """Queue one row (column order of the writer); False (and counted) if the queue is full."""
        if self.queued >= self.maxlen or self.error is not None:
            self.dropped += 1
            return False
        try:
            self._ring[self._put % self.maxlen] = row
        except (TypeError, ValueError) as exc:  # not a row of the trace's numbers: kept for close()
            self.error = ValueError(f"trace row {self._put}: {exc}")
            self.dropped += 1
            return False
        self._put += 1
        return True

    @property
    def queued(self) -> int:
        """Rows put and not yet handed to the sink."""
        return self._put - self._taken

    def _drain(self) -> None:
        end, taken = self._put, self._taken
        while taken < end:
            start = taken % self.maxlen
            stop = min(start + end - taken, self.maxlen)
            self.writer.append_rows(self._ring[start:stop].copy())
            taken += stop - start
            self._taken = taken

    def _drain_loop(self) -> None:
        try:
            while not self._closing.wait(self.poll_s):
                if self.queued:
                    self._drain()
                else:
                    self.writer.flush()
            self._drain()
        except BaseException as exc:  # keep the failure for close(); the control thread goes on
            self.error = exc

    def close(self) -> None:
        """Stop the writer thread, write every queued row and close the trace; then raise the error that
        stopped the trace, if one did (a writer's, or a bad row's: the rows before it are kept)."""
        self._closing.set()
        self._thread.join()
        try:
            self.writer.close()
        except Exception:
            if self.error is None:
                raise
        if self.error is not None:
            raise self.error

    def __enter__(self) -> TraceQueue:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
