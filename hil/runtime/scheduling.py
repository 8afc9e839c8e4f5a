"""Real-time scheduling of a station's control thread (SCHED_FIFO), kept light: a command's parser imports it."""

from __future__ import annotations

import os
import threading

RT_PRIORITY = 50  # the stations' SCHED_FIFO priority for their control threads, as ros2_control's controller manager


def try_sched_fifo(priority: int) -> tuple[bool, str]:
    """Try SCHED_FIFO at `priority` for the calling thread; return whether it was obtained and a note of what
    the thread runs with."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return False, f"SCHED_OTHER (SCHED_FIFO refused: {exc})"
    return True, f"SCHED_FIFO {priority}"


def helper_priority(priority: int) -> int:
    """The SCHED_FIFO priority of the threads that serve a control thread at `priority` (a station's other
    threads, the demo's netem proxy): one below it, at least 1; 0 (normal scheduling) for a priority of 0."""
    return max(1, priority - 1) if priority > 0 else 0


SavedScheduling = list[tuple[int, int, os.sched_param]]  # (thread id, policy, parameters) before a change


def _thread_ids() -> list[int]:
    """Every thread of the process (Linux: /proc/self/task, Zenoh's own threads included), else the Python ones."""
    try:
        return [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        return [t.native_id for t in threading.enumerate() if t.native_id is not None]


def raise_other_threads(priority: int) -> SavedScheduling:
    """Put the process's other threads in SCHED_FIFO at `priority`; return what each had, for
    `restore_threads`. A thread that refuses (or has ended) is left as it is.

    Why: the control thread in SCHED_FIFO still needs the GIL, and a normally scheduled thread of the
    process that holds it (the Zenoh sender, the trace writer, the emulated drive's timers) can be
    preempted by any other process while it does: the control thread then waits for that thread's next
    turn on a core. Zenoh's own threads (its I/O and timers, no GIL) carry the peer's states: preempted,
    they deliver them late. Just below the control thread, such a thread finishes its piece of work first.
    These threads block on queues, sockets and timers between short pieces of work, so they do not starve
    the rest of the machine; a thread that spun would (the kernel's real-time throttling still leaves the
    others 5 % of each core)."""
    me = threading.get_native_id()
    saved: SavedScheduling = []
    for tid in _thread_ids():
        if tid == me:
            continue
        try:
            before = os.sched_getscheduler(tid), os.sched_getparam(tid)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError):
            continue
        saved.append((tid, *before))
    return saved


def restore_threads(saved: SavedScheduling) -> None:
    """Give each thread of `raise_other_threads` its scheduling back (threads that have ended are skipped)."""
    for tid, policy, param in saved:
        try:
            os.sched_setscheduler(tid, policy, param)
        except OSError:
            continue
