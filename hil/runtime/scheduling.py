"""Real-time scheduling of a station's control thread (SCHED_FIFO), kept light: a command's parser imports it."""

from __future__ import annotations

import os

RT_PRIORITY = 50  # the stations' SCHED_FIFO priority for their control threads, as ros2_control's controller manager


def try_sched_fifo(priority: int) -> tuple[bool, str]:
    """Try SCHED_FIFO at `priority` for the calling thread; return whether it was obtained and a note of what
    the thread runs with."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return False, f"SCHED_OTHER (SCHED_FIFO refused: {exc})"
    return True, f"SCHED_FIFO {priority}"
