"""Whether the tests may take SCHED_FIFO here, so that a test can expect either outcome of asking for it."""

from __future__ import annotations

import functools
import os
import threading


@functools.cache
def fifo_allowed() -> bool:
    """True if a thread may take SCHED_FIFO (root or CAP_SYS_NICE); probed in a thread of its own."""
    ok: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            ok.append(True)
        except OSError:
            ok.append(False)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return ok[0]
